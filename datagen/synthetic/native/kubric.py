"""Kubric native layouts, written from a synthetic scene (test fixtures of the Kubric converter).

Three layouts (FORMATS.md, "Kubric")::

    raw worker output   <root>/<scene>/rgba_%05d.png, depth_%05d.tiff, segmentation_%05d.png,
                        forward_flow_%05d.png, backward_flow_%05d.png, object_coordinates_%05d.png,
                        normal_%05d.png, data_ranges.json, metadata.json
    GCD Kubric-4D       <root>/data/scn%05d/scn%05d_p0_v{V}.json (metadata of view V) and
                        <root>/data/scn%05d/frames_p0_v{V}/ (the raw worker files of view V)
    CoTracker3 Kubric   <root>/<seq>/frames/%03d.png, <seq>/<seq>.npy (a pickled dict),
                        <seq>/depths/%03d.npy

Encodings (verified against google-research/kubric ``kubric/file_io.py``, ``kubric/core/cameras.py``,
``kubric/utils.py`` and ``challenges/movi/movi_def_worker.py`` with the search tool):

* ``depth_%05d.tiff``: float32 TIFF of the distance along the ray (``PerspectiveCamera.z_to_depth``
  scales z by ``sqrt(1 + r^2 / f^2)`` with r from pixel centres at ``(i + 0.5) / W * sensor_width``);
* ``segmentation_%05d.png``: 8-bit palette PNG, 0 = background, k = ``instances[k - 1]``;
* flow PNGs: ``(flow - min) * 65535 / (max - min)`` cast to uint16 (truncation), min/max over the whole
  video and both channels, stored per name (``forward_flow``, ``backward_flow``) in
  ``data_ranges.json``; two channels padded with a zero third channel; ch0 = d-row, ch1 = d-col
  (FORMATS.md; the channel order is not visible in file_io.py: assumed);
* ``metadata.json``: ``metadata`` (resolution [W, H], frame_rate, num_frames, ...), ``camera``
  (focal_length, sensor_width, field_of_view, positions, quaternions (w, x, y, z), K normalised as in
  ``PerspectiveCamera.intrinsics`` = [[f/sw, 0, -1/2], [0, -f/sh, -1/2], [0, 0, -1]], R), and
  ``instances`` (positions, quaternions, velocities, bboxes_3d, asset_id, ...), camera and objects in
  Blender axes (camera looks down -z, +y up).

Not modelled: Kubric's dome means real depth is always finite; here pixels without surface get
``NO_SURFACE_DEPTH`` (Blender's background value). ``object_coordinates`` and ``normal`` PNGs are
written with zero content (the converter does not read them). Only rigid synthetic objects are
supported (``num_nonrigid = 0``).

CoTracker3 dict (verified in facebookresearch/co-tracker ``cotracker/datasets/kubric_movif_dataset.py``:
``np.load(..., allow_pickle=True).item()``, ``coords`` (N, T, 2), ``visibility`` negated to get
visibility, i.e. it is an occlusion flag); the other keys (``coords_depth``, ``depth``,
``segmentations``, ``camera``) and the depth kind / pixel convention are assumed (FORMATS.md): the
writer offers both depth kinds and both pixel conventions so that the converter's detection is tested.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from datagen import geometry
from datagen.synthetic.native import projected_motion, write_image

__all__ = ["SENSOR_WIDTH_MM", "NO_SURFACE_DEPTH", "camera_metadata", "instances_metadata", "optical_flow",
           "encode_flow", "write_kubric_frames", "write_kubric", "write_gcd", "write_cotracker", "segment_ids"]

SENSOR_WIDTH_MM = 32.0  # MOVi's camera (focal 35 mm, sensor 32 mm)
NO_SURFACE_DEPTH = 1e10


def _quat_pos(world_from_x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    M = np.asarray(world_from_x, np.float64)
    return M[..., :3, 3], geometry.rotmat_to_quat(M[..., :3, :3], order="wxyz")


def camera_metadata(world_from_cam: np.ndarray, K_pix: np.ndarray, width: int, height: int) -> dict:
    """Kubric ``camera`` block for OpenCV cameras world_from_cam (T, 4, 4) with one K_pix (square pixels,
    principal point at the image centre, as Kubric renders)."""
    K = np.asarray(K_pix, np.float64)
    if not (np.isclose(K[0, 0], K[1, 1]) and np.isclose(K[0, 2], width / 2 - 0.5) and np.isclose(K[1, 2], height / 2 - 0.5)):
        raise ValueError("Kubric cameras have square pixels and a centred principal point")
    gl = geometry.opencv_to_opengl_world_from_cam(world_from_cam)
    pos, quat = _quat_pos(gl)
    focal = K[0, 0] * SENSOR_WIDTH_MM / width
    sensor_height = SENSOR_WIDTH_MM / width * height
    Kn = [[focal / SENSOR_WIDTH_MM, 0.0, -0.5], [0.0, -focal / sensor_height, -0.5], [0.0, 0.0, -1.0]]
    return {"focal_length": focal, "sensor_width": SENSOR_WIDTH_MM, "field_of_view": 2 * np.arctan2(SENSOR_WIDTH_MM / 2, focal),
            "positions": pos.tolist(), "quaternions": quat.tolist(), "K": Kn, "R": gl[-1].tolist()}


def instances_metadata(model, frames) -> list[dict]:
    """``instances`` (one per rigid synthetic object, in ``model.rigid_ids`` order) at frame times ``frames``."""
    if model.nonrigid_ids:
        raise ValueError("Kubric fixtures support rigid objects only (num_nonrigid = 0)")
    out = []
    for k in model.rigid_ids:
        P = np.stack([model.instance_pose(k, t) for t in frames])
        pos, quat = _quat_pos(P)
        vel = np.gradient(pos, axis=0) if len(pos) > 1 else np.zeros_like(pos)
        corners = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
        moving = bool(np.abs(P - P[0]).max() > 1e-12)
        out.append({"asset_id": f"synthetic_{k:03d}", "positions": pos.tolist(), "quaternions": quat.tolist(),
                    "velocities": vel.tolist(), "bboxes_3d": [geometry.transform_points(p, corners).tolist() for p in P],
                    "is_dynamic": moving, "mass": 1.0})
    return out


def segment_ids(model, inst: np.ndarray, depth_z: np.ndarray) -> np.ndarray:
    """Kubric segment ids (H, W) uint8: synthetic rigid id k -> its index in ``model.rigid_ids`` + 1,
    static world and no surface -> 0."""
    lut = np.zeros(int(max(model.rigid_ids, default=0)) + 1, np.uint8)
    for i, k in enumerate(model.rigid_ids):
        lut[k] = i + 1
    ids = np.asarray(inst, np.int64)
    return np.where(np.asarray(depth_z) > 0, lut[np.clip(ids, 0, len(lut) - 1)], 0).astype(np.uint8)


def optical_flow(model, t_src: float, t_tgt: float, depth_z: np.ndarray, inst: np.ndarray, world_from_cam_src: np.ndarray,
                 world_from_cam_tgt: np.ndarray, K_pix: np.ndarray) -> np.ndarray:
    """(H, W, 2) float64 Kubric optical flow [d-row, d-col] of frame t_src's pixels to t_tgt: the analytic
    scene flow projected into the target camera (:func:`~datagen.synthetic.native.projected_motion`; 0 where
    it is not known, e.g. where there is no surface)."""
    d = projected_motion(model, t_src, t_tgt, depth_z, inst, world_from_cam_src, world_from_cam_tgt, K_pix).flow
    return np.stack([d[..., 1], d[..., 0]], axis=-1)


def encode_flow(flows: np.ndarray) -> tuple[np.ndarray, dict]:
    """kubric.file_io.write_flow_batch: (T, H, W, 2) float -> uint16 (T, H, W, 2) and {"min", "max"}."""
    flows = np.asarray(flows, np.float64)
    lo, hi = float(flows.min()), float(flows.max())
    if hi <= lo:
        hi = lo + 1.0  # Kubric divides by zero here; a constant flow never occurs in a moving scene
    return ((flows - lo) * 65535 / (hi - lo)).astype(np.uint16), {"min": lo, "max": hi}


def _write_png16_rgb(path: Path, img: np.ndarray) -> None:
    img = np.asarray(img, np.uint16)
    if img.shape[-1] == 2:
        img = np.concatenate([img, np.zeros_like(img[..., :1])], axis=-1)
    write_image(path, img[..., ::-1])  # OpenCV writes BGR: channel 0 of the file is the last here


def _write_palette(path: Path, ids: np.ndarray) -> None:
    im = Image.fromarray(np.asarray(ids, np.uint8), mode="P")
    n = int(ids.max(initial=0)) + 1
    pal = [0, 0, 0] + [int(c) for i in range(1, n) for c in (37 * i % 256, 91 * i % 256, 173 * i % 256)]
    im.putpalette(pal + [0] * (768 - len(pal)))
    im.save(path)


def write_tiff(path: Path, depth_ray: np.ndarray) -> None:
    Image.fromarray(np.asarray(depth_ray, np.float32), mode="F").save(path, format="TIFF")


def write_kubric_frames(model, out_dir: str | Path, world_from_cam: np.ndarray, K_pix: np.ndarray, width: int, height: int,
                        frame_rate: float, frames=None, views=None, metadata_path: str | Path | None = None) -> dict:
    """Write one camera's raw Kubric worker files into ``out_dir`` and its metadata (``metadata.json`` in
    out_dir unless ``metadata_path`` names another file). world_from_cam (T, 4, 4) OpenCV; ``views`` =
    (rgb, depth_z, inst) arrays (T, ...) if already rendered, else rendered with ``model.render``.
    Returns {"rgb", "depth_z", "inst", "forward_flow", "backward_flow", "ranges"} (the truth written)."""
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    world_from_cam = np.asarray(world_from_cam, np.float64)
    T = len(world_from_cam)
    frames = np.arange(T) if frames is None else np.asarray(frames)
    if views is None:
        views = model.render_video(world_from_cam, K_pix, width, height, frames)
    rgb, depth_z, inst = views
    fwd = np.zeros((T, height, width, 2))
    bwd = np.zeros((T, height, width, 2))
    for t in range(T):
        if t + 1 < T:
            fwd[t] = optical_flow(model, frames[t], frames[t + 1], depth_z[t], inst[t], world_from_cam[t], world_from_cam[t + 1], K_pix)
        if t > 0:
            bwd[t] = optical_flow(model, frames[t], frames[t - 1], depth_z[t], inst[t], world_from_cam[t], world_from_cam[t - 1], K_pix)
    fwd16, fr = encode_flow(fwd)
    bwd16, br = encode_flow(bwd)
    zeros3 = np.zeros((height, width, 3), np.uint16)
    for t in range(T):
        rgba = np.concatenate([rgb[t], np.full((height, width, 1), 255, np.uint8)], axis=-1)
        write_image(d / f"rgba_{t:05d}.png", cv2.cvtColor(rgba, cv2.COLOR_RGBA2BGRA))
        r = geometry.depth_z_to_ray(depth_z[t].astype(np.float64), K_pix)
        write_tiff(d / f"depth_{t:05d}.tiff", np.where(depth_z[t] > 0, r, NO_SURFACE_DEPTH).astype(np.float32))
        _write_palette(d / f"segmentation_{t:05d}.png", segment_ids(model, inst[t], depth_z[t]))
        _write_png16_rgb(d / f"forward_flow_{t:05d}.png", fwd16[t])
        _write_png16_rgb(d / f"backward_flow_{t:05d}.png", bwd16[t])
        _write_png16_rgb(d / f"object_coordinates_{t:05d}.png", zeros3)
        _write_png16_rgb(d / f"normal_{t:05d}.png", zeros3)
    ranges = {"forward_flow": fr, "backward_flow": br}
    (d / "data_ranges.json").write_text(json.dumps(ranges, indent=4, sort_keys=True))
    meta = {"flags": {"frame_rate": frame_rate, "resolution": [width, height]},
            "metadata": {"resolution": [width, height], "frame_rate": frame_rate, "step_rate": 240, "num_frames": T,
                         "num_instances": len(model.rigid_ids)},
            "camera": camera_metadata(world_from_cam, K_pix, width, height),
            "instances": instances_metadata(model, frames)}
    Path(metadata_path or d / "metadata.json").write_text(json.dumps(meta, indent=4, sort_keys=True))
    return {"rgb": rgb, "depth_z": depth_z, "inst": inst, "forward_flow": fwd, "backward_flow": bwd, "ranges": ranges}


def write_kubric(scene, root: str | Path, name: str | None = None) -> Path:
    """Raw Kubric worker output of ``scene`` (:class:`~datagen.synthetic.SyntheticScene`, rigid objects only)
    in ``<root>/<name>/``; returns the folder."""
    d = Path(root) / (name or scene.name)
    T, H, W = scene.depth_z.shape
    write_kubric_frames(scene.model, d, scene.world_from_cam, scene.K_pix[0], W, H, float(scene.model.fps),
                        views=(scene.rgb, scene.depth_z, scene.inst))
    return d


def gcd_cameras(model, num_views: int) -> np.ndarray:
    """(V, 4, 4) static OpenCV cameras: the default trajectory's first camera and the others, spread
    along the default trajectory (so that all look at the objects)."""
    traj = model.default_trajectory()
    T = len(traj)
    idx = np.linspace(0, T - 1, num_views).round().astype(int)
    return traj[idx]


def write_gcd(model, root: str | Path, scene_index: int, num_views: int, width: int, height: int, num_frames: int,
              cameras: np.ndarray | None = None) -> tuple[Path, dict]:
    """GCD Kubric-4D layout of ``model`` with ``num_views`` static cameras (default :func:`gcd_cameras`);
    K = ``model.default_K``. Returns (scene folder, {view: truth dict of :func:`write_kubric_frames`})."""
    scn = f"scn{scene_index:05d}"
    d = Path(root) / "data" / scn
    cameras = gcd_cameras(model, num_views) if cameras is None else np.asarray(cameras)
    K = model.default_K(width, height)
    truth = {}
    for v in range(num_views):
        traj = np.broadcast_to(cameras[v], (num_frames, 4, 4)).copy()
        truth[v] = write_kubric_frames(model, d / f"frames_p0_v{v}", traj, K, width, height, float(model.fps),
                                       metadata_path=d / f"{scn}_p0_v{v}.json")
        truth[v]["world_from_cam"] = traj
        truth[v]["K"] = K
    return d, truth


def write_cotracker(scene, root: str | Path, name: str | None = None, depth_kind: str = "ray", pixel_offset: float = 0.5,
                    depth_files: bool = True, with_rank: bool = False) -> Path:
    """CoTracker3 Kubric layout of ``scene`` in ``<root>/<name>/``: frames/%03d.png, <name>.npy (pickled
    dict via ``np.save`` of a 0-d object array, as ``np.load(allow_pickle=True).item()`` expects) and
    depths/%03d.npy. ``depth_kind`` 'ray' or 'z' for ``coords_depth``, ``depth`` and depths/;
    ``pixel_offset`` added to OpenCV uv to give ``coords`` (0.5 = raster convention)."""
    name = name or scene.name
    d = Path(root) / name
    (d / "frames").mkdir(parents=True, exist_ok=True)
    T, H, W = scene.depth_z.shape
    K = scene.K_pix[0]
    depth = []
    for t in range(T):
        write_image(d / "frames" / f"{t:03d}.png", cv2.cvtColor(scene.rgb[t], cv2.COLOR_RGB2BGR))
        z = scene.depth_z[t].astype(np.float64)
        dm = geometry.depth_z_to_ray(z, K) if depth_kind == "ray" else z
        depth.append(np.where(z > 0, dm, NO_SURFACE_DEPTH).astype(np.float32))
    depth = np.stack(depth)[..., None]
    if depth_files:
        (d / "depths").mkdir(exist_ok=True)
        for t in range(T):
            np.save(d / "depths" / f"{t:03d}.npy", depth[t, ..., 0])
    tr = scene.tracks
    cam_pts = np.stack([geometry.transform_points(geometry.invert_rigid(scene.world_from_cam[t]), tr.xyz[t]) for t in range(T)])
    cd = np.linalg.norm(cam_pts, axis=-1) if depth_kind == "ray" else cam_pts[..., 2]
    cd = np.where(tr.valid, cd, 0.0)
    uv, _ = zip(*[geometry.project(cam_pts[t], K) for t in range(T)])
    coords = np.where(tr.valid[..., None], np.stack(uv) + pixel_offset, 0.0)
    seg = np.stack([segment_ids(scene.model, scene.inst[t], scene.depth_z[t]) for t in range(T)])[..., None]
    cam = camera_metadata(scene.world_from_cam, K, W, H)
    annot = {"coords": np.transpose(coords, (1, 0, 2)).astype(np.float32),
             "visibility": np.transpose(~np.asarray(tr.visible, bool)),  # an OCCLUSION flag, as released
             "coords_depth": np.transpose(cd).astype(np.float32),
             "depth": depth, "segmentations": seg,
             "camera": {"positions": np.asarray(cam["positions"], np.float32), "quaternions": np.asarray(cam["quaternions"], np.float32),
                        "focal_length": float(cam["focal_length"]), "sensor_width": float(cam["sensor_width"])}}
    np.save(d / f"{name}.npy", np.array(annot, dtype=object), allow_pickle=True)  # a 0-d object array: .item() is the dict
    if with_rank:
        w2c = geometry.invert_rigid(scene.world_from_cam)[:, :3, :]
        np.savez(d / f"{name}_with_rank.npz", shared_intrinsics=K.astype(np.float32), extrinsics=w2c.astype(np.float32),
                 ranking=np.zeros((T, T), np.float32))
    return d
