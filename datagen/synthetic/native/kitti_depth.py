"""KITTI depth benchmark + KITTI raw layout, written from a synthetic scene (test fixture of the kitti_depth converter).

Layout and encodings::

    <root>/<split>/<drive>/proj_depth/groundtruth/image_02/<frame:010d>.png   uint16, metres = value / 256, 0 = invalid
    <root>/raw/<date>/<drive>/image_02/data/<frame:010d>.png                  8-bit RGB PNG (left colour camera)
    <root>/raw/<date>/calib_cam_to_cam.txt                                    "key: values" lines; P_rect_02 (3x4)

with ``<drive>`` = ``<date>_drive_<nnnn>_sync`` and ``<date>`` = ``YYYY_MM_DD``.

Sources (searched public code, not the benchmark's own devkit, which is not in the index):

* verified, many independent readers (e.g. nianticlabs/monodepth2 ``datasets/kitti_dataset.py``
  ``KITTIDepthDataset.get_depth``; Junyi42/monst3r ``datasets_preprocess/prepare_kitti.py`` ``depth_read``):
  ground truth at ``<drive>/proj_depth/groundtruth/image_0{2,3}/<frame:010d>.png``, decoded as
  ``png.astype(float) / 256``; ``depth_read`` marks ``png == 0`` invalid and asserts a 16-bit map; images
  at ``<drive>/image_02/data/<frame:010d>.png`` of the raw drives (monst3r's script maps the GT path to
  the image path by replacing ``proj_depth/groundtruth/image_02`` with ``image_02/data``).
* verified, monodepth2 ``kitti_utils.py`` style readers (``read_calib_file``: ``key: values`` lines,
  non-numeric values such as ``calib_time`` kept as text) and ``get_focal_length_baseline``:
  ``calib_cam_to_cam.txt`` at the date folder, ``P_rect_02`` reshaped (3, 4), its fourth column the
  stereo offset (``b2 = P2_rect[0, 3] / -P2_rect[0, 0]``), so K = ``P_rect_02[:, :3]``.
* verified, monst3r ``prepare_kitti.py``: the video-depth protocol takes ``val/*`` drives and the first
  110 sorted ground-truth PNGs of each.
* assumed (unverified): the encoder rounds ``depth * 256`` to the nearest integer (this writer rounds;
  a truncating encoder differs by < 1/256 m); integer pixel centres for K; the benchmark omits the first
  and last 5 frames of each drive (``gt_skip`` models it).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from datagen.synthetic.native import write_image

__all__ = ["DEPTH_SCALE", "calib_text", "drive_name", "encode_depth", "write_kitti_depth"]

DEPTH_SCALE = 256.0


def drive_name(date: str, number: int) -> str:
    return f"{date}_drive_{number:04d}_sync"


def encode_depth(depth_z: np.ndarray, keep: np.ndarray | None = None) -> np.ndarray:
    """Planar depth (H, W) metres -> KITTI uint16 (round(z * 256), clipped to [1, 65535]); 0 where z <= 0
    or where ``keep`` (bool (H, W), the LiDAR returns) is False."""
    z = np.asarray(depth_z, np.float64)
    ok = z > 0 if keep is None else (z > 0) & keep
    v = np.clip(np.rint(z * DEPTH_SCALE), 1, 65535)
    return np.where(ok, v, 0).astype(np.uint16)


def _fmt(a) -> str:
    return " ".join(f"{float(x):.12e}" for x in np.ravel(a))


def calib_text(K: np.ndarray, W: int, H: int, baseline: float = 0.06) -> str:
    """A ``calib_cam_to_cam.txt`` whose rectified cameras 00..03 share K; P_rect_0k = K [I | (-b_k, 0, 0)]."""
    lines = ["calib_time: 09-Jan-2012 13:57:47", "corner_dist: 9.950000e-02"]
    offsets = {0: 0.0, 1: -0.54, 2: baseline, 3: baseline - 0.54}
    for cam, b in offsets.items():
        P = np.hstack([K, K @ np.array([[b], [0.0], [0.0]])])
        lines += [
            f"S_{cam:02d}: {_fmt([W + 50, H + 5])}",
            f"K_{cam:02d}: {_fmt(K)}",
            f"D_{cam:02d}: {_fmt(np.zeros(5))}",
            f"R_{cam:02d}: {_fmt(np.eye(3))}",
            f"T_{cam:02d}: {_fmt([b, 0, 0])}",
            f"S_rect_{cam:02d}: {_fmt([W, H])}",
            f"R_rect_{cam:02d}: {_fmt(np.eye(3))}",
            f"P_rect_{cam:02d}: {_fmt(P)}",
        ]
    return "\n".join(lines) + "\n"


def write_kitti_depth(
    scene,
    root: str | Path,
    split: str = "val",
    date: str = "2011_09_26",
    number: int = 1,
    first_frame: int = 0,
    gt_skip: int = 0,
    lidar_fraction: float = 0.3,
    seed: int = 0,
    raw_dir: str = "raw",
) -> dict:
    """Write ``scene`` (its one K) as KITTI drive ``<date>_drive_<number>_sync``: raw images for every frame
    (numbered from ``first_frame``), ground truth for all but the first and last ``gt_skip`` frames, at a
    seeded ``lidar_fraction`` of the surface pixels. Returns {"gt_dir", "img_dir", "calib", "keep" (T, H, W)
    bool, "gt_frames" (list of scene frame indices with ground truth)}."""
    root = Path(root)
    T, H, W = scene.depth_z.shape
    K = np.asarray(scene.K_pix[0], np.float64)
    if not np.allclose(scene.K_pix, K):
        raise ValueError("KITTI has one K per drive: the scene's K varies")
    drive = drive_name(date, number)
    gt_dir = root / split / drive / "proj_depth" / "groundtruth" / "image_02"
    img_dir = root / raw_dir / date / drive / "image_02" / "data"
    rng = np.random.default_rng(seed)
    keep = rng.random((T, H, W)) < lidar_fraction
    gt_frames = list(range(gt_skip, T - gt_skip))
    for t in range(T):
        name = f"{first_frame + t:010d}.png"
        write_image(img_dir / name, cv2.cvtColor(scene.rgb[t], cv2.COLOR_RGB2BGR))
        if t in gt_frames:
            write_image(gt_dir / name, encode_depth(scene.depth_z[t], keep[t]))
    calib = root / raw_dir / date / "calib_cam_to_cam.txt"
    calib.write_text(calib_text(K, W, H))
    return {"gt_dir": gt_dir, "img_dir": img_dir, "calib": calib, "keep": keep, "gt_frames": gt_frames}
