"""Virtual KITTI 2 native layout, written from a synthetic scene (test fixture of the VKITTI2 converter).

Layout and encodings (FORMATS.md "Virtual KITTI 2"; the VKITTI2 README as quoted by public loaders;
the loaders named in ``docs/datasets.md``)::

    <root>/SceneXX/<variation>/
        intrinsic.txt   frame cameraID K[0,0] K[1,1] K[0,2] K[1,2]
        extrinsic.txt   frame cameraID r1,1 r1,2 r1,3 t1 r2,1 ... t3 0 0 0 1   (row-major world-to-camera)
        pose.txt        frame cameraID trackID alpha width height length world_space_X/Y/Z
                        rotation_world_space_y/x/z camera_space_X/Y/Z rotation_camera_space_y/x/z
        bbox.txt        frame cameraID trackID left right top bottom number_pixels truncation_ratio
                        occupancy_ratio isMoving
        info.txt        trackID label model color
        colors.txt      Category r g b
        frames/rgb/Camera_{0,1}/rgb_%05d.jpg
        frames/depth/Camera_{0,1}/depth_%05d.png                    uint16 centimetres, 65535 = sky
        frames/classSegmentation/Camera_{0,1}/classgt_%05d.png      RGB class colours (colors.txt)
        frames/instanceSegmentation/Camera_{0,1}/instancegt_%05d.png  8-bit palette, index = trackID + 1
        frames/forwardFlow/Camera_{0,1}/flow_%05d.png               t -> t+1 (frames 0..T-2)
        frames/backwardFlow/Camera_{0,1}/backwardFlow_%05d.png      t -> t-1 (frames 1..T-1)
        frames/forwardSceneFlow/Camera_{0,1}/sceneFlow_%05d.png     t -> t+1
        frames/backwardSceneFlow/Camera_{0,1}/backwardSceneFlow_%05d.png  t -> t-1

Optical flow PNG: 16-bit, OpenCV BGR order; B = 0 invalid (65535 written where valid, unverified);
R, G = round((flow / [W-1, H-1] + 1) * 65535 / 2). Scene flow PNG: 16-bit, x in R, y in G, z in B,
value = round((sf / 10 m + 1) * 65535 / 2), clipped to +-10 m, no invalid marker (0 written where the
flow is unknown, i.e. sky). The scene flow written here is the *egocentric* one: the point in camera(t')
coordinates at t' minus the point in camera(t) coordinates at t (what public loaders assume; inferred).

Objects: the synthetic rigid instance k becomes trackID k - 1 (palette index k). Its world_from_object
(the synthetic object frame) is written as ``world_space_X/Y/Z`` plus Euler angles with
R = Ry(rotation_y) Rx(rotation_x) Rz(rotation_z), and likewise in camera space (cam_from_object). Rows
exist only for (frame, camera) pairs where the object has at least one pixel (as in KITTI-style labels;
unverified for VKITTI2). Camera_1 is Camera_0 moved ``baseline`` metres along its +x (image right) axis.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from datagen import geometry
from datagen.synthetic.native import CameraTruth, projected_motion, scene_camera, shifted_camera, write_image

__all__ = [
    "BASELINE_M",
    "CameraTruth",
    "WrittenVariation",
    "write_vkitti2",
    "rotmat_to_euler_yxz",
    "encode_optical_flow",
    "encode_scene_flow",
    "CLASS_COLOURS",
]

BASELINE_M = 0.532725
SCENE_FLOW_RANGE_M = 10.0
#: A few rows of colors.txt (the README quotes 15 classes).
CLASS_COLOURS = {"Terrain": (210, 0, 200), "Sky": (90, 200, 255), "Car": (255, 127, 80)}

INTRINSIC_HEADER = "frame cameraID K[0,0] K[1,1] K[0,2] K[1,2]"
EXTRINSIC_HEADER = "frame cameraID r1,1 r1,2 r1,3 t1 r2,1 r2,2 r2,3 t2 r3,1 r3,2 r3,3 t3 0 0 0 1"
POSE_HEADER = (
    "frame cameraID trackID alpha width height length world_space_X world_space_Y world_space_Z "
    "rotation_world_space_y rotation_world_space_x rotation_world_space_z camera_space_X camera_space_Y "
    "camera_space_Z rotation_camera_space_y rotation_camera_space_x rotation_camera_space_z"
)
BBOX_HEADER = "frame cameraID trackID left right top bottom number_pixels truncation_ratio occupancy_ratio isMoving"


@dataclass
class WrittenVariation:
    """What was written for one variation; ``cameras`` [Camera_0, Camera_1]: :class:`CameraTruth` (depth_z
    before the centimetre encoding, inst = synthetic id = palette index = trackID + 1)."""

    dir: Path
    cameras: list[CameraTruth]
    instance_poses: dict[int, np.ndarray]  # synthetic id -> (T, 4, 4) world_from_object


def rotmat_to_euler_yxz(R: np.ndarray) -> tuple[float, float, float]:
    """(y, x, z) angles with R = Ry(y) Rx(x) Rz(z). From the product: R[1,2] = -sin x,
    R[0,2] = sin y cos x, R[2,2] = cos y cos x, R[1,0] = cos x sin z, R[1,1] = cos x cos z."""
    R = np.asarray(R, dtype=np.float64)
    x = float(np.arcsin(np.clip(-R[1, 2], -1.0, 1.0)))
    y = float(np.arctan2(R[0, 2], R[2, 2]))
    z = float(np.arctan2(R[1, 0], R[1, 1]))
    return y, x, z


def encode_optical_flow(flow: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(H, W, 2) pixels + (H, W) bool -> (H, W, 3) uint16 in OpenCV BGR channel order."""
    H, W = valid.shape
    norm = (np.asarray(flow, np.float64) / np.array([W - 1, H - 1]) + 1.0) * 65535.0 / 2.0
    norm = np.clip(np.rint(norm), 0, 65535).astype(np.uint16)
    bgr = np.zeros((H, W, 3), np.uint16)
    bgr[..., 2] = norm[..., 0]  # R = x
    bgr[..., 1] = norm[..., 1]  # G = y
    bgr[..., 0] = np.where(valid, 65535, 0)
    bgr[~valid, 1:] = 0
    return bgr


def encode_scene_flow(sf: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(H, W, 3) metres (x, y, z) -> (H, W, 3) uint16 in OpenCV BGR order (x in R, y in G, z in B)."""
    v = (np.clip(np.asarray(sf, np.float64) / SCENE_FLOW_RANGE_M, -1.0, 1.0) + 1.0) * 65535.0 / 2.0
    v = np.where(valid[..., None], np.rint(v), 0).astype(np.uint16)
    return np.ascontiguousarray(v[..., ::-1])


def _palette_png(path: Path, idx: np.ndarray) -> None:
    if idx.max(initial=0) > 255:
        raise ValueError("instanceSegmentation palette PNGs hold at most 255 tracks")
    im = Image.fromarray(idx.astype(np.uint8), mode="P")
    pal = np.zeros((256, 3), np.uint8)
    rng = np.random.default_rng(0)
    pal[1:] = rng.integers(0, 256, size=(255, 3))
    im.putpalette(pal.reshape(-1).tolist())
    path.parent.mkdir(parents=True, exist_ok=True)
    im.save(path)


def _depth_png(depth_z: np.ndarray) -> np.ndarray:
    cm = np.rint(np.asarray(depth_z, np.float64) * 100.0)
    return np.where(depth_z > 0, np.clip(cm, 1, 65534), 65535).astype(np.uint16)


def write_vkitti2(
    scene, root: str | Path, scene_id: str = "Scene01", variation: str = "clone", baseline: float = BASELINE_M
) -> WrittenVariation:
    """Write one synthetic video (rigid objects only) as ``root/scene_id/variation`` with both cameras.

    Camera_0 is the scene's own camera (its renders are used as they are); Camera_1 is rendered from
    ``scene.model`` ``baseline`` metres to the right. Returns what was written, for tests."""
    model = scene.model
    if model.nonrigid_ids:
        raise ValueError("VKITTI2 fixtures hold rigid objects only (num_nonrigid=0)")
    d = Path(root) / scene_id / variation
    T = scene.depth_z.shape[0]
    cam0 = scene_camera(scene, "the fixture writes one K per camera; the scene's K varies")
    K = cam0.K_pix
    cams = [cam0, shifted_camera(model, cam0, baseline)]
    poses = {k: np.stack([model.instance_pose(k, t) for t in range(T)]) for k in model.rigid_ids}
    dims = {
        k: np.ptp(model.vertices(k, 0) @ poses[k][0][:3, :3], axis=0) for k in model.rigid_ids
    }  # object-frame extents

    intr, extr, pose_rows, bbox_rows = [INTRINSIC_HEADER], [EXTRINSIC_HEADER], [POSE_HEADER], [BBOX_HEADER]
    for t in range(T):
        for c, cam in enumerate(cams):
            intr.append(f"{t} {c} {K[0, 0]:.17g} {K[1, 1]:.17g} {K[0, 2]:.17g} {K[1, 2]:.17g}")
            cam_from_world = geometry.invert_rigid(cam.world_from_cam[t])
            extr.append(f"{t} {c} " + " ".join(f"{v:.17g}" for v in cam_from_world.reshape(-1)))
            for k in model.rigid_ids:
                n_pix = int(((cam.inst[t] == k) & (cam.depth_z[t] > 0)).sum())
                if n_pix == 0:
                    continue
                wfo = poses[k][t]
                cfo = cam_from_world @ wfo
                wy, wx, wz = rotmat_to_euler_yxz(wfo[:3, :3])
                cy, cx, cz = rotmat_to_euler_yxz(cfo[:3, :3])
                alpha = cy - np.arctan2(cfo[0, 3], cfo[2, 3])
                length, height, width = dims[k]
                vals = [alpha, width, height, length, *wfo[:3, 3], wy, wx, wz, *cfo[:3, 3], cy, cx, cz]
                pose_rows.append(f"{t} {c} {k - 1} " + " ".join(f"{v:.17g}" for v in vals))
                rows, cols = np.nonzero(cam.inst[t] == k)
                t2 = t + 1 if t + 1 < T else t - 1
                moving = bool(np.abs(poses[k][t2] - wfo).max() > 1e-12) if T > 1 else False
                bbox_rows.append(
                    f"{t} {c} {k - 1} {cols.min()} {cols.max()} {rows.min()} {rows.max()} {n_pix} 0 1 "
                    f"{'True' if moving else 'False'}"
                )
            _write_frame(d, model, cam, c, t, T)
    d.mkdir(parents=True, exist_ok=True)
    for name, lines in (("intrinsic", intr), ("extrinsic", extr), ("pose", pose_rows), ("bbox", bbox_rows)):
        (d / f"{name}.txt").write_text("\n".join(lines) + "\n")
    (d / "info.txt").write_text(
        "trackID label model color\n" + "".join(f"{k - 1} Car Sedan4Door Red\n" for k in model.rigid_ids)
    )
    (d / "colors.txt").write_text(
        "Category r g b\n" + "".join(f"{n} {r} {g} {b}\n" for n, (r, g, b) in CLASS_COLOURS.items())
    )
    return WrittenVariation(d, cams, poses)


def _write_frame(d: Path, model, cam: CameraTruth, c: int, t: int, T: int) -> None:
    f = d / "frames"
    cdir = f"Camera_{c}"
    write_image(
        f / "rgb" / cdir / f"rgb_{t:05d}.jpg",
        cv2.cvtColor(cam.rgb[t], cv2.COLOR_RGB2BGR),
        [cv2.IMWRITE_JPEG_QUALITY, 95],
    )
    write_image(f / "depth" / cdir / f"depth_{t:05d}.png", _depth_png(cam.depth_z[t]))
    cls = np.zeros(cam.depth_z[t].shape + (3,), np.uint8)
    cls[:] = CLASS_COLOURS["Terrain"]
    cls[cam.inst[t] > 0] = CLASS_COLOURS["Car"]
    cls[cam.depth_z[t] <= 0] = CLASS_COLOURS["Sky"]
    write_image(f / "classSegmentation" / cdir / f"classgt_{t:05d}.png", cv2.cvtColor(cls, cv2.COLOR_RGB2BGR))
    _palette_png(
        f / "instanceSegmentation" / cdir / f"instancegt_{t:05d}.png", np.where(cam.depth_z[t] > 0, cam.inst[t], 0)
    )
    for t2, of_dir, of_name, sf_dir, sf_name in (
        (t + 1, "forwardFlow", "flow", "forwardSceneFlow", "sceneFlow"),
        (t - 1, "backwardFlow", "backwardFlow", "backwardSceneFlow", "backwardSceneFlow"),
    ):
        if not 0 <= t2 < T:
            continue
        m = projected_motion(
            model, t, t2, cam.depth_z[t], cam.inst[t], cam.world_from_cam[t], cam.world_from_cam[t2], cam.K_pix
        )
        ego = np.where(m.valid[..., None], m.egocentric_scene_flow(), 0.0)
        write_image(f / of_dir / cdir / f"{of_name}_{t:05d}.png", encode_optical_flow(m.flow, m.flow_valid))
        write_image(f / sf_dir / cdir / f"{sf_name}_{t:05d}.png", encode_scene_flow(ego, m.valid))
