"""Dynamic Replica native layout, written from a synthetic scene (test fixture of the DR converter).

Layout and encodings (FORMATS.md, "Dynamic Replica"; facebookresearch/dynamic_stereo's dataset class and
demo notebook; the file names follow a published listing of a real sequence)::

    <root>/<split>/frame_annotations_<split>.jgz        gzip JSON list, one record per frame and camera
    <root>/<split>/<seq>_source_{left,right}/
        images/<dir>-%04d.png                           RGB
        depths/<dir>_%04d.geometric.png                 uint16 PNG holding float16 bits of planar depth
        masks/<dir>_%04d.png                            uint8 foreground mask (255 = person/animal)
        instance_id_maps/<dir>_%04d.png                 uint16 instance ids (0 = static environment)
        flow_forward/<dir>_%04d.png (+ flow_forward_mask/)    (H, 2W) uint16 float16 bits: u | v, t -> t+1
        flow_backward/<dir>_%04d.png (+ flow_backward_mask/)  the same, t -> t-1
        trajectories/%06d.pth                           left camera only: torch.save'd dict of tensors

Paths inside the records are relative to ``<root>/<split>/``. Cameras are written the way DR stores them:
PyTorch3D row-vector convention ``X_cam = X_world @ R + T`` (camera axes +X left, +Y up, +Z forward) and
NDC intrinsics ``ndc_isotropic`` (converted with :mod:`datagen.geometry`; the converter test checks the
written numbers against PyTorch3D's documented formulas by hand, independently of that module).

The right camera is the left camera moved by ``baseline`` metres along the left camera's +x (OpenCV,
image right) axis, rendered from the same :class:`~datagen.synthetic.SceneModel`. Optical flow is the
projected motion of the surface seen at each pixel (the analytic scene flow moved into the other frame's
camera), valid wherever that flow is known. ``traj_2d`` holds pixel x, y in columns 0-1 with the pixel
centre at ``traj_2d_pixel_center`` (0.5 = raster / PyTorch3D screen space, 0.0 = OpenCV; which one DR
uses is not documented, so the converter detects it) and planar depth in column 2 (assumed).
"""

from __future__ import annotations

import gzip
import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from datagen import geometry
from datagen.synthetic.native import CameraTruth, projected_motion, scene_camera, shifted_camera, write_image

__all__ = ["CameraTruth", "WrittenSequence", "write_dynamic_replica", "float16_png", "annotation_path"]


@dataclass
class WrittenSequence:
    """What was written for one sequence; ``cameras`` {"left", "right"}: :class:`CameraTruth` (depth_z
    before the float16 encoding)."""

    name: str
    split_dir: Path
    cameras: dict[str, CameraTruth]
    timestamps: np.ndarray


def annotation_path(root: str | Path, split: str) -> Path:
    return Path(root) / split / f"frame_annotations_{split}.jgz"


def float16_png(values: np.ndarray) -> np.ndarray:
    """float array -> uint16 array holding the float16 bits (what DR's depth and flow PNGs store)."""
    return np.ascontiguousarray(np.asarray(values, dtype=np.float32).astype(np.float16)).view(np.uint16)


def _flow_png(flow: np.ndarray) -> np.ndarray:
    return float16_png(np.concatenate([flow[..., 0], flow[..., 1]], axis=1))


def _viewpoint(world_from_cam: np.ndarray, K: np.ndarray, W: int, H: int) -> dict:
    R, T = geometry.opencv_to_pytorch3d_RT(geometry.invert_rigid(world_from_cam))
    f, pp = geometry.pixel_to_ndc_intrinsics(K, W, H, "ndc_isotropic")
    return {
        "R": R.tolist(),
        "T": T.tolist(),
        "focal_length": f.tolist(),
        "principal_point": pp.tolist(),
        "intrinsics_format": "ndc_isotropic",
    }


def write_dynamic_replica(
    scene,
    root: str | Path,
    split: str = "valid",
    sequence_name: str | None = None,
    baseline: float = 0.1,
    traj_2d_pixel_center: float = 0.5,
    cameras: tuple[str, ...] = ("left", "right"),
) -> WrittenSequence:
    """Write one synthetic video (a :class:`~datagen.synthetic.SyntheticScene`) as a DR stereo sequence
    under ``root/split``, appending its records to the split's annotation file (created if missing).

    The left camera is the scene's own camera (its renders and tracks are used as they are); the right
    camera is rendered from ``scene.model``. Returns what was written, for tests."""
    root = Path(root)
    split_dir = root / split
    seq = sequence_name or scene.name
    T, H, W = scene.depth_z.shape
    left = scene_camera(scene, "DR sequences have one intrinsics matrix per camera; the scene's K varies")
    K = left.K_pix
    truths = {"left": left}
    if "right" in cameras:
        truths["right"] = shifted_camera(scene.model, left, baseline)
    timestamps = np.asarray(scene.timestamps, dtype=np.float64)
    records = []
    for cam in cameras:
        truth = truths[cam]
        d = f"{seq}_source_{cam}"
        base = split_dir / d
        for t in range(T):
            rel = {
                "image": f"{d}/images/{d}-{t:04d}.png",
                "depth": f"{d}/depths/{d}_{t:04d}.geometric.png",
                "mask": f"{d}/masks/{d}_{t:04d}.png",
                "inst": f"{d}/instance_id_maps/{d}_{t:04d}.png",
            }
            write_image(split_dir / rel["image"], cv2.cvtColor(truth.rgb[t], cv2.COLOR_RGB2BGR))
            write_image(split_dir / rel["depth"], float16_png(truth.depth_z[t]))
            fg = (truth.inst[t] > 0) & (truth.depth_z[t] > 0)
            write_image(split_dir / rel["mask"], np.where(fg, 255, 0).astype(np.uint8))
            write_image(split_dir / rel["inst"], truth.inst[t].astype(np.uint16))
            flows = {}
            for name, t2 in (("flow_forward", t + 1), ("flow_backward", t - 1)):
                if not 0 <= t2 < T:
                    flows[name] = flows[name + "_mask"] = None
                    continue
                m = projected_motion(
                    scene.model,
                    t,
                    t2,
                    truth.depth_z[t],
                    truth.inst[t],
                    truth.world_from_cam[t],
                    truth.world_from_cam[t2],
                    K,
                )
                flows[name] = {"path": f"{d}/{name}/{d}_{t:04d}.png"}
                flows[name + "_mask"] = {"path": f"{d}/{name}_mask/{d}_{t:04d}.png"}
                write_image(split_dir / flows[name]["path"], _flow_png(m.flow))
                write_image(split_dir / flows[name + "_mask"]["path"], np.where(m.flow_valid, 255, 0).astype(np.uint8))
            traj = None
            if cam == "left":
                traj = {"path": f"{d}/trajectories/{t:06d}.pth"}
                _save_trajectory(split_dir / traj["path"], scene, t, traj_2d_pixel_center)
            records.append(
                {
                    "sequence_name": seq,
                    "frame_number": t,
                    "frame_timestamp": float(timestamps[t]),
                    "image": {"path": rel["image"], "size": [H, W]},
                    "depth": {"path": rel["depth"], "scale_adjustment": 1.0, "mask_path": None},
                    "mask": {"path": rel["mask"], "mass": float(fg.sum())},
                    "viewpoint": _viewpoint(truth.world_from_cam[t], K, W, H),
                    "meta": None,
                    "camera_name": cam,
                    "instance_id_map_path": rel["inst"],
                    **flows,
                    "trajectories": traj,
                }
            )
        (base / "images" / "done.ok").touch()  # present in real downloads; must not be read as a frame
    _append_records(annotation_path(root, split), records)
    return WrittenSequence(seq, split_dir, truths, timestamps)


def _save_trajectory(path: Path, scene, t: int, pixel_center: float) -> None:
    import torch

    tr = scene.tracks
    xyz = tr.xyz[t]
    _, z = geometry.project(
        geometry.transform_points(geometry.invert_rigid(scene.world_from_cam[t]), xyz), scene.K_pix[t]
    )
    traj_2d = np.concatenate([tr.uv[t] + pixel_center, z[:, None]], axis=1)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(
        {
            "traj_2d": torch.from_numpy(traj_2d.astype(np.float32)),
            "traj_3d_world": torch.from_numpy(xyz.astype(np.float32)),
            "verts_inds_vis": torch.from_numpy(tr.visible[t].copy()),
            "instances": torch.from_numpy(tr.instance.astype(np.float32)),
            "img": torch.from_numpy(np.ascontiguousarray(scene.rgb[t])),
        },
        path,
    )


def _append_records(path: Path, records: list[dict]) -> None:
    existing = []
    if path.exists():
        with gzip.open(path, "rt", encoding="utf8") as f:
            existing = json.load(f)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as raw, gzip.GzipFile(fileobj=raw, mode="wb", mtime=0) as f:
        f.write(json.dumps(existing + records).encode("utf8"))
