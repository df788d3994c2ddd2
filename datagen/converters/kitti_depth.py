"""KITTI depth (the depth completion / prediction benchmark, Uhrig et al. 3DV 2017) with the KITTI raw drives'
left colour images: sparse metric LiDAR ground-truth depth, K from the rectified calibration, no poses.
See docs/datasets.md (KITTI depth) for the layout, options and what the shards hold.

``--root`` holds the annotated depth (``data_depth_annotated.zip``: ``<split>/<drive>/proj_depth/groundtruth/
image_02/<frame:010d>.png``) and, under ``--raw-dir`` (default ``raw``, relative to the root or absolute),
the raw drives (``<date>/<drive>/image_02/data/<frame:010d>.png``, ``<date>/calib_cam_to_cam.txt``). A
scene is one drive of one split, identified as ``<split>/<drive>`` (key name ``<split>-<drive>``); its
frames are the ground-truth frames (the benchmark has none for a drive's first and last 5 raw frames).

Conventions (sources in ``datagen/synthetic/native/kitti_depth.py``):

* depth: uint16 PNG, metres = value / 256, 0 = no LiDAR return (invalid, not sky): sparse coverage;
* K: the first three columns of ``P_rect_02`` in ``calib_cam_to_cam.txt`` (the rectified left colour
  camera; its fourth column is the stereo offset), integer pixel centres (assumed, unverified);
* poses: the depth benchmark has none; frames carry identity ``world_from_cam`` placeholders and the
  coverage declares ``pose`` (and scene flow, Doppler, tracks, dynamic mask) absent. Video depth needs
  no poses.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import geometry
from ..format import MASK_VALID, Coverage, FrameSample, SceneWriter
from .base import ConversionError, Converter, ConvertOptions
from .common import (
    LazyFrames,
    resize_nearest,
    resize_rgb,
    scale_factors,
    target_size,
    video_clips,
)
from .native_io import UnexpectedLayout, read_png, read_png_rgb, read_text

#: Depth PNG scale: metres per unit (0 = invalid).
DEPTH_STEP_M = 1.0 / 256.0
GT_SUB = Path("proj_depth") / "groundtruth" / "image_02"
IMAGE_SUB = Path("image_02") / "data"
CALIB_FILE = "calib_cam_to_cam.txt"


@dataclass(frozen=True)
class KittiDepthOptions(ConvertOptions):
    raw_dir: str = "raw"
    """Folder of the KITTI raw drives (``<date>/<drive>/image_02/data``, ``<date>/calib_cam_to_cam.txt``),
    relative to --root or absolute."""
    max_frames: int = 0
    """Convert at most this many ground-truth frames per drive, the first ones in frame order (0 = all;
    MonST3R's video-depth protocol takes the first 110 of each val drive)."""

    def __post_init__(self):
        super().__post_init__()
        if self.max_frames < 0:
            raise ValueError("option max_frames must be >= 0")


def read_calib(path: Path) -> dict[str, np.ndarray | str]:
    """``key: values`` lines of a KITTI calibration text file; numeric values as float64 arrays, the rest
    (``calib_time``) as strings."""
    out: dict = {}
    for line in read_text(path, "calibration").splitlines():
        if ":" not in line:
            continue
        key, value = line.split(":", 1)
        try:
            out[key.strip()] = np.array([float(v) for v in value.split()], np.float64)
        except ValueError:
            out[key.strip()] = value.strip()
    return out


def K_from_calib(path: Path) -> tuple[np.ndarray, tuple[int, int] | None]:
    """(K (3, 3) of P_rect_02, (W, H) of S_rect_02 or None) from ``calib_cam_to_cam.txt``."""
    c = read_calib(path)
    P = c.get("P_rect_02")
    if not isinstance(P, np.ndarray) or P.size != 12:
        raise ConversionError(path, "lacks a numeric P_rect_02 (12 values): not a KITTI calib_cam_to_cam.txt")
    P = P.reshape(3, 4)
    K = P[:, :3].copy()
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0 or np.any(K[2] != [0, 0, 1]) or K[1, 0] != 0:
        raise ConversionError(path, f"P_rect_02 is not a pinhole projection (K = {K.tolist()})")
    S = c.get("S_rect_02")
    size = (round(float(S[0])), round(float(S[1]))) if isinstance(S, np.ndarray) and S.size == 2 else None
    return K, size


class KittiDepthConverter(Converter):
    name = "kitti_depth"
    Options = KittiDepthOptions

    @property
    def raw_root(self) -> Path:
        p = Path(self.options.raw_dir)
        return p if p.is_absolute() else self.root / p

    def scenes(self) -> list[str]:
        """``<split dir>/<drive>`` for every drive with a ground-truth folder; ``--split`` picks one manifest
        split (its folder, and its drive list where it names one)."""
        return self.split_folder_scenes(
            lambda d: [p.name for p in d.iterdir() if (p / GT_SUB).is_dir()],
            "KITTI depth drives",
            f"<root>/<split>/<drive>/{GT_SUB.as_posix()}/",
        )

    def coverage(self) -> Coverage:
        return Coverage.of(
            metric=True,
            rgb="dense",
            depth="sparse",
            intrinsics="dense",
            pose="absent",
            scene_flow="absent",
            doppler="absent",
            dynamic_mask="absent",
            tracks="absent",
        )

    def extra_meta(self) -> dict:
        return {
            "depth_units": "m",
            "source_version": "KITTI depth benchmark (data_depth_annotated) + KITTI raw",
            "pose_source": "none (identity placeholders; coverage pose absent)",
        }

    def convert_scene(self, scene: str, writer: SceneWriter) -> dict:
        src = _Drive(self.root, self.raw_root, scene, self.options)
        n_clips = 0
        for clip in video_clips(writer.scene, LazyFrames(len(src.frames), src.frame), self.options):
            writer.add_clip(clip)
            n_clips += 1
        return {
            "frames": len(src.frames),
            "source_frames": src.n_gt,
            "clips": n_clips,
            "first_frame": src.frames[0],
            "source_size": [src.W, src.H],
            "size": list(src.size),
            "bytes_per_frame": writer.bytes_per_frame(),
        }


class _Drive:
    def __init__(self, root: Path, raw_root: Path, scene: str, o: KittiDepthOptions):
        self.rel, self.o = scene, o
        drive = Path(scene).name
        self.gt_dir = root / scene / GT_SUB
        date = drive[:10]
        self.img_dir = raw_root / date / drive / IMAGE_SUB
        self.calib = raw_root / date / CALIB_FILE
        index = {int(p.stem): p for p in self.gt_dir.iterdir() if p.suffix == ".png" and p.stem.isdigit()}
        if not index:
            raise ConversionError(self.gt_dir, "no ground-truth depth PNGs (<frame:010d>.png)")
        self.n_gt = len(index)
        frames = sorted(index)
        gaps = [f for a, f in itertools.pairwise(frames) if f != a + 1]
        if gaps:
            raise ConversionError(self.gt_dir, f"ground-truth frames are not consecutive (gap before frame {gaps[0]})")
        if o.max_frames:
            frames = frames[: o.max_frames]
        self.frames = frames
        self.gt_files = [index[f] for f in frames]
        self.img_files = [self.img_dir / p.name for p in self.gt_files]
        for f, p in zip(frames, self.img_files):
            if not p.is_file():
                raise ConversionError(p, f"missing raw image of ground-truth frame {f}")
        if not self.calib.is_file():
            raise ConversionError(self.calib, "missing calib_cam_to_cam.txt of the drive's date")
        K, s_rect = K_from_calib(self.calib)
        first = read_png_rgb(self.img_files[0], what="image")
        self.H, self.W = first.shape[:2]
        if s_rect is not None and s_rect != (self.W, self.H):
            raise ConversionError(self.calib, f"S_rect_02 is {s_rect[0]}x{s_rect[1]}, the images are {self.W}x{self.H}")
        self.size = target_size(self.W, self.H, o.max_side)
        sx, sy = scale_factors((self.W, self.H), self.size)
        self.K = geometry.resize_K(K, sx, sy)

    def frame(self, i: int) -> FrameSample:
        rgb = read_png_rgb(self.img_files[i], what="image")
        try:
            raw = read_png(self.gt_files[i], np.uint16, 1, what="depth")
        except UnexpectedLayout as e:
            raise ConversionError(
                self.gt_files[i], f"{e.reason} (KITTI depth is a 16-bit PNG, metres = value / 256)"
            ) from e
        for name, a, p in (("image", rgb, self.img_files[i]), ("depth", raw, self.gt_files[i])):
            if a.shape[:2] != (self.H, self.W):
                raise ConversionError(
                    p, f"{name} is {a.shape[1]}x{a.shape[0]}, the drive's frames are {self.W}x{self.H}"
                )
        raw = resize_nearest(raw, self.size)
        depth = raw.astype(np.float32) * np.float32(DEPTH_STEP_M)
        mask = np.where(raw > 0, MASK_VALID, 0).astype(np.uint8)
        drive = Path(self.rel).name
        return FrameSample(
            rgb=resize_rgb(rgb, self.size),
            K_pix=self.K,
            world_from_cam=np.eye(4),
            frame_index=self.frames[i],
            timestamp=None,
            depth_z=depth,
            mask=mask,
            source_files=[
                f"{self.rel}/{GT_SUB.as_posix()}/{self.gt_files[i].name}",
                f"{self.o.raw_dir}/{drive[:10]}/{drive}/{IMAGE_SUB.as_posix()}/{self.img_files[i].name}",
                f"{self.o.raw_dir}/{drive[:10]}/{CALIB_FILE}",
            ],
        )
