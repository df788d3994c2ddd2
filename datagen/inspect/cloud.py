"""The ``--glb`` export: a coloured world-space point cloud of a clip plus the scene-flow vectors of a pair.

The GLB holds up to two nodes, both with identity transforms, in the format's world coordinates exactly
as stored (OpenCV-style world, no axis flip to glTF's y-up, so coordinates read back equal the data):

* ``points``: a glTF POINTS primitive (trimesh ``PointCloud``) with per-vertex RGBA colours: every
  frame's pixels with valid geometry (mask bit 1 and depth > 0), unprojected with the frame's K and
  cam2world (:func:`datagen.geometry.unproject_depth_z`), in clip-frame order and row-major pixel order
  within a frame; at most ``max_points`` of them (a seeded uniform subset, order kept).
* ``scene_flow``: a glTF LINES primitive (trimesh ``Path3D`` of two-vertex ``Line`` entities, which the
  trimesh GLB exporter writes as GL_LINES with per-vertex colours): one segment X_src -> X_src + flow per
  chosen pixel, for every k-th pixel (row-major) with valid, non-negligible (> 1e-9) flow, k chosen so
  that at most ``max_vectors`` remain. X_src is the unprojected source depth, or the track point where the
  flow came from a track at a pixel without valid depth. Segments are red; positions are float32 in GLB.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
from trimesh.path.entities import Line

from .. import geometry
from ..format.reader import Clip
from ..format.spec import MASK_VALID

FLOW_COLOR = (255, 40, 40, 255)
MIN_FLOW = 1e-9


def clip_points(clip: Clip, max_points: int = 200_000, seed: int = 0) -> tuple[np.ndarray, np.ndarray, int]:
    """(xyz (N, 3) float64 world, rgba (N, 4) uint8, number of valid pixels before subsampling)."""
    if not clip.has("depth"):
        return np.zeros((0, 3)), np.zeros((0, 4), np.uint8), 0
    frames = [clip.frame(i, ["rgb", "depth", "mask"]) for i in range(len(clip))]
    valids = [((f["mask"] & MASK_VALID) > 0) & (f["depth"] > 0) for f in frames]
    counts = np.array([int(v.sum()) for v in valids])
    total = int(counts.sum())
    keep = None
    if total > max_points:
        keep = np.sort(np.random.default_rng(seed).choice(total, size=max_points, replace=False))
    offsets = np.concatenate([[0], np.cumsum(counts)])
    xyz, rgba = [], []
    for i, (f, valid) in enumerate(zip(frames, valids)):
        sel = np.flatnonzero(valid)
        if keep is not None:
            lo, hi = np.searchsorted(keep, [offsets[i], offsets[i + 1]])
            sel = sel[keep[lo:hi] - offsets[i]]
        if sel.size == 0:
            continue
        m = f["meta"]
        X = geometry.unproject_depth_z(f["depth"], m["K"], m["cam2world"]).reshape(-1, 3)
        xyz.append(X[sel])
        rgb = f["rgb"].reshape(-1, 3)[sel]
        rgba.append(np.concatenate([rgb, np.full((sel.size, 1), 255, np.uint8)], axis=1))
    if not xyz:
        return np.zeros((0, 3)), np.zeros((0, 4), np.uint8), total
    return np.concatenate(xyz), np.concatenate(rgba), total


def flow_vectors(clip: Clip, src: int, tgt: int, max_vectors: int = 5000) -> tuple[np.ndarray, np.ndarray, int]:
    """(starts (M, 3), ends (M, 3) world, number of candidate pixels before subsampling) for src -> tgt."""
    flow, fvalid, tidx = clip.scene_flow(src, tgt, with_track_index=True)
    H, W = fvalid.shape
    starts = np.full((H, W, 3), np.nan)
    if clip.has("depth"):
        f = clip.frame(src, ["depth", "mask"])
        geo = ((f["mask"] & MASK_VALID) > 0) & (f["depth"] > 0)
        X = geometry.unproject_depth_z(f["depth"], f["meta"]["K"], f["meta"]["cam2world"])
        starts[geo] = X[geo]
    fill = fvalid & ~np.isfinite(starts[..., 0]) & (tidx >= 0)  # flow from a track where depth is missing
    if fill.any():
        starts[fill] = clip.frame(src, ["tracks"])["tracks"]["xyz"][tidx[fill]].astype(np.float64)
    cand = np.flatnonzero(fvalid & (np.linalg.norm(flow, axis=-1) > MIN_FLOW) & np.isfinite(starts[..., 0]))
    k = max(1, -(-cand.size // max(1, max_vectors)))
    sel = cand[::k]
    s = starts.reshape(-1, 3)[sel]
    return s, s + flow.reshape(-1, 3)[sel], int(cand.size)


def write_glb(path: str | Path, xyz: np.ndarray, rgba: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> None:
    """Write the points and flow segments (see the module doc) to ``path``; ValueError if both are empty."""
    if len(xyz) == 0 and len(starts) == 0:
        raise ValueError("nothing to export: no valid depth and no scene-flow vectors")
    scene = trimesh.Scene()
    if len(xyz):
        scene.add_geometry(
            trimesh.PointCloud(np.asarray(xyz, np.float64), colors=rgba), geom_name="points", node_name="points"
        )
    if len(starts):
        m = len(starts)
        vertices = np.stack([starts, ends], axis=1).reshape(-1, 3)
        entities = [Line(np.array([2 * j, 2 * j + 1])) for j in range(m)]
        path3d = trimesh.path.Path3D(
            entities=entities, vertices=vertices, process=False, colors=np.tile(np.array(FLOW_COLOR, np.uint8), (m, 1))
        )
        scene.add_geometry(path3d, geom_name="scene_flow", node_name="scene_flow")
    data = scene.export(file_type="glb")
    Path(path).write_bytes(data)
