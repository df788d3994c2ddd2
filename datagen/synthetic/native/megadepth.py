"""MegaDepth v1 native layout, written from a static synthetic scene (test fixture of the MegaDepth converter).

Layout and encodings (FORMATS.md "MegaDepth")::

    <root>/<scene>/dense<N>/imgs/<name>.jpg           undistorted RGB JPEG
                   dense<N>/depths/<stem>.h5          dataset "depth": (H, W) float32 planar depth, SfM units, 0 = none
                   sparse/manhattan/<N>/cameras.txt   COLMAP text, one camera per image (the distorted SfM camera)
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
* cameras (issue 13): the dense images are COLMAP ``image_undistorter`` outputs of the SfM photos
  (COLMAP ``src/colmap/image/undistortion.cc`` ``UndistortImage`` / ``UndistortCamera``; D2-Net's
  ``megadepth_utils/undistort_reconstructions.py``, read in the fork xmlyqing00/d2-net, re-runs exactly
  that on ``MegaDepth_v1_SfM/<scene>/sparse/manhattan/0`` with ``--max_image_size`` = the largest side of
  the scene's ``dense0/imgs`` to recover their cameras; the D2-Net README calls it "generating the
  undistorted reconstructions"). Assumed: MegaDepth's own run used COLMAP's default options. So each
  view has a distorted SfM camera (``sfm_cameras``: any COLMAP model of the converter, e.g.
  SIMPLE_RADIAL with k != 0, at the photo's size) and a dense camera = COLMAP's undistorted PINHOLE
  camera of it, rescaled by max_image_size. The caller computes that dense camera (the test does, from
  COLMAP's algorithm, independently of the converter) and the dense views are rendered with it
  (:func:`render_views`): rendering the undistorted pinhole view directly is what COLMAP's warp of the
  distorted photo approximates, without its resampling. The 2D observations in images.txt are the
  points projected by the DISTORTED SfM camera (COLMAP ``ImgFromCam``: normalised point, OPENCV-style
  radial + tangential distortion, then f and c), in raster pixels. Default (no ``sfm_cameras``): the
  SfM camera is the dense PINHOLE camera itself (no distortion, no resize).
* assumed: image names and ids; h5 dtype float32; how the ordinal-depth maps look (here: a few integer
  levels, 0 = none).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import h5py
import numpy as np

from datagen import geometry
from datagen.synthetic.native import write_image

__all__ = [
    "CAMERAS_HEADER",
    "IMAGES_HEADER",
    "POINTS_HEADER",
    "DenseView",
    "SfMCameraSpec",
    "render_views",
    "sfm_img_from_cam",
    "write_megadepth",
]

CAMERAS_HEADER = (
    "# Camera list with one line of data per camera:\n"
    "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
    "# Number of cameras: {n}\n"
)
IMAGES_HEADER = (
    "# Image list with two lines of data per image:\n"
    "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
    "#   POINTS2D[] as (X, Y, POINT3D_ID)\n"
    "# Number of images: {n}, mean observations per image: {m}\n"
)
POINTS_HEADER = (
    "# 3D point list with one line of data per point:\n"
    "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n"
    "# Number of points: {n}, mean track length: {m}\n"
)


def _g(x) -> str:
    return f"{float(x):.17g}"


def image_name(t: int) -> str:
    """Flickr-like file name of view t."""
    return f"{1000000 + 7919 * t}_{(t * 2654435761) % 16**10:010x}_o.jpg"


@dataclass(frozen=True)
class SfMCameraSpec:
    """A COLMAP camera line of cameras.txt: model, image size, params (COLMAP raster convention)."""

    model: str
    width: int
    height: int
    params: tuple[float, ...]


@dataclass
class DenseView:
    """One dense (undistorted) view: rgb (H, W, 3) uint8, planar depth (H, W) float32 in the scene's metres
    (0 = none), OpenCV K (3, 3) of that image."""

    rgb: np.ndarray
    depth_z: np.ndarray
    K: np.ndarray


#: name -> number of params of the COLMAP models written here.
_NUM_PARAMS = {"SIMPLE_PINHOLE": 3, "PINHOLE": 4, "SIMPLE_RADIAL": 4, "RADIAL": 5, "OPENCV": 8}


def sfm_img_from_cam(cam: SfMCameraSpec, xn: np.ndarray, yn: np.ndarray) -> np.ndarray:
    """COLMAP ``ImgFromCam`` (src/colmap/sensor/models.h) of normalised camera points (x / z, y / z):
    raster pixels (N, 2) in the distorted SfM image. OPENCV: du = u (k1 r2 + k2 r4) + 2 p1 u v + p2 (r2 + 2 u2),
    dv = v (k1 r2 + k2 r4) + 2 p2 u v + p1 (r2 + 2 v2); SIMPLE_RADIAL / RADIAL are its radial part with
    one f; the PINHOLE models have none."""
    p = [float(x) for x in cam.params]
    if cam.model not in _NUM_PARAMS:
        raise ValueError(f"camera model {cam.model} not written by this fixture ({sorted(_NUM_PARAMS)})")
    one_f = cam.model in ("SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL")
    fx, fy = (p[0], p[0]) if one_f else (p[0], p[1])
    cx, cy = p[1:3] if one_f else p[2:4]
    dist = p[3:] if one_f else p[4:]
    k1, k2, p1, p2 = (dist + [0.0] * 4)[:4]  # SIMPLE_RADIAL k / RADIAL k1 k2 / OPENCV k1 k2 p1 p2
    u, v = np.asarray(xn, np.float64), np.asarray(yn, np.float64)
    r2 = u * u + v * v
    radial = k1 * r2 + k2 * r2 * r2
    xd = u + u * radial + 2 * p1 * u * v + p2 * (r2 + 2 * u * u)
    yd = v + v * radial + 2 * p2 * u * v + p1 * (r2 + 2 * v * v)
    return np.stack([fx * xd + cx, fy * yd + cy], axis=-1)


def render_views(scene, cameras: Sequence[tuple[np.ndarray, int, int]]) -> list[DenseView]:
    """The static ``scene`` rendered at frame t's pose by ``cameras[t]`` = (OpenCV K, width, height): the
    dense views of a COLMAP-undistorted camera (``scene.model.render``, exact depth)."""
    out = []
    for t, (K, W, H) in enumerate(cameras):
        r = scene.model.render(
            float(scene.timestamps[t]), scene.world_from_cam[t], np.asarray(K, np.float64), int(W), int(H)
        )
        out.append(DenseView(r.rgb, r.depth_z, np.asarray(K, np.float64)))
    return out


def write_megadepth(
    scene,
    root: str | Path,
    name: str = "0015",
    dense: int = 0,
    scale: float = 1.0,
    sfm_cameras: Sequence[SfMCameraSpec] | None = None,
    views: Sequence[DenseView] | None = None,
    ordinal_view: int | None = None,
    point_stride: int = 6,
    jpeg_quality: int = 95,
    observations: bool = True,
) -> Path:
    """Write a static ``scene`` (every frame one view) as MegaDepth scene ``name`` with one dense
    reconstruction ``dense``; the world is scaled by ``scale`` (SfM units).

    ``views``: the dense views (default: the scene's own frames at ``scene.K_pix``); ``sfm_cameras``: per
    view the distorted SfM camera whose COLMAP undistortion (+ max_image_size rescale) is that view's
    camera (the caller's responsibility, see the module docstring; default: the dense PINHOLE camera).
    3D points: a grid of pixels (every ``point_stride``) of each view unprojected, kept where at least two
    views see them unoccluded; their 2D observations are projected by the SfM cameras. ``observations``
    False: images.txt holds no 2D points at all (every point line empty) and points3D.txt no points.
    ``ordinal_view``: that view's .h5 holds an ordinal map (integer levels) instead of depth.
    Returns the scene folder."""
    d = Path(root) / name
    dd = d / f"dense{dense}"
    sp = d / "sparse" / "manhattan" / str(dense)
    for p in (dd / "imgs", dd / "depths", sp):
        p.mkdir(parents=True, exist_ok=True)
    T = len(scene.world_from_cam)
    if views is None:
        views = [DenseView(scene.rgb[t], scene.depth_z[t], scene.K_pix[t]) for t in range(T)]
    if len(views) != T:
        raise ValueError(f"write_megadepth: {len(views)} views for {T} frames")
    if sfm_cameras is None:
        sfm_cameras = []
        for v in views:
            K_r = geometry.opencv_to_raster_K(v.K)
            sfm_cameras.append(
                SfMCameraSpec(
                    "PINHOLE", v.depth_z.shape[1], v.depth_z.shape[0], (K_r[0, 0], K_r[1, 1], K_r[0, 2], K_r[1, 2])
                )
            )
    if len(sfm_cameras) != T or any(len(c.params) != _NUM_PARAMS[c.model] for c in sfm_cameras):
        raise ValueError("write_megadepth: need one SfM camera per view with its model's number of params")
    depth = [(v.depth_z * np.float32(scale)).astype(np.float32) for v in views]
    world_from_cam = scene.world_from_cam.copy()
    world_from_cam[:, :3, 3] *= scale
    # 3D points
    pts = []
    for t in range(T):
        H, W = depth[t].shape
        ys, xs = np.mgrid[point_stride // 2 : H : point_stride, point_stride // 2 : W : point_stride]
        z = depth[t][ys, xs]
        ok = z > 0
        X = geometry.unproject_depth_z(depth[t], views[t].K, world_from_cam[t])[ys[ok], xs[ok]]
        pts.append(X)
    P = np.concatenate(pts)
    obs = []  # per view: (point index, SfM raster pixels)
    for t in range(T):
        H, W = depth[t].shape
        Xc = geometry.transform_points(geometry.invert_rigid(world_from_cam[t]), P)
        uv, z = geometry.project(Xc, views[t].K)
        ok, row, col = geometry.nearest_pixels(uv, z, H, W)
        zz = np.zeros_like(z)
        zz[ok] = depth[t][row[ok], col[ok]]
        ok &= (zz > 0) & (np.abs(z - zz) <= 0.01 * zz)
        idx = np.flatnonzero(ok) if observations else np.zeros(0, np.int64)
        obs.append((idx, sfm_img_from_cam(sfm_cameras[t], Xc[idx, 0] / Xc[idx, 2], Xc[idx, 1] / Xc[idx, 2])))
    seen = np.zeros(len(P), np.int64)
    for idx, _ in obs:
        seen[idx] += 1
    keep = seen >= 2
    pid = np.full(len(P), -1, np.int64)
    pid[keep] = np.arange(1, keep.sum() + 1) * 3  # COLMAP ids are not contiguous
    image_ids = [10 + 2 * t for t in range(T)]
    cam_lines, img_lines, tracks = [], [], {}
    for t in range(T):
        c = sfm_cameras[t]
        cam_lines.append(f"{t + 1} {c.model} {c.width} {c.height} " + " ".join(_g(x) for x in c.params) + "\n")
        cfw = geometry.invert_rigid(world_from_cam[t])
        q = geometry.rotmat_to_quat(cfw[:3, :3], order="wxyz")
        tr = cfw[:3, 3]
        idx, xy = obs[t]
        items = []
        for k, (i, (x, y)) in enumerate(zip(idx, xy)):
            items.append(f"{_g(x)} {_g(y)} {pid[i]}")
            if pid[i] > 0:
                tracks.setdefault(int(pid[i]), []).append((image_ids[t], k))
        if observations:
            items.append(f"{_g(3.5)} {_g(4.5)} -1")  # a keypoint without a 3D point
        img_lines.append(f"{image_ids[t]} " + " ".join(_g(v) for v in (*q, *tr)) + f" {t + 1} {image_name(t)}\n")
        img_lines.append(" ".join(items) + "\n")
        bgr = cv2.cvtColor(views[t].rgb, cv2.COLOR_RGB2BGR)
        write_image(dd / "imgs" / image_name(t), bgr, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        dm = depth[t]
        if ordinal_view == t:  # a few integer levels (near / middle / far), 0 where no surface
            q3 = np.quantile(dm[dm > 0], [1 / 3, 2 / 3]) if np.any(dm > 0) else [0, 0]
            dm = np.where(dm > 0, 1 + (dm > q3[0]).astype(np.float32) + (dm > q3[1]), 0).astype(np.float32)
        with h5py.File(dd / "depths" / (Path(image_name(t)).stem + ".h5"), "w") as h:
            h.create_dataset("depth", data=dm)
    n_obs = sum(len(o[0]) + (1 if observations else 0) for o in obs)
    (sp / "cameras.txt").write_text(CAMERAS_HEADER.format(n=T) + "".join(cam_lines))
    (sp / "images.txt").write_text(IMAGES_HEADER.format(n=T, m=_g(n_obs / T)) + "".join(img_lines))
    pl = []
    for i in np.flatnonzero(keep):
        tr = tracks.get(int(pid[i]), [])
        pl.append(
            f"{pid[i]} {_g(P[i, 0])} {_g(P[i, 1])} {_g(P[i, 2])} 128 128 128 0.5 "
            + " ".join(f"{a} {b}" for a, b in tr)
            + "\n"
        )
    mean_track = sum(len(v) for v in tracks.values()) / max(len(tracks), 1)
    (sp / "points3D.txt").write_text(POINTS_HEADER.format(n=len(pl), m=_g(mean_track)) + "".join(pl))
    return d
