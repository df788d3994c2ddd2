"""MVS-Synth (Huang et al., CVPR 2018, the DeepMVS training set; GTA-V) -> shard format v2.

Geometry of 120 GTA-V sequences of 100 frames: per frame an image, planar depth, K and the camera pose.
No flow, tracks, Doppler or dynamic mask ship (the scenes hold moving cars and people: coverage says
absent, not static).

``--root`` holds the release folders ``GTAV_<H>/`` (``GTAV_720``, ``GTAV_540``), or is one of them::

    GTAV_<H>/<seq>/images/%04d.png        RGB PNG (1280 x 720 for GTAV_720)
                   depths/%04d.exr        float depth, planar z, in GTA units; inf = sky
                   poses/%04d.json        {"extrinsic": 4 x 4 world-to-camera, "f_x", "f_y", "c_x", "c_y"}

A scene is ``GTAV_<H>/<seq>`` (key name ``GTAV_<H>-<seq>``); ``--resolution`` picks the release folder.

Sources, file:line at a commit: phuang17/DeepMVS @4276bf1 (the dataset authors' own training code,
``python/generate_volume_train.py``, below "DeepMVS"); facebookresearch/map-anything @f7ebafb
``data_processing/wai_processing/scripts/conversion/mvs_synth.py`` (below "MA"); CUT3R/CUT3R @8bc15dc
``datasets_preprocess/preprocess_mvs_synth.py`` (below "CUT3R"):

* layout: DeepMVS:82, 98, 141 (``{seq:04d}/depths/{f:04d}.exr``, ``poses/{f:04d}.json``, ``images/{f:04d}.png``);
  MA:32-48; the JSON keys: DeepMVS:100-104;
* intrinsics: ``x = (u - c_x) / f_x`` at integer pixel u (DeepMVS:119-120, 157-158): OpenCV pixel centres,
  ``--pixel-center opencv`` (default; ``raster`` subtracts 0.5);
* depth: planar z: DeepMVS unprojects ``[x / d, y / d, 1 / d]`` with d = 1 / depth (DeepMVS:84, 119-125); the
  sky is inf (MA:81-82; CUT3R:101 zeroes inf), 0 is invalid (DeepMVS:83) -> 0, sky with the sky bit;
* poses: ``extrinsic`` is world-to-camera (DeepMVS:126, 155: ``n_extrinsic @ inv(r_extrinsic)``) with OpenCV
  camera axes (projection ``x / z f + c``, z > 0 in front, DeepMVS:127-129). **The world is mirrored**
  (GTA-V's left-handed world): the extrinsic's rotation has determinant -1. MA turns it right-handed by
  flipping the world's y (``flip_y @ inv(extrinsic)``, MA:106-111), CUT3R by swapping world x and y
  (``R_conv @ inv(extrinsic)``, CUT3R:29-32, 89). ``--world-mirror flip_y`` (default, MA's) / ``swap_xy``
  (CUT3R's) left-multiplies inv(extrinsic) by that reflection (both give a right-handed world; they differ by
  a rotation of the world only); the result must be a rigid transform with determinant +1, else the scene
  fails (``none`` expects an unmirrored world). The camera axes are not changed;
* length unit: MA divides depth and translations by 10 to metres, "determined by checking length of cars
  (Range Rover) and standing people" (MA:85-87, 113-115); CUT3R keeps the stored units and marks the set
  metric (CUT3R docs/preprocess.md:597). ``--unit-m`` (metres per stored unit, default 0.1 after MA's
  measurement) scales depth and translations; the shards declare metric depth in metres;
* timestamps: none ship: ``timestamp`` null, ``frame_index`` the file number.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import geometry
from ..format import Coverage, FrameSample, SceneWriter, mask_bits
from .base import ConversionError, Converter, ConvertOptions
from .common import LazyFrames, resize_nearest, resize_rgb, scale_factors, set_covisibility, target_size, video_clips
from .native_io import read_exr, read_json, read_png_rgb

#: World reflections that make GTA-V's left-handed world right-handed (left-multiplied onto inv(extrinsic)).
WORLD_MIRRORS = {
    "flip_y": np.diag([1.0, -1.0, 1.0, 1.0]),
    "swap_xy": np.array([[0.0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]),
    "none": np.eye(4),
}
POSE_KEYS = ("extrinsic", "f_x", "f_y", "c_x", "c_y")


@dataclass(frozen=True)
class MVSSynthOptions(ConvertOptions):
    resolution: str = "720"
    """Release folder GTAV_<resolution> to convert ('720', '540' or 'all')."""
    world_mirror: str = "flip_y"
    """Reflection of the mirrored world: 'flip_y' (MapAnything), 'swap_xy' (CUT3R) or 'none'."""
    unit_m: float = 0.1
    """Metres per stored length unit of depth and translations (MapAnything measured 0.1)."""
    pixel_center: str = "opencv"
    """Convention of c_x, c_y: 'opencv' (DeepMVS unprojects integer pixels with them) or 'raster'."""
    max_depth_m: float = 0.0
    """Depth above this (metres, after --unit-m) is written 0 (not sky); 0 = no cap."""

    def __post_init__(self):
        super().__post_init__()
        if self.resolution not in ("720", "540", "all"):
            raise ValueError(f"option resolution must be '720', '540' or 'all', got {self.resolution!r}")
        if self.world_mirror not in WORLD_MIRRORS:
            raise ValueError(f"option world_mirror must be one of {sorted(WORLD_MIRRORS)}, got {self.world_mirror!r}")
        if self.pixel_center not in ("raster", "opencv"):
            raise ValueError(f"option pixel_center must be 'raster' or 'opencv', got {self.pixel_center!r}")
        if not (self.unit_m > 0 and self.max_depth_m >= 0):
            raise ValueError("mvssynth options: unit_m must be > 0 and max_depth_m >= 0")


def read_pose_json(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(extrinsic (4, 4) as stored, (f_x, f_y, c_x, c_y)) of an MVS-Synth pose file."""
    d = read_json(path, "pose json")
    if not isinstance(d, dict) or any(k not in d for k in POSE_KEYS):
        got = sorted(d) if isinstance(d, dict) else type(d).__name__
        raise ConversionError(path, f"pose json: expected keys {list(POSE_KEYS)}, got {got}")
    try:
        E = np.asarray(d["extrinsic"], np.float64)
        intr = np.array([float(d[k]) for k in POSE_KEYS[1:]])
    except (TypeError, ValueError) as e:
        raise ConversionError(path, f"pose json: not numeric ({e})") from e
    if E.shape != (4, 4) or not np.all(np.isfinite(E)) or not np.all(np.isfinite(intr)) or not np.all(intr[:2] > 0):
        raise ConversionError(
            path, f"pose json: extrinsic {E.shape} (want finite 4 x 4), f_x f_y c_x c_y {intr.tolist()}"
        )
    return E, intr


class MVSSynthConverter(Converter):
    name = "mvssynth"
    Options = MVSSynthOptions

    def _release_dirs(self) -> list[Path]:
        res = ("720", "540") if self.options.resolution == "all" else (self.options.resolution,)
        if self.root.name.startswith("GTAV_"):
            return [self.root] if self.root.name[5:] in res else []
        return [self.root / f"GTAV_{r}" for r in res if (self.root / f"GTAV_{r}").is_dir()]

    def scenes(self) -> list[str]:
        found = []
        for rel in self._release_dirs():
            for p in sorted(rel.iterdir()):
                if p.is_dir() and (p / "images").is_dir():
                    found.append(str(p.relative_to(self.root)))
        found = self.split_scenes(sorted(found), self.options.split, self.root)
        if not found:
            raise ValueError(
                f"no MVS-Synth sequences under {self.root} for --resolution {self.options.resolution} "
                "(expected GTAV_720/<seq>/images/0000.png, depths/, poses/)"
            )
        return found

    def scene_name(self, scene: str) -> str:
        from ..format import sanitize_name

        top = [] if "/" in scene else [self.root.name]
        return sanitize_name("-".join(top + scene.split("/")))

    def coverage(self) -> Coverage:
        return Coverage.of(metric=True, rgb="dense", depth="dense", intrinsics="dense", pose="dense")

    def extra_meta(self) -> dict:
        o = self.options
        return {
            "depth_units": "m",
            "source_length_unit_m": o.unit_m,
            "world_mirror": o.world_mirror,
            "pixel_center": o.pixel_center,
            "source_version": "MVS-Synth (DeepMVS, CVPR 2018)",
        }

    def convert_scene(self, scene: str, writer: SceneWriter) -> dict:
        o = self.options
        d = self.root / scene
        stems = sorted(p.stem for p in (d / "images").glob("*.png"))
        if not stems:
            raise ConversionError(d / "images", "no images/*.png")
        mirror = WORLD_MIRRORS[o.world_mirror]
        counts = {"sky": 0, "invalid": 0}
        shift = 0.5 if o.pixel_center == "raster" else 0.0

        def frame(k: int) -> FrameSample:
            s = stems[k]
            files = {
                "rgb": d / "images" / f"{s}.png",
                "depth": d / "depths" / f"{s}.exr",
                "pose": d / "poses" / f"{s}.json",
            }
            rgb = read_png_rgb(files["rgb"], what="image")
            H, W = rgb.shape[:2]
            E, (fx, fy, cx, cy) = read_pose_json(files["pose"])
            world_from_cam = mirror @ np.linalg.inv(E)
            try:
                geometry.check_rigid(world_from_cam, "mirrored inverse extrinsic", atol=1e-4)
            except ValueError as e:
                raise ConversionError(
                    files["pose"], f"{e} (--world-mirror {o.world_mirror}: is the world mirrored as assumed?)"
                ) from e
            world_from_cam[:3, 3] *= o.unit_m
            raw = read_exr(files["depth"], "depth", (H, W))
            sky = np.isposinf(raw)
            z = raw.astype(np.float64) * o.unit_m
            valid = np.isfinite(z) & (z > 0)
            if o.max_depth_m:
                valid &= z <= o.max_depth_m
            counts["sky"] += int(sky.sum())
            counts["invalid"] += int((~valid & ~sky).sum())
            z = np.where(valid, z, 0.0).astype(np.float32)
            size = target_size(W, H, o.max_side)
            mask = mask_bits(valid, sky=sky)
            return FrameSample(
                rgb=resize_rgb(rgb, size),
                K_pix=geometry.resize_K(geometry.make_K(fx, fy, cx - shift, cy - shift), *scale_factors((W, H), size)),
                world_from_cam=world_from_cam,
                frame_index=int(s) if s.isdigit() else k,
                timestamp=None,
                depth_z=resize_nearest(z, size),
                mask=resize_nearest(mask, size),
                source_files=[str(p.relative_to(self.root)) for p in files.values()],
            )

        n_clips = n_frames = 0
        for clip in video_clips(self.scene_name(scene), LazyFrames(len(stems), frame), o):
            writer.add_clip(set_covisibility(clip, static_only=False))
            n_clips += 1
            n_frames += len(clip.frames)
        return {
            "frames": len(stems),
            "frames_written": n_frames,
            "clips": n_clips,
            "sky_pixels": counts["sky"],
            "invalid_depth_values": counts["invalid"],
        }
