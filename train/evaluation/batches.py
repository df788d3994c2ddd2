"""The batch of one window (the loader's own code, ``loaders.window``) and the ground-truth motion it is
scored against."""

from __future__ import annotations

import numpy as np

from loaders.window import WindowSpec, window_batch

from .manifest import INPUTS, Benchmark


def track_mask(track_pix: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """(V, H, W) bool: the reference-grid pixels holding a track known at view v's time, from the packed
    ``track_pix`` (V, T) flat indices (-1 padding): the query points of a sparse-tracking benchmark."""
    V, H, W = shape
    m = np.zeros((V, H * W), bool)
    for v in range(V):
        p = track_pix[v]
        m[v, p[p >= 0]] = True
    return m.reshape(V, H, W)


def make_batch(
    clip, frames: list[int], bench: Benchmark, inputs: str, sensors: str | None = None, sensors_fps: float | None = None
):
    """(contract batch of one sample, crop boxes) for the window ``frames`` of ``clip`` at the benchmark's
    resolution with the conditioning of ``inputs`` (an ``INPUTS`` name); ``sensors``: a
    ``loaders.sensors.SUITES`` name whose simulated sensors replace the exact inputs (seeded by the clip
    and the window's first frame, ``loaders.window.window_seed``, so every run draws the same noise).

    Besides the contract keys the batch carries ``eval_K_pix`` (1, V, 3, 3) the grid's intrinsics and
    ``eval_ref_from_view`` (1, V, 4, 4) the GT poses (float64), for the TAPVid-3D camera-frame metric, and
    ``eval_track_pix`` (V, T) the reference-grid pixels of the tracks known at each view's time (-1
    padding), for ``points: tracks``."""
    w = window_batch(
        WindowSpec(
            clip=clip,
            frames=tuple(frames),
            resolution=tuple(bench.resolution),
            modalities=INPUTS[inputs],
            dataset=bench.dataset,
            sensors=sensors,
            sensors_fps=sensors_fps,
        )
    )
    batch, packed = w.batch, w.packed
    batch["eval_K_pix"] = packed["K_pix"].double().clone()
    batch["eval_ref_from_view"] = packed["ref_from_view"].double().clone()
    batch["eval_track_pix"] = packed["track_pix"][0].clone()
    return batch, w.boxes


def gt_after_motion(clip, frames: list[int], batch: dict, box) -> tuple[np.ndarray, np.ndarray]:
    """GT reference points moved to each view's time (V, H, W, 3) in the reference camera, and where the
    GT flow is known (V, H, W): ``gt_pts3d`` of view 0 + R_ref_from_world ``Clip.scene_flow(ref, t)``."""
    from loaders.crop import nearest_indices

    rows, cols = nearest_indices(box)
    ref = frames[0]
    R = np.linalg.inv(clip.meta(ref)["cam2world"])[:3, :3]
    pts = batch["gt_pts3d"][0, 0].permute(1, 2, 0).double().numpy()
    geo = batch["gt_valid"][0, 0].numpy()
    out, ok = [], []
    for t in frames:
        flow, valid = clip.scene_flow(ref, t)
        flow, valid = flow[rows[:, None], cols[None, :]], valid[rows[:, None], cols[None, :]]
        out.append(pts + flow @ R.T)
        ok.append(valid & geo)
    return np.stack(out), np.stack(ok)


def loader_after_motion(batch: dict) -> tuple[np.ndarray, np.ndarray]:
    """The same target from the loader's own flow (``loaders.expand``: (M - I) X for the batch grid's points
    X = ``gt_pts3d``, track splats), ``gt_pts3d`` of view 0 + ``gt_scene_flow``, valid where
    ``gt_flow_valid`` and ``gt_valid``. Equal to :func:`gt_after_motion` when the batch grid is the native
    one (tested); on a resized grid it keeps each point and its motion consistent (``Clip.scene_flow`` is
    the flow of the nearest native pixel's point, not of the grid point)."""
    pts = batch["gt_pts3d"][0, 0].permute(1, 2, 0).double().numpy()
    flow = batch["gt_scene_flow"][0].permute(0, 2, 3, 1).double().numpy()
    ok = batch["gt_flow_valid"][0].numpy() & batch["gt_valid"][0, 0].numpy()[None]
    return pts[None] + flow, ok
