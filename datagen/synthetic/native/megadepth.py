"""MegaDepth v1 native layout, written from a static synthetic scene (test fixture of the MegaDepth converter).

Layout and encodings (FORMATS.md "MegaDepth")::

    <root>/<scene>/dense<N>/imgs/<name>.jpg           undistorted RGB JPEG
                   dense<N>/depths/<stem>.h5          dataset "depth": (H, W) float32 planar depth, SfM units, 0 = none
                   sparse/manhattan/<N>/cameras.txt   COLMAP text, one SIMPLE_RADIAL camera per image (SfM image size)
                   sparse/manhattan/<N>/images.txt    IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME (world-to-camera),
                                                      then "X Y POINT3D_ID ..." (raster pixels, -1 = no point)
                   sparse/manhattan/<N>/points3D.txt  POINT3D_ID X Y Z R G B ERROR TRACK[] as (IMAGE_ID, POINT2D_IDX)

What was checked against primary sources (search tool):

* verified, naver/dust3r ``datasets_preprocess/preprocess_megadepth.py`` (after D2-Net's
  ``megadepth_utils``): paths ``<scene>/dense<N>/imgs/<name>``, ``dense<N>/depths/<stem>.h5`` with dataset
  ``depth``, ``<scene>/sparse/manhattan/<N>/{cameras,images}.txt``; cameras.txt read after 3 header lines
  as ``ID MODEL W H f cx cy k`` (SIMPLE_RADIAL), images.txt after 4 header lines in pairs of lines, the
  second holding (X, Y, POINT3D_ID) triplets with -1 for no point; qvec (w, x, y, z) and t world-to-camera.
* COLMAP text format: the header comment lines below as COLMAP writes them (reproduced verbatim by many
  COLMAP-compatible writers found with the search tool; some omit the "Number of" line); pixel
  coordinates with the first pixel's centre at (0.5, 0.5) (COLMAP documentation). Assumed: 17
  significant digits (COLMAP's text writer precision, from memory, not re-checked).
* assumed: the dense images are the undistorted SfM images (possibly resized), so the pinhole K of a dense
  image is the SfM camera's (f, cx, cy) scaled to the dense size, with the radial k dropped (the images
  are written undistorted here, and k is small); image names and ids; h5 dtype float32; how the
  ordinal-depth maps look (here: a few integer levels, 0 = none).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import h5py
import numpy as np

from datagen import geometry
from datagen.synthetic.native import write_image

__all__ = ["write_megadepth", "CAMERAS_HEADER", "IMAGES_HEADER", "POINTS_HEADER"]

CAMERAS_HEADER = ("# Camera list with one line of data per camera:\n"
                  "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
                  "# Number of cameras: {n}\n")
IMAGES_HEADER = ("# Image list with two lines of data per image:\n"
                 "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
                 "#   POINTS2D[] as (X, Y, POINT3D_ID)\n"
                 "# Number of images: {n}, mean observations per image: {m}\n")
POINTS_HEADER = ("# 3D point list with one line of data per point:\n"
                 "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n"
                 "# Number of points: {n}, mean track length: {m}\n")


def _g(x) -> str:
    return f"{float(x):.17g}"


def image_name(t: int) -> str:
    """Flickr-like file name of view t."""
    return f"{1000000 + 7919 * t}_{(t * 2654435761) % 16**10:010x}_o.jpg"


def write_megadepth(scene, root: str | Path, name: str = "0015", dense: int = 0, scale: float = 1.0,
                    sfm_factor: float = 2.0, radial_k: float = 1e-3, ordinal_view: int | None = None,
                    point_stride: int = 6, jpeg_quality: int = 95) -> Path:
    """Write a static ``scene`` (every frame one view) as MegaDepth scene ``name`` with one dense
    reconstruction ``dense``; the world is scaled by ``scale`` (SfM units). The SfM cameras are at
    ``sfm_factor`` x the dense image size (SIMPLE_RADIAL with ``radial_k``). 3D points: a grid of pixels
    (every ``point_stride``) of each view unprojected, kept where at least two views see them unoccluded.
    ``ordinal_view``: that view's .h5 holds an ordinal map (integer levels) instead of depth.
    Returns the scene folder."""
    d = Path(root) / name
    dd = d / f"dense{dense}"
    sp = d / "sparse" / "manhattan" / str(dense)
    for p in (dd / "imgs", dd / "depths", sp):
        p.mkdir(parents=True, exist_ok=True)
    T, H, W = scene.depth_z.shape
    depth = (scene.depth_z * np.float32(scale)).astype(np.float32)
    world_from_cam = scene.world_from_cam.copy()
    world_from_cam[:, :3, 3] *= scale
    Ws, Hs = round(W * sfm_factor), round(H * sfm_factor)
    # 3D points
    pts = []
    for t in range(T):
        ys, xs = np.mgrid[point_stride // 2:H:point_stride, point_stride // 2:W:point_stride]
        z = depth[t][ys, xs]
        ok = z > 0
        X = geometry.unproject_depth_z(depth[t], scene.K_pix[t], world_from_cam[t])[ys[ok], xs[ok]]
        pts.append(X)
    P = np.concatenate(pts)
    obs = []  # per view: (point index, u, v) raster pixels
    for t in range(T):
        Xc = geometry.transform_points(geometry.invert_rigid(world_from_cam[t]), P)
        uv, z = geometry.project(Xc, scene.K_pix[t])
        ok, row, col = geometry.nearest_pixels(uv, z, H, W)
        zz = np.zeros_like(z)
        zz[ok] = depth[t][row[ok], col[ok]]
        ok &= (zz > 0) & (np.abs(z - zz) <= 0.01 * zz)
        obs.append((np.flatnonzero(ok), uv[ok]))
    seen = np.zeros(len(P), np.int64)
    for idx, _ in obs:
        seen[idx] += 1
    keep = seen >= 2
    pid = np.full(len(P), -1, np.int64)
    pid[keep] = np.arange(1, keep.sum() + 1) * 3  # COLMAP ids are not contiguous
    image_ids = [10 + 2 * t for t in range(T)]
    cam_lines, img_lines, tracks = [], [], {}
    s = np.array([Ws / W, Hs / H])
    for t in range(T):
        K_r = geometry.opencv_to_raster_K(scene.K_pix[t])
        f = K_r[0, 0] * s[0]
        cx, cy = K_r[0, 2] * s[0], K_r[1, 2] * s[1]
        cam_lines.append(f"{t + 1} SIMPLE_RADIAL {Ws} {Hs} {_g(f)} {_g(cx)} {_g(cy)} {_g(radial_k)}\n")
        cfw = geometry.invert_rigid(world_from_cam[t])
        q = geometry.rotmat_to_quat(cfw[:3, :3], order="wxyz")
        tr = cfw[:3, 3]
        idx, uv = obs[t]
        items = []
        for k, (i, (u, v)) in enumerate(zip(idx, uv)):
            items.append(f"{_g((u + 0.5) * s[0])} {_g((v + 0.5) * s[1])} {pid[i]}")
            if pid[i] > 0:
                tracks.setdefault(int(pid[i]), []).append((image_ids[t], k))
        items.append(f"{_g(3.5)} {_g(4.5)} -1")  # a keypoint without a 3D point
        img_lines.append(f"{image_ids[t]} " + " ".join(_g(v) for v in (*q, *tr)) + f" {t + 1} {image_name(t)}\n")
        img_lines.append(" ".join(items) + "\n")
        bgr = cv2.cvtColor(scene.rgb[t], cv2.COLOR_RGB2BGR)
        write_image(dd / "imgs" / image_name(t), bgr, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        dm = depth[t]
        if ordinal_view == t:  # a few integer levels (near / middle / far), 0 where no surface
            q3 = np.quantile(dm[dm > 0], [1 / 3, 2 / 3]) if np.any(dm > 0) else [0, 0]
            dm = np.where(dm > 0, 1 + (dm > q3[0]).astype(np.float32) + (dm > q3[1]), 0).astype(np.float32)
        with h5py.File(dd / "depths" / (Path(image_name(t)).stem + ".h5"), "w") as h:
            h.create_dataset("depth", data=dm)
    n_obs = sum(len(o[0]) + 1 for o in obs)
    (sp / "cameras.txt").write_text(CAMERAS_HEADER.format(n=T) + "".join(cam_lines))
    (sp / "images.txt").write_text(IMAGES_HEADER.format(n=T, m=_g(n_obs / T)) + "".join(img_lines))
    pl = []
    for i in np.flatnonzero(keep):
        tr = tracks.get(int(pid[i]), [])
        pl.append(f"{pid[i]} {_g(P[i, 0])} {_g(P[i, 1])} {_g(P[i, 2])} 128 128 128 0.5 "
                  + " ".join(f"{a} {b}" for a, b in tr) + "\n")
    mean_track = sum(len(v) for v in tracks.values()) / max(len(tracks), 1)
    (sp / "points3D.txt").write_text(POINTS_HEADER.format(n=len(pl), m=_g(mean_track)) + "".join(pl))
    return d
