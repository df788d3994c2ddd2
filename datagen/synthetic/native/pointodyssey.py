"""PointOdyssey v1.2 native layout, written from a synthetic scene (test fixture of the PointOdyssey converter).

Layout and encodings (FORMATS.md, "PointOdyssey")::

    <root>/<split>/<scene>/rgbs/rgb_%05d.jpg        RGB JPEG (OpenCV's default quality 95)
                          depths/depth_%05d.png     uint16 planar z: value = floor(clip(z, 0, 1000) * 65535 / 1000)
                          masks/mask_%05d.png       8-bit palette PNG, index k = scene_info.json assets[k - 1], 0 = none
                          normals/normal_%05d.jpg   camera-frame normals, (n + 1) / 2 * 255
                          anno.npz                  trajs_2d, trajs_3d, visibs, valids, intrinsics, extrinsics
                          info.npz                  trajs_3d = the shape of anno.npz's trajs_3d
                          scene_info.json           {"assets": [...], ...}

What was checked against primary sources (the search tool, June 2025 snapshot of public code):

* verified, y-zheng18/point_odyssey ``utils/gen_tracking*.py``: frames renamed from 0 (``rgb_%05d.jpg``,
  ``depth_%05d.png``, ``mask_%05d.png``, ``normal_%05d.jpg``); RGB and normals written with ``cv2.imwrite``
  (default JPEG quality 95); depth clipped to [0, 1000] m, multiplied by 65535 / 1000 and cast with
  ``astype(np.uint16)`` (truncation, so 65535 = anything at or beyond 1000 m, i.e. Blender's 1e10
  background); the depth is Blender's z pass (``process_depth`` returns the z buffer: planar depth);
  every annotation array is cast to float16 before ``np.savez`` (uncompressed); the segmentation is a
  palette PNG (``write_palette_png`` with pypng) whose index is asset index + 1 (0 = background/none).
* verified, aharley/pips2 ``datasets/pointodysseydataset.py`` and CUT3R ``preprocess_point_odyssey.py``
  (v1.2 readers): ``anno.npz`` keys ``trajs_2d, trajs_3d, valids, visibs, intrinsics, extrinsics``;
  ``extrinsics`` is world-to-camera and ``intrinsics`` projects camera points to ``trajs_2d`` pixels
  (``pix_T_cams @ (cams_T_world @ X)``); ``info.npz['trajs_3d']`` holds the shape (T, N, 3); ``trajs_2d``
  may be inf/NaN where a point is valid in 3D but not in 2D; depth decodes as ``png / 65535 * 1000``.
* verified, the raster pixel convention of K and ``trajs_2d``: y-zheng18/point_odyssey ``render_animal.py``
  ``get_calibration_matrix_K_from_blender`` (mode 'simple', written per frame to ``cam/K_%04d.txt`` by
  ``Blender_render.render``) sets ``K[0][2] = width / 2``, ``K[1][2] = height / 2``; ``utils/gen_tracking.py``
  ``tracking`` projects the tracked vertices with that same K (``reprojection``), indexes the track's
  pixel with ``np.floor(uv)`` (pixel i spans [i, i + 1), centre i + 0.5) and saves the K as the
  intrinsics. So OpenCV cx = K[0, 2] - 0.5 and uv = trajs_2d - 0.5. (``tracking`` also snaps some uv to
  an integer neighbour pixel index where the point's own pixel is off its asset mask; not modelled here.)
* assumed (not confirmed by a v1.2 file): ``visibs``/``valids`` stored as float16 0/1; ``scene_info.json``
  keys beyond ``assets``; the exact palette colours (this writer uses its own; readers must use indices,
  never colours). ``render_animal.py`` ``Blender_render.render`` writes ``scene_info.json`` with
  ``sensor_width``, ``sensor_height``, ``focal_length``, ``assets`` (``'background'`` first) and ``character``.

The v1.2 generator's post-processing that produced ``anno.npz`` (with ``valids``) is not public; the older
public scripts write ``annotations.npz`` with ``visibilities`` instead (the v1.0 layout the converter refuses).
"""

from __future__ import annotations

import colorsys
import json
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from datagen import geometry
from datagen.synthetic.native import write_image

__all__ = ["DEPTH_MAX_M", "DEPTH_SCALE", "write_pointodyssey", "encode_depth", "mask_ids", "palette"]

#: Depth PNG: metres = value / 65535 * DEPTH_MAX_M; 65535 = at or beyond DEPTH_MAX_M (sky / far).
DEPTH_MAX_M = 1000.0
DEPTH_SCALE = 65535.0 / DEPTH_MAX_M


def encode_depth(depth_z: np.ndarray) -> np.ndarray:
    """Planar depth (H, W) metres, 0 = no surface -> PointOdyssey uint16 (no surface = far = 65535).

    Computed in float64 and truncated like the generator's ``astype(np.uint16)``: the decoded value
    ``v / 65535 * 1000`` lies in (z - 1000/65535, z]."""
    z = np.asarray(depth_z, dtype=np.float64)
    z = np.where(z > 0, z, DEPTH_MAX_M)  # Blender's background depth is 1e10, clipped to 1000
    return np.floor(np.clip(z, 0.0, DEPTH_MAX_M) * DEPTH_SCALE).astype(np.uint16)


def palette(n: int) -> list[int]:
    """Flat RGB palette of 256 entries: 0 black, 1..n evenly spaced hues (like the generator's hls palette)."""
    colours = [(0, 0, 0)] + [
        tuple(round(255 * c) for c in colorsys.hls_to_rgb(i / max(n, 1), 0.5, 0.8)) for i in range(n)
    ]
    colours += [(0, 0, 0)] * (256 - len(colours))
    return [c for rgb in colours[:256] for c in rgb]


def mask_ids(inst: np.ndarray, depth_z: np.ndarray) -> np.ndarray:
    """Palette indices (H, W) uint8 of a synthetic frame: instance k (0 = static world) -> asset index k,
    written as k + 1; no surface -> 0."""
    ids = np.asarray(inst, dtype=np.int64) + 1
    if ids.max(initial=0) > 255:
        raise ValueError("PointOdyssey masks are 8-bit: at most 255 assets")
    return np.where(np.asarray(depth_z) > 0, ids, 0).astype(np.uint8)


def _normals_cam(depth_z: np.ndarray, K_pix: np.ndarray) -> np.ndarray:
    """Camera-frame unit normals (H, W, 3) from depth by central differences (0 where no surface); the
    converter ignores normals, they only complete the layout."""
    X = geometry.unproject_depth_z(depth_z, K_pix)
    n = np.cross(np.gradient(X, axis=1), np.gradient(X, axis=0))
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = np.where(norm > 0, n / norm, 0.0)
    return np.where((np.asarray(depth_z) > 0)[..., None], n, 0.0)


def write_pointodyssey(
    scene,
    root: str | Path,
    split: str = "train",
    name: str | None = None,
    anno_dtype=np.float16,
    jpeg_quality: int = 95,
    write_normals: bool = True,
) -> Path:
    """Write ``scene`` (:class:`~datagen.synthetic.SyntheticScene`) as ``<root>/<split>/<name>/`` in the
    PointOdyssey v1.2 layout; returns the scene folder.

    ``anno_dtype`` float16 is what the generator stores (default); float32 is offered so that tests can
    separate the conversion's own error from float16 rounding (poses, K and tracks). Tracks: ``trajs_2d``
    is the OpenCV uv + 0.5 (raster pixels), inf where the point is behind the camera (not valid in 2D);
    ``valids`` = the synthetic ``valid`` (in front of the camera), ``visibs`` = ``visible``.
    """
    name = scene.name if name is None else name
    d = Path(root) / split / name
    for sub in ("rgbs", "depths", "masks", "normals"):
        (d / sub).mkdir(parents=True, exist_ok=True)
    T, H, W = scene.depth_z.shape
    n_assets = int(scene.inst.max(initial=0)) + 1
    assets = ["background"] + [f"object_{k:03d}" for k in range(1, n_assets)]
    pal = palette(len(assets))
    for t in range(T):
        write_image(
            d / "rgbs" / f"rgb_{t:05d}.jpg",
            cv2.cvtColor(scene.rgb[t], cv2.COLOR_RGB2BGR),
            [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)],
        )
        write_image(d / "depths" / f"depth_{t:05d}.png", encode_depth(scene.depth_z[t]))
        m = Image.fromarray(mask_ids(scene.inst[t], scene.depth_z[t]), mode="P")
        m.putpalette(pal)
        m.save(d / "masks" / f"mask_{t:05d}.png")
        if write_normals:
            n8 = np.clip(np.rint((_normals_cam(scene.depth_z[t], scene.K_pix[t]) + 1.0) * 127.5), 0, 255).astype(
                np.uint8
            )
            write_image(d / "normals" / f"normal_{t:05d}.jpg", cv2.cvtColor(n8, cv2.COLOR_RGB2BGR))

    tr = scene.tracks
    uv_raster = np.asarray(tr.uv, np.float64) + 0.5
    ok2d = np.asarray(tr.valid, bool) & np.all(np.isfinite(uv_raster), axis=-1)
    trajs_2d = np.where(ok2d[..., None], uv_raster, np.inf)
    K_raster = np.stack([geometry.opencv_to_raster_K(K) for K in scene.K_pix])
    cam_from_world = geometry.world_from_cam_to_cam_from_world(scene.world_from_cam)
    dt = np.dtype(anno_dtype)
    with np.errstate(over="ignore"):  # far off-image projections overflow float16 to inf, as in the release
        trajs_2d = trajs_2d.astype(dt)
    anno = {
        "trajs_2d": trajs_2d,
        "trajs_3d": np.asarray(tr.xyz, np.float64).astype(dt),
        "visibs": np.asarray(tr.visible, bool).astype(dt),
        "valids": np.asarray(tr.valid, bool).astype(dt),
        "intrinsics": K_raster.astype(dt),
        "extrinsics": cam_from_world.astype(dt),
    }
    np.savez(d / "anno.npz", **anno)
    np.savez(d / "info.npz", trajs_3d=np.array(anno["trajs_3d"].shape, dtype=np.int64))
    info = {
        "assets": assets,
        "character": None,
        "scene": name,
        "num_frames": int(T),
        "resolution": [int(W), int(H)],
        "note": "synthetic PointOdyssey-layout fixture (datagen.synthetic.native.pointodyssey)",
    }
    (d / "scene_info.json").write_text(json.dumps(info, indent=1))
    return d
