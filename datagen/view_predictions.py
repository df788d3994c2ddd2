"""Predictions next to ground truth in a rerun recording (``python -m train.evaluate ... --viz N``).

One evaluation window (B = 1 of a batch, V views, view 0 the reference) is logged under
``eval/<benchmark>/w<k>`` on the timeline ``view`` (= view index in the window), everything in the
reference camera frame (the model's world frame, OpenCV axes, declared ``ViewCoordinates.RDF``), metres:

* ``.../gt/points`` and ``.../pred/points``: ``gt_pts3d`` at valid pixels and the predicted ``pts3d`` at
  the same pixels (view v's surface at view v's time), coloured by the image (prediction) or grey-green
  (ground truth, so the two clouds can be told apart when both are shown);
* ``.../gt/after_motion`` and ``.../pred/after_motion``: where the reference view's surface points are at
  view v's time (the quantity the point metrics score: ``gt`` / ``pred`` as ``train.evaluate`` compares
  them, at its mask);
* ``.../gt/camera`` and ``.../pred/camera``: view v's camera (ref_from_view from ``gt_cam_quats`` /
  ``gt_cam_trans`` and the predicted ``cam_quats`` / ``metric_scale * cam_trans``; quaternions (x, y, z, w))
  with a pinhole whose K is read off the ground-truth ray directions and the view's image.

Inputs are numpy arrays or tensors (anything with ``.detach()`` is moved to the CPU); nothing here imports
torch or the model.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .view import import_rerun, log_camera

GT_COLOR = (120, 200, 120)


def _np(x) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().float().cpu()
    return np.asarray(x)


def quat_xyzw_to_rotmat(q: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion (x, y, z, w) -> (3, 3) rotation."""
    x, y, z, w = np.asarray(q, np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def K_from_rays(ray_dirs: np.ndarray) -> np.ndarray:
    """Pinhole K (3, 3) in pixels of unit ray directions (3, H, W) of an undistorted camera (OpenCV pixel
    centres): x/z grows by 1/fx per column and y/z by 1/fy per row; the principal point is where both are 0."""
    xz, yz = ray_dirs[0] / ray_dirs[2], ray_dirs[1] / ray_dirs[2]
    H, W = xz.shape
    fx = (W - 1) / float(xz[H // 2, -1] - xz[H // 2, 0]) if W > 1 else 1.0
    fy = (H - 1) / float(yz[-1, W // 2] - yz[0, W // 2]) if H > 1 else 1.0
    return np.array([[fx, 0.0, -float(xz[0, 0]) * fx], [0.0, fy, -float(yz[0, 0]) * fy], [0.0, 0.0, 1.0]])


def _pose(quat_xyzw: np.ndarray, trans: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = quat_xyzw_to_rotmat(quat_xyzw)
    T[:3, 3] = trans
    return T


def log_window(
    rec, prefix: str, batch: dict, out: dict | None, gt_after: np.ndarray, pred_after: np.ndarray, mask: np.ndarray
) -> int:
    """Log sample 0 of ``batch`` (the batch contract) and the model output ``out`` (None: an oracle run, the
    prediction is the ground truth) under ``prefix`` (module doc). ``gt_after`` / ``pred_after`` (V, H, W, 3)
    and ``mask`` (V, H, W) are the evaluator's after-motion points. Returns the number of views logged."""
    rr = import_rerun()
    rec.log(prefix, rr.ViewCoordinates.RDF, static=True)
    images = (np.clip(_np(batch["images"])[0], 0, 1).transpose(0, 2, 3, 1) * 255 + 0.5).astype(np.uint8)
    gt_pts = _np(batch["gt_pts3d"])[0].transpose(0, 2, 3, 1)
    valid = _np(batch["gt_valid"])[0].astype(bool)
    pred_pts = gt_pts if out is None else _np(out["pts3d"])[0].transpose(0, 2, 3, 1)
    gq, gt_t = _np(batch["gt_cam_quats"])[0], _np(batch["gt_cam_trans"])[0]
    if out is None:
        pq, pt = gq, gt_t
    else:
        pq, pt = _np(out["cam_quats"])[0], _np(out["cam_trans"])[0] * float(_np(out["metric_scale"]).reshape(-1)[0])
    rays = _np(batch["gt_ray_dirs"])[0]
    V = images.shape[0]
    for v in range(V):
        rec.set_time("view", sequence=v)
        sel = valid[v]
        rec.log(f"{prefix}/gt/points", rr.Points3D(gt_pts[v][sel], colors=GT_COLOR, radii=rr.Radius.ui_points(2.0)))
        rec.log(
            f"{prefix}/pred/points",
            rr.Points3D(pred_pts[v][sel], colors=images[v][sel], radii=rr.Radius.ui_points(2.0)),
        )
        m = mask[v]
        rec.log(f"{prefix}/gt/after_motion", rr.Points3D(gt_after[v][m], colors=GT_COLOR))
        rec.log(f"{prefix}/pred/after_motion", rr.Points3D(pred_after[v][m], colors=images[0][m]))
        K = K_from_rays(rays[v])
        log_camera(rec, f"{prefix}/gt/camera", images[v], K, _pose(gq[v], gt_t[v]))
        log_camera(rec, f"{prefix}/pred/camera", images[v], K, _pose(pq[v], pt[v]))
    return V


class PredictionRecorder:
    """Writes the first ``max_windows`` windows an evaluation scores to one ``.rrd`` file (``log`` is a no-op
    after that), one ``eval/<benchmark>/w<k>`` entity tree per window."""

    def __init__(self, path: str | Path, max_windows: int):
        rr = import_rerun()
        self.path, self.max_windows, self.windows = Path(path), int(max_windows), 0
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rec = rr.RecordingStream("any4d_eval")
        self.rec.save(str(self.path))

    def log(self, benchmark: str, batch: dict, out: dict | None, gt_after, pred_after, mask) -> None:
        if self.windows >= self.max_windows:
            return
        log_window(
            self.rec,
            f"eval/{benchmark}/w{self.windows}",
            batch,
            out,
            np.asarray(gt_after),
            np.asarray(pred_after),
            np.asarray(mask, bool),
        )
        self.windows += 1
        self.rec.flush()
