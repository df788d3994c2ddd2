"""SAIL-VOS 3D native layout, written from a synthetic scene (test fixture of the SAIL-VOS 3D converter;
sources in datagen/converters/sailvos3d.py)::

    <root>/<seq>/images/%06d.bmp          24-bit BMP
                 camera/%06d.yaml          8 lines: "K:", 3 rows "- [a, b, c]", "Rt:", 3 rows "- [a, b, c, d]"
                                           (the line layout MVSAnywhere's load_pose slices: lines[5 + i][3:-2])
                 depth/%06d.npy            float32 6 * (NDC depth + 4e-5); sky (no surface) = 24e-5
                 rage_matrices/%06d.npz    P (4, 4) and P_inv, row-vector convention: clip = [x y z 1]_gl @ P

The projection is a reversed-z, infinite-far OpenGL-axes perspective with near plane ``near``: NDC depth =
near / depth, so the NDC depth of the sky is 0 (raw 24e-5). Its x, y rows put OpenCV's K (pixel centres at
integers) on OpenGL's viewport (NDC -1..1 over the image edges); the yaml K holds fx, fy and the principal
point relative to the raster image centre (cx + 0.5 - W / 2).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from datagen import geometry
from datagen.synthetic.native import scene_camera, write_image

__all__ = ["NEAR", "projection_row", "write_sailvos3d"]

NEAR = 0.15
GL_TO_CV = np.diag([1.0, -1.0, -1.0, 1.0])


def projection_row(K: np.ndarray, W: int, H: int, near: float = NEAR) -> np.ndarray:
    """(4, 4) row-vector projection of OpenGL camera points for the OpenCV ``K`` at W x H (reversed z, far = inf)."""
    a = 2.0 * (K[0, 2] + 0.5) / W - 1.0
    b = 1.0 - 2.0 * (K[1, 2] + 0.5) / H
    Pc = np.array(
        [[2 * K[0, 0] / W, 0, -a, 0], [0, 2 * K[1, 1] / H, -b, 0], [0, 0, 0, near], [0, 0, -1, 0]], np.float64
    )
    return Pc.T


def _rows(M: np.ndarray) -> str:
    return "".join("- [" + ", ".join(repr(float(v)) for v in r) + "]\n" for r in M)


def write_sailvos3d(
    scene, root: str | Path, seq: str, drop_depth: tuple[int, ...] = (), extra_image: bool = True
) -> dict:
    """Write ``<root>/<seq>/`` from a :class:`~datagen.synthetic.SyntheticScene`. ``drop_depth``: frames whose
    depth file is not written; ``extra_image`` adds an image with no camera file (both must be skipped).
    Returns the truth: ``world_from_cam`` (T, 4, 4), ``K`` (3, 3), ``depth`` (T, H, W) float32 (0 = sky), ``dir``."""
    d = Path(root) / seq
    cam = scene_camera(scene, "SAIL-VOS 3D fixture: needs one constant K")
    T, H, W = cam.depth_z.shape
    K = cam.K_pix
    P = projection_row(K, W, H)
    P_inv = np.linalg.inv(P)
    K_yaml = np.array([[K[0, 0], 0, K[0, 2] + 0.5 - W / 2], [0, K[1, 1], K[1, 2] + 0.5 - H / 2], [0, 0, 1]])
    for sub in ("camera", "depth", "rage_matrices"):
        (d / sub).mkdir(parents=True, exist_ok=True)
    for t in range(T):
        s = f"{t:06d}"
        write_image(d / "images" / f"{s}.bmp", cv2.cvtColor(cam.rgb[t], cv2.COLOR_RGB2BGR))
        Rt = (GL_TO_CV @ geometry.invert_rigid(cam.world_from_cam[t]))[:3]
        (d / "camera" / f"{s}.yaml").write_text("K:\n" + _rows(K_yaml) + "Rt:\n" + _rows(Rt))
        z = np.asarray(cam.depth_z[t], np.float64)
        with np.errstate(divide="ignore"):
            ndc = np.where(z > 0, NEAR / np.where(z > 0, z, 1.0), 0.0)
        if t not in drop_depth:
            np.save(d / "depth" / f"{s}.npy", (6.0 * (ndc + 4e-5)).astype(np.float32))
        np.savez(d / "rage_matrices" / f"{s}.npz", P=P, P_inv=P_inv)
    if extra_image:
        write_image(d / "images" / f"{T:06d}.bmp", cv2.cvtColor(cam.rgb[0], cv2.COLOR_RGB2BGR))
    return {"world_from_cam": cam.world_from_cam, "K": K, "depth": np.asarray(cam.depth_z, np.float32), "dir": d}
