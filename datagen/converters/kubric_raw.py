"""Kubric raw worker output (MOVi-style ``<scene>/metadata.json`` + frame files): one camera per scene.
:class:`RawCamera` also reads each view of the GCD layout (:mod:`datagen.converters.kubric_gcd`).
Conventions and sources: :mod:`datagen.converters.kubric`.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from .. import geometry
from ..format import FrameSample, SceneWriter, mask_bits
from .base import ConversionError
from .common import LazyFrames, resize_nearest, resize_rgb, scale_factors, set_covisibility, target_size, video_clips
from .kubric_core import (
    KubricOptions,
    depth_validity,
    dynamic_ids,
    kubric_K,
    kubric_poses,
    read_depth_tiff,
    read_rgb,
    read_segmentation,
)
from .native_io import read_json, read_png


def raw_scenes(root: Path) -> list[str]:
    """Scene folders of a raw layout root: those holding ``metadata.json``, sorted."""
    return sorted(p.name for p in root.iterdir() if p.is_dir() and (p / "metadata.json").is_file())


def convert_raw_scene(root: Path, scene: str, writer: SceneWriter, o: KubricOptions) -> dict:
    """One raw worker scene (one camera) -> video clips; returns the scene stats."""
    cam = RawCamera(root, scene, root / scene / "metadata.json", root / scene, o)
    n = write_videos(writer, [cam], o)
    return {
        "frames": cam.T,
        "clips": n,
        "source_size": [cam.W, cam.H],
        "size": list(cam.size),
        "instances": len(cam.poses),
    }


def write_videos(writer: SceneWriter, cams: list[RawCamera], o: KubricOptions) -> int:
    """Each camera's frames as video clips (after the optional forward-flow check), numbered from 0; their count."""
    if o.check_flow_pngs:
        for cam in cams:
            cam.check_forward_flow()
    n = 0
    for cam in cams:
        for clip in video_clips(writer.scene, cam.frames, o):
            clip.clip_id = n
            writer.add_clip(set_covisibility(clip))
            n += 1
    return n


class RawCamera:
    """One Kubric camera: its metadata JSON and its folder of raw worker files.

    ``scene_key`` names the top-level block holding resolution / num_frames / frame_rate: 'metadata' in
    raw worker output (MOVi's ``metadata.json``), 'scene' in GCD's per-view JSON (basilevh/gcd
    ``data-gen/kubric_sim.py`` ``get_metadata``: ``metadata['scene'] = kb.get_scene_metadata(self.scene)``).
    Both blocks are Kubric's ``utils.get_scene_metadata``: resolution [W, H], frame_rate, num_frames."""

    def __init__(
        self,
        root: Path,
        rel: str,
        meta_path: Path,
        frames_dir: Path,
        o: KubricOptions,
        view: int | None = None,
        scene_key: str = "metadata",
    ):
        self.rel, self.meta_path, self.dir, self.o, self.view = rel, meta_path, frames_dir, o, view
        self.root = root
        meta = read_json(meta_path)
        if not isinstance(meta, dict):
            raise ConversionError(meta_path, f"expected a JSON object, got {type(meta).__name__}")
        for k in (scene_key, "camera", "instances"):
            if k not in meta:
                layout = (
                    "GCD Kubric-4D per-view JSON (scene, camera, instances)"
                    if scene_key == "scene"
                    else "Kubric metadata.json (metadata, camera, instances)"
                )
                raise ConversionError(meta_path, f"missing key {k!r} of a {layout} (has {sorted(meta)})")
        md = meta[scene_key]
        try:
            self.W, self.H = (int(x) for x in md["resolution"])
            self.T = int(md["num_frames"])
            self.fps = float(md["frame_rate"])
        except (KeyError, TypeError, ValueError) as e:
            raise ConversionError(
                meta_path, f"{scene_key} needs resolution [W, H], num_frames, frame_rate ({e})"
            ) from e
        if self.T < 1 or self.W < 1 or self.H < 1 or not self.fps > 0:
            raise ConversionError(meta_path, f"bad metadata: {self.T} frames, {self.W}x{self.H}, frame_rate {self.fps}")
        cam = meta["camera"]
        if "positions" not in cam or "quaternions" not in cam:
            raise ConversionError(meta_path, "camera lacks positions / quaternions")
        self.world_from_cam = geometry.opengl_to_opencv_world_from_cam(
            kubric_poses(meta_path, cam["positions"], cam["quaternions"], "camera", self.T)
        )
        self.K_native = kubric_K(meta_path, cam, self.W, self.H)
        self.poses = {}
        for i, inst in enumerate(meta["instances"]):
            if not isinstance(inst, dict) or "positions" not in inst or "quaternions" not in inst:
                raise ConversionError(meta_path, f"instances[{i}] lacks positions / quaternions")
            self.poses[i + 1] = kubric_poses(
                meta_path, inst["positions"], inst["quaternions"], f"instances[{i}]", self.T
            )
        self.files = {}
        for kind, ext in (("rgba", "png"), ("depth", "tiff"), ("segmentation", "png")):
            self.files[kind] = self._frame_files(kind, ext)
        self.size = target_size(self.W, self.H, o.max_side)
        self.sx, self.sy = scale_factors((self.W, self.H), self.size)
        self.K = geometry.resize_K(self.K_native, self.sx, self.sy)
        self.cos = geometry.ray_directions(self.K_native, self.H, self.W)[..., 2]
        self.frames = LazyFrames(self.T, self._frame)

    def _frame_files(self, kind: str, ext: str) -> list[Path]:
        if not self.dir.is_dir():
            raise ConversionError(self.dir, "missing frames folder")
        pat = re.compile(rf"^{kind}_(\d{{5}})\.{ext}$")
        found = {int(m.group(1)) for p in self.dir.iterdir() if (m := pat.match(p.name))}
        for t in range(self.T):
            if t not in found:
                raise ConversionError(
                    self.dir / f"{kind}_{t:05d}.{ext}", f"missing frame {t} (metadata says {self.T} frames)"
                )
        if len(found) != self.T:
            raise ConversionError(
                self.dir, f"mismatched counts: {len(found)} {kind} files, metadata says {self.T} frames"
            )
        return [self.dir / f"{kind}_{t:05d}.{ext}" for t in range(self.T)]

    def check_forward_flow(self) -> None:
        """Frame 0's forward-flow PNG against the rigid motion projected into frame 1 (native resolution).
        Kubric encodes ``(flow - min) * 65535 / (max - min)`` as uint16 (kubric/file_io.py), ch0 = d-row."""
        if self.T < 2:
            return
        path = self.dir / "forward_flow_00000.png"
        rpath = self.dir / "data_ranges.json"
        try:
            lo, hi = (float(read_json(rpath)["forward_flow"][k]) for k in ("min", "max"))
        except (KeyError, TypeError, ValueError) as e:
            raise ConversionError(rpath, f"no forward_flow min/max ({e})") from e
        png = read_png(path, np.uint16, (3, 4), (self.H, self.W), what="forward flow")
        flow = (
            png[..., ::-1][..., :2].astype(np.float64) / 65535 * (hi - lo) + lo
        )  # file channel order (OpenCV reads BGR)
        shape = (self.H, self.W)
        ray = read_depth_tiff(self.files["depth"][0], shape)
        seg = read_segmentation(self.files["segmentation"][0], shape, len(self.poses))
        valid, _ = depth_validity(self.files["depth"][0], ray, self.o.max_depth)
        X = geometry.unproject_depth_ray(np.where(valid, ray, 0.0), self.K_native, self.world_from_cam[0])
        sflow, fvalid = geometry.rigid_scene_flow(
            X, seg, valid, {k: P[0] for k, P in self.poses.items()}, {k: P[1] for k, P in self.poses.items()}
        )
        uv, z = geometry.project(
            geometry.transform_points(geometry.invert_rigid(self.world_from_cam[1]), X + sflow), self.K_native
        )
        ok = fvalid & (z > 0)
        if ok.sum() < 10:
            return
        d = (uv - geometry.pixel_grid(self.H, self.W))[ok]
        err = np.median(np.max(np.abs(flow[ok] - d[:, ::-1]), axis=-1))
        if not err <= self.o.flow_check_px:
            swapped = np.median(np.max(np.abs(flow[ok] - d), axis=-1))
            raise ConversionError(
                path,
                f"optical flow disagrees with the cameras, instance poses and depth: median "
                f"{err:.3g} px (with channels swapped: {swapped:.3g} px; tolerance {self.o.flow_check_px} px); "
                "a convention error, or pass --no-check-flow-pngs",
            )

    def _frame(self, t: int) -> FrameSample:
        shape = (self.H, self.W)
        rgb = read_rgb(self.files["rgba"][t], shape)
        ray = read_depth_tiff(self.files["depth"][t], shape)
        seg = read_segmentation(self.files["segmentation"][t], shape, len(self.poses))
        valid, sky = depth_validity(self.files["depth"][t], ray, self.o.max_depth)
        z = np.where(valid, ray.astype(np.float64) * self.cos, 0.0).astype(
            np.float32
        )  # geometry.depth_ray_to_z, masked
        size = self.size
        rgb = resize_rgb(rgb, size)
        z, seg, valid, sky = (resize_nearest(a, size) for a in (z, seg, valid.astype(np.uint8), sky.astype(np.uint8)))
        valid, sky = valid.astype(bool), sky.astype(bool)
        dyn = np.isin(seg, dynamic_ids(self.poses, t, self.o.moving_threshold)) & valid
        mask = mask_bits(valid, dynamic=dyn, sky=sky)
        poses_t = {k: P[t] for k, P in self.poses.items()}
        if t + 1 < self.T:
            X = geometry.unproject_depth_z(z, self.K, self.world_from_cam[t])
            flow, fvalid = geometry.rigid_scene_flow(
                X, seg, valid, poses_t, {k: P[t + 1] for k, P in self.poses.items()}
            )
            doppler = geometry.doppler_from_flow(
                z, self.K, self.world_from_cam[t], self.world_from_cam[t + 1], flow, fvalid, 1.0 / self.fps
            )
        else:
            doppler = np.full(z.shape, np.nan, np.float32)
        rel = lambda p: str(p.relative_to(self.root))  # noqa: E731
        extra = {"doppler_next_frame_index": t + 1 if t + 1 < self.T else None}
        if self.view is not None:
            extra["camera"] = self.view
        return FrameSample(
            rgb=rgb,
            K_pix=self.K,
            world_from_cam=self.world_from_cam[t],
            frame_index=t,
            timestamp=t / self.fps,
            depth_z=z,
            mask=mask,
            inst=seg,
            instance_poses=poses_t,
            doppler=doppler,
            source_files=[rel(self.files[k][t]) for k in ("rgba", "depth", "segmentation")] + [rel(self.meta_path)],
            extra=extra,
        )
