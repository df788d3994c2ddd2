"""Scores of one window: EPE / APD / inliers of points after motion (``train.metrics``), tapnet's
depth-adaptive APD in each view's camera (TAPVid-3D), and the benchmark mean over sequences."""

from __future__ import annotations

import math
import warnings

import numpy as np

from train import metrics as M


def _mean(values: list[float]) -> float:
    v = [x for x in values if x is not None and not math.isnan(x)]
    return float(np.mean(v)) if v else float("nan")


def point_scores(
    pred: np.ndarray, gt: np.ndarray, mask: np.ndarray, metric: bool, ref_valid: np.ndarray | None = None
) -> dict:
    """Scores of one window. ``pred``, ``gt`` (V, H, W, 3): the reference view's points at each view's time
    (view 0: at the reference time), metres, reference camera; ``mask`` (V, H, W) the counted points;
    ``ref_valid`` (H, W) where the reference view's GT point is valid (None: everywhere).

    ``epe``, ``apd``, ``inliers``: of the points after motion (EPE and APD as the paper's "Dynamic Points"
    columns); ``flow_epe`` and ``flow_inliers`` (the paper's "Scene Flow" columns, EPE and tau, its
    eq. "APD / tau": ||F - F~|| < 0.1 m): of the scene flow vectors F_t = P_t - P_0 (points after motion
    minus the reference view's points, predicted and GT), counted where the point is counted at t and
    valid at the reference view. Not metric: the prediction is median-scaled first (St4RTrack's
    ``_compute_scale_factor_global``), then both are computed from the scaled prediction."""
    if not metric and mask.any():
        pred = pred * M.median_scale(pred, gt, mask)
    fmask = mask if ref_valid is None else mask & ref_valid[None]
    pflow, gflow = pred - pred[:1], gt - gt[:1]
    return {
        "epe": M.epe(pred, gt, mask),
        "apd": M.apd(pred, gt, mask),
        "inliers": M.inlier_ratio(pred, gt, mask),
        "flow_epe": M.epe(pflow, gflow, fmask),
        "flow_inliers": M.inlier_ratio(pflow, gflow, fmask),
        "points": int(mask.sum()),
    }


def tapvid3d_apd(
    pred: np.ndarray,
    gt: np.ndarray,
    mask: np.ndarray,
    ref_from_view: np.ndarray,
    K: np.ndarray,
    image_hw: tuple[int, int],
    metric: bool,
) -> float:
    """tapnet's depth-adaptive APD (``train.metrics.tapvid3d_metrics``) of one window.

    ``pred``, ``gt`` (V, H, W, 3) reference-camera points at each view's time, ``mask`` (V, H, W) the counted
    points (view 0 already excluded), ``ref_from_view`` (V, 4, 4) GT poses, ``K`` (3, 3) the grid's
    intrinsics, ``image_hw`` the grid size. Both point sets are moved into each view's own camera (GT pose;
    TAPVid-3D tracks are camera-frame XYZ, and the threshold k z / sqrt(fx fy) uses the GT z there), the
    counted grid points are the tracks (T = V, N = H W, visible = ``mask``) and the intrinsics are rescaled
    to 256 px short side (``image_hw``). When the benchmark is not metric the prediction is scaled by
    tapnet's ``median`` rule (median |gt| / median |pred| over the counted points, ``median_scale``) in the
    reference camera, where it lives, before the metric GT poses move it (scaling it in each view's camera
    would scale the GT camera translation too); the metric is then called with ``scaling='none'``.
    NaN when nothing is counted."""
    if not mask.any():
        return float("nan")
    if not metric:
        pred = pred * M.median_scale(pred, gt, mask)
    V = pred.shape[0]
    view_from_ref = np.linalg.inv(ref_from_view)
    R, t = view_from_ref[:, :3, :3], view_from_ref[:, None, :3, 3]
    g, p = (np.einsum("vij,vnj->vni", R, x.reshape(V, -1, 3)) + t for x in (gt, pred))
    vis = mask.reshape(V, -1)
    keep = vis.any(axis=0)  # grid points counted in some view
    intr = np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2]])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        r = M.tapvid3d_metrics(
            p[:, keep], g[:, keep], vis[:, keep], vis[:, keep], intr, scaling="none", image_hw=image_hw
        )
    return float(r["average_pts_within_thresh"])
