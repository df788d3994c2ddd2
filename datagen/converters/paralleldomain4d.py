"""ParallelDomain-4D (the driving data of GCD, Van Hoorick et al., ECCV 2024) -> shard format v2.

Geometry only, as the Any4D paper trains on it (appendix "Datasets": scene flow is supervised only on
CoTracker3-Kubric, PointOdyssey and Dynamic Replica): per camera and frame an image, metric planar depth,
K and the camera-to-world pose. No flow, tracks, Doppler or dynamic mask (docs/datasets.md, ParallelDomain-4D).

``--root`` is GCD's ``ParallelDomain-4D/data`` folder (or its parent) holding TRI's DGP scene layout::

    scene_%06d/scene_<hash>.json                    DGP Scene: ``data`` = list of datums
              calibration/<hash>.json               ``names``, ``intrinsics`` ({fx, fy, cx, cy, ...}), ``extrinsics``
              rgb/<camera>/%018d.png                RGB(A) PNG (cameras camera0..camera15, yaw-0, yaw-60, yaw-neg-60)
              depth/<camera>/%018d.npz              key ``data``: (H, W) float planar depth, metres
              semantic_segmentation_2d/, ontology/, ...   (not read)

Conventions and their sources, confirmed in the release code through the search tools (repository at
commit, file:line): TRI-ML/dgp @1e06dc9 (the DGP format of the release), basilevh/gcd @761569f (GCD's own
ParallelDomain-4D readers) and facebookresearch/map-anything @f7ebafb (the Any4D authors' preprocessing,
``data_processing/wai_processing/scripts/conversion/paralleldomain4d.py``, below "MA pd4d.py"):

* scene JSON: every datum with ``datum.image`` is a camera frame (MA pd4d.py:90-91); ``datum.image.filename``
  is ``rgb/<camera>/<frame>.png`` (MA pd4d.py:93, 104), ``datum.image.annotations["6"]`` its depth file
  (MA pd4d.py:96; dgp ``dgp/proto/annotations.proto:42`` ``DEPTH = 6``); datums whose rgb or depth file is
  absent are skipped (MA pd4d.py:98-102);
* pose: ``datum.image.pose`` = {translation {x, y, z}, rotation {qw, qx, qy, qz}} is the pose of the sensor in
  the scene's world frame (dgp ``dgp/proto/image.proto:31-32`` "Ego-pose of this datum with respect to the
  first sample in the scene"; ``dgp/datasets/base_dataset.py:1665-1667, 1685`` "Pose of sensor with respect to
  the world/global/local frame", ``pose_WC``), i.e. camera-to-world: ``x_ref = rotation . x_pose +
  translation`` (``dgp/proto/geometry.proto:32-39``), a unit quaternion {qx, qy, qz, qw}
  (``geometry.proto:22-29``). Camera axes are OpenCV's: DGP projects with ``cv2.projectPoints``
  (``dgp/utils/camera.py:270``) and GCD unprojects ``x = (u - cx) z / fx``, ``y = (v - cy) z / fy``
  (``data-gen/data_utils.py:103-126``); MapAnything builds the 4x4 with ``Rotation.from_quat([qx, qy, qz,
  qw])`` and only left-multiplies a fixed permutation (``lfu_to_rdf @ pose_lfu``, MA pd4d.py:131-155), which
  re-orients the *world*, not the camera. The world frame is kept as DGP gives it (no permutation);
* intrinsics: ``calibration/*.json`` ``intrinsics[i]`` for ``names[i]`` (MA pd4d.py:82-87; GCD
  ``data-gen/convert_pcl_pardom.py:119-126``), fx, fy, cx, cy in pixels ("Unlike Kubric, the intrinsics
  matrix is already unnormalized", ``convert_pcl_pardom.py:126``) on the pixel grid ``u = 0..W-1``
  (``data_utils.py:116-126``), i.e. OpenCV centres. A non-zero skew, fisheye flag or distortion field of
  DGP's ``CameraIntrinsics`` (``geometry.proto:42-87``: skew, fisheye, k1..k6, p1, p2, s1..s4, taux, tauy,
  alpha, beta, w, xi, equirectangular) fails the scene;
* calibration ``names`` also list the lidar (GCD ``gcd-model/sgm/data/geometry.py:110`` skips names
  containing "velodyne"): only cameras with image datums have their intrinsics read;
* depth: ``np.load(...)['data']`` (DGP's own reader, ``dgp/annotations/depth_annotation.py:41``;
  ``convert_pcl_pardom.py:164``; MA pd4d.py:113-114), planar z (DGP renders its depth maps as the camera-frame
  z, ``dgp/utils/camera.py:13-47`` ``generate_depth_map``; GCD unprojects it as z, ``data_utils.py:122-126``);
  sky and far pixels hold huge values (GCD clamps at 30 km, ``MAX_DEPTH``, ``convert_pcl_pardom.py:51, 166``),
  MapAnything keeps ``depth < 500`` (MA pd4d.py:117-118): values at or beyond ``--max-depth`` (default 500 m)
  or non-finite -> 0 + the sky bit;
* frames: 50 per camera at 10 fps, file numbers ``t * 10 + 5`` (``convert_pcl_pardom.py:150-151``:
  ``f'{t * 10 + 5:018d}'``; ``gcd-model/sgm/data/pardom_arbit.py:127-128``: ``self.avail_frames = 50``,
  ``self.avail_fps = 10``); ``frame_index`` is the file number and ``timestamp`` = (number - 5) / 10 /
  ``--fps`` seconds (frame t at t / 10 s). DGP datums also carry ``id.timestamp`` (``base_dataset.py:1699``);
  the fixture has none and it is not read here (not established on a real scene).

Camera axes checked on data: DGP's own test scenes (TRI-ML/dgp @1e06dc9 ``tests/data/dgp/*/scene_*.json``, five
scenes, two with ParallelDomain-4D's file numbering ``rgb/<camera>/000000000000000005.png``) give every camera datum a
pose whose camera y axis is world -z (a z-up world) and whose z axis is horizontal: OpenCV axes (x right, y down,
z forward); with OpenGL axes y would point up. Not checked on a ParallelDomain-4D scene itself. Those scenes'
datums carry ``id.timestamp`` as an RFC 3339 string, one sample each, so the frame interval cannot be read there.

Clips: each camera's frames form ``video`` clips (clip_length at clip_stride); every ``--multiview-stride``
frames the cameras that have that frame form a ``multiview`` clip (one time, covisibility filled), as the
GCD Kubric variant does. Missing rgb/depth files of a datum: ``--missing-files skip`` (default, counted in
the stats; GCD notes that not every frame of the release exists) or ``fail``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from .. import geometry
from ..format import ClipSample, Coverage, FrameSample, SceneWriter, mask_bits
from .base import ConversionError, Converter, ConvertOptions
from .common import LazyFrames, resize_nearest, resize_rgb, scale_factors, set_covisibility, target_size, video_clips
from .native_io import read_json, read_npz, read_png_rgb

#: DGP ``AnnotationType.DEPTH`` (dgp/proto/annotations.proto).
DGP_DEPTH = "6"
_SCENE_DIR = re.compile(r"^scene_\d+$")
_RGB_PATH = re.compile(r"^rgb/([^/]+)/(\d+)\.png$")
#: DGP CameraIntrinsics fields (dgp/proto/geometry.proto) that must be zero for an undistorted pinhole camera.
_NON_PINHOLE = (
    "skew",
    "fisheye",
    "k1",
    "k2",
    "k3",
    "k4",
    "k5",
    "k6",
    "p1",
    "p2",
    "s1",
    "s2",
    "s3",
    "s4",
    "taux",
    "tauy",
    "alpha",
    "beta",
    "w",
    "xi",
    "equirectangular",
)


@dataclass(frozen=True)
class ParallelDomain4DOptions(ConvertOptions):
    max_depth: float = 500.0
    """Depth (m) at or beyond which a pixel counts as sky / no surface (MapAnything keeps depth < 500)."""
    cameras: str = ""
    """Comma-separated camera names to convert (empty = every camera of the scene)."""
    multiview_stride: int = 10
    """A multiview clip of the cameras at every this many-th frame number of the scene (0 = none)."""
    missing_files: Literal["skip", "fail"] = "skip"
    """A datum whose rgb or depth file is absent: 'skip' it (counted) or 'fail' the scene."""
    fps: float = 10.0
    """Frames per second; file numbers advance by 10 per frame (GCD: ``avail_fps = 10``, ``t * 10 + 5``)."""

    def __post_init__(self):
        super().__post_init__()
        if not self.max_depth > 0 or self.multiview_stride < 0 or not self.fps > 0:
            raise ValueError("paralleldomain4d options: need max_depth > 0, multiview_stride >= 0 and fps > 0")
        if self.missing_files not in ("skip", "fail"):
            raise ValueError(f"option missing_files must be 'skip' or 'fail', got {self.missing_files!r}")


def dgp_pose(path: Path, pose: dict, what: str) -> np.ndarray:
    """(4, 4) float64 from a DGP Pose dict {translation {x, y, z}, rotation {qw, qx, qy, qz}} (unit quaternion)."""
    try:
        t = [float(pose["translation"][k]) for k in ("x", "y", "z")]
        q = [float(pose["rotation"][k]) for k in ("qx", "qy", "qz", "qw")]
    except (KeyError, TypeError, ValueError) as e:
        raise ConversionError(
            path, f"{what}: not a DGP pose {{translation {{x,y,z}}, rotation {{qw,qx,qy,qz}}}} ({e!r})"
        ) from e
    q = np.asarray(q, np.float64)
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))) or abs(np.linalg.norm(q) - 1) > 1e-3:
        raise ConversionError(
            path, f"{what}: non-finite pose or quaternion not of unit norm (|q| = {np.linalg.norm(q):.6g})"
        )
    M = np.eye(4)
    M[:3, :3] = geometry.quat_to_rotmat(q / np.linalg.norm(q), order="xyzw")
    M[:3, 3] = t
    return M


def dgp_intrinsics(path: Path, d: dict, camera: str) -> np.ndarray:
    """(3, 3) pinhole K from a DGP CameraIntrinsics dict; distortion or skew fails."""
    try:
        fx, fy, cx, cy = (float(d[k]) for k in ("fx", "fy", "cx", "cy"))
    except (KeyError, TypeError, ValueError) as e:
        raise ConversionError(path, f"intrinsics of {camera!r}: need fx, fy, cx, cy ({e!r})") from e
    try:
        bad = {k: d[k] for k in _NON_PINHOLE if k in d and float(d[k]) != 0.0}
    except (TypeError, ValueError) as e:
        raise ConversionError(path, f"intrinsics of {camera!r}: non-numeric model field ({e!r})") from e
    if bad:
        raise ConversionError(
            path,
            f"intrinsics of {camera!r}: not a pinhole camera ({bad}); only undistorted pinhole cameras are converted",
        )
    if not (fx > 0 and fy > 0 and np.isfinite([cx, cy]).all()):
        raise ConversionError(path, f"intrinsics of {camera!r}: fx {fx}, fy {fy}, cx {cx}, cy {cy}")
    return geometry.make_K(fx, fy, cx, cy)


def _single(d: Path, pattern: str, what: str) -> Path:
    found = sorted(d.glob(pattern))
    if len(found) != 1:
        raise ConversionError(d, f"expected exactly one {what} ({pattern}), found {len(found)}")
    return found[0]


class ParallelDomain4DConverter(Converter):
    name = "paralleldomain4d"
    Options = ParallelDomain4DOptions

    def __init__(self, root, options):
        super().__init__(root, options)
        data = self.root / "data"
        self.base = data if not self._scene_dirs(self.root) and data.is_dir() else self.root

    @staticmethod
    def _scene_dirs(d: Path) -> list[str]:
        return sorted(p.name for p in d.iterdir() if p.is_dir() and _SCENE_DIR.match(p.name))

    def scenes(self) -> list[str]:
        found = self.split_scenes(self._scene_dirs(self.base), self.options.split, self.base)
        if not found:
            raise ValueError(
                f"no ParallelDomain-4D scenes under {self.root} (expected scene_%06d/ folders, directly or under data/)"
            )
        return found

    def coverage(self) -> Coverage:
        return Coverage.of(metric=True, rgb="dense", depth="dense", intrinsics="dense", pose="dense")

    def extra_meta(self) -> dict:
        return {"depth_units": "m", "source_version": "GCD ParallelDomain-4D (DGP scene layout)"}

    # -- one scene ---------------------------------------------------------------------------------
    def _datums(self, d: Path) -> tuple[dict, int]:
        """{camera: [(frame number, rgb rel path, depth rel path, world_from_cam)] sorted}, datums skipped."""
        o = self.options
        scene_json = _single(d, "scene_*.json", "DGP scene JSON")
        calib_json = _single(d / "calibration", "*.json", "calibration JSON")
        calib = read_json(calib_json, "calibration")
        try:  # parsed only for the cameras that have image datums (the list also holds the lidar, "velodyne")
            intr = dict(zip(calib["names"], calib["intrinsics"], strict=True))
        except (KeyError, TypeError, ValueError) as e:
            raise ConversionError(
                calib_json, f"calibration: expected lists 'names' and 'intrinsics' of one length ({e!r})"
            ) from e
        meta = read_json(scene_json, "DGP scene")
        if not isinstance(meta, dict) or not isinstance(meta.get("data"), list):
            raise ConversionError(scene_json, "DGP scene: no 'data' list of datums")
        wanted = {c.strip() for c in o.cameras.split(",") if c.strip()} or None
        cams: dict[str, list] = {}
        skipped = 0
        for k, entry in enumerate(meta["data"]):
            image = (entry.get("datum") or {}).get("image") if isinstance(entry, dict) else None
            if image is None:
                continue  # lidar and other non-camera datums
            rgb = str(image.get("filename", ""))
            m = _RGB_PATH.match(rgb)
            if not m:
                raise ConversionError(scene_json, f"datum {k}: image filename {rgb!r} is not rgb/<camera>/<frame>.png")
            cam, frame = m.group(1), int(m.group(2))
            if wanted is not None and cam not in wanted:
                continue
            depth = (image.get("annotations") or {}).get(DGP_DEPTH)
            if depth is None:
                raise ConversionError(scene_json, f"datum {k} ({rgb}): no depth annotation (key {DGP_DEPTH!r})")
            if not ((d / rgb).is_file() and (d / depth).is_file()):
                if o.missing_files == "fail":
                    raise ConversionError(d / (rgb if not (d / rgb).is_file() else depth), "missing file of a datum")
                skipped += 1
                continue
            if cam not in intr:
                raise ConversionError(calib_json, f"no intrinsics for camera {cam!r} (has {sorted(intr)})")
            c2w = dgp_pose(scene_json, image.get("pose"), f"datum {k} pose")
            cams.setdefault(cam, []).append((frame, rgb, depth, c2w))
        if wanted is not None and wanted - set(cams):
            raise ConversionError(scene_json, f"cameras {sorted(wanted - set(cams))} have no frame here")
        for cam, rows in cams.items():
            rows.sort(key=lambda r: r[0])
            if len({r[0] for r in rows}) != len(rows):
                raise ConversionError(scene_json, f"camera {cam!r} lists a frame twice")
        if not cams:
            raise ConversionError(scene_json, f"no camera datum with its files ({skipped} skipped for missing files)")
        return {"cams": cams, "K": {c: dgp_intrinsics(calib_json, intr[c], c) for c in cams}}, skipped

    def convert_scene(self, scene: str, writer: SceneWriter) -> dict:
        o = self.options
        d = self.base / scene
        info, skipped = self._datums(d)
        rel = str(d.relative_to(self.root))
        invalid = [0]

        def frame(cam: str, row) -> FrameSample:
            num, rgb_rel, depth_rel, c2w = row
            rgb = read_png_rgb(d / rgb_rel, what="image")
            z = np.asarray(read_npz(d / depth_rel, ["data"], what="depth")["data"])
            H, W = rgb.shape[:2]
            if z.shape != (H, W):
                raise ConversionError(d / depth_rel, f"depth is {z.shape}, image is {(H, W)}")
            z = z.astype(np.float64)
            sky = ~np.isfinite(z) | (z >= o.max_depth)
            valid = ~sky & (z > 0)
            invalid[0] += int((~valid & ~sky).sum())
            z = np.where(valid, z, 0.0).astype(np.float32)
            size = target_size(W, H, o.max_side)
            mask = mask_bits(valid, sky=sky)
            K = geometry.resize_K(info["K"][cam], *scale_factors((W, H), size))
            return FrameSample(
                rgb=resize_rgb(rgb, size),
                K_pix=K,
                world_from_cam=c2w,
                frame_index=num,
                timestamp=(num - 5) / 10 / o.fps,
                depth_z=resize_nearest(z, size),
                mask=resize_nearest(mask, size),
                source_files=[f"{rel}/{rgb_rel}", f"{rel}/{depth_rel}"],
                extra={"camera": cam},
            )

        n = n_frames = 0
        for cam in sorted(info["cams"]):
            rows = info["cams"][cam]
            frames = LazyFrames(len(rows), lambda t, c=cam, r=rows: frame(c, r[t]))
            for clip in video_clips(f"{scene}_{cam}", frames, o):
                clip.clip_id = n
                writer.add_clip(set_covisibility(clip))
                n += 1
                n_frames += len(clip.frames)
        n_multi = 0
        if o.multiview_stride and len(info["cams"]) > 1:
            rows_at: dict[int, list] = {}
            for cam in sorted(info["cams"]):
                for row in info["cams"][cam]:
                    rows_at.setdefault(row[0], []).append((cam, row))
            for num in sorted(rows_at)[:: o.multiview_stride]:  # every stride-th frame number of the scene
                if len(rows_at[num]) > 1:
                    views = [frame(c, r) for c, r in rows_at[num]]
                    writer.add_clip(set_covisibility(ClipSample(n, views, kind="multiview")))
                    n += 1
                    n_multi += 1
        return {
            "cameras": sorted(info["cams"]),
            "frames": sum(len(r) for r in info["cams"].values()),
            "frames_written": n_frames,
            "clips": n,
            "multiview_clips": n_multi,
            "datums_missing_files": skipped,
            "invalid_depth_values": invalid[0],
        }
