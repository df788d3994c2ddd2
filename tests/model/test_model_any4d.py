"""End-to-end behaviour of the Any4D network (tiny config, CPU)."""

from __future__ import annotations

import itertools

import pytest
import torch
from model_testlib import close, make_batch, tiny_model  # noqa: F401  (fixture)

from model import build_model
from model.conditioning import MODALITIES

DENSE = (
    "ray_dirs",
    "depth_along_ray",
    "conf",
    "non_ambiguous_mask_logits",
    "non_ambiguous_mask",
    "scene_flow",
    "pts3d",
    "pts3d_after_motion",
)
CHANNELS = {
    "ray_dirs": 3,
    "depth_along_ray": 1,
    "conf": 1,
    "non_ambiguous_mask_logits": 1,
    "non_ambiguous_mask": 1,
    "scene_flow": 3,
    "pts3d": 3,
    "pts3d_after_motion": 3,
}


@pytest.mark.parametrize(
    "batch_size,num_views,height,width", [(1, 1, 28, 28), (2, 3, 28, 42), (1, 4, 56, 42), (1, 2, 42, 70)]
)
def test_output_shapes(tiny_model, batch_size, num_views, height, width):
    out = tiny_model(make_batch(batch_size, num_views, height, width))
    for name in DENSE:
        assert out[name].shape == (batch_size, num_views, CHANNELS[name], height, width), name
    assert out["cam_trans"].shape == (batch_size, num_views, 3)
    assert out["cam_quats"].shape == (batch_size, num_views, 4)
    assert out["metric_scale"].shape == (batch_size, 1)
    assert out["non_ambiguous_mask"].dtype == torch.bool
    floats = {k: t for k, t in out.items() if k != "non_ambiguous_mask"}
    assert all(t.dtype == torch.float32 and torch.isfinite(t).all() for t in floats.values())


def test_output_ranges(tiny_model):
    out = tiny_model(make_batch())
    assert close(out["ray_dirs"].norm(dim=2), torch.ones(()).expand_as(out["ray_dirs"][:, :, 0]), atol=1e-5)
    assert (out["depth_along_ray"] > 0).all() and (out["conf"] > 1).all() and (out["metric_scale"] > 0).all()
    quats = out["cam_quats"]
    assert close(quats.norm(dim=-1), torch.ones(quats.shape[:2]), atol=1e-5)
    assert (quats[..., 3] >= 0).all()
    assert torch.equal(out["non_ambiguous_mask"], out["non_ambiguous_mask_logits"] > 0)


def test_quaternion_sign_option():
    """Without canonicalisation the pose head returns the normalised quaternion with its sign."""
    torch.manual_seed(0)
    raw = build_model("tiny", {"heads": {"canonical_quats": False}}).eval()
    torch.manual_seed(0)
    canon = build_model("tiny").eval()
    with torch.no_grad():
        a, b = raw(make_batch(2, 4, 28, 28))["cam_quats"], canon(make_batch(2, 4, 28, 28))["cam_quats"]
    sign = torch.where(a[..., 3:] < 0, -1.0, 1.0)
    assert close(a * sign, b, atol=1e-6) and (a[..., 3] < 0).any() == bool((sign < 0).any())


@pytest.mark.parametrize(
    "subset", [s for n in range(len(MODALITIES) + 1) for s in itertools.combinations(MODALITIES, n)]
)
def test_every_modality_subset_runs(tiny_model, subset):
    batch = make_batch(1, 2, 28, 28, modalities=subset, seed=len(subset))
    out = tiny_model(batch)
    assert all(torch.isfinite(t).all() for t in out.values())


def test_modalities_change_the_prediction(tiny_model):
    """Each modality, flagged on, changes the output (it is not ignored)."""
    base = tiny_model(make_batch(modalities=()))["pts3d"]
    for name in MODALITIES:
        out = tiny_model(make_batch(modalities=(name,)))["pts3d"]
        assert (out - base).abs().max() > 1e-4, name


def test_missing_modality_keys_equal_flagged_off(tiny_model):
    """A modality with has_*=False gives the same output as the modality not being sent at all."""
    batch = make_batch(modalities=("cam_trans",))
    dropped = {
        k: t for k, t in batch.items() if not k.endswith(("ray_dirs", "depth_along_ray", "doppler", "cam_quats"))
    }
    a, b = tiny_model(batch), tiny_model(dropped)
    assert all(close(a[k], b[k], atol=1e-6) for k in a)


def test_per_view_flags(tiny_model):
    """Dropping a modality on one view changes the output; its values there then do not matter."""
    batch = make_batch(modalities=("depth_along_ray",))
    batch["has_depth_along_ray"][:, 2] = False
    ref = tiny_model(batch)["pts3d"]
    batch["cond_depth_along_ray"][:, 2] = float("nan")
    out = tiny_model(batch)["pts3d"]
    assert close(out, ref, atol=1e-6)
    batch["has_depth_along_ray"][:, 2] = True
    batch["cond_depth_along_ray"][:, 2] = 2.0
    assert (tiny_model(batch)["pts3d"] - ref).abs().max() > 1e-4


def _permute_views(batch, perm):
    return {k: (t[:, perm] if t.ndim >= 2 and k != "is_metric" else t) for k, t in batch.items()}


def test_non_reference_view_permutation_equivariance(tiny_model):
    batch = make_batch(2, 4, 28, 42)
    perm = [0, 3, 1, 2]
    with torch.no_grad():
        out = tiny_model(batch)
        out_perm = tiny_model(_permute_views(batch, perm))
    for name, value in out.items():
        expected = value if name == "metric_scale" else value[:, perm]
        assert close(out_perm[name], expected, atol=1e-5), name


@pytest.mark.parametrize("kind,name", [("sinusoid", "ref_view_pe"), ("learned", "ref_view_embed")])
def test_reference_view_is_distinguished(kind, name):
    torch.manual_seed(0)
    model = build_model("tiny", {"transformer": {"ref_view_embedding": kind}}).eval()
    batch = make_batch(1, 3, 28, 28, modalities=())
    perm = [1, 0, 2]
    with torch.no_grad():
        out = model(batch)
        swapped = model(_permute_views(batch, perm))
        assert (swapped["depth_along_ray"] - out["depth_along_ray"][:, perm]).abs().max() > 1e-4
        # The only asymmetry among image-only views is the reference-view embedding.
        getattr(model.transformer, name).zero_()
        out, swapped = model(batch), model(_permute_views(batch, perm))
    assert close(swapped["depth_along_ray"], out["depth_along_ray"][:, perm], atol=1e-5)


def test_reference_view_sinusoid_is_the_official_table():
    """Position 0 of the sinusoid table: sin(0) on even channels, cos(0) on odd ones."""
    model = build_model("tiny")
    expected = torch.tensor([0.0, 1.0] * (24 // 2)).view(1, 24)
    assert torch.equal(model.transformer.ref_view_pe, expected)
    assert "transformer.ref_view_pe" in model.state_dict()
    assert not any("ref_view" in n for n, _ in model.named_parameters())


def _loss(out, seed=0):
    g = torch.Generator().manual_seed(seed)
    return sum((t * torch.randn(t.shape, generator=g)).mean() for t in out.values() if t.is_floating_point())


def test_every_parameter_gets_a_gradient():
    torch.manual_seed(0)
    model = build_model("tiny").train()
    _loss(model(make_batch(2, 3, 28, 42))).backward()
    no_grad = [n for n, p in model.named_parameters() if p.grad is None or p.grad.abs().max() == 0]
    assert not no_grad, f"parameters without gradient: {no_grad}"


def test_gradient_checkpointing_matches():
    torch.manual_seed(0)
    model = build_model("tiny").train()
    batch = make_batch(1, 2, 28, 28)
    _loss(model(batch)).backward()
    ref = {n: p.grad.clone() for n, p in model.named_parameters()}
    model.zero_grad()
    model.set_gradient_checkpointing(True)
    _loss(model(batch)).backward()
    assert all(close(p.grad, ref[n], atol=1e-5) for n, p in model.named_parameters())


def test_bf16_autocast(tiny_model):
    batch = make_batch(1, 2, 28, 28)
    with torch.no_grad():
        ref = tiny_model(batch)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            out = tiny_model(batch)
    for name, value in out.items():
        if name != "non_ambiguous_mask":
            assert value.dtype == torch.float32 and torch.isfinite(value).all(), name
    assert (out["pts3d"] - ref["pts3d"]).abs().max() < 0.05 * ref["pts3d"].abs().max()


def test_bad_inputs_raise(tiny_model):
    batch = make_batch(1, 2, 28, 28)
    with pytest.raises(ValueError, match="multiple of the patch size"):
        tiny_model({**batch, "images": torch.rand(1, 2, 3, 30, 28)})
    with pytest.raises(ValueError, match=r"\(B, V, 3, H, W\)"):
        tiny_model({**batch, "images": torch.rand(2, 3, 28, 28)})
    with pytest.raises(ValueError, match="float"):
        tiny_model({**batch, "images": torch.zeros(1, 2, 3, 28, 28, dtype=torch.uint8)})
    with pytest.raises(ValueError, match="cond_depth_along_ray must have shape"):
        tiny_model({**batch, "cond_depth_along_ray": torch.rand(1, 2, 28, 28)})
    with pytest.raises(ValueError, match="has_cam_quats must be a bool"):
        tiny_model({**batch, "has_cam_quats": torch.ones(1, 2)})
    without_flag = {k: t for k, t in batch.items() if k != "has_doppler"}
    with pytest.raises(ValueError, match="given together"):
        tiny_model(without_flag)
    with pytest.raises(ValueError, match="is_metric"):
        tiny_model({**batch, "is_metric": torch.ones(3, dtype=torch.bool)})
