"""MegaDepth v1 (Li and Snavely, CVPR 2018) -> shard format v1.

Internet photos of landmarks with MVS depth and COLMAP SfM cameras; static multi-view, SfM scale (not
metric). See docs/datasets.md (MegaDepth).

``--root`` holds ``<scene>/`` folders (``0015``, ``0022``, ...). One converted scene = one dense
reconstruction ``<scene>/dense<N>`` with its SfM model ``<scene>/sparse/manhattan/<N>/`` (identified as
``<scene>/dense<N>``, key name ``<scene>-dense<N>``). Clips are ``multiview``: a reference view followed by
the views sharing most SfM points with it (``--cover``: a view already in a clip is not made a reference).

Conventions handled here (checked by tests/datagen/test_megadepth.py against synthetic truth):

* cameras: ``images.txt`` qvec (w, x, y, z) and t are world-to-camera (OpenCV axes, COLMAP), inverted;
* intrinsics: MegaDepth does not ship the dense images' intrinsics. As in D2-Net/DUSt3R-style loaders,
  the pinhole part (f, cx, cy) of the SfM camera (SIMPLE_RADIAL, or any listed model) is scaled to the
  dense image size, per axis, in COLMAP's raster convention, then shifted to OpenCV centres
  (``geometry.raster_to_opencv_K``); the radial terms are dropped because the dense images are already
  undistorted. (DUSt3R instead recomputes K with ``cv2.getOptimalNewCameraMatrix(..., alpha=0,
  centerPrincipalPoint=True)``, which assumes a particular undistortion crop: not done here.) A dense
  image whose aspect ratio differs from its SfM camera's by more than ``max_aspect_change`` fails the scene;
* depth: ``dense<N>/depths/<stem>.h5`` dataset ``depth`` read exactly (float32), planar z, 0 = invalid;
  non-finite values become 0;
* ordinal maps: some .h5 files hold ordinal/semantic labels under the same key. A map with negative
  values, an integer dtype, or only integer values at <= ``ordinal_max_levels`` distinct positive levels
  is recognised as one. Default (``--ordinal-maps skip``): that frame is left out of every clip and
  listed with the reason in the scene's stats (``ordinal_maps_skipped``): such maps are part of the
  release, not damage, and failing the scene would discard hundreds of good views. ``fail`` makes the
  scene fail with the file named;
* covisibility: shared SfM points (images.txt POINT3D_IDs): ``|P_i & P_j| / |P_i|``
  (``multiview.shared_point_covisibility``), stored for every pair of a clip that shares points;
* COLMAP text headers: the column lines must be COLMAP's, and a "Number of ..." count, where present
  (COLMAP writes it; some third-party writers do not), must equal the records: a mismatch means another
  writer or a truncated file, so the scene fails.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from .. import geometry
from ..format import Coverage, FrameSample, SceneWriter
from .base import ConversionError, Converter, ConvertOptions
from .colmap import SfMCamera, SfMImage, read_cameras, read_colmap_text, read_images  # noqa: F401 (SfM* re-exported)
from .multiview import (ViewCache, covisible_groups, group_scores, multiview_clip, neighbours_from_scores,
                        shared_point_covisibility, static_coverage, static_view)
from .native_io import read_jpg

DENSE_RE = re.compile(r"^dense(\d+)$")
#: COLMAP camera models of MegaDepth's SfM models (their dense images are undistorted pinhole views).
CAMERA_MODELS = ("SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV")


@dataclass(frozen=True)
class MegaDepthOptions(ConvertOptions):
    ordinal_maps: str = "skip"
    """An .h5 holding an ordinal/semantic map instead of depth: skip (drop the frame, listed in the
    scene stats) or fail (the scene fails naming the file)."""
    ordinal_max_levels: int = 8
    """A map whose positive values are all integers with at most this many distinct levels is ordinal."""
    min_covisibility: float = 0.01
    """Neighbours sharing at most this fraction of a view's SfM points are not put into its clip."""
    cover: bool = True
    """Make a view a clip reference only if no earlier clip holds it (False: one clip per view)."""
    max_aspect_change: float = 0.02
    """Largest relative difference between the dense image's and its SfM camera's scale factors in x and y."""

    def __post_init__(self):
        super().__post_init__()
        if self.ordinal_maps not in ("skip", "fail"):
            raise ValueError(f"option ordinal_maps must be 'skip' or 'fail', got {self.ordinal_maps!r}")
        if self.ordinal_max_levels < 1 or not 0 <= self.min_covisibility < 1 or not self.max_aspect_change >= 0:
            raise ValueError("options: need ordinal_max_levels >= 1, 0 <= min_covisibility < 1, max_aspect_change >= 0")


# -- depth ----------------------------------------------------------------------------------------------


def ordinal_reason(depth: np.ndarray, max_levels: int = 8) -> str | None:
    """Why an .h5 ``depth`` array looks like an ordinal/semantic map rather than depth (None: depth)."""
    a = np.asarray(depth)
    if a.dtype.kind in "iub":
        return f"integer dtype {a.dtype}"
    finite = a[np.isfinite(a)]
    if finite.size and finite.min() < 0:
        return f"negative values (min {float(finite.min()):.3g})"
    pos = finite[finite > 0]
    if pos.size and np.all(pos == np.round(pos)):
        levels = np.unique(pos)
        if len(levels) <= max_levels:
            return f"only {len(levels)} integer levels {levels[:8].tolist()}"
    return None


def read_depth_h5(path: Path) -> np.ndarray:
    try:
        with h5py.File(path, "r") as h:
            if "depth" not in h:
                raise ConversionError(path, f"no 'depth' dataset (has {sorted(h.keys())})")
            a = np.asarray(h["depth"])
    except ConversionError:
        raise
    except Exception as e:  # truncated or not HDF5
        raise ConversionError(path, f"unreadable depth .h5 ({type(e).__name__}: {e})") from e
    if a.ndim != 2:
        raise ConversionError(path, f"depth has shape {a.shape}, expected (H, W)")
    return a


# -- converter ------------------------------------------------------------------------------------------


class MegaDepthConverter(Converter):
    name = "megadepth"
    Options = MegaDepthOptions

    def scenes(self) -> list[str]:
        out = []
        for sd in sorted(p for p in self.root.iterdir() if p.is_dir()):
            out += [f"{sd.name}/{dd.name}" for dd in sorted(sd.iterdir()) if dd.is_dir() and DENSE_RE.match(dd.name)]
        if self.options.split:
            splits = self.manifest()["splits"]
            spec = self.split_spec(self.options.split, splits)
            if "scenes" in spec:
                keep = set(spec["scenes"])
                out = [s for s in out if s.split("/")[0] in keep]
            else:  # every scene not in the listed held-out splits
                held = {x for k in spec.get("exclude_splits", []) for x in splits[k]["scenes"]}
                out = [s for s in out if s.split("/")[0] not in held]
        if not out:
            raise ValueError(f"no MegaDepth reconstructions under {self.root} (expected <root>/<scene>/dense<N>/"
                             + (f", of split {self.options.split!r}" if self.options.split else "") + ")")
        return out

    def coverage(self) -> Coverage:
        return static_coverage(metric=False)

    def extra_meta(self) -> dict:
        return {"depth_units": "SfM units (per-reconstruction scale, not metric)", "source_version": "MegaDepth v1",
                "covisibility_source": "shared SfM points |P_i & P_j| / |P_i|"}

    def convert_scene(self, scene: str, writer: SceneWriter) -> dict:
        o = self.options
        name, dense = scene.split("/")
        n = DENSE_RE.match(dense).group(1)
        sd = self.root / name
        dd = sd / dense
        model = sd / "sparse" / "manhattan" / n
        cameras = read_cameras(model / "cameras.txt", CAMERA_MODELS)
        images = read_images(model / "images.txt")
        read_colmap_text(model / "points3D.txt")  # header and count only: covisibility comes from images.txt
        views, not_dense = {}, []
        for iid in sorted(images):
            im = images[iid]
            jpg = dd / "imgs" / im.name
            h5 = dd / "depths" / (Path(im.name).stem + ".h5")
            if im.camera_id not in cameras:
                raise ConversionError(model / "images.txt", f"image {iid} uses camera {im.camera_id}, not in cameras.txt")
            if not jpg.is_file() and not h5.is_file():
                not_dense.append(im.name)  # registered in SfM but not part of this dense reconstruction
                continue
            if not h5.is_file():
                raise ConversionError(h5, f"missing depth of image {im.name} (the image is in dense{n}/imgs)")
            if not jpg.is_file():
                raise ConversionError(jpg, f"missing image {im.name} (its depth is in dense{n}/depths)")
            views[iid] = (jpg, h5)
        cov = shared_point_covisibility({i: images[i].point3d_ids for i in views})
        neighbours = neighbours_from_scores(cov, o.min_covisibility)
        groups = covisible_groups(neighbours, o.clip_length, cover=o.cover, min_views=2)
        ordinal: dict[str, str] = {}

        def load(iid: int) -> FrameSample | None:
            jpg, h5 = views[iid]
            raw = read_depth_h5(h5)
            why = ordinal_reason(raw, o.ordinal_max_levels)
            if why is not None:
                msg = f"ordinal/semantic map, not depth: {why}"
                if o.ordinal_maps == "fail":
                    raise ConversionError(h5, msg)
                ordinal[f"{name}/{h5.relative_to(sd)}"] = msg
                return None
            rgb = read_jpg(jpg)
            depth = np.where(np.isfinite(raw), raw, 0).astype(np.float32)
            cam = cameras[images[iid].camera_id]

            def dense_K(W: int, H: int) -> np.ndarray:
                sx0, sy0 = W / cam.width, H / cam.height
                if abs(sx0 - sy0) > o.max_aspect_change * max(sx0, sy0):
                    raise ConversionError(jpg, f"dense image {W}x{H} does not have the aspect of its SfM camera {cam.width}x{cam.height}")
                # COLMAP raster K scaled to the dense size (c_r -> c_r s), then OpenCV centres: the same as
                # resize_K of the OpenCV K, since (c_r - 0.5 + 0.5) s - 0.5 = c_r s - 0.5
                return geometry.resize_K(geometry.raster_to_opencv_K(cam.K_raster()), sx0, sy0)

            return static_view(rgb, depth, h5, dense_K, geometry.invert_rigid(images[iid].cam_from_world), o.max_side,
                               frame_index=iid,
                               source_files=[f"{name}/{p.relative_to(sd)}" for p in (jpg, h5)] + [f"{name}/{(model / 'images.txt').relative_to(sd)}"],
                               extra={"image_id": iid, "image_name": images[iid].name, "sfm_camera_model": cam.model,
                                      "sfm_distortion_dropped": cam.distortion()})

        cache = ViewCache(load, maxsize=4 * o.clip_length)
        clip_id, written = 0, set()
        for group in groups:
            frames = [(v, cache[v]) for v in group]
            frames = [(v, f) for v, f in frames if f is not None]
            if len(frames) < 2:
                continue
            ids = [v for v, _ in frames]
            scores = group_scores(ids, lambda a, b: cov[a].get(b))
            writer.add_clip(multiview_clip(clip_id, [f for _, f in frames], scores))
            written.update(ids)
            clip_id += 1
        return {"images_in_model": len(images), "views": len(views), "not_in_dense": len(not_dense), "clips": clip_id,
                "views_written": len(written), "views_in_no_clip": len(set(views) - written),
                "ordinal_maps_skipped": ordinal, "views_loaded": cache.loads}
