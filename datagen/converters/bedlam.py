"""BEDLAM (Black et al., CVPR 2023; Unreal Engine 5 renders of animated SMPL-X bodies) -> shard format v2.

Per frame: an image, metric planar depth, K (from the focal length in mm on the stated sensor), the
camera-to-world pose converted from Unreal's left-handed centimetre frame, and the bodies (plus their
clothing and hair) as the dynamic mask. No scene flow, tracks or Doppler (the SMPL-X body parameters
that would give them are not read).

``--root`` holds the render jobs (one folder each, e.g. ``20221010_3_1000_batch01hand``)::

    <job>/be_seq.csv                                   Index,Type,Body,X,Y,Z,Yaw,Pitch,Roll,Comment
    <job>/png/<seq>/<seq>_%04d.png                     RGB PNG (1280 x 720)
    <job>/depth/<seq>/<seq>_%04d_depth.exr             EXR channel 'Depth', Unreal units (cm)
    <job>/masks/<seq>/<seq>_%04d_env.png               255 = environment (always written)
    <job>/masks/<seq>/<seq>_%04d_<nn>_{body,clothing,hair}.png   255 = that actor's part (where visible)
    <job>/ground_truth/camera/<seq>_camera.csv         name,x,y,z,yaw,pitch,roll,focal_length,sensor_width,sensor_height,hfov

A scene is ``<job>/<seq>`` (key name ``<job>-<seq>``), one ``video`` clip series per sequence.

Sources, file:line at a commit: PerceivingSystems/bedlam_render @82d6c67 (the authors' render pipeline:
``unreal/render/unreal_coordinate_system.md`` below "UCS", ``tools/post_render_pipeline/exr_save_depth_masks.py``
below "post", ``tools/sequence_generation/be_generate_sequences_crowd.py`` below "seqgen",
``unreal/render/Core/Python/create_level_sequences_csv.py`` below "levels"); CUT3R/CUT3R @8bc15dc
``datasets_preprocess/preprocess_bedlam.py`` (below "CUT3R"):

* sequences: be_seq.csv's ``Comment`` rows ``sequence_name=<seq>;frames=<n>`` (seqgen:437-451; CUT3R:345-349);
  the camera CSV of each (CUT3R:343, 349); its ``name`` column names the frame's PNG (UCS:26-32);
* units and axes: Unreal world in cm, X forward, Y right, Z up (left-handed); the camera looks along +X
  (UCS:4-6). Rotation: yaw about world Z (left-handed: positive turns right), then pitch about the new local
  Y, then roll about the new local X (right-handed: negative pitch looks down, positive roll rotates the
  camera clockwise) (UCS:7-9, 20-23, 35-39). So with the camera's forward f, right r and up u in Unreal
  coordinates, yaw psi, pitch theta, roll phi: f = (cos theta cos psi, cos theta sin psi, sin theta) after
  yaw and pitch, and roll turns u towards r (u' = cos phi u + sin phi r). The OpenCV camera axes are
  (x, y, z) = (r', -u', f') (:func:`unreal_camera_axes`). The world is made right-handed by
  ``C (x, y, z) = (y, -z, x)`` (Unreal -> OpenCV-like y-down world; BEDLAM's own ``unreal2cv2`` and CUT3R's
  ``convert_translation_to_opencv``, CUT3R:53-58, 89-91; a reflection: det C = -1 undoes the left-handed
  world), translations x 0.01 to metres (CUT3R:62, 172). ``--world`` ``opencv`` (default, that C) or
  ``zup`` (C = diag(1, -1, 1): forward, left, up);
* intrinsics: "All BEDLAM sequences use same camera sensor 36mm x 20.25mm"; focal_length in mm (UCS:13-17):
  fx = focal_length / sensor_width x W, fy = focal_length / sensor_height x H (CUT3R:41-49 with c = W / 2);
  a sensor aspect other than the image's (the rotated portrait "closeup" renders CUT3R skips, CUT3R:333)
  fails the scene. The principal point is the sensor centre, the raster image centre: ``--pixel-center
  raster`` (default) gives OpenCV c = W / 2 - 0.5 (CUT3R uses W / 2 as is: ``opencv``);
* depth: the render's WorldDepth channel saved as 'Depth' float32 (post:107-137), in cm (CUT3R:269-270
  divides by 100); planar z (Unreal's scene depth is along the view axis; CUT3R stores it as z-depth):
  ``--depth-kind planar`` (default) or ``ray`` (distance along the ray, converted to z); depth at or above
  ``--far-depth-m`` (1000 m; no source gives the background's value) is the background: 0 + the sky bit;
* dynamic mask: the actors' ``_body`` / ``_clothing`` / ``_hair`` masks (post:218-228, written where the
  actor is in view) with ``--dynamic-source bodies`` (default), or everything outside the environment
  mask ``_env`` (post:210-216, 257-260, always written) with ``env``. Animated bodies move, so these pixels
  are dynamic; a frame without its env mask fails;
* timestamps: the level sequences play at 30 fps (levels:351-352): ``timestamp`` = frame / ``--fps``.
"""

from __future__ import annotations

import csv
import io
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import geometry
from ..format import Coverage, FrameSample, SceneWriter, mask_bits
from .base import ConversionError, Converter, ConvertOptions
from .common import LazyFrames, resize_nearest, resize_rgb, scale_factors, set_covisibility, target_size, video_clips
from .native_io import read_exr, read_pil, read_png_rgb, read_text

CAMERA_COLUMNS = ("name", "x", "y", "z", "yaw", "pitch", "roll", "focal_length", "sensor_width", "sensor_height")
#: Unreal world coordinates (x fwd, y right, z up; left-handed) -> the right-handed world of the shards.
WORLDS = {
    "opencv": np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]),
    "zup": np.diag([1.0, -1.0, 1.0]),
}
CM_TO_M = 0.01
SEQ_RE = re.compile(r"sequence_name=([^;]+)")
MASK_PARTS = ("body", "clothing", "hair")


@dataclass(frozen=True)
class BedlamOptions(ConvertOptions):
    world: str = "opencv"
    """Right-handed world of the shards: 'opencv' ((x, y, z)_unreal -> (y, -z, x), as BEDLAM's unreal2cv2) or 'zup'."""
    pixel_center: str = "raster"
    """Principal point: 'raster' (the sensor centre W / 2 is the raster centre: OpenCV (W - 1) / 2) or 'opencv' (W / 2)."""
    depth_kind: str = "planar"
    """What the 'Depth' channel holds: 'planar' (Unreal scene depth, z along the view axis) or 'ray'."""
    dynamic_source: str = "bodies"
    """Dynamic mask from the actors' body/clothing/hair masks ('bodies') or from outside the env mask ('env')."""
    fps: float = 30.0
    """Frame rate of the renders (the level sequences play at 30 fps) for the timestamps."""
    aspect_tolerance: float = 0.01
    """Largest relative difference of the sensor's and the image's aspect ratio."""
    far_depth_m: float = 1000.0
    """Depth at or above this (m) is the background at infinity (HDRI dome, far plane): 0 with the sky bit."""

    def __post_init__(self):
        super().__post_init__()
        for name, allowed in (
            ("world", tuple(WORLDS)),
            ("pixel_center", ("raster", "opencv")),
            ("depth_kind", ("planar", "ray")),
            ("dynamic_source", ("bodies", "env")),
        ):
            if getattr(self, name) not in allowed:
                raise ValueError(f"option {name} must be one of {list(allowed)}, got {getattr(self, name)!r}")
        if not (self.fps > 0 and self.aspect_tolerance > 0 and self.far_depth_m > 0):
            raise ValueError("bedlam options: fps, aspect_tolerance and far_depth_m must be > 0")


def unreal_camera_axes(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """(3, 3) columns = the OpenCV camera axes (x right, y down, z forward) in Unreal world coordinates for
    an Unreal camera rotation in degrees (yaw about world Z, left-handed; then pitch about the local Y and
    roll about the local X, right-handed; BEDLAM's unreal_coordinate_system.md)."""
    psi, theta, phi = np.deg2rad([yaw, pitch, roll])
    f_yaw = np.array([np.cos(psi), np.sin(psi), 0.0])  # positive yaw turns right (towards +Y)
    r = np.array([-np.sin(psi), np.cos(psi), 0.0])
    z = np.array([0.0, 0.0, 1.0])
    f = np.cos(theta) * f_yaw + np.sin(theta) * z  # positive pitch looks up
    u = -np.sin(theta) * f_yaw + np.cos(theta) * z
    u_rolled = np.cos(phi) * u + np.sin(phi) * r  # positive roll: clockwise, the up vector leans right
    r_rolled = np.cos(phi) * r - np.sin(phi) * u
    return np.stack([r_rolled, -u_rolled, f], axis=1)


def unreal_to_opencv_world_from_cam(x, y, z, yaw, pitch, roll, world: str = "opencv") -> np.ndarray:
    """(4, 4) OpenCV camera-to-world in metres, right-handed world ``WORLDS[world]``, of an Unreal camera at
    (x, y, z) cm with the rotation (yaw, pitch, roll) in degrees."""
    C = WORLDS[world]
    out = np.eye(4)
    out[:3, :3] = C @ unreal_camera_axes(yaw, pitch, roll)
    out[:3, 3] = C @ (np.array([x, y, z], np.float64) * CM_TO_M)
    return out


def read_csv_rows(path: Path, what: str, columns: tuple[str, ...]) -> list[dict]:
    """Rows of a CSV with a header holding at least ``columns``."""
    text = read_text(path, what)
    reader = csv.DictReader(io.StringIO(text))
    missing = [c for c in columns if c not in (reader.fieldnames or [])]
    if missing:
        raise ConversionError(path, f"{what}: header lacks columns {missing} (has {reader.fieldnames})")
    return list(reader)


def parse_be_seq(path: Path) -> dict[str, int | None]:
    """{sequence name: frame count or None} from be_seq.csv's Comment rows ``sequence_name=...;frames=...``."""
    out: dict[str, int | None] = {}
    for row in read_csv_rows(path, "be_seq.csv", ("Type", "Comment")):
        if row["Type"] != "Comment" or "sequence_name=" not in (row["Comment"] or ""):
            continue
        kv = dict(p.split("=", 1) for p in row["Comment"].split(";") if "=" in p)
        try:
            out[kv["sequence_name"]] = int(kv["frames"]) if "frames" in kv else None
        except ValueError:
            raise ConversionError(path, f"be_seq.csv: frames is not an integer in {row['Comment']!r}") from None
    return out


class BedlamConverter(Converter):
    name = "bedlam"
    Options = BedlamOptions

    def scenes(self) -> list[str]:
        found = []
        for job in sorted(p for p in self.root.iterdir() if (p / "be_seq.csv").is_file()):
            try:
                seqs = parse_be_seq(job / "be_seq.csv")
            except ConversionError as e:
                raise ValueError(str(e)) from None
            found += [f"{job.name}/{s}" for s in sorted(seqs) if (job / "png" / s).is_dir()]
        found = self.split_scenes(found, self.options.split, self.root)
        if not found:
            raise ValueError(
                f"no BEDLAM sequences under {self.root} (expected <job>/be_seq.csv with sequence_name comments "
                "and <job>/png/<seq>/)"
            )
        return found

    def coverage(self) -> Coverage:
        return Coverage.of(
            metric=True, rgb="dense", depth="dense", intrinsics="dense", pose="dense", dynamic_mask="dense"
        )

    def extra_meta(self) -> dict:
        o = self.options
        return {
            "depth_units": "m",
            "world": f"right-handed from Unreal ({o.world})",
            "pixel_center": o.pixel_center,
            "dynamic_source": o.dynamic_source,
            "frame_rate_hz": o.fps,
            "source_version": "BEDLAM (CVPR 2023)",
        }

    def convert_scene(self, scene: str, writer: SceneWriter) -> dict:
        o = self.options
        job, seq = scene.split("/")
        d = self.root / job
        frames_stated = parse_be_seq(d / "be_seq.csv").get(seq)
        cam_csv = d / "ground_truth" / "camera" / f"{seq}_camera.csv"
        rows = read_csv_rows(cam_csv, "camera csv", CAMERA_COLUMNS)
        if not rows:
            raise ConversionError(cam_csv, "camera csv: no rows")
        if frames_stated is not None and len(rows) != frames_stated:
            raise ConversionError(
                cam_csv, f"mismatched counts: {len(rows)} camera rows, be_seq.csv says {frames_stated} frames"
            )
        try:
            cams = [{k: (r[k] if k == "name" else float(r[k])) for k in CAMERA_COLUMNS} for r in rows]
        except (TypeError, ValueError) as e:
            raise ConversionError(cam_csv, f"camera csv: not numeric ({e})") from None
        for i, c in enumerate(cams):
            if (
                not all(np.isfinite(c[k]) for k in CAMERA_COLUMNS[1:])
                or min(c["focal_length"], c["sensor_width"], c["sensor_height"]) <= 0
            ):
                raise ConversionError(cam_csv, f"camera csv row {i + 1}: non-finite or non-positive values")
        counts = {"dynamic": 0, "invalid": 0, "sky": 0}

        def frame(k: int) -> FrameSample:
            c = cams[k]
            stem = Path(c["name"]).stem
            files = {
                "rgb": d / "png" / seq / f"{stem}.png",
                "depth": d / "depth" / seq / f"{stem}_depth.exr",
                "env": d / "masks" / seq / f"{stem}_env.png",
            }
            rgb = read_png_rgb(files["rgb"], what="image")
            H, W = rgb.shape[:2]
            if abs(c["sensor_width"] / c["sensor_height"] / (W / H) - 1) > o.aspect_tolerance:
                raise ConversionError(
                    cam_csv,
                    f"row {k + 1}: image {files['rgb'].name} ({W}x{H}) has another aspect than the sensor "
                    f"{c['sensor_width']}x{c['sensor_height']} mm (a rotated portrait render?)",
                )
            fx, fy = c["focal_length"] / c["sensor_width"] * W, c["focal_length"] / c["sensor_height"] * H
            shift = 0.5 if o.pixel_center == "raster" else 0.0
            K = geometry.make_K(fx, fy, W / 2 - shift, H / 2 - shift)
            raw = read_exr(files["depth"], "depth", (H, W), channel="Depth").astype(np.float64) * CM_TO_M
            z = geometry.depth_ray_to_z(raw, K) if o.depth_kind == "ray" else raw
            sky = np.isinf(z) | (np.isfinite(z) & (z >= o.far_depth_m))
            valid = np.isfinite(z) & (z > 0) & ~sky
            z = np.where(valid, z, 0.0).astype(np.float32)
            env = read_pil(files["env"], "environment mask", modes=("L",), expect="greyscale ('L')", png=True)
            if env.shape != (H, W):
                raise ConversionError(files["env"], f"environment mask is {env.shape}, expected {(H, W)}")
            if o.dynamic_source == "env":
                dynamic = env == 0
                parts = []
            else:
                parts = sorted(p for q in MASK_PARTS for p in (d / "masks" / seq).glob(f"{stem}_[0-9][0-9]_{q}.png"))
                dynamic = np.zeros((H, W), bool)
                for p in parts:
                    m = read_pil(p, "actor mask", modes=("L",), expect="greyscale ('L')", png=True)
                    if m.shape != (H, W):
                        raise ConversionError(p, f"actor mask is {m.shape}, expected {(H, W)}")
                    dynamic |= m > 127
            dynamic &= valid
            counts["dynamic"] += int(dynamic.sum())
            counts["invalid"] += int((~valid & ~sky).sum())
            counts["sky"] += int(sky.sum())
            size = target_size(W, H, o.max_side)
            mask = mask_bits(valid, dynamic=dynamic, sky=sky)
            index = int(stem.rsplit("_", 1)[-1]) if stem.rsplit("_", 1)[-1].isdigit() else k
            return FrameSample(
                rgb=resize_rgb(rgb, size),
                K_pix=geometry.resize_K(K, *scale_factors((W, H), size)),
                world_from_cam=unreal_to_opencv_world_from_cam(
                    c["x"], c["y"], c["z"], c["yaw"], c["pitch"], c["roll"], o.world
                ),
                frame_index=index,
                timestamp=index / o.fps,
                depth_z=resize_nearest(z, size),
                mask=resize_nearest(mask, size),
                source_files=[str(p.relative_to(self.root)) for p in [*files.values(), *parts]],
            )

        n_clips = n_frames = 0
        for clip in video_clips(self.scene_name(scene), LazyFrames(len(cams), frame), o):
            writer.add_clip(set_covisibility(clip))
            n_clips += 1
            n_frames += len(clip.frames)
        return {
            "frames": len(cams),
            "frames_written": n_frames,
            "clips": n_clips,
            "dynamic_pixels": counts["dynamic"],
            "invalid_depth_values": counts["invalid"],
            "sky_pixels": counts["sky"],
        }
