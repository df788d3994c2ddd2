"""ParallelDomain-4D native layout (GCD's release, TRI's DGP scene format), written from a synthetic scene
(test fixture of the ParallelDomain-4D converter; sources in datagen/converters/paralleldomain4d.py)::

    <root>/scene_%06d/scene_<hash>.json          DGP Scene: ``data`` = camera datums (+ one lidar datum, skipped)
                      calibration/<hash>.json    names (cameras + "velodyne"), intrinsics {fx, fy, cx, cy, skew, ...},
                                                 extrinsics
                      rgb/<camera>/%018d.png     RGBA PNG
                      depth/<camera>/%018d.npz   ``data``: float32 planar depth (m); no surface = SKY_DEPTH
                      ontology/<hash>.json       placeholder (not read)

Frame t of the synthetic video is file number ``t * 10 + 5``. Camera ``camera0`` is the scene's own camera;
further cameras are rendered from the same model, offset along the camera's x axis (a rig, fixed to the
moving "ego"); their calibration extrinsics are camera-to-ego with ego = camera0.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from datagen import geometry
from datagen.synthetic.native import CameraTruth, scene_camera, shifted_camera, write_image

__all__ = ["SKY_DEPTH", "frame_number", "write_paralleldomain4d"]

#: Depth written where the synthetic scene has no surface (the release's sky holds such huge values).
SKY_DEPTH = 1.0e5


def frame_number(t: int) -> int:
    """File number of synthetic frame ``t`` (GCD reads ``t * 10 + 5``)."""
    return t * 10 + 5


def _pose_dict(M: np.ndarray) -> dict:
    q = geometry.rotmat_to_quat(M[:3, :3], order="xyzw")
    return {
        "translation": {"x": float(M[0, 3]), "y": float(M[1, 3]), "z": float(M[2, 3])},
        "rotation": {"qw": float(q[3]), "qx": float(q[0]), "qy": float(q[1]), "qz": float(q[2])},
    }


def write_paralleldomain4d(
    scene,
    root: str | Path,
    index: int = 0,
    num_cameras: int = 2,
    baseline: float = 0.6,
    drop: tuple[tuple[int, int], ...] = (),
) -> dict:
    """Write ``<root>/scene_%06d/`` from a :class:`~datagen.synthetic.SyntheticScene`; ``drop`` lists
    (camera index, frame t) whose rgb file is not written (the scene JSON still lists them). Returns
    ``{"dir", "cameras": {name: CameraTruth}}`` (depth_z: 0 where no surface)."""
    d = Path(root) / f"scene_{index:06d}"
    cam0 = scene_camera(scene, "ParallelDomain-4D fixture: needs one constant K")
    truths: dict[str, CameraTruth] = {"camera0": cam0}
    for k in range(1, num_cameras):
        truths[f"camera{k}"] = shifted_camera(scene.model, cam0, baseline * k)
    names = list(truths)
    W, H = cam0.depth_z.shape[2], cam0.depth_z.shape[1]
    K = cam0.K_pix
    intr = {
        "fx": float(K[0, 0]),
        "fy": float(K[1, 1]),
        "cx": float(K[0, 2]),
        "cy": float(K[1, 2]),
        "skew": 0.0,
        "k1": 0.0,
        "k2": 0.0,
        "p1": 0.0,
        "p2": 0.0,
        "fisheye": 0,
    }
    ego_from_world = geometry.invert_rigid(cam0.world_from_cam[0])
    lidar = {"fx": 0.0, "fy": 0.0, "cx": 0.0, "cy": 0.0, "skew": 0.0}  # the lidar has no pinhole model
    calib = {
        "names": names + ["velodyne"],
        "intrinsics": [intr] * len(names) + [lidar],
        "extrinsics": [_pose_dict(ego_from_world @ truths[n].world_from_cam[0]) for n in names]
        + [_pose_dict(np.eye(4))],
    }
    (d / "calibration").mkdir(parents=True, exist_ok=True)
    (d / "calibration" / "7c1e9a.json").write_text(json.dumps(calib))
    (d / "ontology").mkdir(exist_ok=True)
    (d / "ontology" / "3fa0b2.json").write_text(json.dumps({"items": []}))
    data = [
        {
            "id": {"name": "lidar", "index": "0"},
            "key": "lidar0",
            "datum": {"point_cloud": {"filename": "point_cloud/lidar/000000000000000005.npz", "annotations": {}}},
        }
    ]
    T = cam0.depth_z.shape[0]
    for k, name in enumerate(names):
        cam = truths[name]
        for t in range(T):
            num = frame_number(t)
            rgb_rel, depth_rel = f"rgb/{name}/{num:018d}.png", f"depth/{name}/{num:018d}.npz"
            if (k, t) not in drop:
                bgr = cv2.cvtColor(cam.rgb[t], cv2.COLOR_RGB2BGR)
                rgba = np.concatenate([bgr, np.full((H, W, 1), 255, np.uint8)], -1)
                write_image(d / rgb_rel, rgba)
            z = np.where(cam.depth_z[t] > 0, cam.depth_z[t], SKY_DEPTH).astype(np.float32)
            (d / depth_rel).parent.mkdir(parents=True, exist_ok=True)
            np.savez_compressed(d / depth_rel, data=z)
            data.append(
                {
                    "id": {"name": name, "index": str(t)},
                    "key": f"{name}_{num}",
                    "datum": {
                        "image": {
                            "filename": rgb_rel,
                            "height": H,
                            "width": W,
                            "channels": 4,
                            "annotations": {"2": f"semantic_segmentation_2d/{name}/{num:018d}.png", "6": depth_rel},
                            "pose": _pose_dict(cam.world_from_cam[t]),
                        }
                    },
                }
            )
    (d / "scene_6e42c0.json").write_text(json.dumps({"name": d.name, "data": data}))
    return {"dir": d, "cameras": truths}
