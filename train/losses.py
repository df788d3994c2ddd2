"""The Any4D training losses, on the loader's batch contract and the model's output dict.

``any4d_loss(pred, batch, LossConfig())`` returns a ``LossOutput``: ``total`` (scalar, differentiable),
``terms`` (the eight scalar terms below, before weighting), ``logged`` (detached global means, for
logs) and ``counts`` (global number of samples that carry each term).

Frames and units. Everything is in the reference camera frame (view 0's OpenCV camera), ref_from_view
poses, (x, y, z, w) quaternions. The ground truth is in metres (``is_metric``) or dataset units; the
prediction's depth, translations and scene flow are in normalised scene units (``metric_scale`` turns
them into metres). Both sides are divided by their own scale before they are compared:

* ``z``  = mean |X| over the sample's valid GT points (``gt_valid``, all views), X = ``gt_pts3d``;
* ``z~`` = the same mean, over the same pixels, of the predicted points in normalised units,
  X~ = R(q~)(D~ r~) + t~ (``compose_normalised_points``; ``pred["pts3d"]`` is metric and unused).

Terms (|.| = L2 norm per pixel or per view; f_log(x) = x / |x| * log(1 + |x|), ``f_log``):

* ``rays``       |r - r~| at every pixel of every view, where ``sup_rays``;
* ``rot``        min(|q - q~|, |q + q~|) per view, where ``sup_pose``;
* ``trans``      |t / z - t~ / z~| per view, where ``sup_pose``;
* ``depth``      |f_log(D / z) - f_log(D~ / z~)| where ``gt_valid`` and ``sup_depth``;
* ``pointmap``   |f_log(X / z) - f_log(X~ / z~)|, the same pixels;
* ``scene_flow`` M |f_log(F / z) - f_log(F~ / z~)| where ``gt_flow_valid`` and ``sup_scene_flow``
  (F on the reference grid); M = ``dynamic_weight`` where |F| / z > ``dynamic_threshold``, else 1;
* ``scale``      |f_log(z) - f_log(s~ sg(z~))| where ``is_metric``; s~ = ``metric_scale``, sg = detach:
  this term trains the scale head only;
* ``mask``       BCE with logits of ``non_ambiguous_mask_logits`` against ``gt_valid``, every pixel of
  every view, where ``sup_depth``.

With ``confidence_alpha`` set, the depth and pointmap per-pixel errors e become conf e - alpha log(conf)
(MapAnything's ``ConfLoss``).

Averaging. A term is first the mean over its valid elements within a sample (pixels of all views, or
views); a sample *carries* the term when it has >= 1 valid element, the supervision flag, and (for the
terms that divide by z) >= 1 valid GT point. The term is the mean over the carrying samples; a sample
that does not carry it contributes exactly 0, and a batch where none does gives exactly 0 with zero
gradients. ``total`` = sum_k weights[k] * terms[k].

Distributed data parallel. The samples per rank differ, so the per-term sample counts are summed over
the process group (one ``all_reduce`` per call, the same on every rank) and each rank's term is
local_sum * world_size / global_count: after DDP averages the gradients over the ranks, every sample of
the world weighs 1 / global_count.

Sources. The term definitions are the Any4D paper's (factored rays / rotation / translation / depth,
points, scene flow with the 10x weight on dynamic pixels, metric scale with stop-gradient), in the
form of MapAnything's ``FactoredGeometryScaleRegr3D`` (facebookresearch/map-anything,
mapanything/train/losses.py: ``apply_log_to_norm``, ``ConfLoss``). The mask term: the official Any4D
model outputs ``non_ambiguous_mask_logits`` (Any-4D/Any4D aa9f1b0, any4d/models/any4d/model.py);
MapAnything's loss ``NonAmbiguousMaskLoss(BCELoss())`` is ``F.binary_cross_entropy_with_logits``
against the dataset's ``non_ambiguous_mask`` (which defaults to the depth-valid mask), mean over the
pixels, with weight 0.03 in its total loss (configs/loss/overall_loss_highpm_plus_rel_pose.yaml). Here
the target is ``gt_valid`` and the default weight is 1.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import torch
import torch.distributed as dist
import torch.nn.functional as F

from cfg import validate
from model.compose import compose_points

TERMS = ("rays", "rot", "trans", "depth", "pointmap", "scene_flow", "scale", "mask")
"""The loss terms, in the order of ``LossOutput.terms``."""

_BATCH_KEYS = (
    "gt_pts3d",
    "gt_ray_dirs",
    "gt_depth_along_ray",
    "gt_cam_quats",
    "gt_cam_trans",
    "gt_scene_flow",
    "gt_valid",
    "gt_flow_valid",
    "is_metric",
    "sup_depth",
    "sup_rays",
    "sup_pose",
    "sup_scene_flow",
)
_PRED_KEYS = ("ray_dirs", "depth_along_ray", "cam_quats", "cam_trans", "metric_scale", "scene_flow")


@dataclass(frozen=True)
class LossConfig:
    """Settings of ``any4d_loss``; validated on construction."""

    weights: Mapping[str, float] = field(default_factory=dict)
    """Weight of each term in ``total`` (names from ``TERMS``); a name left out weighs 1.0. Stored filled in.
    MapAnything's main recipe weighs its mask BCE 0.03."""
    dynamic_weight: float = 10.0
    """Factor M on the scene-flow error of dynamic pixels (the paper's 10x)."""
    dynamic_threshold: float = 0.01
    """A pixel is dynamic where |F| / z exceeds this (F = GT scene flow, z = GT scale)."""
    confidence_alpha: float | None = None
    """None: plain regression. A float: depth and pointmap errors e become conf e - alpha log(conf)
    (MapAnything ``ConfLoss``; alpha 0.2 in its main recipe). Needs ``pred["conf"]``."""
    eps: float = 1e-8
    """Smallest scale (z, z~) and the |x| below which f_log(x) = x."""

    def __post_init__(self) -> None:
        if not isinstance(self.weights, Mapping):
            got = type(self.weights).__name__
            raise ValueError(f"LossConfig.weights must be a mapping of term name -> weight, got {got}")  # noqa: TRY004
        unknown = sorted(set(self.weights) - set(TERMS))
        if unknown:
            raise ValueError(f"LossConfig.weights: unknown term(s) {unknown}; known: {list(TERMS)}")
        full = {}
        for name in TERMS:
            w = self.weights.get(name, 1.0)
            validate.number(w, f"LossConfig.weights[{name!r}]", 0.0)
            full[name] = float(w)
        object.__setattr__(self, "weights", full)
        for name in ("dynamic_weight", "dynamic_threshold", "eps"):
            validate.number(getattr(self, name), f"LossConfig.{name}", 0.0, lo_open=True)
        validate.optional_number(self.confidence_alpha, "LossConfig.confidence_alpha", 0.0)


@dataclass
class LossOutput:
    """What ``any4d_loss`` returns (all values scalar tensors on the batch's device)."""

    total: torch.Tensor
    """sum_k weights[k] * terms[k]; differentiable (the value to backpropagate)."""
    terms: dict[str, torch.Tensor]
    """Each term of ``TERMS``, differentiable. One process: the mean over the samples carrying it. Under
    DDP: local_sum * world_size / global_count (its gradient, averaged by DDP, is the global mean's)."""
    logged: dict[str, torch.Tensor]
    """Detached global means of each term over all carrying samples of the world, and 'total'
    (sum_k weights[k] * logged[k]); in one process equal to ``terms`` / ``total``."""
    counts: dict[str, torch.Tensor]
    """Global number of samples carrying each term (int64)."""


def _norm(x: torch.Tensor, dim: int, keepdim: bool = False) -> torch.Tensor:
    """L2 norm over ``dim``: exact, 0 at x = 0 with a zero (finite) gradient there; NaN stays NaN."""
    sq = (x * x).sum(dim=dim, keepdim=keepdim)
    zero = sq == 0
    return torch.where(zero, torch.zeros_like(sq), torch.sqrt(torch.where(zero, torch.ones_like(sq), sq)))


def f_log(x: torch.Tensor, dim: int = -1, eps: float = 1e-8) -> torch.Tensor:
    """x / |x| * log(1 + |x|), the norm taken over ``dim`` (a size-1 dim gives sign(x) log(1 + |x|)).

    MapAnything's ``apply_log_to_norm``. Below |x| = eps it is x itself (the limit), so x = 0 maps to 0
    with the identity as its gradient (finite everywhere).
    """
    d = _norm(x, dim, keepdim=True)
    small = d <= eps
    ratio = torch.log1p(d) / torch.where(small, torch.ones_like(d), d)
    return x * torch.where(small, torch.ones_like(d), ratio)


def compose_normalised_points(pred: Mapping[str, torch.Tensor]) -> torch.Tensor:
    """Predicted points in normalised scene units, reference camera frame: (B, V, 3, H, W).

    R(q~_v)(D~ r~) + t~_v per view (``model.compose.compose_points`` with a unit metric scale), from
    ``ray_dirs`` (B, V, 3, H, W), ``depth_along_ray`` (B, V, 1, H, W), ``cam_quats`` (B, V, 4) and
    ``cam_trans`` (B, V, 3).
    """
    rays = pred["ray_dirs"]
    ones = torch.ones(rays.shape[0], 1, dtype=rays.dtype, device=rays.device)
    zeros = torch.zeros_like(rays)  # compose_points also moves points by a flow; not needed here
    pts, _ = compose_points(rays, pred["depth_along_ray"], pred["cam_quats"], pred["cam_trans"], ones, zeros)
    return pts


def _check_inputs(pred: Mapping[str, torch.Tensor], batch: Mapping[str, torch.Tensor], cfg: LossConfig) -> None:
    missing = [f"batch[{k!r}]" for k in _BATCH_KEYS if k not in batch]
    missing += [f"pred[{k!r}]" for k in _PRED_KEYS if k not in pred]
    if cfg.confidence_alpha is not None and "conf" not in pred:
        missing.append("pred['conf'] (confidence_alpha is set)")
    if missing:
        raise KeyError(f"any4d_loss: missing {', '.join(missing)}")
    b, v, _, h, w = batch["gt_pts3d"].shape
    shapes = {
        "gt_ray_dirs": (b, v, 3, h, w),
        "gt_depth_along_ray": (b, v, 1, h, w),
        "gt_cam_quats": (b, v, 4),
        "gt_cam_trans": (b, v, 3),
        "gt_scene_flow": (b, v, 3, h, w),
        "gt_valid": (b, v, h, w),
        "gt_flow_valid": (b, v, h, w),
        "is_metric": (b,),
        "sup_depth": (b,),
        "sup_rays": (b,),
        "sup_pose": (b,),
        "sup_scene_flow": (b,),
    }
    pred_shapes = {
        "ray_dirs": (b, v, 3, h, w),
        "depth_along_ray": (b, v, 1, h, w),
        "cam_quats": (b, v, 4),
        "cam_trans": (b, v, 3),
        "metric_scale": (b, 1),
        "scene_flow": (b, v, 3, h, w),
        "conf": (b, v, 1, h, w),
        "non_ambiguous_mask_logits": (b, v, 1, h, w),
    }
    bad = [f"batch[{k!r}] {tuple(batch[k].shape)} != {s}" for k, s in shapes.items() if tuple(batch[k].shape) != s]
    bad += [
        f"pred[{k!r}] {tuple(pred[k].shape)} != {s}"
        for k, s in pred_shapes.items()
        if k in pred and tuple(pred[k].shape) != s
    ]
    if bad:
        raise ValueError("any4d_loss: shape mismatch: " + "; ".join(bad))


def _masked_mean(err: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-sample mean of ``err`` over ``mask`` (both (B, ...)) and the per-sample count of valid elements."""
    count = mask.flatten(1).sum(1)
    total = torch.where(mask, err, torch.zeros_like(err)).flatten(1).sum(1)
    return total / count.clamp_min(1).to(err.dtype), count


def per_sample_terms(
    pred: Mapping[str, torch.Tensor], batch: Mapping[str, torch.Tensor], cfg: LossConfig
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-sample term means (len(TERMS), B) and whether each sample carries each term (bool, same shape).

    A mean where the sample does not carry the term is finite but meaningless (it is weighted 0).
    """
    _check_inputs(pred, batch, cfg)
    dt = torch.promote_types(pred["depth_along_ray"].dtype, torch.float32)
    eps = cfg.eps
    valid = batch["gt_valid"].bool()  # (B, V, H, W)
    flow_valid = batch["gt_flow_valid"].bool()  # (B, V, H, W), on the reference grid
    flag = {k: batch[k].bool() for k in ("is_metric", "sup_depth", "sup_rays", "sup_pose", "sup_scene_flow")}
    b = valid.shape[0]
    p = {k: pred[k].to(dt) for k in _PRED_KEYS}

    def gt(key: str, mask: torch.Tensor | None = None) -> torch.Tensor:  # GT, zeroed where not valid
        x = batch[key].to(dt)
        return x if mask is None else torch.where(mask[:, :, None], x, torch.zeros_like(x))

    # Scales: z from the GT points, z~ from the predicted normalised points, same pixels.
    pts_gt, pts_pr = gt("gt_pts3d", valid), compose_normalised_points(p)
    z_mean, n_pts = _masked_mean(_norm(pts_gt, 2), valid)
    z_pr_mean, _ = _masked_mean(_norm(pts_pr, 2), valid)
    has_z = n_pts > 0
    z = torch.where(has_z, z_mean, torch.ones_like(z_mean)).clamp_min(eps)  # (B,)
    z_pr = torch.where(has_z, z_pr_mean, torch.ones_like(z_pr_mean)).clamp_min(eps)  # (B,)
    z5, z5_pr = z.view(b, 1, 1, 1, 1), z_pr.view(b, 1, 1, 1, 1)

    def log_err(x: torch.Tensor, x_pr: torch.Tensor) -> torch.Tensor:  # (B, V, C, H, W) -> (B, V, H, W)
        return _norm(f_log(x / z5, 2, eps) - f_log(x_pr / z5_pr, 2, eps), 2)

    def conf_weighted(e: torch.Tensor) -> torch.Tensor:
        if cfg.confidence_alpha is None:
            return e
        conf = pred["conf"].to(dt)[:, :, 0]
        return conf * e - cfg.confidence_alpha * torch.log(conf)

    means, carry = {}, {}
    # rays: every pixel (rays through pixel centres are known wherever the intrinsics are).
    e = _norm(gt("gt_ray_dirs") - p["ray_dirs"], 2)
    means["rays"], carry["rays"] = e.flatten(1).mean(1), flag["sup_rays"]
    # rot / trans: one element per view.
    q, q_pr = gt("gt_cam_quats"), p["cam_quats"]
    e = torch.minimum(_norm(q - q_pr, -1), _norm(q + q_pr, -1))
    means["rot"], carry["rot"] = e.mean(1), flag["sup_pose"]
    e = _norm(gt("gt_cam_trans") / z.view(b, 1, 1) - p["cam_trans"] / z_pr.view(b, 1, 1), -1)
    means["trans"], carry["trans"] = e.mean(1), flag["sup_pose"] & has_z
    # depth / pointmap: valid GT pixels of every view.
    geo = flag["sup_depth"] & has_z
    e = conf_weighted(log_err(gt("gt_depth_along_ray", valid), p["depth_along_ray"]))
    means["depth"], carry["depth"] = _masked_mean(e, valid)[0], geo
    e = conf_weighted(log_err(pts_gt, pts_pr))
    means["pointmap"], carry["pointmap"] = _masked_mean(e, valid)[0], geo
    # scene flow: flow-valid pixels of the reference grid, dynamic ones weighted by M.
    flow = gt("gt_scene_flow", flow_valid)
    dynamic = _norm(flow, 2) / z.view(b, 1, 1, 1) > cfg.dynamic_threshold
    weight = torch.where(dynamic, cfg.dynamic_weight, 1.0).to(dt)
    m, n_flow = _masked_mean(weight * log_err(flow, p["scene_flow"]), flow_valid)
    means["scene_flow"], carry["scene_flow"] = m, flag["sup_scene_flow"] & has_z & (n_flow > 0)
    # scale: z~ detached, so only the scale head learns from it.
    s_pr = p["metric_scale"][:, 0]
    e = (f_log(z[:, None], -1, eps) - f_log((s_pr * z_pr.detach())[:, None], -1, eps)).abs()[:, 0]
    means["scale"], carry["scale"] = e, flag["is_metric"] & has_z
    # mask: BCE with logits against gt_valid, every pixel of every view.
    if "non_ambiguous_mask_logits" in pred:
        logits = pred["non_ambiguous_mask_logits"].to(dt)[:, :, 0]
        e = F.binary_cross_entropy_with_logits(logits, valid.to(dt), reduction="none")
        means["mask"], carry["mask"] = e.flatten(1).mean(1), flag["sup_depth"]
    else:  # the model config has no mask output: nothing carries the term
        means["mask"], carry["mask"] = torch.zeros(b, dtype=dt, device=z.device), torch.zeros_like(has_z)
    return torch.stack([means[k] for k in TERMS]), torch.stack([carry[k] for k in TERMS])


def any4d_loss(
    pred: Mapping[str, torch.Tensor],
    batch: Mapping[str, torch.Tensor],
    cfg: LossConfig | None = None,
    process_group: dist.ProcessGroup | None = None,
    distributed: bool | None = None,
) -> LossOutput:
    """The Any4D loss of one batch (see the module docstring for the terms and the averaging).

    Args:
        pred: the model's output dict: ray_dirs (B, V, 3, H, W) unit, depth_along_ray (B, V, 1, H, W),
            cam_quats (B, V, 4), cam_trans (B, V, 3), scene_flow (B, V, 3, H, W), all normalised units;
            metric_scale (B, 1); conf (B, V, 1, H, W) > 1 (needed with ``confidence_alpha``);
            non_ambiguous_mask_logits (B, V, 1, H, W) (without it the mask term is 0).
        batch: the loader's batch contract (docs/loader.md): the gt_* tensors, gt_valid, gt_flow_valid,
            is_metric and the sup_* flags.
        cfg: ``LossConfig()`` when None.
        process_group: the group to reduce over (default: the world).
        distributed: None = reduce when torch.distributed is initialised; True = reduce (error if not
            initialised); False = never reduce (per-process means).
    """
    cfg = LossConfig() if cfg is None else cfg
    means, carry = per_sample_terms(pred, batch, cfg)
    carryf = carry.to(means.dtype)
    local_sum = torch.where(carry, means, torch.zeros_like(means)).sum(1)  # (K,), differentiable
    local_count = carryf.sum(1)  # (K,)
    if distributed is None:
        distributed = dist.is_available() and dist.is_initialized()
    if distributed:
        if not (dist.is_available() and dist.is_initialized()):
            raise RuntimeError("any4d_loss(distributed=True) needs an initialised torch.distributed process group")
        stats = torch.cat([local_count, local_sum.detach()])  # one collective, the same on every rank
        dist.all_reduce(stats, op=dist.ReduceOp.SUM, group=process_group)
        global_count, global_sum = stats.split(len(TERMS))
        world = dist.get_world_size(process_group)
        values = local_sum * world / global_count.clamp_min(1)
        logged = global_sum / global_count.clamp_min(1)
    else:
        global_count = local_count
        values = local_sum / local_count.clamp_min(1)
        logged = values.detach()
    weights = torch.tensor([cfg.weights[k] for k in TERMS], dtype=values.dtype, device=values.device)
    total = (weights * values).sum()
    logged_d = {k: logged[i] for i, k in enumerate(TERMS)}
    logged_d["total"] = (weights * logged).sum()
    return LossOutput(
        total=total,
        terms={k: values[i] for i, k in enumerate(TERMS)},
        logged=logged_d,
        counts={k: global_count[i].round().to(torch.int64) for i, k in enumerate(TERMS)},
    )
