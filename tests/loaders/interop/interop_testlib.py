"""Helpers of the interop tests: the peers' unprojection written independently of our code, the frame a
view came from, and the 1e-5 relative comparison the issue asks for."""

import numpy as np

REL = 1e-5


def peer_unproject(depthmap, K, pose):
    """DUSt3R's pointmap: pixel (u, v) at ((u - cx) z / fx, (v - cy) z / fy, z), then R X + t (cam2world)."""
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
