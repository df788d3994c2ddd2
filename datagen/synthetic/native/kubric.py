"""Kubric native layouts, written from a synthetic scene (test fixtures of the Kubric converter).

Three layouts (FORMATS.md, "Kubric")::

    raw worker output   <root>/<scene>/rgba_%05d.png, depth_%05d.tiff, segmentation_%05d.png,
                        forward_flow_%05d.png, backward_flow_%05d.png, object_coordinates_%05d.png,
                        normal_%05d.png, data_ranges.json, metadata.json
    GCD Kubric-4D       <root>/data/scn%05d/scn%05d_p0_v{V}.json (metadata of view V: top-level ``scene``,
                        ``camera``, ``instances``, ...) and <root>/data/scn%05d/frames_p0_v{V}/ (the raw
                        worker files of view V, without backward flow and without metadata.json)
    CoTracker3 Kubric   <root>/<seq>/frames/%03d.png, <seq>/<seq>.npy (a pickled dict),
                        <seq>/depths/%03d.npy

Encodings (verified against google-research/kubric ``kubric/file_io.py``, ``kubric/core/cameras.py``,
``kubric/utils.py``, ``challenges/movi/movi_def_worker.py`` and ``challenges/movi/movi_f.py`` with the
search tool):

* ``depth_%05d.tiff``: float32 TIFF of the distance along the ray (``PerspectiveCamera.z_to_depth``
  scales z by ``sqrt(1 + r^2 / f^2)`` with r from pixel centres at ``(i + 0.5) / W * sensor_width``);
* ``segmentation_%05d.png``: 8-bit palette PNG, 0 = background, k = ``instances[k - 1]``;
* flow PNGs: ``(flow - min) * 65535 / (max - min)`` cast to uint16 (truncation, ``file_io.write_flow_batch``),
  min/max over the whole video and both channels, stored per name (``forward_flow``, ``backward_flow``)
  in ``data_ranges.json``; two channels padded with a zero third channel (``file_io.write_png``);
  ch0 = d-row, ch1 = d-col (``movi_f.py`` ``_DESCRIPTION``: "forward_flow ... in the form (delta_row,
  delta_column)", read back as ``read_png(...)[..., :2]`` in ``load_scene_directory``);
* ``metadata.json``: ``metadata`` (``utils.get_scene_metadata``: resolution [W, H], frame_rate,
  num_frames, ...), ``camera`` (``utils.get_camera_info``: focal_length, sensor_width, field_of_view,
  positions, quaternions (w, x, y, z), K normalised as in ``PerspectiveCamera.intrinsics`` =
  [[f/sw, 0, -1/2], [0, -f/sh, -1/2], [0, 0, -1]], R), and ``instances`` (positions, quaternions,
  velocities, bboxes_3d, asset_id, ...), camera and objects in Blender axes (camera looks down -z, +y up).

GCD Kubric-4D (verified in basilevh/gcd ``data-gen/``): ``export_kub_mv.py`` ``main.do_scene`` writes
``frames_p{P}_v{V}/`` with ``kubric_sim.MyKubricSimulatorRenderer.write_all_data`` (Kubric's
``write_image_dict``; layers rgba, forward_flow, normal, segmentation, depth, object_coordinates, and
backward_flow only with ``save_bkfw``, default 0) and then ``{scn}_p{P}_v{V}.json`` with ``kb.write_json``
of ``kubric_sim.get_metadata``: ``scene`` = ``kb.get_scene_metadata`` (the block raw Kubric calls
``metadata``), ``camera`` = ``kb.get_camera_info``, ``instances`` = ``kb.get_instance_info`` of all
foreground assets (segment k = instances[k - 1], ``render_frames`` comment), ``collisions`` (view 0
only), ``dome``, ``random_seed``. ``convert_pcl_kubric.py`` ``get_kubric_camera_matrices_torch`` reads
``scene.num_frames``, ``scene.resolution`` as (W, H), per-frame ``camera.quaternions`` (pyquaternion,
w first) and ``camera.positions``, and one ``camera.K``, taking ``np.abs(K)`` (the stored K carries
Kubric's signs) scaled by (W, H). GCD's vendored ``kubric/file_io.write_palette_png`` passes
(width, height) correctly, so non-square segmentations are well formed. The mp4 previews
(``{scn}_p0_v{V}_rgb.mp4`` ...) are written here as placeholders (the converter ignores them).

Not modelled: Kubric's dome means real depth is always finite; here pixels without surface get
``NO_SURFACE_DEPTH`` (Blender's background value) in the float maps. ``object_coordinates`` and
``normal`` PNGs are written with zero content (the converter does not read them). Only rigid synthetic
objects are supported (``num_nonrigid = 0``).

CoTracker3 dict (facebookresearch/co-tracker ``cotracker/datasets/kubric_movif_dataset.py``:
``np.load(..., allow_pickle=True).item()``, ``coords`` (N, T, 2), ``visibility`` negated to get
visibility, i.e. it is an occlusion flag). The three depth sources have different kinds, written as
the sources settle them:

* ``depths/%03d.npy``: planar z. The releaser, co-tracker issue #153: "in the original kubric data,
  they exported depth to the principal center and I wanted the depth to camera plane (z value)"; the
  issue's example reads 44.60 from ``depths/000.npy`` against ``coords_depth`` 49.96 at the same track;
* ``coords_depth``: distance to the camera centre (ray distance), as Kubric's point-tracking code
  computes it (google-research/kubric ``challenges/point_tracking/dataset.py`` ``reproject``: "Compute
  depths by taking the distance between the points and the camera center");
* the dict's ``depth``: Kubric MOVi's uint16 encoding of the ray distance, with
  ``metadata.depth_range`` = [min, max] (``movi_f.py`` ``load_scene_directory``: ``depth_min, depth_max
  = np.min, np.max`` of the TIFFs, ``convert_float_to_uint16`` = ``round((d - min) / (max - min) * 65535)``;
  ``_DESCRIPTION``: "Distance of each pixel from the center of the camera ... depth = sample["depth"] /
  65535 * (maxv - minv) + minv"; decoded the same way in ``point_tracking/dataset.py`` ``track_points``).
  Where the synthetic scene has no surface the writer puts a finite "dome" at ``dome_depth`` (Kubric's
  dome is everywhere), so that the range stays tight; a converter run with ``--max-depth`` below it
  marks those pixels as sky.

``coords`` are raster pixels (centre of pixel i at i + 0.5): ``point_tracking/dataset.py``
``estimate_occlusion_by_depth_and_segment`` ("need to convert from raster to pixel coordinates x = x -
0.5") and ``unproject`` ("Need to convert from pixel to raster coordinate. (coord + 0.5)"). Assumed
(not in a public source): where the dict keeps ``depth_range`` (``metadata``, as MOVi's tfds records
do), the ``camera`` keys beyond positions / quaternions / focal_length / sensor_width, and that the
frames/ and depths/ files are numbered like ``%03d``. The writer can also write z in ``coords_depth`` and
OpenCV pixels in ``coords`` so that the converter's detection is tested.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from datagen import geometry
from datagen.synthetic.native import projected_motion, write_image

__all__ = [
    "SENSOR_WIDTH_MM",
    "NO_SURFACE_DEPTH",
    "camera_metadata",
    "instances_metadata",
    "optical_flow",
    "encode_flow",
    "write_kubric_frames",
    "write_kubric",
    "write_gcd",
    "write_cotracker",
    "segment_ids",
]

SENSOR_WIDTH_MM = 32.0  # MOVi's camera (focal 35 mm, sensor 32 mm)
NO_SURFACE_DEPTH = 1e10


def _quat_pos(world_from_x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    M = np.asarray(world_from_x, np.float64)
    return M[..., :3, 3], geometry.rotmat_to_quat(M[..., :3, :3], order="wxyz")


def camera_metadata(world_from_cam: np.ndarray, K_pix: np.ndarray, width: int, height: int) -> dict:
    """Kubric ``camera`` block for OpenCV cameras world_from_cam (T, 4, 4) with one K_pix (square pixels,
    principal point at the image centre, as Kubric renders)."""
    K = np.asarray(K_pix, np.float64)
    if not (
        np.isclose(K[0, 0], K[1, 1]) and np.isclose(K[0, 2], width / 2 - 0.5) and np.isclose(K[1, 2], height / 2 - 0.5)
    ):
        raise ValueError("Kubric cameras have square pixels and a centred principal point")
    gl = geometry.opencv_to_opengl_world_from_cam(world_from_cam)
    pos, quat = _quat_pos(gl)
    focal = K[0, 0] * SENSOR_WIDTH_MM / width
    sensor_height = SENSOR_WIDTH_MM / width * height
    Kn = [[focal / SENSOR_WIDTH_MM, 0.0, -0.5], [0.0, -focal / sensor_height, -0.5], [0.0, 0.0, -1.0]]
    return {
        "focal_length": focal,
        "sensor_width": SENSOR_WIDTH_MM,
        "field_of_view": 2 * np.arctan2(SENSOR_WIDTH_MM / 2, focal),
        "positions": pos.tolist(),
        "quaternions": quat.tolist(),
        "K": Kn,
        "R": gl[-1].tolist(),
    }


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
        out.append(
            {
                "asset_id": f"synthetic_{k:03d}",
                "positions": pos.tolist(),
                "quaternions": quat.tolist(),
                "velocities": vel.tolist(),
                "bboxes_3d": [geometry.transform_points(p, corners).tolist() for p in P],
                "is_dynamic": moving,
                "mass": 1.0,
            }
        )
    return out


def segment_ids(model, inst: np.ndarray, depth_z: np.ndarray) -> np.ndarray:
    """Kubric segment ids (H, W) uint8: synthetic rigid id k -> its index in ``model.rigid_ids`` + 1,
    static world and no surface -> 0."""
    lut = np.zeros(int(max(model.rigid_ids, default=0)) + 1, np.uint8)
    for i, k in enumerate(model.rigid_ids):
        lut[k] = i + 1
    ids = np.asarray(inst, np.int64)
    return np.where(np.asarray(depth_z) > 0, lut[np.clip(ids, 0, len(lut) - 1)], 0).astype(np.uint8)


def optical_flow(
    model,
    t_src: float,
    t_tgt: float,
    depth_z: np.ndarray,
    inst: np.ndarray,
    world_from_cam_src: np.ndarray,
    world_from_cam_tgt: np.ndarray,
    K_pix: np.ndarray,
) -> np.ndarray:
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


def write_kubric_frames(
    model,
    out_dir: str | Path,
    world_from_cam: np.ndarray,
    K_pix: np.ndarray,
    width: int,
    height: int,
    frame_rate: float,
    frames=None,
    views=None,
    metadata_path: str | Path | None = None,
    layout: str = "raw",
    view: int = 0,
) -> dict:
    """Write one camera's raw Kubric worker files into ``out_dir`` and its metadata (``metadata.json`` in
    out_dir unless ``metadata_path`` names another file). world_from_cam (T, 4, 4) OpenCV; ``views`` =
    (rgb, depth_z, inst) arrays (T, ...) if already rendered, else rendered with ``model.render``.

    ``layout`` 'raw': MOVi worker output (``metadata`` block, backward flow written); 'gcd': GCD
    Kubric-4D's per-view JSON (``scene`` block, ``collisions`` on view 0 only, ``dome``, ``random_seed``;
    no backward flow, GCD's ``save_bkfw`` default). Returns {"rgb", "depth_z", "inst", "forward_flow",
    "backward_flow", "ranges"} (the truth written)."""
    if layout not in ("raw", "gcd"):
        raise ValueError(f"layout must be 'raw' or 'gcd', got {layout!r}")
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    world_from_cam = np.asarray(world_from_cam, np.float64)
    T = len(world_from_cam)
    frames = np.arange(T) if frames is None else np.asarray(frames)
    if views is None:
        views = model.render_video(world_from_cam, K_pix, width, height, frames)
    rgb, depth_z, inst = views
    with_bwd = layout == "raw"
    fwd = np.zeros((T, height, width, 2))
    bwd = np.zeros((T, height, width, 2))
    for t in range(T):
        if t + 1 < T:
            fwd[t] = optical_flow(
                model, frames[t], frames[t + 1], depth_z[t], inst[t], world_from_cam[t], world_from_cam[t + 1], K_pix
            )
        if t > 0 and with_bwd:
            bwd[t] = optical_flow(
                model, frames[t], frames[t - 1], depth_z[t], inst[t], world_from_cam[t], world_from_cam[t - 1], K_pix
            )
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
        if with_bwd:
            _write_png16_rgb(d / f"backward_flow_{t:05d}.png", bwd16[t])
        _write_png16_rgb(d / f"object_coordinates_{t:05d}.png", zeros3)
        _write_png16_rgb(d / f"normal_{t:05d}.png", zeros3)
    ranges = {"forward_flow": fr, "backward_flow": br} if with_bwd else {"forward_flow": fr}
    (d / "data_ranges.json").write_text(json.dumps(ranges, indent=4, sort_keys=True))
    scene_md = {
        "resolution": [width, height],
        "frame_rate": frame_rate,
        "step_rate": 240,
        "num_frames": T,
        "gravity": [0.0, 0.0, -10.0],
        "num_instances": len(model.rigid_ids),
    }
    camera = camera_metadata(world_from_cam, K_pix, width, height)
    instances = instances_metadata(model, frames)
    if layout == "raw":  # movi_def_worker.py: kb.write_json({"flags", "metadata", "camera", "instances"})
        meta = {
            "flags": {"frame_rate": frame_rate, "resolution": [width, height]},
            "metadata": scene_md,
            "camera": camera,
            "instances": instances,
        }
    else:  # GCD kubric_sim.py get_metadata: scene, camera, instances, (collisions on view 0), dome, random_seed
        meta = {
            "scene": dict(scene_md, background="synthetic", num_valo_instances=len(model.rigid_ids)),
            "camera": camera,
            "instances": instances,
            "dome": {"asset_id": "dome", "positions": [[0.0, 0.0, 0.0]] * T, "quaternions": [[1.0, 0.0, 0.0, 0.0]] * T},
            "random_seed": 0,
        }
        if view == 0:
            meta["collisions"] = []
    Path(metadata_path or d / "metadata.json").write_text(json.dumps(meta, indent=4, sort_keys=True))
    return {"rgb": rgb, "depth_z": depth_z, "inst": inst, "forward_flow": fwd, "backward_flow": bwd, "ranges": ranges}


def write_kubric(scene, root: str | Path, name: str | None = None) -> Path:
    """Raw Kubric worker output of ``scene`` (:class:`~datagen.synthetic.SyntheticScene`, rigid objects only)
    in ``<root>/<name>/``; returns the folder."""
    d = Path(root) / (name or scene.name)
    T, H, W = scene.depth_z.shape
    write_kubric_frames(
        scene.model,
        d,
        scene.world_from_cam,
        scene.K_pix[0],
        W,
        H,
        float(scene.model.fps),
        views=(scene.rgb, scene.depth_z, scene.inst),
    )
    return d


def gcd_cameras(model, num_views: int) -> np.ndarray:
    """(V, 4, 4) static OpenCV cameras: the default trajectory's first camera and the others, spread
    along the default trajectory (so that all look at the objects)."""
    traj = model.default_trajectory()
    T = len(traj)
    idx = np.linspace(0, T - 1, num_views).round().astype(int)
    return traj[idx]


def write_gcd(
    model,
    root: str | Path,
    scene_index: int,
    num_views: int,
    width: int,
    height: int,
    num_frames: int,
    cameras: np.ndarray | None = None,
) -> tuple[Path, dict]:
    """GCD Kubric-4D layout of ``model`` with ``num_views`` static cameras (default :func:`gcd_cameras`);
    K = ``model.default_K``: per view V, ``frames_p0_v{V}/`` (raw worker files) and ``scn%05d_p0_v{V}.json``
    in GCD's own keys (``scene``, ``camera``, ``instances``, ...; basilevh/gcd ``export_kub_mv.py``), plus
    placeholder mp4 previews. Returns (scene folder, {view: truth dict of :func:`write_kubric_frames`})."""
    scn = f"scn{scene_index:05d}"
    d = Path(root) / "data" / scn
    cameras = gcd_cameras(model, num_views) if cameras is None else np.asarray(cameras)
    K = model.default_K(width, height)
    truth = {}
    for v in range(num_views):
        traj = np.broadcast_to(cameras[v], (num_frames, 4, 4)).copy()
        truth[v] = write_kubric_frames(
            model,
            d / f"frames_p0_v{v}",
            traj,
            K,
            width,
            height,
            float(model.fps),
            metadata_path=d / f"{scn}_p0_v{v}.json",
            layout="gcd",
            view=v,
        )
        truth[v]["world_from_cam"] = traj
        truth[v]["K"] = K
        for kind in ("rgb", "depth", "segm"):
            (d / f"{scn}_p0_v{v}_{kind}.mp4").write_bytes(b"placeholder")
    (d / f"{scn}_bundle.mp4").write_bytes(b"placeholder")
    return d, truth


def write_cotracker(
    scene,
    root: str | Path,
    name: str | None = None,
    coords_depth_kind: str = "ray",
    pixel_offset: float = 0.5,
    depth_files: bool = True,
    with_rank: bool = False,
    dome_depth: float | None = None,
) -> Path:
    """CoTracker3 Kubric layout of ``scene`` in ``<root>/<name>/``: frames/%03d.png, <name>.npy (pickled
    dict via ``np.save`` of a 0-d object array, as ``np.load(allow_pickle=True).item()`` expects) and
    depths/%03d.npy.

    The depth sources in their released kinds (module docstring): depths/ planar z (float32, no surface
    = ``NO_SURFACE_DEPTH``); the dict's ``depth`` uint16 ray distance with ``metadata.depth_range``, no
    surface = ``dome_depth`` (default: twice the farthest surface ray distance); ``coords_depth`` ray
    distance, or z with ``coords_depth_kind='z'``. ``pixel_offset`` is added to OpenCV uv to give
    ``coords`` (0.5 = Kubric's raster convention)."""
    if coords_depth_kind not in ("ray", "z"):
        raise ValueError(f"coords_depth_kind must be 'ray' or 'z', got {coords_depth_kind!r}")
    name = name or scene.name
    d = Path(root) / name
    (d / "frames").mkdir(parents=True, exist_ok=True)
    T, H, W = scene.depth_z.shape
    K = scene.K_pix[0]
    z = scene.depth_z.astype(np.float64)
    has = z > 0
    ray = np.stack([geometry.depth_z_to_ray(z[t], K) for t in range(T)])
    if dome_depth is None:
        dome_depth = float(np.ceil(2 * ray[has].max()))
    if not dome_depth > ray[has].max():
        raise ValueError(f"dome_depth {dome_depth} must lie beyond every surface (farthest {ray[has].max():.3f} m)")
    ray = np.where(has, ray, dome_depth)
    lo, hi = (float(np.float32(v)) for v in (ray.min(), ray.max()))  # depth_range is stored as float32, as in MOVi
    depth16 = np.clip(np.round((ray - lo) / (hi - lo) * 65535), 0, 65535).astype(np.uint16)[
        ..., None
    ]  # movi_f.convert_float_to_uint16
    for t in range(T):
        write_image(d / "frames" / f"{t:03d}.png", cv2.cvtColor(scene.rgb[t], cv2.COLOR_RGB2BGR))
    if depth_files:
        (d / "depths").mkdir(exist_ok=True)
        for t in range(T):
            np.save(d / "depths" / f"{t:03d}.npy", np.where(has[t], z[t], NO_SURFACE_DEPTH).astype(np.float32))
    tr = scene.tracks
    cam_pts = np.stack(
        [geometry.transform_points(geometry.invert_rigid(scene.world_from_cam[t]), tr.xyz[t]) for t in range(T)]
    )
    cd = np.linalg.norm(cam_pts, axis=-1) if coords_depth_kind == "ray" else cam_pts[..., 2]
    cd = np.where(tr.valid, cd, 0.0)
    uv, _ = zip(*[geometry.project(cam_pts[t], K) for t in range(T)])
    coords = np.where(tr.valid[..., None], np.stack(uv) + pixel_offset, 0.0)
    seg = np.stack([segment_ids(scene.model, scene.inst[t], scene.depth_z[t]) for t in range(T)])[..., None]
    cam = camera_metadata(scene.world_from_cam, K, W, H)
    annot = {
        "coords": np.transpose(coords, (1, 0, 2)).astype(np.float32),
        "visibility": np.transpose(~np.asarray(tr.visible, bool)),  # an OCCLUSION flag, as released
        "coords_depth": np.transpose(cd).astype(np.float32),
        "depth": depth16,
        "segmentations": seg,
        "metadata": {"width": W, "height": H, "num_frames": T, "depth_range": np.array([lo, hi], np.float32)},
        "camera": {
            "positions": np.asarray(cam["positions"], np.float32),
            "quaternions": np.asarray(cam["quaternions"], np.float32),
            "focal_length": float(cam["focal_length"]),
            "sensor_width": float(cam["sensor_width"]),
        },
    }
    np.save(
        d / f"{name}.npy", np.array(annot, dtype=object), allow_pickle=True
    )  # a 0-d object array: .item() is the dict
    if with_rank:
        w2c = geometry.invert_rigid(scene.world_from_cam)[:, :3, :]
        np.savez(
            d / f"{name}_with_rank.npz",
            shared_intrinsics=K.astype(np.float32),
            extrinsics=w2c.astype(np.float32),
            ranking=np.zeros((T, T), np.float32),
        )
    return d
