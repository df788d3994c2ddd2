"""Hand-computed checks of train.metrics (St4RTrack 3D tracking, TAPVid-3D, video depth)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from train import metrics as M


def _gt_points(n=20, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(-2.0, 2.0, size=(n, 3)) + np.array([0.0, 0.0, 5.0])


# ---------------------------------------------------------------------------------------------
# EPE / APD / inlier ratio


def test_constant_offset_005():
    gt = _gt_points()
    pred = gt + np.array([0.03, 0.04, 0.0])  # |offset| = sqrt(0.0009 + 0.0016) = 0.05 m
    mask = np.ones(len(gt), bool)
    assert M.epe(pred, gt, mask) == pytest.approx(0.05, abs=1e-12)
    assert M.inlier_ratio(pred, gt, mask, tau=0.1) == 1.0
    assert M.inlier_ratio(pred, gt, mask, tau=0.01) == 0.0
    # St4RTrack thresholds 0.1, 0.3, 0.5, 1.0 m: 0.05 is within all four -> (1+1+1+1)/4
    assert M.ST4RTRACK_APD_THRESHOLDS == (0.1, 0.3, 0.5, 1.0)
    assert M.apd(pred, gt, mask) == 1.0
    # thresholds that split: 0.05 <= 0.1 yes, 0.05 <= 0.01 no, 0.05 <= 0.04 no -> 1/3
    assert M.apd(pred, gt, mask, thresholds=(0.01, 0.04, 0.1)) == pytest.approx(1 / 3)


def test_apd_offset_02_by_hand():
    gt = _gt_points()
    pred = gt + np.array([0.0, 0.2, 0.0])  # 0.2 m: no for 0.1, yes for 0.3, 0.5, 1.0 -> 3/4
    v, per = M.apd(pred, gt, None, return_per_threshold=True)
    assert v == pytest.approx(0.75)
    assert per == {0.1: 0.0, 0.3: 1.0, 0.5: 1.0, 1.0: 1.0}


def test_outlier_fraction():
    gt = _gt_points(n=10)
    pred = gt.copy()
    pred[:3] += np.array([1.0, 0.0, 0.0])  # 30 % of points 1 m off
    mask = np.ones(10, bool)
    assert M.inlier_ratio(pred, gt, mask, tau=0.1) == pytest.approx(0.7)
    assert M.epe(pred, gt, mask) == pytest.approx(0.3)  # (3 * 1 + 7 * 0) / 10
    # APD: outliers at exactly 1.0 m count only for thr 1.0 (<=): (0.7 + 0.7 + 0.7 + 1.0) / 4
    assert M.apd(pred, gt, mask) == pytest.approx((0.7 * 3 + 1.0) / 4)
    # the mask drops the outliers -> all inliers
    mask[:3] = False
    assert M.inlier_ratio(pred, gt, mask) == 1.0
    assert M.epe(pred, gt, mask) == 0.0


def test_nd_shapes_and_torch():
    gt = _gt_points(n=12).reshape(3, 4, 3)
    pred = gt + np.array([0.0, 0.0, 0.05])
    mask = np.ones((3, 4), bool)
    assert M.epe(torch.from_numpy(pred), torch.from_numpy(gt), torch.from_numpy(mask)) == pytest.approx(0.05)


def test_empty_masks_nan_and_warning():
    gt = _gt_points(n=5)
    empty = np.zeros(5, bool)
    for fn in (M.epe, M.apd, M.inlier_ratio, M.median_scale, M.align_scale):
        with pytest.warns(RuntimeWarning, match="empty mask"):
            assert math.isnan(fn(gt, gt, empty))
    with pytest.warns(RuntimeWarning):
        s, t = M.align_scale_shift(gt[:, 2], gt[:, 2], empty)
    assert math.isnan(s) and math.isnan(t)
    d = np.ones((4, 5))
    with pytest.warns(RuntimeWarning):
        assert math.isnan(M.abs_rel(d, d, np.zeros((4, 5), bool)))
    with pytest.warns(RuntimeWarning):
        assert math.isnan(M.delta_inlier(d, d, np.zeros((4, 5), bool), 1.25))
    with pytest.warns(RuntimeWarning):  # gt <= 0 everywhere is also empty
        assert math.isnan(M.abs_rel(d, np.zeros((4, 5)), None))


# ---------------------------------------------------------------------------------------------
# scale alignment


def test_scale_invariance_after_alignment():
    gt = _gt_points()
    pred = 3.0 * gt
    mask = np.ones(len(gt), bool)
    assert M.epe(pred, gt, mask) > 1.0
    s = M.median_scale(pred, gt, mask)
    assert s == pytest.approx(1 / 3, rel=1e-12)
    assert M.epe(s * pred, gt, mask) == pytest.approx(0.0, abs=1e-12)
    s2 = M.align_scale(pred, gt, mask)
    assert s2 == pytest.approx(1 / 3, rel=1e-12)
    assert M.epe(s2 * pred, gt, mask) == pytest.approx(0.0, abs=1e-12)
    assert M.align_scale(pred, gt, mask, method="l1") == pytest.approx(1 / 3, rel=1e-6)


def test_median_scale_uses_l2_norm_median_by_hand():
    # L2 norms: gt 1, 2, 10 -> median 2; pred 1, 4, 5 -> median 4; s = 2 / 4
    gt = np.array([[1.0, 0, 0], [0, 2.0, 0], [0, 0, 10.0]])
    pred = np.array([[0, 1.0, 0], [0, 0, 4.0], [3.0, 4.0, 0]])  # |.| = 1, 4, 5
    assert M.median_scale(pred, gt, None) == pytest.approx(2.0 / 4.0)
    # depth (per-pixel values, not norms): median gt 3 / median pred 6; a (1, 3) depth map has a last axis
    # of 3, so points=False says it is depth (the auto rule would read it as one 3D point)
    d_pred, d_gt = np.array([[2.0, 6.0, 9.0]]), np.array([[1.0, 3.0, 8.0]])
    assert M.median_scale(d_pred, d_gt, None, points=False) == pytest.approx(0.5)
    assert M.median_scale(d_pred, d_gt, np.ones((1, 3), bool)) == pytest.approx(0.5)  # mask shape -> depth
    assert M.median_scale(d_pred, d_gt, None) == pytest.approx(math.sqrt(74) / math.sqrt(121))  # one point


def test_scale_shift_recovered_exactly():
    rng = np.random.default_rng(3)
    gt = rng.uniform(1.0, 10.0, size=(4, 6, 7))
    pred = (gt - 0.7) / 2.5  # gt = 2.5 pred + 0.7
    mask = np.ones_like(gt, bool)
    mask[0, 0, 0] = False
    s, t = M.align_scale_shift(pred, gt, mask)
    assert s == pytest.approx(2.5, rel=1e-10)
    assert t == pytest.approx(0.7, rel=1e-10)
    assert M.abs_rel(s * pred + t, gt, mask) == pytest.approx(0.0, abs=1e-10)
    r = M.video_depth_metrics(pred, gt, align="scale&shift")
    assert r["abs_rel"] == pytest.approx(0.0, abs=1e-10) and r["delta_1.25"] == 1.0
    assert r["valid_pixels"] == gt.size


def test_align_scale_lstsq_by_hand():
    # s = sum(p g) / sum(p p) = (1*2 + 2*3) / (1 + 4) = 8 / 5
    assert M.align_scale(np.array([1.0, 2.0]), np.array([2.0, 3.0]), None) == pytest.approx(1.6)


# ---------------------------------------------------------------------------------------------
# video depth


def test_abs_rel_and_delta_by_hand():
    gt = np.array([[1.0, 2.0], [4.0, 5.0]])
    pred = np.array([[1.1, 3.0], [4.0, 0.0]])
    mask = np.array([[True, True], [True, False]])
    # |1.1-1|/1 = 0.1, |3-2|/2 = 0.5, 0 -> mean 0.6 / 3 = 0.2
    assert M.abs_rel(pred, gt, mask) == pytest.approx(0.2)
    # ratios max(p/g, g/p): 1.1 (<1.25), 1.5 (no), 1.0 (yes) -> 2/3
    assert M.delta_inlier(pred, gt, mask, 1.25) == pytest.approx(2 / 3)
    # delta_2 = 1.5625: 1.5 passes -> 3/3
    assert M.delta_inlier(pred, gt, mask, 1.25**2) == 1.0
    # unmasked: the zero prediction is clamped to 1e-5 -> ratio 5e5, an outlier; abs rel adds |0-5|/5 = 1
    assert M.delta_inlier(pred, gt, None) == pytest.approx(2 / 4)
    assert M.abs_rel(pred, gt, None) == pytest.approx((0.1 + 0.5 + 0 + 1.0) / 4)
    # (T, H, W)
    assert M.abs_rel(pred[None], gt[None], mask[None]) == pytest.approx(0.2)


def test_video_depth_max_depth_cap():
    gt = np.array([[[10.0, 80.0]]])
    pred = np.array([[[10.0, 10.0]]])
    # metric, no cap: abs rel (0 + 70/80) / 2
    assert M.video_depth_metrics(pred, gt, align="metric")["abs_rel"] == pytest.approx(70 / 160)
    r = M.video_depth_metrics(pred, gt, align="metric", max_depth=M.VIDEO_DEPTH_MAX_DEPTH["sintel"])
    assert r["abs_rel"] == 0.0 and r["valid_pixels"] == 1


# ---------------------------------------------------------------------------------------------
# TAPVid-3D


def _tapvid3d_case():
    """3 tracks, 2 frames, layout (T, N). GT z = 1 m everywhere, fx = fy = 100 px, so the depth-scaled
    thresholds k * z / sqrt(fx fy) are 0.01, 0.02, 0.04, 0.08, 0.16 m for k = 1, 2, 4, 8, 16.

    errors (m)      t0      t1
      track 0     0.005   0.030
      track 1     0.100   (gt occluded, pred = gt)
      track 2     0.015   0.500
    gt visible:   [[1, 1, 1], [1, 0, 1]]   (rows = frames)
    pred visible: [[1, 1, 0], [1, 1, 1]]   (t0n2: pred says occluded, t1n1: pred says visible)
    """
    gt = np.zeros((2, 3, 3))
    gt[..., 0] = [[0.0, 0.5, -0.5], [0.1, 0.6, -0.4]]
    gt[..., 2] = 1.0
    err = np.array([[0.005, 0.100, 0.015], [0.030, 0.0, 0.500]])
    pred = gt.copy()
    pred[..., 1] += err  # offset along y keeps z (the threshold depth is from gt anyway)
    gt_vis = np.array([[1, 1, 1], [1, 0, 1]], bool)
    pred_vis = np.array([[1, 1, 0], [1, 1, 1]], bool)
    return pred, gt, pred_vis, gt_vis


def test_tapvid3d_hand_example():
    pred, gt, pvis, gvis = _tapvid3d_case()
    r = M.tapvid3d_metrics(pred, gt, pvis, gvis, np.array([100.0, 100.0, 50.0, 50.0]), scaling="none")
    # OA: equal at t0n0, t0n1, t1n0, t1n2; differ at t0n2, t1n1 -> 4/6
    assert r["occlusion_accuracy"] == pytest.approx(4 / 6)
    assert r["oa"] == r["occlusion_accuracy"]
    # 5 gt-visible points, errors 0.005, 0.100, 0.015, 0.030, 0.500:
    # k=1 (<0.01): 1;  k=2 (<0.02): 2;  k=4 (<0.04): 3;  k=8 (<0.08): 3;  k=16 (<0.16): 4
    expected_within = {1: 1 / 5, 2: 2 / 5, 4: 3 / 5, 8: 3 / 5, 16: 4 / 5}
    for k, v in expected_within.items():
        assert r[f"pts_within_{k}"] == pytest.approx(v), k
    assert r["apd"] == pytest.approx((1 + 2 + 3 + 3 + 4) / 25)  # 0.52
    # Jaccard = TP / (gt visible (5) + FP); pred-visible points: t0n0, t0n1, t1n0, t1n1, t1n2
    # k=1:  within {t0n0, t1n1}; TP {t0n0}=1; FP {t0n1, t1n0, t1n1 (gt occ), t1n2}=4 -> 1/9
    # k=2:  within + t0n2 (pred occluded, so not TP, not FP) -> TP 1, FP 4 -> 1/9
    # k=4:  within + t1n0 -> TP {t0n0, t1n0}=2, FP {t0n1, t1n1, t1n2}=3 -> 2/8
    # k=8:  same as k=4 -> 2/8
    # k=16: within + t0n1 -> TP 3, FP {t1n1, t1n2}=2 -> 3/7
    expected_j = {1: 1 / 9, 2: 1 / 9, 4: 2 / 8, 8: 2 / 8, 16: 3 / 7}
    for k, v in expected_j.items():
        assert r[f"jaccard_{k}"] == pytest.approx(v), k
    # AJ = (1/9 + 1/9 + 1/4 + 1/4 + 3/7) / 5 = (28 + 28 + 31.5 + 31.5 + 54) / 126 / 5 = 145 / 630 = 29 / 126
    assert r["aj"] == pytest.approx(29 / 126)
    assert r["average_jaccard"] == r["aj"]


def test_tapvid3d_order_torch_and_intrinsics_rescale():
    pred, gt, pvis, gvis = _tapvid3d_case()
    base = M.tapvid3d_metrics(pred, gt, pvis, gvis, [100.0, 100.0, 50.0, 50.0], scaling="none")
    # 'n t' order gives the same numbers
    r = M.tapvid3d_metrics(
        pred.swapaxes(0, 1), gt.swapaxes(0, 1), pvis.T, gvis.T, [100.0, 100.0, 50.0, 50.0], scaling="none", order="n t"
    )
    assert r["aj"] == pytest.approx(base["aj"]) and r["apd"] == pytest.approx(base["apd"])
    # intrinsics of a 512 x 1024 video: tapnet scales them by 256 / min(512, 1024) = 0.5 -> fx = fy = 100
    r = M.tapvid3d_metrics(
        torch.from_numpy(pred),
        torch.from_numpy(gt),
        torch.from_numpy(pvis),
        torch.from_numpy(gvis),
        [200.0, 200.0, 100.0, 100.0],
        scaling="none",
        image_hw=(512, 1024),
    )
    assert r["aj"] == pytest.approx(29 / 126) and r["apd"] == pytest.approx(0.52)
    # without the rescale, fx = 200 halves every threshold (0.005 .. 0.08 m): within counts
    # k=1 (<0.005): 0 (0.005 is not strictly less); k=2 (<0.01): 1; k=4 (<0.02): 2; k=8 (<0.04): 3;
    # k=16 (<0.08): 3 -> APD (0 + 1 + 2 + 3 + 3) / 25
    r = M.tapvid3d_metrics(pred, gt, pvis, gvis, [200.0, 200.0, 100.0, 100.0], scaling="none")
    assert r["apd"] == pytest.approx(9 / 25)


def test_tapvid3d_fixed_metric_thresholds():
    pred, gt, pvis, gvis = _tapvid3d_case()
    r = M.tapvid3d_metrics(
        pred, gt, pvis, gvis, [100.0, 100.0, 50.0, 50.0], scaling="none", use_fixed_metric_threshold=True
    )
    # thresholds 0.01, 0.04, 0.16, 0.64, 2.56 m on errors 0.005, 0.1, 0.015, 0.03, 0.5: 1, 3, 4, 5, 5
    assert r["apd"] == pytest.approx((1 + 3 + 4 + 5 + 5) / 25)


def test_tapvid3d_median_scaling():
    _, gt, _, gvis = _tapvid3d_case()
    intr = [100.0, 100.0, 50.0, 50.0]
    exact = 3.0 * gt
    r = M.tapvid3d_metrics(exact, gt, gvis, gvis, intr)  # default scaling='median'
    assert r["scale_factor"] == pytest.approx(1 / 3)
    assert r["apd"] == pytest.approx(1.0) and r["aj"] == pytest.approx(1.0) and r["oa"] == 1.0
    r = M.tapvid3d_metrics(exact, gt, gvis, gvis, intr, scaling="none")
    assert r["apd"] == 0.0
    # the median is over points visible in both: make the (gt-occluded) t1n1 prediction huge -> no effect
    exact[1, 1] *= 100.0
    assert M.tapvid3d_metrics(exact, gt, gvis, gvis, intr)["scale_factor"] == pytest.approx(1 / 3)


def test_tapvid3d_per_trajectory_scaling():
    _, gt, _, gvis = _tapvid3d_case()
    scaled = gt * np.array([2.0, 4.0, 0.5])[None, :, None]  # a different scale per track (axis N)
    query = np.array([[0, 0, 0], [0, 0, 0], [1, 0, 0]], float)  # query frame first (t, y, x)
    r = M.tapvid3d_metrics(
        scaled, gt, gvis, gvis, [100.0, 100.0, 50.0, 50.0], scaling="per_trajectory", query_points=query
    )
    assert r["apd"] == pytest.approx(1.0) and r["aj"] == pytest.approx(1.0)
    r = M.tapvid3d_metrics(scaled, gt, gvis, gvis, [100.0, 100.0, 50.0, 50.0], scaling="median")
    assert r["apd"] < 1.0


def test_tapvid3d_empty_visibility():
    pred, gt, pvis, gvis = _tapvid3d_case()
    with pytest.warns(RuntimeWarning):
        r = M.tapvid3d_metrics(pred, gt, pvis, np.zeros_like(gvis), [100.0, 100.0, 50.0, 50.0])
    assert math.isnan(r["apd"]) and math.isnan(r["aj"]) and math.isnan(r["oa"])


def test_tapvid3d_local_neighborhood():
    pred, gt, pvis, gvis = _tapvid3d_case()
    intr = [100.0, 100.0, 50.0, 50.0]
    query = np.array([[0, 0, 0], [0, 0, 0], [0, 0, 0]], float)
    # tracks are >= 0.5 m apart (> 0.05 m): each neighbourhood is the track itself with weight 1,
    # so local_neighborhood equals per_trajectory (here pred z = gt z, scale 1, i.e. the hand case)
    a = M.tapvid3d_metrics(pred, gt, pvis, gvis, intr, scaling="local_neighborhood", query_points=query)
    b = M.tapvid3d_metrics(pred, gt, pvis, gvis, intr, scaling="per_trajectory", query_points=query)
    for k in ("apd", "aj", "oa"):
        assert a[k] == pytest.approx(b[k])
    assert a["aj"] == pytest.approx(29 / 126)
    # two tracks 1 cm apart, scale 2 in the prediction: each neighbourhood holds both tracks' points,
    # row i scaled by track i's factor (1/2 for both) -> exact -> APD = AJ = 1
    g = np.zeros((2, 2, 3))
    g[..., 2] = 1.0
    g[:, 1, 0] = 0.01
    vis = np.ones((2, 2), bool)
    r = M.tapvid3d_metrics(2 * g, g, vis, vis, intr, scaling="local_neighborhood", query_points=np.zeros((2, 3)))
    assert r["apd"] == pytest.approx(1.0) and r["aj"] == pytest.approx(1.0)


def test_inlier_ratio_strict_and_apd_inclusive_at_boundary():
    gt = np.zeros((4, 3))
    pred = np.zeros((4, 3))
    pred[:2, 0] = 0.1  # errors exactly 0.1 m on two points, 0 on two
    assert M.inlier_ratio(pred, gt, None, tau=0.1) == 0.5  # error < tau: 0.1 is not an inlier
    assert M.apd(pred, gt, None, thresholds=(0.1,)) == 1.0  # St4RTrack: dists <= thr
