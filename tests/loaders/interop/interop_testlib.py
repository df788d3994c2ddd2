"""Helpers of the interop tests: the peers' unprojection written independently of our code, the frame a
view came from, and the 1e-5 relative comparison the issue asks for."""

import numpy as np

REL = 1e-5


def peer_unproject(depthmap, K, pose):
    """DUSt3R's pointmap, written here from their description (naver/dust3r ``dust3r/utils/geometry.py``
    ``depthmap_to_camera_coordinates`` and ``depthmap_to_absolute_camera_coordinates``, stored 29d20e2):
    pixel (u, v) on the integer grid ``meshgrid(arange(W), arange(H))`` at ((u - cx) z / fx,
    (v - cy) z / fy, z), valid where depth > 0, then R X + t with the cam2world ``camera_pose``. They
    compute in float32; float64 here (the 1e-5 relative comparisons hold for either)."""
    H, W = depthmap.shape
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    z = depthmap.astype(np.float64)
    K, pose = np.asarray(K, np.float64), np.asarray(pose, np.float64)
    X = np.stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z], -1)
    return X @ pose[:3, :3].T + pose[:3, 3], depthmap > 0


def frame_of(ds, idx, view):
    pos = int(view["instance"].rsplit("_f", 1)[1])
    return ds.clip(idx).meta(pos)["frame_index"], pos


def close(a, b, scale):
    return np.abs(a - b).max() <= REL * scale


def shard_crop_points(clip, pos, K_out, width, height):
    """The shards' own world points of frame ``pos`` under a pure crop to (width, height) whose output
    intrinsics are ``K_out`` (the offset is the principal points' difference): the frame's depth (0 where
    mask bit 1 is unset), K and cam2world read with the format reader, unprojected the peer's way.
    Returns (X (H, W, 3) float64 world, valid (H, W) bool, mask (H, W) uint8, (x0, y0))."""
    m = clip.meta(pos)
    f = clip.frame(pos, ("depth", "mask"))
    x0, y0 = np.round(m["K"][:2, 2] - np.asarray(K_out, np.float64)[:2, 2]).astype(int)
    depth = np.where(f["mask"] & 1, f["depth"], 0)[y0 : y0 + height, x0 : x0 + width]
    K = m["K"].copy()
    K[:2, 2] -= (x0, y0)
    X, ok = peer_unproject(depth, K, m["cam2world"])
    return X, ok, f["mask"][y0 : y0 + height, x0 : x0 + width], (x0, y0)
