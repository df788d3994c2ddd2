"""Evaluation metrics for Any4D: 3D tracking (St4RTrack style), TAPVid-3D and video depth.

Pure functions on numpy arrays (torch tensors are accepted and converted with ``detach().cpu()``);
no model, no I/O. All arithmetic is float64. Units follow the inputs: 3D points in metres for the
metric benchmarks, depth in metres.

Sources (read, not copied; the facts below are what each function reproduces):

* St4RTrack, ``zhaoliangzhang/St4RTrack``, ``dust3r/track_eval_util.py``:
  ``compute_average_pts_within_thresh`` (EPE = mean 3D L2 distance; APD = mean over the fixed metric
  thresholds ``PIXEL_TO_FIXED_METRIC_THRESH`` = {1: 0.1, 2: 0.3, 4: 0.5, 8: 1.0} m of the fraction of
  points with distance ``<=`` threshold), ``_compute_scale_factor_global`` (median of L2 norms of GT
  points / median of L2 norms of predicted points) and ``dust3r/track_eval.py``: ``eval_tapvid3d``
  (tracks are the points visible in the first frame; every frame of those tracks is scored).
* TAPVid-3D, ``google-deepmind/tapnet``, ``tapnet/tapvid3d/evaluation/metrics.py``:
  ``compute_tapvid3d_metrics``, ``get_pointwise_threshold_multiplier``, ``create_local_tracks``,
  ``PIXEL_TO_FIXED_METRIC_THRESH``; ``tapnet/tapvid3d/evaluation/evaluate_model.py``:
  ``evaluate_data_source`` (intrinsics rescaled so that the short image side is
  ``metric_eval_resolution`` = 256, via ``get_new_hw_with_given_smallest_side_length``).
* Video depth, MonST3R ``Junyi42/monst3r``, ``dust3r/depth_eval.py``: ``depth_evaluation`` (Abs Rel =
  mean |d - d*| / d*, delta = mean(max(d / d*, d* / d) < 1.25), predicted depth clamped to >= 1e-5 before
  delta; GT valid where 0 < d* < max_depth; alignment per sequence: median ratio (default),
  least squares scale+shift (``align_with_lstsq``: ``np.linalg.lstsq`` on [d, 1]), L1 scale+shift
  (``align_with_lad2``) or L1 scale by IRLS/Weiszfeld (``align_with_scale``)); CUT3R
  ``eval/video_depth/eval_depth.py`` (read in the fork ``NeutrinoLiu/CUT3R``; the official repository is
  not in the index): ``--align`` ``scale&shift`` (-> ``align_with_lad2``), ``scale`` (->
  ``align_with_scale``), ``metric``; caps ``max_depth=70`` (Sintel, also ``post_clip_max=70``) and
  Bonn (``max_depth=70``), none for KITTI (``max_depth=None``); the sequence means are averaged with
  weights = valid pixel count.

Empty masks give NaN with a ``RuntimeWarning`` (``warnings.warn``); nothing raises on empty input.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = [
    "ST4RTRACK_APD_THRESHOLDS",
    "TAPVID3D_FIXED_METRIC_THRESH",
    "TAPVID3D_PIXEL_THRESHOLDS",
    "VIDEO_DEPTH_MAX_DEPTH",
    "abs_rel",
    "align_scale",
    "align_scale_shift",
    "apd",
    "delta_inlier",
    "epe",
    "inlier_ratio",
    "median_scale",
    "point_errors",
    "tapvid3d_metrics",
    "video_depth_metrics",
]

# St4RTrack dust3r/track_eval_util.py PIXEL_TO_FIXED_METRIC_THRESH (values, metres), used by
# compute_average_pts_within_thresh with `dists <= thr` (its keys 1, 2, 4, 8 are labels only).
ST4RTRACK_APD_THRESHOLDS: tuple[float, ...] = (0.1, 0.3, 0.5, 1.0)
# tapnet compute_tapvid3d_metrics: `for thresh in [1, 2, 4, 8, 16]` (pixels at 256 px short side).
TAPVID3D_PIXEL_THRESHOLDS: tuple[int, ...] = (1, 2, 4, 8, 16)
# tapnet metrics.py PIXEL_TO_FIXED_METRIC_THRESH (metres), for use_fixed_metric_threshold=True.
TAPVID3D_FIXED_METRIC_THRESH: Mapping[int, float] = {1: 0.01, 2: 0.04, 4: 0.16, 8: 0.64, 16: 2.56}
# CUT3R eval/video_depth/eval_depth.py: GT depth cap (metres) per dataset; None = no cap.
VIDEO_DEPTH_MAX_DEPTH: Mapping[str, float | None] = {"sintel": 70.0, "bonn": 70.0, "kitti": None}


# ----------------------------------------------------------------------------------------------
# helpers


def _np(x: Any, dtype=np.float64) -> np.ndarray:
    """numpy copy of x (torch tensors detached and moved to the CPU first)."""
    if hasattr(x, "detach") and hasattr(x, "cpu"):
        x = x.detach().cpu().numpy()
    arr = np.asarray(x)
    return arr.astype(dtype) if dtype is not None else arr


def _mask(mask: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    """Boolean mask of `shape` (None = all True); raises on a shape mismatch (a caller bug)."""
    if mask is None:
        return np.ones(shape, dtype=bool)
    m = _np(mask, dtype=None).astype(bool)
    if m.shape != shape:
        raise ValueError(f"{name}: mask shape {m.shape} != expected {shape}")
    return m


def _nan(name: str, what: str = "empty mask") -> float:
    warnings.warn(f"{name}: {what}; returning NaN", RuntimeWarning, stacklevel=3)
    return float("nan")


def point_errors(pred: Any, gt: Any, mask: Any = None) -> np.ndarray:
    """L2 distances |pred - gt| (metres) of the masked points, flattened to (M,).

    pred, gt: (..., 3); mask: pred.shape[:-1] bool or None (all points).
    """
    p, g = _np(pred), _np(gt)
    if p.shape != g.shape or p.shape[-1] != 3:
        raise ValueError(f"point_errors: pred {p.shape} and gt {g.shape} must match and end in 3")
    m = _mask(mask, p.shape[:-1], "point_errors")
    return np.linalg.norm(p[m] - g[m], axis=-1)


# ----------------------------------------------------------------------------------------------
# 3D tracking / scene flow (St4RTrack protocol)


def epe(pred: Any, gt: Any, mask: Any = None) -> float:
    """Mean end-point error: mean over masked points of |pred - gt|_2 (metres).

    pred, gt: (N, 3) or (..., 3) points in metres; mask: pred.shape[:-1] bool (None = all).
    Source: St4RTrack ``dust3r/track_eval_util.py`` ``compute_average_pts_within_thresh``
    (``dists = norm(pred_aligned - gt)``, ``epe = dists.mean()``). NaN + warning on an empty mask.
    """
    d = point_errors(pred, gt, mask)
    if d.size == 0:
        return _nan("epe")
    return float(d.mean())


def apd(
    pred: Any,
    gt: Any,
    mask: Any = None,
    thresholds: Sequence[float] = ST4RTRACK_APD_THRESHOLDS,
    return_per_threshold: bool = False,
):
    """Average percent of points within delta: mean over thresholds of mean(|pred - gt| <= thr).

    pred, gt: (N, 3) or (..., 3) metres; mask: pred.shape[:-1] bool; thresholds in metres,
    default (0.1, 0.3, 0.5, 1.0) = St4RTrack ``PIXEL_TO_FIXED_METRIC_THRESH`` values, compared with
    ``<=`` as in ``compute_average_pts_within_thresh`` (``within_dist = dists <= pointwise_thresh``).
    Returns a fraction in [0, 1] (papers print x100); with ``return_per_threshold`` also a dict
    {threshold: fraction}. NaN + warning on an empty mask.
    For TAPVid-3D's depth-scaled APD use ``tapvid3d_metrics``.
    """
    d = point_errors(pred, gt, mask)
    if d.size == 0:
        v = _nan("apd")
        return (v, {float(t): v for t in thresholds}) if return_per_threshold else v
    fr = {float(t): float(np.mean(d <= t)) for t in thresholds}
    v = float(np.mean(list(fr.values())))
    return (v, fr) if return_per_threshold else v


def inlier_ratio(pred: Any, gt: Any, mask: Any = None, tau: float = 0.1) -> float:
    """Fraction of masked points with |pred - gt|_2 < tau (metres, strict).

    pred, gt: (N, 3) or (..., 3); mask: pred.shape[:-1] bool. tau = 0.1 m by default. NaN + warning
    on an empty mask. (No inlier-ratio function exists in St4RTrack's released code; this is the
    brief's definition, the single-threshold counterpart of ``apd``.)
    """
    d = point_errors(pred, gt, mask)
    if d.size == 0:
        return _nan("inlier_ratio")
    return float(np.mean(d < tau))


# ----------------------------------------------------------------------------------------------
# scale alignment


def _is_points(p: np.ndarray, m_shape: tuple[int, ...] | None, points: bool | None) -> bool:
    if points is not None:
        return points
    if p.ndim >= 2 and p.shape[-1] == 3:
        return m_shape is None or m_shape == p.shape[:-1]
    return False


def median_scale(pred: Any, gt: Any, mask: Any = None, points: bool | None = None) -> float:
    """Median scale s with s * pred ~ gt, for predictions without metric scale.

    * 3D points (pred, gt (..., 3), mask pred.shape[:-1]): s = median(|gt|_2) / median(|pred|_2), the
      medians of the L2 norms (distance from the camera / world origin) over the masked points. Source:
      tapnet ``compute_tapvid3d_metrics`` ``scaling='median'`` (norms floored at sqrt(1e-12), medians
      over points visible in both GT and prediction) and St4RTrack ``_compute_scale_factor_global``.
    * depth (pred, gt (H, W) or (T, H, W), mask the same shape): s = median(gt) / median(pred) over the
      mask (MonST3R ``depth_evaluation`` default branch).

    ``points=None`` decides by shape: points if the last axis is 3 and the mask (if given) has shape
    pred.shape[:-1]. NaN + warning on an empty mask or a zero median of the prediction.
    """
    p, g = _np(pred), _np(gt)
    m_shape = None if mask is None else tuple(np.shape(_np(mask, dtype=None)))
    if _is_points(p, m_shape, points):
        m = _mask(mask, p.shape[:-1], "median_scale")
        pv = np.sqrt(np.maximum(1e-12, np.sum(p[m] ** 2, axis=-1)))
        gv = np.sqrt(np.maximum(1e-12, np.sum(g[m] ** 2, axis=-1)))
    else:
        m = _mask(mask, p.shape, "median_scale")
        pv, gv = p[m], g[m]
    if pv.size == 0:
        return _nan("median_scale")
    den = float(np.median(pv))
    if den == 0.0:
        return _nan("median_scale", "zero median prediction")
    return float(np.median(gv)) / den


def align_scale(pred: Any, gt: Any, mask: Any = None, method: str = "lstsq", iters: int = 10) -> float:
    """Per-sequence scale s minimising |s pred - gt| over the mask (elementwise: depth or coordinates).

    pred, gt: any equal shapes ((H, W), (T, H, W) depth or (..., 3) points, flattened elementwise);
    mask: pred.shape, or pred.shape[:-1] for (..., 3) points.

    * ``method='lstsq'``: closed-form least squares, s = sum(p g) / sum(p p) (the scale-only case of
      MonST3R ``depth_evaluation(align_with_lstsq=True)``).
    * ``method='l1'``: L1 scale by iteratively reweighted least squares, as MonST3R/CUT3R
      ``depth_evaluation(align_with_scale=True)`` (the CUT3R ``--align scale`` protocol): start
      s = mean(gt) / mean(pred), then ``iters`` (10) steps s = sum(w p g) / sum(w p^2) with
      w = 1 / (|s p - g| + 1e-8), finally s = max(s, 1e-3).

    NaN + warning on an empty mask or an all-zero prediction.
    """
    p, g, _ = _flat_pair(pred, gt, mask, "align_scale")
    if p.size == 0:
        return _nan("align_scale")
    if method == "lstsq":
        den = float(np.dot(p, p))
        if den == 0.0:
            return _nan("align_scale", "all-zero prediction")
        return float(np.dot(p, g)) / den
    if method == "l1":
        if float(np.mean(p)) == 0.0:
            return _nan("align_scale", "zero-mean prediction")
        s = float(np.mean(g) / np.mean(p))
        for _ in range(iters):
            w = 1.0 / (np.abs(s * p - g) + 1e-8)
            s = float(np.sum(w * p * g) / np.sum(w * p * p))
        return max(s, 1e-3)
    raise ValueError(f"align_scale: unknown method {method!r}")


def align_scale_shift(pred: Any, gt: Any, mask: Any = None) -> tuple[float, float]:
    """Per-sequence least-squares scale and shift (s, t) minimising sum (s pred + t - gt)^2 over the mask.

    pred, gt: (H, W) or (T, H, W) depth (or any equal shapes, elementwise); mask: same shape.
    Source: MonST3R ``dust3r/depth_eval.py`` ``depth_evaluation(align_with_lstsq=True)``
    (``np.linalg.lstsq`` on A = [d, 1]). Note CUT3R's ``--align scale&shift`` uses the L1 variant
    (``align_with_lad2``, Adam on sum |s d + t - d*|, s initialised to the median ratio); on exact
    data both give the same (s, t). (NaN, NaN) + warning on an empty mask.
    """
    p, g, _ = _flat_pair(pred, gt, mask, "align_scale_shift")
    if p.size == 0:
        v = _nan("align_scale_shift")
        return v, v
    a = np.stack([p, np.ones_like(p)], axis=1)
    (s, t), *_ = np.linalg.lstsq(a, g, rcond=None)
    return float(s), float(t)


def _flat_pair(pred: Any, gt: Any, mask: Any, name: str):
    p, g = _np(pred), _np(gt)
    if p.shape != g.shape:
        raise ValueError(f"{name}: pred {p.shape} != gt {g.shape}")
    if mask is not None and p.ndim >= 2 and p.shape[-1] == 3 and np.shape(mask) == p.shape[:-1]:
        m = _mask(mask, p.shape[:-1], name)
        return p[m].reshape(-1), g[m].reshape(-1), m
    m = _mask(mask, p.shape, name)
    return p[m], g[m], m


# ----------------------------------------------------------------------------------------------
# video depth (MonST3R / CUT3R protocol)


def _depth_valid(pred: Any, gt: Any, mask: Any, name: str):
    p, g = _np(pred), _np(gt)
    if p.shape != g.shape or p.ndim not in (2, 3):
        raise ValueError(f"{name}: pred {p.shape} and gt {g.shape} must be equal (H, W) or (T, H, W)")
    m = _mask(mask, p.shape, name) & (g > 0)
    return p[m], g[m]


def abs_rel(pred: Any, gt: Any, mask: Any = None) -> float:
    """Absolute relative depth error mean(|d - d*| / d*) over mask & (d* > 0) (unitless).

    pred, gt: (H, W) or (T, H, W) depth in metres (already aligned); mask: same shape bool.
    Source: MonST3R ``depth_evaluation`` (``abs_rel = mean(|pred - gt| / gt)``; its valid mask is
    gt > 0 (and gt < max_depth), here gt > 0 is always added). NaN + warning on an empty mask.
    """
    p, g = _depth_valid(pred, gt, mask, "abs_rel")
    if g.size == 0:
        return _nan("abs_rel")
    return float(np.mean(np.abs(p - g) / g))


def delta_inlier(pred: Any, gt: Any, mask: Any = None, threshold: float = 1.25) -> float:
    """Fraction of pixels with max(d / d*, d* / d) < threshold (strict), over mask & (d* > 0).

    pred, gt: (H, W) or (T, H, W) depth (aligned); threshold 1.25 (delta_1; 1.25**2, 1.25**3 for
    delta_2, delta_3). The prediction is clamped to >= 1e-5 first, as MonST3R ``depth_evaluation``.
    NaN + warning on an empty mask.
    """
    p, g = _depth_valid(pred, gt, mask, "delta_inlier")
    if g.size == 0:
        return _nan("delta_inlier")
    p = np.maximum(p, 1e-5)
    return float(np.mean(np.maximum(p / g, g / p) < threshold))


def video_depth_metrics(
    pred: Any,
    gt: Any,
    mask: Any = None,
    align: str = "scale&shift",
    max_depth: float | None = None,
    post_clip_max: float | None = None,
) -> dict:
    """Per-sequence video-depth evaluation: align once over the whole sequence, then Abs Rel and delta.

    pred, gt: (T, H, W) (or (H, W)) depth of one sequence; mask: optional extra validity (same shape).
    Valid pixels: mask & gt > 0 & gt < max_depth (``VIDEO_DEPTH_MAX_DEPTH``: 70 m Sintel / Bonn, none for
    KITTI, from CUT3R ``eval_depth.py``). ``align``: ``'scale&shift'`` (least squares,
    ``align_scale_shift``), ``'scale'`` (``align_scale(method='l1')``, CUT3R ``--align scale``),
    ``'scale_lstsq'``, ``'median'`` (``median_scale``), ``'metric'`` (none). After alignment the
    prediction is clipped to ``post_clip_max`` if given (CUT3R: 70 for Sintel). Returns
    {'abs_rel', 'delta_1.25', 'scale', 'shift', 'valid_pixels'}; benchmark means weight sequences by
    ``valid_pixels`` (CUT3R ``np.average(..., weights=valid_pixels)``).
    """
    p, g = _np(pred), _np(gt)
    m = _mask(mask, p.shape, "video_depth_metrics") & (g > 0)
    if max_depth is not None:
        m &= g < max_depth
    s, t = 1.0, 0.0
    if align == "scale&shift":
        s, t = align_scale_shift(p, g, m)
    elif align == "scale":
        s = align_scale(p, g, m, method="l1")
    elif align == "scale_lstsq":
        s = align_scale(p, g, m, method="lstsq")
    elif align == "median":
        s = median_scale(p, g, m, points=False)
    elif align != "metric":
        raise ValueError(f"video_depth_metrics: unknown align {align!r}")
    q = s * p + t
    if post_clip_max is not None:
        q = np.minimum(q, post_clip_max)
    return {
        "abs_rel": abs_rel(q, g, m),
        "delta_1.25": delta_inlier(q, g, m, 1.25),
        "scale": s,
        "shift": t,
        "valid_pixels": int(m.sum()),
    }


# ----------------------------------------------------------------------------------------------
# TAPVid-3D (tapnet)


def _local_tracks(gt_occ, gt_tr, pr_occ, pr_tr, thresh):
    """tapnet ``create_local_tracks`` (inputs (n, t)/(n, t, 3)): for each track i, every point (any track,
    any frame) within ``thresh`` of track i's GT point on the same frame (broadcast over frames),
    padded; weights = (#visible frames of track i) / max(1, #visible gathered points)."""
    n = gt_occ.shape[0]
    out_g, out_p, out_go, out_po = [], [], [], []
    for i in range(n):
        near = (np.sum((gt_tr - gt_tr[i : i + 1]) ** 2, axis=-1) < thresh * thresh).reshape(-1)
        out_g.append(gt_tr.reshape(-1, 3)[near])
        out_p.append(pr_tr.reshape(-1, 3)[near])
        out_go.append(gt_occ.reshape(-1)[near])
        out_po.append(pr_occ.reshape(-1)[near])
    k = max(x.shape[0] for x in out_g)

    def pad(xs, fill_shape, dtype):
        res = np.zeros((len(xs), k) + fill_shape, dtype=dtype)
        for j, x in enumerate(xs):
            res[j, : x.shape[0]] = x
        return res

    g, p = pad(out_g, (3,), gt_tr.dtype), pad(out_p, (3,), pr_tr.dtype)
    go, po = pad(out_go, (), bool), pad(out_po, (), bool)
    valid = pad([np.ones(x.shape[0]) for x in out_go], (), np.float64)
    weight = np.sum(1.0 - gt_occ, axis=1, keepdims=True) / np.maximum(
        1.0, np.sum((1.0 - go) * valid, axis=1, keepdims=True)
    )
    return go, g, po, p, valid * weight


def tapvid3d_metrics(
    pred_tracks: Any,
    gt_tracks: Any,
    pred_visible: Any,
    gt_visible: Any,
    intrinsics: Any,
    *,
    scaling: str = "median",
    query_points: Any = None,
    use_fixed_metric_threshold: bool = False,
    get_trackwise_metrics: bool = False,
    local_neighborhood_thresh: float = 0.05,
    order: str = "t n",
    image_hw: tuple[int, int] | None = None,
    metric_eval_resolution: int = 256,
) -> dict:
    """TAPVid-3D metrics of one video, as tapnet ``compute_tapvid3d_metrics``.

    Shapes (``order='t n'``, the TAPVid-3D npz layout; ``'n t'`` swaps the first two axes):
    pred_tracks, gt_tracks (T, N, 3) camera-frame XYZ in metres; pred_visible, gt_visible (T, N) bool;
    intrinsics (4,) [fx, fy, cx, cy] in pixels. ``query_points`` (N, 3) with the query frame index
    first (tapnet's t/y/x; ``queries_xyt[..., ::-1]``), needed by ``per_trajectory``,
    ``local_neighborhood`` and ``median_on_queries``.

    Intrinsics: tapnet's thresholds are pixels at 256 px short side, so ``evaluate_data_source`` scales
    [fx, fy, cx, cy] by 256 / min(H, W) of the video before calling the metric. Pass ``image_hw=(H, W)``
    of the video the intrinsics belong to and this function does that rescale
    (``metric_eval_resolution``); with ``image_hw=None`` the intrinsics are used as given (already at
    256 px short side).

    Scaling of the prediction (``scaling``): ``'median'`` (default) s = nanmedian |gt| / nanmedian |pred|
    over points visible in both GT and prediction (norms floored at 1e-6), one s per video; ``'mean'``
    the same with means; ``'none'``; ``'per_trajectory'`` per track, gt z / pred z at its query frame
    (each floored at 1e-12); ``'local_neighborhood'`` (``order`` of one video only) each track i is
    replaced by all points, of any track, within ``local_neighborhood_thresh`` (0.05 m) of track i's GT
    point on the same frame, all scaled by track i's per-trajectory factor, weighted by
    (#visible frames of i) / (#visible gathered points) (tapnet ``create_local_tracks``);
    ``'reproduce_2d'`` per point, gt z / pred z; ``'median_on_queries'`` median over the query-frame
    points only.

    Thresholds: for k in (1, 2, 4, 8, 16), a GT-visible point is within if
    |pred - gt|^2 < (k * z_gt / sqrt(fx fy))^2 (strict), or, with ``use_fixed_metric_threshold``,
    < {0.01, 0.04, 0.16, 0.64, 2.56}[k]^2 m^2.

    Returns (fractions in [0, 1]; per video, or per track with ``get_trackwise_metrics``):
    ``occlusion_accuracy`` = mean(pred_occluded == gt_occluded) over all points;
    ``pts_within_{k}`` = #(within & gt visible) / #gt visible; ``jaccard_{k}`` = TP / (#gt visible + FP)
    with TP = within & gt visible & pred visible, FP = pred visible & (gt occluded | not within);
    ``average_pts_within_thresh`` (APD) and ``average_jaccard`` (3D-AJ): means over the five k; and the
    aliases ``apd``, ``aj``, ``oa``, plus ``scale_factor``. All NaN (with a warning) when no point is
    visible in the ground truth.
    """
    pr, gt, pvis, gvis, intr = _tapvid3d_inputs(
        pred_tracks, gt_tracks, pred_visible, gt_visible, intrinsics, order, image_hw, metric_eval_resolution
    )
    gocc, pocc = ~gvis, ~pvis
    if not gvis.any():
        return _tapvid3d_nan(gt.shape[0], get_trackwise_metrics)
    scale, gocc, gt, pocc, pr, weights = _tapvid3d_scale(
        pr, gt, gocc, pocc, scaling, query_points, local_neighborhood_thresh
    )
    out = _tapvid3d_threshold_scores(
        pr * scale, gt, gocc, pocc, weights, intr, use_fixed_metric_threshold, get_trackwise_metrics
    )
    out["scale_factor"] = scale if np.ndim(scale) == 0 else np.asarray(scale).reshape(scale.shape[:-1])
    return out


_TAPVID3D_KEYS = (
    ["occlusion_accuracy"]
    + [f"{n}_{k}" for k in TAPVID3D_PIXEL_THRESHOLDS for n in ("pts_within", "jaccard")]
    + ["average_jaccard", "average_pts_within_thresh"]
)


def _tapvid3d_inputs(
    pred_tracks, gt_tracks, pred_visible, gt_visible, intrinsics, order, image_hw, metric_eval_resolution
):
    """Step 1 of :func:`tapvid3d_metrics`: the inputs checked, as float64 / bool arrays in (N, T) order (tracks
    first), and the intrinsics [fx, fy, cx, cy] rescaled to ``metric_eval_resolution`` short side when
    ``image_hw`` is given."""
    if order not in ("t n", "n t"):
        raise ValueError(f"tapvid3d_metrics: order must be 't n' or 'n t', got {order!r}")
    pr, gt = _np(pred_tracks), _np(gt_tracks)
    pvis, gvis = _np(pred_visible, dtype=None).astype(bool), _np(gt_visible, dtype=None).astype(bool)
    if order == "t n":
        pr, gt, pvis, gvis = (np.swapaxes(x, 0, 1) for x in (pr, gt, pvis, gvis))
    if (
        pr.shape != gt.shape
        or pr.ndim != 3
        or pr.shape[-1] != 3
        or pvis.shape != gt.shape[:2]
        or gvis.shape != gt.shape[:2]
    ):
        raise ValueError(
            f"tapvid3d_metrics: shapes pred {pr.shape} gt {gt.shape} "
            f"pred_visible {pvis.shape} gt_visible {gvis.shape} disagree"
        )
    intr = _np(intrinsics).reshape(-1)
    if intr.shape != (4,):
        raise ValueError("tapvid3d_metrics: intrinsics must be [fx, fy, cx, cy]")
    if image_hw is not None:
        h, w = image_hw
        intr = intr * (metric_eval_resolution / min(h, w))
    return pr, gt, pvis, gvis, intr


def _tapvid3d_nan(n_tracks: int, trackwise: bool) -> dict:
    """The all-NaN result (with one warning) when no point is visible in the ground truth."""
    v = _nan("tapvid3d_metrics", "no point visible in the ground truth")
    out = {k: (np.full(n_tracks, v) if trackwise else v) for k in _TAPVID3D_KEYS}
    out.update(
        apd=out["average_pts_within_thresh"], aj=out["average_jaccard"], oa=out["occlusion_accuracy"], scale_factor=v
    )
    return out


def _tapvid3d_scale(pr, gt, gocc, pocc, scaling, query_points, local_neighborhood_thresh):
    """Step 2: the prediction's scale by tapnet's ``scaling`` rule (see :func:`tapvid3d_metrics`): returns
    (scale (scalar or broadcastable array), gocc, gt, pocc, pr, weights); ``local_neighborhood`` replaces the
    tracks by the gathered neighbourhoods and their weights, the other rules keep them with weights 1."""
    weights = np.ones(gocc.shape)
    if scaling in ("per_trajectory", "local_neighborhood", "median_on_queries"):
        if query_points is None:
            raise ValueError(f"tapvid3d_metrics: scaling={scaling!r} needs query_points")
        qf = np.round(_np(query_points)[..., 0]).astype(np.int64)
    if scaling == "reproduce_2d":
        return gt[..., -1:] / pr[..., -1:], gocc, gt, pocc, pr, weights
    if scaling in ("per_trajectory", "local_neighborhood"):
        idx = qf[:, None]

        def take(x):
            return np.maximum(np.take_along_axis(x, idx, axis=-1), 1e-12)[..., None]

        scale = take(gt[..., -1]) / take(pr[..., -1])
        if scaling == "local_neighborhood":
            # as tapnet: gather first, then row i (track i's neighbourhood) is scaled by track i's factor
            gocc, gt, pocc, pr, weights = _local_tracks(gocc, gt, pocc, pr, local_neighborhood_thresh)
        return scale, gocc, gt, pocc, pr, weights
    pred_norms = np.sqrt(np.maximum(1e-12, np.sum(pr**2, axis=-1)))
    gt_norms = np.sqrt(np.maximum(1e-12, np.sum(gt**2, axis=-1)))
    either = gocc | pocc
    pn, gn = np.where(either, np.nan, pred_norms), np.where(either, np.nan, gt_norms)
    if scaling == "median_on_queries":
        n_idx = np.arange(pn.shape[0])
        pn, gn = pn[n_idx, qf], gn[n_idx, qf]
    if scaling in ("median", "mean", "median_on_queries"):
        if np.all(np.isnan(pn)):
            scale = _nan("tapvid3d_metrics", "no point visible in both GT and prediction for scaling")
        else:
            f = np.nanmean if scaling == "mean" else np.nanmedian
            scale = float(f(gn) / f(pn))
    elif scaling == "none":
        scale = 1.0
    else:
        raise ValueError(f"tapvid3d_metrics: unknown scaling {scaling!r}")
    return scale, gocc, gt, pocc, pr, weights


def _tapvid3d_threshold_scores(pr, gt, gocc, pocc, weights, intr, use_fixed, trackwise) -> dict:
    """Step 3: occlusion accuracy, points within / Jaccard at each threshold and their means (the already
    scaled prediction ``pr``), weighted by ``weights``; per video, or per track with ``trackwise``."""
    axis = (-1,) if trackwise else (-2, -1)

    def wsum(x):
        return np.sum(x * weights, axis=axis)

    out: dict = {}
    with np.errstate(divide="ignore", invalid="ignore"):
        out["occlusion_accuracy"] = wsum(pocc == gocc) / wsum(np.ones_like(weights))
        vis, pv = ~gocc, ~pocc
        mean_f = math.sqrt(intr[0] * intr[1])
        fracs, jacs = [], []
        for k in TAPVID3D_PIXEL_THRESHOLDS:
            thr = TAPVID3D_FIXED_METRIC_THRESH[k] if use_fixed else k * gt[..., -1] / mean_f
            within = np.sum((pr - gt) ** 2, axis=-1) < np.square(thr)
            correct = within & vis
            frac = wsum(correct) / wsum(vis)
            tp = wsum(correct & pv)
            fp = wsum((~vis & pv) | (~within & pv))
            jac = tp / (wsum(vis) + fp)
            out[f"pts_within_{k}"], out[f"jaccard_{k}"] = _scalar(frac), _scalar(jac)
            fracs.append(frac)
            jacs.append(jac)
        out["average_jaccard"] = _scalar(np.mean(np.stack(jacs), axis=0))
        out["average_pts_within_thresh"] = _scalar(np.mean(np.stack(fracs), axis=0))
    out["occlusion_accuracy"] = _scalar(out["occlusion_accuracy"])
    out["apd"], out["aj"], out["oa"] = (
        out["average_pts_within_thresh"],
        out["average_jaccard"],
        out["occlusion_accuracy"],
    )
    return out


def _scalar(x):
    x = np.asarray(x, dtype=np.float64)
    return float(x) if x.ndim == 0 else x
