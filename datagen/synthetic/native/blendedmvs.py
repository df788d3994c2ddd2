"""BlendedMVS (low-res, MVSNet input format) native layout, written from a static synthetic scene (test
fixture of the BlendedMVS converter).

Layout and encodings (FORMATS.md "BlendedMVS"; YoYo000/BlendedMVS README "Dataset Structure")::

    <root>/<PID>/blended_images/%08d.jpg          RGB JPEG
                 blended_images/%08d_masked.jpg   the same, black where the mesh has no surface
                 cams/%08d_cam.txt                 extrinsic (world-to-camera 4x4, OpenCV), intrinsic (3x3),
                                                   DEPTH_MIN DEPTH_INTERVAL DEPTH_NUM DEPTH_MAX
                 cams/pair.txt                     N, then per view: id line, "K id score id score ..." line
                 rendered_depth_maps/%08d.pfm      "Pf" float32 planar depth, rows bottom to top, 0 = none

What was checked against primary sources (search tool):

* verified, YoYo000/BlendedMVS README: the folder layout above, PID = project id, "the number of selected
  source images ... might be smaller than 10", depth_min/depth_max may be <= 0, depth maps and blended
  images may be empty where the textured mesh is incomplete; licence CC BY 4.0.
* verified, a cam.txt quoted in YoYo000/BlendedMVS issue #34 (768x576 view): lines ``extrinsic``, four
  rows with a trailing space, blank line, ``intrinsic``, three rows, blank line, four depth numbers;
  rotation/translation printed with 6 significant digits (C++ stream default, like ``%g``), principal
  point near (W/2, H/2) (384.0675, 288.286875).
* verified, MapAnything's WAI BlendedMVS converter and the common ``read_pfm``: PFM header ``Pf``/``PF``,
  ``W H``, scale (< 0 little-endian), rows stored bottom to top (``flip(0)`` after reading); the extrinsic
  is world-to-camera (inverted to cam2world) and K used as is (OpenCV pixel centres, see the converter).
* assumed: JPEG quality (95 here), the pair.txt score scale (MVSNet's view-selection scores; here
  1000 x depth-reprojection covisibility), the exact number format of pair.txt and the depth line.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from datagen import geometry
from datagen.synthetic.native import write_image

__all__ = ["write_blendedmvs", "write_pfm", "format_cam_txt"]


def write_pfm(path: str | Path, img: np.ndarray) -> None:
    """(H, W) or (H, W, 3) float32 -> PFM, little-endian (scale -1), rows bottom to top."""
    a = np.asarray(img, dtype="<f4")
    header = "Pf" if a.ndim == 2 else "PF"
    H, W = a.shape[:2]
    with open(path, "wb") as f:
        f.write(f"{header}\n{W} {H}\n-1\n".encode("ascii"))
        f.write(np.ascontiguousarray(a[::-1]).tobytes())


def _row(values, fmt: str) -> str:
    return " ".join(fmt % float(v) for v in values) + " \n"


def format_cam_txt(
    cam_from_world: np.ndarray,
    K_pix: np.ndarray,
    depth_min: float,
    depth_interval: float,
    depth_num: int,
    depth_max: float,
    fmt: str = "%g",
) -> str:
    """One ``%08d_cam.txt``: ``fmt`` ``%g`` prints 6 significant digits like the release."""
    lines = ["extrinsic\n"] + [_row(r, fmt) for r in np.asarray(cam_from_world)] + ["\n", "intrinsic\n"]
    lines += [_row(r, fmt) for r in np.asarray(K_pix)] + ["\n"]
    lines.append(f"{depth_min:g} {depth_interval:g} {float(depth_num):g} {depth_max:g}\n")
    return "".join(lines)


def write_blendedmvs(
    scene,
    root: str | Path,
    pid: str = "5b7a3890fc8fcf6781e2593a",
    scale: float = 1.0,
    fmt: str = "%g",
    max_neighbours: int = 10,
    jpeg_quality: int = 95,
) -> Path:
    """Write a static ``scene`` (:class:`~datagen.synthetic.SyntheticScene`, every frame one view) as
    ``<root>/<pid>/``; the world is scaled by ``scale`` (BlendedMVS is not metric): translations and depth
    are multiplied by it. ``fmt`` is the number format of the cam files (``%.17g`` for exact poses).
    Returns the scene folder."""
    d = Path(root) / pid
    for sub in ("blended_images", "cams", "rendered_depth_maps"):
        (d / sub).mkdir(parents=True, exist_ok=True)
    T = scene.depth_z.shape[0]
    depth = (scene.depth_z * np.float32(scale)).astype(np.float32)
    world_from_cam = scene.world_from_cam.copy()
    world_from_cam[:, :3, 3] *= scale
    for t in range(T):
        bgr = cv2.cvtColor(scene.rgb[t], cv2.COLOR_RGB2BGR)
        q = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)]
        write_image(d / "blended_images" / f"{t:08d}.jpg", bgr, q)
        write_image(d / "blended_images" / f"{t:08d}_masked.jpg", np.where((depth[t] > 0)[..., None], bgr, 0), q)
        z = depth[t][depth[t] > 0]
        dmin, dmax = (float(z.min()), float(z.max())) if z.size else (0.0, 0.0)
        (d / "cams" / f"{t:08d}_cam.txt").write_text(
            format_cam_txt(
                geometry.invert_rigid(world_from_cam[t]), scene.K_pix[t], dmin, (dmax - dmin) / 127.0, 128, dmax, fmt
            )
        )
        write_pfm(d / "rendered_depth_maps" / f"{t:08d}.pfm", depth[t])
    lines = [f"{T}\n"]
    for t in range(T):
        scores = []
        for j in range(T):
            if j != t:
                s = geometry.covisibility_score(
                    depth[t], scene.K_pix[t], world_from_cam[t], depth[j], scene.K_pix[j], world_from_cam[j]
                )
                if s > 0:
                    scores.append((1000.0 * s, j))
        scores = sorted(scores, key=lambda x: (-x[0], x[1]))[:max_neighbours]
        lines.append(f"{t}\n")
        lines.append(f"{len(scores)} " + "".join(f"{j} {s:g} " for s, j in scores) + "\n")
    (d / "cams" / "pair.txt").write_text("".join(lines))
    return d
