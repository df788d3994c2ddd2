"""Bonn RGB-D Dynamic native layout (TUM RGB-D format), written from a synthetic scene (test fixture of
the Bonn converter).

Layout and encodings (see datagen/converters/bonn.py for the sources)::

    <root>/<seq>/rgb/<stamp>.png     8-bit RGB
                 depth/<stamp>.png   uint16, metres x 5000 (0 = none; deeper than 65535 / 5000 m also 0)
                 rgb.txt, depth.txt  3 '#' header lines, then "timestamp filename"
                 groundtruth.txt     3 '#' header lines, then "timestamp tx ty tz qx qy qz qw" (camera-to-world)

Timestamps: rgb at ``t0 + t / fps`` plus a small deterministic jitter, depth ``depth_offset`` s after its
rgb frame (the sensor's two streams are not synchronous); groundtruth rows at ``rgb stamp -+ gt_half_gap``
with translations ``-+ gt_spread`` around the truth, so that interpolation at the rgb stamp gives the
truth exactly and the nearest row is ``gt_spread`` off (0: both rows are the truth). ``extra_rgb`` adds
an rgb frame with no depth within 0.02 s (the association must drop it).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from datagen import geometry
from datagen.synthetic.native import write_image

__all__ = ["write_bonn", "HEADER"]

HEADER = "# {what}\n# file: 'rgbd_bonn_dataset'\n# timestamp {cols}\n"


def _stamp(t: float) -> str:
    return f"{t:.6f}"


def write_bonn(
    scene,
    root: str | Path,
    seq: str,
    t0: float = 1548266469.0,
    fps: float = 30.0,
    depth_offset: float = 0.004,
    gt_half_gap: float = 0.005,
    gt_spread=(0.0, 0.0, 0.0),
    extra_rgb: bool = True,
    depth_scale: float = 5000.0,
) -> dict:
    """Write ``<root>/<seq>/`` from a :class:`~datagen.synthetic.SyntheticScene`. Returns the truth:
    ``rgb_stamps`` (T,), ``depth_stamps`` (T,), ``world_from_cam`` (T, 4, 4), ``K`` (3, 3), ``depth`` (T, H, W)
    float32 as the PNGs encode it (metres, 0 where not representable)."""
    d = Path(root) / seq
    T = len(scene.world_from_cam)
    jitter = 0.002 * np.sin(np.arange(T) * 1.7)
    rgb_t = t0 + np.arange(T) / fps + jitter
    depth_t = rgb_t + depth_offset
    depth_out = []
    rgb_lines, depth_lines, gt_lines = [], [], []
    for t in range(T):
        rn, dn = f"rgb/{_stamp(rgb_t[t])}.png", f"depth/{_stamp(depth_t[t])}.png"
        write_image(d / rn, cv2.cvtColor(scene.rgb[t], cv2.COLOR_RGB2BGR))
        z = np.asarray(scene.depth_z[t], np.float64)
        raw = np.rint(z * depth_scale)
        raw[(raw > 65535) | ~(z > 0)] = 0
        raw = raw.astype(np.uint16)
        write_image(d / dn, raw)
        depth_out.append((raw.astype(np.float32) / np.float32(depth_scale)).astype(np.float32))
        rgb_lines.append(f"{_stamp(rgb_t[t])} {rn}\n")
        depth_lines.append(f"{_stamp(depth_t[t])} {dn}\n")
        c2w = np.asarray(scene.world_from_cam[t], np.float64)
        q = geometry.rotmat_to_quat(c2w[:3, :3], order="xyzw")
        for sign in (-1.0, 1.0):
            p = c2w[:3, 3] + sign * np.asarray(gt_spread, np.float64)
            vals = " ".join(f"{v:.9f}" for v in (*p, *q))
            gt_lines.append(f"{_stamp(rgb_t[t] + sign * gt_half_gap)} {vals}\n")
    if extra_rgb:  # an rgb frame 1 s after the end: no depth frame is near it
        te = rgb_t[-1] + 1.0
        write_image(d / f"rgb/{_stamp(te)}.png", cv2.cvtColor(scene.rgb[0], cv2.COLOR_RGB2BGR))
        rgb_lines.append(f"{_stamp(te)} rgb/{_stamp(te)}.png\n")
    (d / "rgb.txt").write_text(HEADER.format(what="color images", cols="filename") + "".join(rgb_lines))
    (d / "depth.txt").write_text(HEADER.format(what="depth maps", cols="filename") + "".join(depth_lines))
    (d / "groundtruth.txt").write_text(
        HEADER.format(what="ground truth trajectory", cols="tx ty tz qx qy qz qw") + "".join(gt_lines)
    )
    return {
        "rgb_stamps": rgb_t,
        "depth_stamps": depth_t,
        "world_from_cam": np.asarray(scene.world_from_cam, np.float64),
        "K": np.asarray(scene.K_pix[0], np.float64),
        "depth": np.stack(depth_out),
        "dir": d,
    }
