"""train.losses: the Any4D loss terms against hand-computed and analytic values, masking, averaging, DDP.

The synthetic cases are built by hand: GT points are composed from GT rays, depths and poses (so the
GT is self-consistent), and the "exact" prediction is the GT divided by the sample's scale z.
"""

from __future__ import annotations

import math

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp
import torch.nn.functional as F

from model.rotation import canonical_quat, quat_to_rotmat
from train.losses import TERMS, LossConfig, any4d_loss, compose_normalised_points, f_log

DT = torch.float64
FLAGS = ("sup_depth", "sup_rays", "sup_pose", "sup_scene_flow")
PLANES = ("ray_dirs", "depth_along_ray", "scene_flow", "conf", "non_ambiguous_mask_logits")


def make_case(b=2, v=2, h=4, w=4, seed=0):
    """(batch, exact pred, z): random self-consistent GT; pred = GT / z (metric_scale = z)."""
    g = torch.Generator().manual_seed(seed)
    rays = F.normalize(
        torch.randn(b, v, 3, h, w, generator=g, dtype=DT) + torch.tensor([0, 0, 2.0], dtype=DT)[:, None, None], dim=2
    )
    depth = torch.rand(b, v, 1, h, w, generator=g, dtype=DT) * 2 + 1
    quats = canonical_quat(torch.randn(b, v, 4, generator=g, dtype=DT))
    quats[:, 0] = torch.tensor([0, 0, 0, 1.0], dtype=DT)
    trans = torch.randn(b, v, 3, generator=g, dtype=DT)
    trans[:, 0] = 0
    valid = torch.rand(b, v, h, w, generator=g) > 0.3
    valid[:, 0, 0, 0] = True
    pts = torch.einsum("bvij,bvjhw->bvihw", quat_to_rotmat(quats), depth * rays) + trans[..., None, None]
    flow = torch.randn(b, v, 3, h, w, generator=g, dtype=DT) * 0.3
    flow = flow * (torch.rand(b, v, 1, h, w, generator=g) > 0.4)  # static pixels: exactly 0
    flow[:, 0] = 0
    flow_valid = valid[:, :1] & (torch.rand(b, v, h, w, generator=g) > 0.2)
    batch = {
        "gt_pts3d": pts * valid[:, :, None],
        "gt_ray_dirs": rays,
        "gt_depth_along_ray": depth * valid[:, :, None],
        "gt_cam_quats": quats,
        "gt_cam_trans": trans,
        "gt_scene_flow": flow * flow_valid[:, :, None],
        "gt_valid": valid,
        "gt_flow_valid": flow_valid,
        "is_metric": torch.ones(b, dtype=torch.bool),
        **{k: torch.ones(b, dtype=torch.bool) for k in FLAGS},
    }
    z = torch.stack([pts[i].norm(dim=1)[valid[i]].mean() for i in range(b)])  # mean |X| over valid pixels
    z5 = z.view(b, 1, 1, 1, 1)
    pred = {
        "ray_dirs": rays.clone(),
        "depth_along_ray": depth / z5,
        "cam_quats": quats.clone(),
        "cam_trans": trans / z.view(b, 1, 1),
        "scene_flow": flow / z5,
        "metric_scale": z[:, None].clone(),
        "conf": 1 + torch.rand(b, v, 1, h, w, generator=g, dtype=DT),
        "non_ambiguous_mask_logits": torch.where(valid, 40.0, -40.0).to(DT)[:, :, None],
    }
    return batch, pred, z


def perturb(pred, seed=1):
    """A prediction off the exact one in every factor."""
    g = torch.Generator().manual_seed(seed)

    def n(x, s):
        return x + s * torch.randn(x.shape, generator=g, dtype=x.dtype)

    return {
        "ray_dirs": F.normalize(n(pred["ray_dirs"], 0.2), dim=2),
        "depth_along_ray": pred["depth_along_ray"] * torch.exp(n(torch.zeros_like(pred["depth_along_ray"]), 0.3)),
        "cam_quats": canonical_quat(n(pred["cam_quats"], 0.2)),
        "cam_trans": n(pred["cam_trans"], 0.2),
        "scene_flow": n(pred["scene_flow"], 0.1),
        "metric_scale": pred["metric_scale"] * 1.3,
        "conf": pred["conf"] + 0.5,
        "non_ambiguous_mask_logits": n(torch.zeros_like(pred["non_ambiguous_mask_logits"]), 2.0),
    }


def leaves(pred):
    return {k: x.detach().clone().requires_grad_(True) for k, x in pred.items()}


def tiny_case():
    """The hand case of test 8: B=1, V=2, H=1, W=2. GT: rays (0,0,1), depth 2, identity rotations,
    view 1 translated by (1,0,0); only view 0 valid, so z = 2. Pred: view 0 depths 0.5 and 1.5 (z~ = 1),
    one tilted ray, view 1 rotated by 0.5 rad about x with the negative quaternion sign, t~_1 = (0.3, 0.1, 0)."""
    ones = torch.ones(1, 2, 1, 1, 2, dtype=DT)
    zrays = torch.zeros(1, 2, 3, 1, 2, dtype=DT)
    zrays[:, :, 2] = 1
    valid = torch.tensor([[[[True, True]], [[False, False]]]])
    gt_trans = torch.tensor([[[0, 0, 0], [1.0, 0, 0]]], dtype=DT)
    pts = (2 * zrays + gt_trans[..., None, None]) * valid[:, :, None]
    batch = {
        "gt_pts3d": pts,
        "gt_ray_dirs": zrays.clone(),
        "gt_depth_along_ray": 2 * ones * valid[:, :, None],
        "gt_cam_quats": torch.tensor([[[0, 0, 0, 1.0], [0, 0, 0, 1.0]]], dtype=DT),
        "gt_cam_trans": gt_trans,
        "gt_scene_flow": torch.zeros(1, 2, 3, 1, 2, dtype=DT),
        "gt_valid": valid,
        "gt_flow_valid": torch.zeros(1, 2, 1, 2, dtype=torch.bool),
        "is_metric": torch.tensor([True]),
        **{k: torch.tensor([True]) for k in FLAGS},
    }
    rays = zrays.clone()
    rays[0, 1, :, 0, 0] = torch.tensor([0.6, 0, 0.8], dtype=DT)
    half = 0.25
    pred = {
        "ray_dirs": rays,
        "depth_along_ray": torch.tensor([0.5, 1.5, 1.0, 1.0], dtype=DT).view(1, 2, 1, 1, 2),
        "cam_quats": torch.tensor([[[0, 0, 0, 1.0], [-math.sin(half), 0, 0, -math.cos(half)]]], dtype=DT),
        "cam_trans": torch.tensor([[[0, 0, 0], [0.3, 0.1, 0]]], dtype=DT),
        "metric_scale": torch.tensor([[3.0]], dtype=DT),
        "scene_flow": torch.zeros(1, 2, 3, 1, 2, dtype=DT),
        "conf": 2 * ones,
        "non_ambiguous_mask_logits": torch.tensor([0.0, 2.0, -1.0, 3.0], dtype=DT).view(1, 2, 1, 1, 2),
    }
    return batch, pred


def tiny_expected():
    """The terms of tiny_case, by hand."""

    def sp(x):  # softplus: BCE(l, 1) = sp(-l), BCE(l, 0) = sp(l)
        return math.log1p(math.exp(x))

    depth = (abs(math.log(2) - math.log(1.5)) + abs(math.log(2) - math.log(2.5))) / 2
    return {
        "rays": math.sqrt(0.6**2 + 0.2**2) / 4,  # |(0,0,1) - (0.6,0,0.8)| at 1 of 4 pixels
        "rot": math.sqrt(2 - 2 * math.cos(0.25)) / 2,  # min(|q - q~|, |q + q~|) for view 1, 0 for view 0
        "trans": math.sqrt(0.2**2 + 0.1**2) / 2,  # |(1,0,0)/2 - (0.3,0.1,0)/1| for view 1
        "depth": depth,
        "pointmap": depth,  # points on view 0's optical axis: same errors
        "scene_flow": 0.0,  # nothing flow-valid
        "scale": math.log(4 / 3),  # |log(1 + 2) - log(1 + 3 * 1)|
        "mask": (sp(0) + sp(-2) + sp(-1) + sp(3)) / 4,
    }


def cat_samples(*cases):
    return {k: torch.cat([c[k] for c in cases]) for k in cases[0]}


# ---------------------------------------------------------------------------------------------------


def test_config_validation_and_weights():
    """Weights are filled in with 1.0; unknown names, negative or non-finite weights and non-positive
    thresholds are rejected; total is the weighted sum of the terms."""
    cfg = LossConfig(weights={"mask": 0.03})
    assert cfg.weights == {**{k: 1.0 for k in TERMS}, "mask": 0.03}
    for bad in (
        {"weights": {"flow": 1.0}},
        {"weights": {"rays": -1.0}},
        {"weights": {"rays": float("nan")}},
        {"dynamic_threshold": 0.0},
        {"dynamic_weight": -10.0},
        {"confidence_alpha": 0.0},
        {"eps": 0.0},
        {"weights": [1.0]},
    ):
        with pytest.raises(ValueError):
            LossConfig(**bad)
    batch, pred, _ = make_case()
    weights = {k: 0.5 + i for i, k in enumerate(TERMS)}
    out = any4d_loss(perturb(pred), batch, LossConfig(weights=weights))
    expected = sum(weights[k] * out.terms[k] for k in TERMS)
    torch.testing.assert_close(out.total, expected)
    assert abs(out.total.item() - sum(out.terms[k].item() for k in TERMS)) > 1e-3  # the weights matter


def test_f_log_values_and_gradient_at_zero():
    """f_log of a vector is x/|x| log(1+|x|); of a scalar sign(x) log(1+|x|); at 0 it is 0 with the identity
    as gradient; gradcheck elsewhere."""
    x = torch.tensor([[3.0, 4.0, 0.0], [0.0, 0.0, 0.0]], dtype=DT, requires_grad=True)
    y = f_log(x, dim=-1)
    torch.testing.assert_close(y[0], torch.tensor([3, 4, 0], dtype=DT) / 5 * math.log(6))
    assert torch.equal(y[1].detach(), torch.zeros(3, dtype=DT))
    (jac,) = torch.autograd.functional.jacobian(lambda t: f_log(t, dim=-1)[1], (x,))
    torch.testing.assert_close(jac[:, 1], torch.eye(3, dtype=DT))
    s = torch.tensor([[-2.0], [0.5]], dtype=DT)
    torch.testing.assert_close(f_log(s), torch.tensor([[-math.log(3)], [math.log(1.5)]], dtype=DT))
    assert torch.autograd.gradcheck(lambda t: f_log(t, dim=1), (torch.randn(4, 3, 2, dtype=DT, requires_grad=True),))


def test_compose_normalised_points_formula():
    """compose_normalised_points = R(q)(D r) + t, independent of metric_scale and scene_flow."""
    batch, pred, z = make_case()
    pts = compose_normalised_points(
        {**pred, "metric_scale": pred["metric_scale"] * 7, "scene_flow": pred["scene_flow"] + 1}
    )
    valid = batch["gt_valid"][:, :, None]
    torch.testing.assert_close(pts * valid, batch["gt_pts3d"] / z.view(-1, 1, 1, 1, 1))


def test_exact_prediction_gives_zero_terms():
    """1. pred = GT / z with metric_scale = z: every term is 0 (mask: BCE of +-40 logits, ~4e-18); a perturbed
    prediction makes every term clearly positive."""
    batch, pred, _ = make_case()
    out = any4d_loss(pred, batch, LossConfig())
    for k in TERMS:
        assert abs(out.terms[k].item()) < 1e-12, (k, out.terms[k].item())
        assert out.counts[k].item() == 2
    bad = any4d_loss(perturb(pred), batch, LossConfig())
    for k in TERMS:
        assert bad.terms[k].item() > 1e-3, k
    torch.testing.assert_close(out.logged["total"], out.total)


def test_invariance_to_gt_and_prediction_scales():
    """2. Scaling the GT by s and the prediction's depth, translations and flow by s' changes no term but scale."""
    batch, pred, _ = make_case()
    pr = perturb(pred)
    cfg = LossConfig(confidence_alpha=0.2)
    base = any4d_loss(pr, batch, cfg)
    s, s2 = 3.7, 0.45
    batch2 = {**batch, **{k: batch[k] * s for k in ("gt_pts3d", "gt_depth_along_ray", "gt_cam_trans", "gt_scene_flow")}}
    pr2 = {**pr, **{k: pr[k] * s2 for k in ("depth_along_ray", "cam_trans", "scene_flow")}}
    out = any4d_loss(pr2, batch2, cfg)
    for k in TERMS:
        if k != "scale":
            torch.testing.assert_close(out.terms[k], base.terms[k], rtol=1e-10, atol=0, msg=k)
    assert abs(out.terms["scale"].item() - base.terms["scale"].item()) > 1e-2


def test_rotation_term_ignores_quaternion_sign():
    """3. q and -q are the same rotation: flipping the sign of predicted and GT quaternions (some views)
    changes no term, while the naive |q - q~| would change."""
    batch, pred, _ = make_case()
    pr = perturb(pred)
    base = any4d_loss(pr, batch, LossConfig())
    sign = torch.tensor([[1.0, -1.0], [-1.0, 1.0]], dtype=DT)[..., None]
    out = any4d_loss({**pr, "cam_quats": pr["cam_quats"] * sign}, batch, LossConfig())
    out2 = any4d_loss(pr, {**batch, "gt_cam_quats": batch["gt_cam_quats"] * sign}, LossConfig())
    for k in TERMS:
        torch.testing.assert_close(out.terms[k], base.terms[k], rtol=1e-12, atol=1e-14, msg=k)
        torch.testing.assert_close(out2.terms[k], base.terms[k], rtol=1e-12, atol=1e-14, msg=k)
    assert base.terms["rot"].item() > 1e-3
    naive = (batch["gt_cam_quats"] - pr["cam_quats"]).norm(dim=-1).mean()
    naive_flipped = (batch["gt_cam_quats"] - pr["cam_quats"] * sign).norm(dim=-1).mean()
    assert abs(naive - naive_flipped) > 0.1


def flow_case():
    """B=1, V=2, H=1, W=2: GT points (0,0,2) everywhere (z = 2), pred points (0,0,1) (z~ = 1); view 1 GT flow
    (0.1,0,0) at pixel 0 (|F|/z = 0.05: dynamic) and (0,0.015,0) at pixel 1 (|F|/z = 0.0075: static, though
    |F| > 0.01); only view 1's two pixels flow-valid; predicted flow 0."""
    zrays = torch.zeros(1, 2, 3, 1, 2, dtype=DT)
    zrays[:, :, 2] = 1
    ident = torch.tensor([[[0, 0, 0, 1.0], [0, 0, 0, 1.0]]], dtype=DT)
    flow = torch.zeros(1, 2, 3, 1, 2, dtype=DT)
    flow[0, 1, 0, 0, 0], flow[0, 1, 1, 0, 1] = 0.1, 0.015
    batch = {
        "gt_pts3d": 2 * zrays,
        "gt_ray_dirs": zrays,
        "gt_depth_along_ray": torch.full((1, 2, 1, 1, 2), 2.0, dtype=DT),
        "gt_cam_quats": ident,
        "gt_cam_trans": torch.zeros(1, 2, 3, dtype=DT),
        "gt_scene_flow": flow,
        "gt_valid": torch.ones(1, 2, 1, 2, dtype=torch.bool),
        "gt_flow_valid": torch.tensor([[[[False, False]], [[True, True]]]]),
        "is_metric": torch.tensor([False]),
        **{k: torch.tensor([True]) for k in FLAGS},
    }
    pred = {
        "ray_dirs": zrays.clone(),
        "depth_along_ray": torch.ones(1, 2, 1, 1, 2, dtype=DT),
        "cam_quats": ident.clone(),
        "cam_trans": torch.zeros(1, 2, 3, dtype=DT),
        "metric_scale": torch.ones(1, 1, dtype=DT),
        "scene_flow": torch.zeros(1, 2, 3, 1, 2, dtype=DT),
    }
    return batch, pred


def test_dynamic_pixels_weigh_ten_times():
    """4. scene_flow = mean over flow-valid pixels of M |f_log(F/z) - f_log(F~/z~)|, M = 10 on the dynamic
    pixel: (10 log(1.05) + log(1.0075)) / 2; M = 1 everywhere with dynamic_weight 1."""
    batch, pred = flow_case()
    out = any4d_loss(pred, batch, LossConfig())
    assert out.terms["scene_flow"].item() == pytest.approx((10 * math.log1p(0.05) + math.log1p(0.0075)) / 2, rel=1e-12)
    assert out.counts["scene_flow"].item() == 1
    plain = any4d_loss(pred, batch, LossConfig(dynamic_weight=1.0))
    assert plain.terms["scene_flow"].item() == pytest.approx((math.log1p(0.05) + math.log1p(0.0075)) / 2, rel=1e-12)
    both = any4d_loss(pred, batch, LossConfig(dynamic_threshold=0.005))  # now both pixels are dynamic
    assert both.terms["scene_flow"].item() == pytest.approx(10 * plain.terms["scene_flow"].item(), rel=1e-12)
    # a prediction along the dynamic pixel's flow: |log(1.05) - log(1.02)| there
    pr = {**pred, "scene_flow": pred["scene_flow"].clone()}
    pr["scene_flow"][0, 1, 0, 0, 0] = 0.02
    moved = any4d_loss(pr, batch, LossConfig())
    expected = (10 * abs(math.log1p(0.05) - math.log1p(0.02)) + math.log1p(0.0075)) / 2
    assert moved.terms["scene_flow"].item() == pytest.approx(expected, rel=1e-12)


def test_masked_pixels_change_neither_loss_nor_gradient():
    """5. Garbage at gt_valid False / gt_flow_valid False pixels (GT points, NaN depths, infinite flow;
    predicted depth, flow, confidence, rays) changes no term (rays, over every pixel, excepted for the ray perturbation) and
    no gradient; the gradient is 0 at those pixels."""
    batch, pred, _ = make_case(seed=3)
    pr = perturb(pred, seed=4)
    cfg = LossConfig(confidence_alpha=0.2)
    inv = ~batch["gt_valid"][:, :, None]
    finv = ~batch["gt_flow_valid"][:, :, None]
    g = torch.Generator().manual_seed(5)

    def garbage(x, where, scale):
        return torch.where(where, scale * (1 + torch.rand(x.shape, generator=g, dtype=x.dtype)), x)

    batch2 = {
        **batch,
        "gt_pts3d": garbage(batch["gt_pts3d"], inv, 1e3),  # not even finite GT is read there
        "gt_depth_along_ray": garbage(batch["gt_depth_along_ray"], inv, float("nan")),
        "gt_scene_flow": garbage(batch["gt_scene_flow"], finv, float("inf")),
    }
    pr2 = {
        **pr,
        "depth_along_ray": garbage(pr["depth_along_ray"], inv, 30.0),
        "conf": garbage(pr["conf"], inv, 1e2),
        "scene_flow": garbage(pr["scene_flow"], finv, 20.0),
        "ray_dirs": torch.where(inv, F.normalize(pr["ray_dirs"] + 1, dim=2), pr["ray_dirs"]),
    }

    def run(p, b):
        p = leaves(p)
        out = any4d_loss(p, b, cfg)
        (out.total - cfg.weights["rays"] * out.terms["rays"]).backward()
        return out, {k: p[k].grad for k in p}

    out, grads = run(pr, batch)
    out2, grads2 = run(pr2, batch2)
    for k in TERMS:
        if k != "rays":
            torch.testing.assert_close(out2.terms[k], out.terms[k], rtol=1e-12, atol=1e-14, msg=k)
        assert out.terms[k].item() > 1e-3, k
    assert abs(out2.terms["rays"].item() - out.terms["rays"].item()) > 1e-3
    for k in grads:
        torch.testing.assert_close(grads2[k], grads[k], rtol=1e-10, atol=1e-14, msg=k)
    for k, m in (
        ("depth_along_ray", inv),
        ("conf", inv),
        ("ray_dirs", inv.expand(-1, -1, 3, -1, -1)),
        ("scene_flow", finv.expand(-1, -1, 3, -1, -1)),
    ):
        assert torch.all(grads[k][m] == 0), k
        assert grads[k][~m].abs().max() > 0, k


def test_finite_gradients_without_valid_data_or_with_zero_flow():
    """6. Nothing valid: the terms needing valid pixels are exactly 0 with zero gradients, total and every
    gradient finite; no supervision at all: total exactly 0, all gradients 0; all-zero GT and predicted flow:
    term 0, gradients finite, and f_log still passes a gradient to a zero prediction."""
    batch, pred, _ = make_case()
    b0 = {
        **batch,
        "gt_valid": torch.zeros_like(batch["gt_valid"]),
        "gt_flow_valid": torch.zeros_like(batch["gt_flow_valid"]),
        "gt_pts3d": torch.zeros_like(batch["gt_pts3d"]),
        "gt_depth_along_ray": torch.zeros_like(batch["gt_depth_along_ray"]),
        "gt_scene_flow": torch.zeros_like(batch["gt_scene_flow"]),
    }
    p = leaves(perturb(pred))
    out = any4d_loss(p, b0, LossConfig(confidence_alpha=0.2))
    empty = ("trans", "depth", "pointmap", "scene_flow", "scale")
    for k in empty:
        assert out.terms[k].item() == 0.0 and out.counts[k].item() == 0, k
    for k in ("rays", "rot", "mask"):
        assert out.terms[k].item() > 0, k
    sum(out.terms[k] for k in empty).backward(retain_graph=True)
    for k, x in p.items():
        assert x.grad is None or torch.all(x.grad == 0), k
    out.total.backward()
    assert torch.isfinite(out.total)
    assert all(torch.isfinite(x.grad).all() for x in p.values())

    none = {
        **batch,
        "is_metric": torch.zeros(2, dtype=torch.bool),
        **{k: torch.zeros(2, dtype=torch.bool) for k in FLAGS},
    }
    p = leaves(perturb(pred))
    out = any4d_loss(p, none, LossConfig())
    assert out.total.item() == 0.0 and out.total.requires_grad
    out.total.backward()
    assert all(x.grad is None or torch.all(x.grad == 0) for x in p.values())

    zf = {**batch, "gt_scene_flow": torch.zeros_like(batch["gt_scene_flow"])}
    p = leaves({**pred, "scene_flow": torch.zeros_like(pred["scene_flow"])})
    out = any4d_loss(p, zf, LossConfig())
    assert out.terms["scene_flow"].item() == 0.0 and out.counts["scene_flow"].item() == 2
    out.total.backward()
    assert p["scene_flow"].grad is not None
    assert all(torch.isfinite(x.grad).all() for x in p.values() if x.grad is not None)
    p = leaves({**pred, "scene_flow": torch.zeros_like(pred["scene_flow"])})
    any4d_loss(p, batch, LossConfig()).terms["scene_flow"].backward()  # GT flow nonzero, prediction exactly 0
    assert torch.isfinite(p["scene_flow"].grad).all() and p["scene_flow"].grad.abs().max() > 0


def test_non_finite_valid_ground_truth_is_not_hidden():
    """A NaN GT point at a valid pixel makes the pointmap term (and the total) NaN: masking only hides what
    is masked, so the trainer can detect and skip the step."""
    batch, pred, _ = make_case()
    pts = batch["gt_pts3d"].clone()
    pts[0, 0, :, 0, 0] = float("nan")  # valid by construction
    out = any4d_loss(perturb(pred), {**batch, "gt_pts3d": pts}, LossConfig())
    assert torch.isnan(out.terms["pointmap"]) and torch.isnan(out.total)
    assert torch.isfinite(out.terms["rays"]) and torch.isfinite(out.terms["rot"])


def test_scale_term_trains_only_the_scale():
    """7. The scale term sends no gradient into rays, depth, pose or flow; metric_scale gets one (and the
    pointmap term, which shares z~, does reach depth: the stop-gradient is what isolates the scale)."""
    batch, pred, _ = make_case()
    p = leaves(perturb(pred))
    out = any4d_loss(p, batch, LossConfig())
    out.terms["scale"].backward(retain_graph=True)
    for k in ("ray_dirs", "depth_along_ray", "cam_quats", "cam_trans", "scene_flow"):
        assert p[k].grad is None or torch.all(p[k].grad == 0), k
    assert p["metric_scale"].grad.abs().min() > 0
    out.terms["pointmap"].backward()
    assert p["depth_along_ray"].grad.abs().max() > 0


def test_hand_computed_terms():
    """8. Every term of tiny_case against its hand value; with confidence_alpha the depth and pointmap
    errors become conf e - alpha log(conf) (conf = 2)."""
    batch, pred = tiny_case()
    out = any4d_loss(pred, batch, LossConfig())
    for k, v in tiny_expected().items():
        assert out.terms[k].item() == pytest.approx(v, rel=1e-12, abs=1e-15), k
    assert out.counts["scene_flow"].item() == 0 and out.counts["depth"].item() == 1
    conf = any4d_loss(pred, batch, LossConfig(confidence_alpha=0.2))
    for k in ("depth", "pointmap"):
        assert conf.terms[k].item() == pytest.approx(2 * tiny_expected()[k] - 0.2 * math.log(2), rel=1e-12), k
    torch.testing.assert_close(
        out.terms["mask"],
        F.binary_cross_entropy_with_logits(pred["non_ambiguous_mask_logits"][:, :, 0], batch["gt_valid"].to(DT)),
    )


def test_samples_without_a_quantity_contribute_nothing():
    """8 (averaging). Two samples: the second without pose supervision (or without valid geometry, or not
    metric) leaves the term at the first sample's hand value; with it, the term is the mean of both."""
    batch, pred = tiny_case()
    exp = tiny_expected()
    p1 = {
        **pred,
        "cam_trans": torch.tensor([[[0, 0, 0], [0.9, -0.4, 0.2]]], dtype=DT),
        "cam_quats": torch.tensor([[[0, 0, 0, 1.0], [0, 0.6, 0, 0.8]]], dtype=DT),
    }
    pp = cat_samples(pred, p1)
    nopose = cat_samples(batch, {**batch, "sup_pose": torch.tensor([False])})
    out = any4d_loss(pp, nopose, LossConfig())
    for k in ("trans", "rot"):
        assert out.terms[k].item() == pytest.approx(exp[k], rel=1e-12), k
        assert out.counts[k].item() == 1
    both = any4d_loss(pp, cat_samples(batch, batch), LossConfig())
    assert both.terms["trans"].item() == pytest.approx(
        (exp["trans"] + 0.6 / 2) / 2, rel=1e-12
    )  # |(0.5,0,0)-(0.9,-0.4,0.2)| = 0.6
    assert both.counts["trans"].item() == 2
    empty = {**batch, "gt_valid": torch.zeros_like(batch["gt_valid"]), "is_metric": torch.tensor([False])}
    out = any4d_loss(cat_samples(pred, pred), cat_samples(batch, empty), LossConfig())
    for k in ("trans", "depth", "pointmap", "scale"):
        assert out.terms[k].item() == pytest.approx(exp[k], rel=1e-12), k
        assert out.counts[k].item() == 1
    assert out.counts["mask"].item() == 2  # the empty sample's mask target is all False: still supervised


# ------------------------------------------------------------------------------------------ DDP (gloo)

RANK_SAMPLES = {0: [0], 1: [1, 2, 3]}


def ddp_samples():
    """4 samples whose carried terms differ: 0 not metric, 2 without pose, 3 without flow supervision."""
    batch, pred, _ = make_case(b=4, seed=11)
    pred = perturb(pred, seed=12)
    batch["is_metric"][0] = False
    batch["sup_pose"][2] = False
    batch["sup_scene_flow"][3] = False
    return batch, pred


def _ddp_worker(rank, world, rdzv, out_dir):
    dist.init_process_group("gloo", init_method=f"file://{rdzv}", rank=rank, world_size=world)
    try:
        batch, pred = ddp_samples()
        idx = RANK_SAMPLES[rank]
        p = leaves({k: x[idx] for k, x in pred.items()})
        out = any4d_loss(p, {k: x[idx] for k, x in batch.items()}, LossConfig(confidence_alpha=0.2))
        out.total.backward()
        torch.save(
            {
                "terms": {k: x.detach() for k, x in out.terms.items()},
                "logged": out.logged,
                "counts": out.counts,
                "grads": {k: x.grad for k, x in p.items()},
            },
            f"{out_dir}/rank{rank}.pt",
        )
    finally:
        dist.destroy_process_group()


def test_ddp_reduction_matches_single_process(tmp_path):
    """9. Two gloo ranks with 1 and 3 samples: logged means and counts equal the single-process values over
    all 4 samples; sum over ranks of term / world_size equals the global mean; each rank's gradient divided
    by world_size (what DDP's averaging gives) equals the single-process gradient of its samples."""
    world = 2
    mp.spawn(_ddp_worker, args=(world, str(tmp_path / "rdzv"), str(tmp_path)), nprocs=world, join=True)
    ranks = [torch.load(tmp_path / f"rank{r}.pt", weights_only=True) for r in range(world)]
    batch, pred = ddp_samples()
    p = leaves(pred)
    ref = any4d_loss(p, batch, LossConfig(confidence_alpha=0.2))
    ref.total.backward()
    assert ref.counts["scale"].item() == 3 and ref.counts["rot"].item() == 3 and ref.counts["rays"].item() == 4
    for r in ranks:
        for k in TERMS:
            torch.testing.assert_close(r["logged"][k], ref.terms[k].detach(), rtol=1e-12, atol=1e-14, msg=k)
            assert r["counts"][k].item() == ref.counts[k].item(), k
        torch.testing.assert_close(r["logged"]["total"], ref.total.detach(), rtol=1e-12, atol=1e-14)
    assert ranks[0]["terms"]["scale"].item() == 0.0  # rank 0's only sample is not metric
    for k in TERMS:
        torch.testing.assert_close(
            sum(r["terms"][k] for r in ranks) / world, ref.terms[k].detach(), rtol=1e-12, atol=1e-14, msg=k
        )
    # rank 0's term is its sample's mean * world / global count, not its plain per-rank mean
    solo = any4d_loss(
        {k: x[:1] for k, x in pred.items()}, {k: x[:1] for k, x in batch.items()}, LossConfig(confidence_alpha=0.2)
    )
    torch.testing.assert_close(ranks[0]["terms"]["depth"], solo.terms["depth"] * world / 4, rtol=1e-12, atol=0)
    assert abs(ranks[0]["terms"]["depth"].item() - solo.terms["depth"].item()) > 1e-3
    for rank, r in enumerate(ranks):
        for k, g in r["grads"].items():
            torch.testing.assert_close(g / world, p[k].grad[RANK_SAMPLES[rank]], rtol=1e-10, atol=1e-14, msg=k)
