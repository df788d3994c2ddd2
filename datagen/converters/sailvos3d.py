"""SAIL-VOS 3D (Hu et al., CVPR 2021; GTA-V video) -> shard format v2.

Geometry only, as the Any4D paper trains on it (appendix "Datasets": scene flow is supervised only on
CoTracker3-Kubric, PointOdyssey and Dynamic Replica): per frame an image, metric planar depth, K and the
camera-to-world pose. No flow, tracks, Doppler or dynamic mask (docs/datasets.md, SAIL-VOS 3D).

``--root`` holds one folder per sequence::

    <seq>/images/<frame>.bmp            RGB(A) BMP, 1280 x 800
          camera/<frame>.yaml           ``K`` (3 x 3, principal point relative to the image centre), ``Rt`` (3 x 4)
          depth/<frame>.npy             (H, W) float: 6 * (NDC depth + 4e-5); 24e-5 = sky
          rage_matrices/<frame>.npz     ``P_inv`` (4 x 4, row-vector convention), ``P``
          (other modalities: not read)

No primary source: the dataset has no public release code that the search look-ups reach (no repository
named sailvos / sail-vos is indexed), so every convention below is taken from the two loaders that do
reach, which agree on every point used here (repository at commit, file:line): facebookresearch/map-anything
@f7ebafb ``data_processing/wai_processing/scripts/conversion/sailvos3d.py`` (below "MA sv3d.py"; it cites
MVSAnywhere as its reference, line 30) and nianticlabs/mvsanywhere @202865c
``src/mvsanywhere/datasets/sailvos3d.py`` (below "MVSA sv3d.py"). None of it is confirmed against the
dataset's authors or a real sequence here:

* frames: the stems present in ``images/*.bmp`` and ``camera/*.yaml`` (MapAnything skips the others with a
  warning, MA sv3d.py:158-170; MVSAnywhere returns a NaN pose for a missing camera file, MVSA
  sv3d.py:601-602); a frame lacking its depth or rage_matrices file is skipped too. Every skip is counted in the stats;
* pose: ``Rt`` is world-to-camera with OpenGL camera axes (x right, y up, looking down -z): both invert it
  and flip y and z (MA sv3d.py:225-227, ``gl2cv`` of ``mapanything/utils/wai/camera.py:294``; MVSA
  sv3d.py:606-616, ``ChangeOfBasis.convert_matrix_to_vision_convention`` of
  ``src/mvsanywhere/datasets/change_of_basis.py:51``), i.e.
  ``world_from_cam = inv([Rt; 0 0 0 1]) @ diag(1, -1, -1, 1)``;
* depth: ``ndc = raw / 6 - 4e-5`` (MA sv3d.py:71; MVSA sv3d.py:439); the point ``[x_ndc, y_ndc, ndc, 1] @
  P_inv`` (row vector), divided by its w, has camera z = -depth (MA sv3d.py:86-98; MVSA sv3d.py:452-463);
  ``raw == 24e-5`` is sky (MA sv3d.py:207, 234; MVSA sv3d.py:490) -> 0 + the sky bit. The NDC x, y of a
  pixel follow OpenGL's viewport here (NDC -1..1 spans the image edges, pixel centres at +0.5); the loaders
  use ``2 u / (W - 1) - 1`` (MA sv3d.py:27-48; MVSA sv3d.py:523-550), which differs by under a pixel and
  does not change z for a projection whose z row does not mix x, y;
* intrinsics: MapAnything reads ``K`` from the yaml and adds ``W / 2``, ``H / 2`` to its principal point
  (MA sv3d.py:212-217); MVSAnywhere derives fx = W / 2 / tan(fov_x / 2) = W / 2 * P[0, 0] and cx = W / 2
  from ``P`` (MVSA sv3d.py:625-655), on 1280 x 800 frames (MVSA sv3d.py:126). Both put the principal point
  at the raster centre ``W / 2``; in OpenCV's pixel convention (DESIGN.md) that is ``W / 2 - 0.5``, so with
  ``--pixel-center raster`` (default) c = K + W / 2 - 0.5 (``opencv`` keeps MapAnything's + W / 2): the
  half pixel is our reading, not a source's. When ``P`` is present, fx and fy must agree with
  W / 2 * P[0, 0] and H / 2 * P[1, 1] within ``--projection-check-rel`` (0 = no check), which would catch a
  yaml K in other units;
* units: metres (MapAnything declares ``scale_type: metric``, MA sv3d.py:268); no frame rate is given by
  either loader, so ``timestamp`` is null and ``frame_index`` is the frame number of the file name.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import yaml

from .. import geometry
from ..format import Coverage, FrameSample, SceneWriter, mask_bits
from .base import ConversionError, Converter, ConvertOptions
from .common import LazyFrames, resize_nearest, resize_rgb, scale_factors, set_covisibility, target_size, video_clips
from .native_io import read_bytes, read_npz, read_text

#: Raw depth value of the sky (NDC depth 0 of GTA's reversed-z projection), as both loaders test it.
SKY_RAW = 24e-5
#: Scale and offset of the raw depth: ndc = raw / DEPTH_SCALE - DEPTH_OFFSET.
DEPTH_SCALE, DEPTH_OFFSET = 6.0, 4e-5
GL_TO_CV = np.diag([1.0, -1.0, -1.0, 1.0])


@dataclass(frozen=True)
class SailVos3DOptions(ConvertOptions):
    pixel_center: Literal["raster", "opencv"] = "raster"
    """Principal point of the yaml K: 'raster' (c = K + W/2 - 0.5, OpenCV centres) or 'opencv' (c = K + W/2)."""
    projection_check_rel: float = 0.01
    """Largest relative disagreement of the yaml fx, fy with W/2 P[0,0], H/2 P[1,1] (0 = no check)."""
    max_depth: float = 0.0
    """Depth above this (m) is written 0 (not sky); 0 = no cap."""

    def __post_init__(self):
        super().__post_init__()
        if self.pixel_center not in ("raster", "opencv"):
            raise ValueError(f"option pixel_center must be 'raster' or 'opencv', got {self.pixel_center!r}")
        if self.projection_check_rel < 0 or self.max_depth < 0:
            raise ValueError("sailvos3d options: need projection_check_rel >= 0 and max_depth >= 0")


def read_camera_yaml(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(K (3, 3) as stored, Rt (3, 4) world-to-camera, OpenGL axes) of a SAIL-VOS 3D camera yaml."""
    try:
        d = yaml.safe_load(read_text(path, "camera yaml"))
    except yaml.YAMLError as e:
        raise ConversionError(path, f"corrupt camera yaml ({e})") from e
    if not isinstance(d, dict) or "K" not in d or "Rt" not in d:
        got = sorted(d) if isinstance(d, dict) else type(d).__name__
        raise ConversionError(path, f"camera yaml: expected keys K and Rt, got {got}")
    out = []
    for key, shape in (("K", (3, 3)), ("Rt", (3, 4))):
        try:
            a = np.asarray(d[key], np.float64)
        except (TypeError, ValueError) as e:
            raise ConversionError(path, f"camera yaml {key}: not numeric ({e})") from e
        if a.shape != shape or not np.all(np.isfinite(a)):
            raise ConversionError(path, f"camera yaml {key}: shape {a.shape}, expected {shape}, finite")
        out.append(a)
    K, Rt = out
    if not (K[0, 0] > 0 and K[1, 1] > 0 and K[0, 1] == 0 and np.allclose(K[2], [0, 0, 1])):
        raise ConversionError(
            path, f"camera yaml K is not a pinhole [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]: {K.tolist()}"
        )
    try:
        geometry.check_rigid(np.vstack([Rt, [0, 0, 0, 1]]), "Rt", atol=1e-4)
    except ValueError as e:
        raise ConversionError(path, f"camera yaml {e}") from e
    return K, Rt


def read_bmp(path: Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB of a 24- or 32-bit BMP (alpha dropped)."""
    data = read_bytes(path, "image")
    if not data.startswith(b"BM"):
        raise ConversionError(path, f"not a BMP ({len(data)} bytes, no 'BM' signature)")
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None or img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] not in (3, 4):
        raise ConversionError(path, "truncated or corrupt BMP, or not 8-bit RGB(A)")
    return cv2.cvtColor(img[..., :3], cv2.COLOR_BGR2RGB)


def ndc_depth_to_z(raw: np.ndarray, P_inv: np.ndarray) -> np.ndarray:
    """(H, W) float64 planar depth (m, camera z forward) of a raw SAIL-VOS 3D depth map (H, W) through the
    row-vector inverse projection ``P_inv`` (4, 4); non-finite where the inversion has no point."""
    H, W = raw.shape
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    ndc = np.stack(
        [
            (u + 0.5) * 2.0 / W - 1.0,
            1.0 - (v + 0.5) * 2.0 / H,
            raw.astype(np.float64) / DEPTH_SCALE - DEPTH_OFFSET,
            np.ones((H, W)),
        ],
        -1,
    )
    cam = ndc @ np.asarray(P_inv, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return -cam[..., 2] / cam[..., 3]


class SailVos3DConverter(Converter):
    name = "sailvos3d"
    Options = SailVos3DOptions

    def scenes(self) -> list[str]:
        found = sorted(p.name for p in self.root.iterdir() if p.is_dir() and (p / "images").is_dir())
        found = self.split_scenes(found, self.options.split, self.root)
        if not found:
            raise ValueError(f"no SAIL-VOS 3D sequences under {self.root} (expected <root>/<seq>/images/*.bmp)")
        return found

    def coverage(self) -> Coverage:
        return Coverage.of(metric=True, rgb="dense", depth="dense", intrinsics="dense", pose="dense")

    def extra_meta(self) -> dict:
        return {"depth_units": "m", "pixel_center": self.options.pixel_center, "source_version": "SAIL-VOS 3D"}

    def _frames(self, d: Path) -> tuple[list[str], dict]:
        imgs = {p.stem for p in (d / "images").glob("*.bmp")}
        cams = {p.stem for p in (d / "camera").glob("*.yaml")} if (d / "camera").is_dir() else set()
        both = imgs & cams
        complete = sorted(
            s for s in both if (d / "depth" / f"{s}.npy").is_file() and (d / "rage_matrices" / f"{s}.npz").is_file()
        )
        skipped = {
            "images_without_camera": len(imgs - cams),
            "cameras_without_image": len(cams - imgs),
            "frames_without_depth_or_matrices": len(both) - len(complete),
        }
        if not complete:
            raise ConversionError(d, f"no frame with images/, camera/, depth/ and rage_matrices/ files ({skipped})")
        return complete, skipped

    def convert_scene(self, scene: str, writer: SceneWriter) -> dict:
        o = self.options
        d = self.root / scene
        stems, skipped = self._frames(d)
        counts = {"sky": 0, "invalid": 0}

        def frame(k: int) -> FrameSample:
            s = stems[k]
            files = {
                "rgb": d / "images" / f"{s}.bmp",
                "cam": d / "camera" / f"{s}.yaml",
                "depth": d / "depth" / f"{s}.npy",
                "rage": d / "rage_matrices" / f"{s}.npz",
            }
            rgb = read_bmp(files["rgb"])
            H, W = rgb.shape[:2]
            K_yaml, Rt = read_camera_yaml(files["cam"])
            try:
                raw = np.load(files["depth"], allow_pickle=False)
            except Exception as e:
                raise ConversionError(files["depth"], f"unreadable depth npy ({type(e).__name__}: {e})") from e
            if raw.shape != (H, W) or raw.dtype.kind != "f":
                raise ConversionError(
                    files["depth"], f"depth: {raw.dtype} {raw.shape}, expected float {(H, W)} (the image's size)"
                )
            mats = read_npz(files["rage"], ["P_inv"], what="rage matrices", optional=["P"])
            P_inv = np.asarray(mats["P_inv"], np.float64)
            if P_inv.shape != (4, 4) or not np.all(np.isfinite(P_inv)):
                raise ConversionError(files["rage"], f"P_inv: shape {P_inv.shape}, expected finite (4, 4)")
            shift = -0.5 if o.pixel_center == "raster" else 0.0
            K = geometry.make_K(K_yaml[0, 0], K_yaml[1, 1], K_yaml[0, 2] + W / 2 + shift, K_yaml[1, 2] + H / 2 + shift)
            if "P" in mats and o.projection_check_rel:
                P = np.asarray(mats["P"], np.float64)
                want = np.array([W / 2 * P[0, 0], H / 2 * P[1, 1]])
                rel = np.abs(np.array([K[0, 0], K[1, 1]]) - want) / np.abs(want)
                if not np.all(rel <= o.projection_check_rel):
                    raise ConversionError(
                        files["cam"],
                        f"yaml fx, fy {K[0, 0]:.6g}, {K[1, 1]:.6g} disagree with the "
                        f"projection P of {files['rage'].name} (W/2 P00, H/2 P11 = "
                        f"{want[0]:.6g}, {want[1]:.6g})",
                    )
            sky = raw == raw.dtype.type(SKY_RAW)
            z = ndc_depth_to_z(raw, P_inv)
            valid = ~sky & np.isfinite(z) & (z > 0)
            if o.max_depth:
                valid &= z <= o.max_depth
            counts["sky"] += int(sky.sum())
            counts["invalid"] += int((~valid & ~sky).sum())
            z = np.where(valid, z, 0.0).astype(np.float32)
            world_from_cam = geometry.invert_rigid(np.vstack([Rt, [0, 0, 0, 1]])) @ GL_TO_CV
            size = target_size(W, H, o.max_side)
            mask = mask_bits(valid, sky=sky)
            return FrameSample(
                rgb=resize_rgb(rgb, size),
                K_pix=geometry.resize_K(K, *scale_factors((W, H), size)),
                world_from_cam=world_from_cam,
                frame_index=int(s) if s.isdigit() else k,
                timestamp=None,
                depth_z=resize_nearest(z, size),
                mask=resize_nearest(mask, size),
                source_files=[str(p.relative_to(self.root)) for p in files.values()],
            )

        n_clips = n_frames = 0
        for clip in video_clips(scene, LazyFrames(len(stems), frame), o):
            writer.add_clip(set_covisibility(clip, static_only=False))
            n_clips += 1
            n_frames += len(clip.frames)
        return {
            "frames": len(stems),
            "frames_written": n_frames,
            "clips": n_clips,
            **skipped,
            "sky_pixels": counts["sky"],
            "invalid_depth_values": counts["invalid"],
        }
