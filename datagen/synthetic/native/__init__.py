"""Exporters of synthetic scenes into the datasets' native layouts (test fixtures for the converters).

Each module writes one dataset's exact on-disk layout and encodings from a ``SyntheticScene`` whose
ground truth is known, so a converter can be checked against truth instead of against itself.

This package module holds what several writers share: :class:`CameraTruth` (one written camera),
:func:`scene_camera` / :func:`shifted_camera` (a scene's own camera and a rendered stereo partner),
:func:`projected_motion` (the analytic surface motion of every pixel, moved into another frame's
camera) and :func:`write_image` (a checked ``cv2.imwrite``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from datagen import geometry

__all__ = ["CameraTruth", "scene_camera", "shifted_camera", "ProjectedMotion", "projected_motion", "write_image"]


@dataclass
class CameraTruth:
    """What was written for one camera: world_from_cam (T, 4, 4) OpenCV camera-to-world, K_pix (3, 3),
    rgb (T, H, W, 3) uint8, depth_z (T, H, W) float32 (before the dataset's depth encoding), inst
    (T, H, W) uint16 synthetic instance ids."""

    world_from_cam: np.ndarray
    K_pix: np.ndarray
    rgb: np.ndarray
    depth_z: np.ndarray
    inst: np.ndarray


def scene_camera(scene, varying_K_message: str) -> CameraTruth:
    """The scene's own camera (its renders used as they are) with its one K; ``ValueError(varying_K_message)``
    if the scene's K varies over frames."""
    K = np.asarray(scene.K_pix[0], dtype=np.float64)
    if not np.allclose(scene.K_pix, K):
        raise ValueError(varying_K_message)
    return CameraTruth(np.asarray(scene.world_from_cam, np.float64), K, scene.rgb, scene.depth_z, scene.inst)


def shifted_camera(model, cam: CameraTruth, baseline: float) -> CameraTruth:
    """``cam`` moved ``baseline`` metres along its own +x (OpenCV, image right) axis, same K and size,
    rendered from ``model`` (:class:`~datagen.synthetic.SceneModel`) at frames 0..T-1."""
    offset = np.eye(4)
    offset[0, 3] = baseline
    world_from_cam = cam.world_from_cam @ offset
    T, H, W = cam.depth_z.shape
    return CameraTruth(world_from_cam, cam.K_pix, *model.render_video(world_from_cam, cam.K_pix, W, H))


@dataclass
class ProjectedMotion:
    """The analytic motion of the surface seen at each pixel of a source frame (see :func:`projected_motion`).

    points_world (H, W, 3): the surface points at the source time, world; world_from_cam_src (4, 4);
    scene_flow (H, W, 3) float64 allocentric world flow as :meth:`~datagen.synthetic.SceneModel.scene_flow`
    gives it (0 where not ``valid``); valid (H, W): the scene flow is known; points_tgt (H, W, 3): the
    moved points in the target camera; flow (H, W, 2) optical flow (u, v) pixels, 0 where not
    ``flow_valid``; flow_valid (H, W): ``valid``, in front of the target camera and finite."""

    points_world: np.ndarray
    world_from_cam_src: np.ndarray
    scene_flow: np.ndarray
    valid: np.ndarray
    points_tgt: np.ndarray
    flow: np.ndarray
    flow_valid: np.ndarray

    def egocentric_scene_flow(self) -> np.ndarray:
        """(H, W, 3) the point in the target camera at the target time minus the point in the source
        camera at the source time (:func:`datagen.geometry.egocentric_scene_flow`); not masked."""
        p_src = geometry.transform_points(geometry.invert_rigid(self.world_from_cam_src), self.points_world)
        return self.points_tgt - p_src


def projected_motion(
    model,
    t_src: float,
    t_tgt: float,
    depth_z: np.ndarray,
    inst: np.ndarray,
    world_from_cam_src: np.ndarray,
    world_from_cam_tgt: np.ndarray,
    K_pix: np.ndarray,
) -> ProjectedMotion:
    """Motion of frame ``t_src``'s pixels (one camera's depth_z (H, W) and inst (H, W) at world_from_cam_src)
    to frame ``t_tgt``: the analytic scene flow of ``model`` and its projection into the target camera
    world_from_cam_tgt (same K_pix) minus the pixel grid."""
    flow_w, valid = model.scene_flow(t_src, t_tgt, depth_z, inst, world_from_cam_src, K_pix)
    X = geometry.unproject_depth_z(depth_z, K_pix, world_from_cam_src)
    p_tgt = geometry.transform_points(geometry.invert_rigid(world_from_cam_tgt), X + flow_w)
    uv, z = geometry.project(p_tgt, K_pix)
    flow = uv - geometry.pixel_grid(*np.shape(depth_z))
    flow_valid = valid & (z > 0) & np.all(np.isfinite(flow), axis=-1)
    return ProjectedMotion(
        X,
        np.asarray(world_from_cam_src, np.float64),
        flow_w,
        valid,
        p_tgt,
        np.where(flow_valid[..., None], flow, 0.0),
        flow_valid,
    )


def write_image(path: str | Path, img: np.ndarray, params=()) -> None:
    """``cv2.imwrite(path, img, params)`` (img in OpenCV channel order) into a created parent folder;
    OSError if OpenCV reports a failure (it returns False instead of raising)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), img, list(params)):
        raise OSError(f"could not write {path}")
