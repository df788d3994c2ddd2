"""MPI Sintel native layout (training set with the depth/camera release), written from a synthetic scene
(test fixture of the Sintel converter).

Layout and encodings (see datagen/converters/sintel.py for the sources)::

    <root>/training/{final,clean}/<seq>/frame_%04d.png   RGB PNG, frames numbered from 1
                   depth/<seq>/frame_%04d.dpt             float32 tag 202021.25, int32 W, int32 H, W*H float32
                   camdata_left/<seq>/frame_%04d.cam      float32 tag 202021.25, 9 float64 K, 12 float64 3x4
                                                          world-to-camera extrinsic (x = K N X)

Verified against the SDK readers ``depth_read`` / ``cam_read`` (``sintel_io.py``) as copied in
Junyi42/monst3r ``dust3r/datasets/sintel.py``: little-endian bytes as numpy writes them on x86. The clean
pass here is the final image unchanged (the fixture's passes differ only in name); depth is the synthetic
planar z-depth, written in ``scale`` x its metres (Sintel's units are scene units).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from datagen import geometry
from datagen.synthetic.native import write_image

__all__ = ["TAG_FLOAT", "write_sintel", "write_dpt", "write_cam"]

TAG_FLOAT = 202021.25


def write_dpt(path: str | Path, depth: np.ndarray, tag: float = TAG_FLOAT) -> None:
    """(H, W) depth -> a Sintel ``.dpt``."""
    d = np.asarray(depth, "<f4")
    H, W = d.shape
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_bytes(np.array([tag], "<f4").tobytes() + np.array([W, H], "<i4").tobytes() + d.tobytes())


def write_cam(path: str | Path, K: np.ndarray, cam_from_world: np.ndarray) -> None:
    """K (3, 3) and the world-to-camera (3 or 4, 4) extrinsic -> a Sintel ``.cam``."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_bytes(
        np.array([TAG_FLOAT], "<f4").tobytes()
        + np.asarray(K, "<f8").reshape(9).tobytes()
        + np.asarray(cam_from_world, "<f8")[:3, :4].reshape(12).tobytes()
    )


def write_sintel(scene, root: str | Path, seq: str, scale: float = 1.0, passes=("final", "clean")) -> Path:
    """Write ``<root>/training/...`` for sequence ``seq`` from a :class:`~datagen.synthetic.SyntheticScene`
    (its own renders, K and poses). Truth: frame t (file number t + 1) has world_from_cam with the
    translation times ``scale``, depth_z times ``scale`` and K_pix[t]. Returns ``<root>/training``."""
    tr = Path(root) / "training"
    for t in range(len(scene.world_from_cam)):
        name = f"frame_{t + 1:04d}"
        for p in passes:
            write_image(tr / p / seq / f"{name}.png", cv2.cvtColor(scene.rgb[t], cv2.COLOR_RGB2BGR))
        write_dpt(tr / "depth" / seq / f"{name}.dpt", scene.depth_z[t] * np.float32(scale))
        c2w = np.asarray(scene.world_from_cam[t], np.float64).copy()
        c2w[:3, 3] *= scale
        write_cam(tr / "camdata_left" / seq / f"{name}.cam", scene.K_pix[t], geometry.invert_rigid(c2w))
    return tr
