"""One sample of a packed batch: decode the tuple's frames and write what the device needs to make targets
and conditioning (``loaders.expand``) into the batch buffers.

Per view: the decoded planes themselves (RGB, mask bits, z depth, and radial velocity for views that
keep Doppler; the reference's instance ids when rigid flow needs them), referenced, not copied; the crop
box drawn for the output size and the adjusted K' = resize_K(crop_K(K)); ref_from_view =
world_from_ref^-1 world_from_view; the colour-jitter draw. Per sample: the motion tables and track
splats of the flow (``loaders.flow``), the pose targets (quaternion x y z w, translation) and their
conditioning copies, modality flags, supervision flags, the sparse-depth seed. Only the fields a sample
needs are decoded: inst for the reference only, tracks only when they give flow, Doppler only when a
view keeps it.

Cost model (docs/loader.md, Performance): a view costs its decode plus a few small-table operations;
crop, resize and every per-pixel quantity are computed batched on the device.
"""

from __future__ import annotations

import numpy as np

from datagen import geometry
from datagen.format import FormatError

from . import seeding
from .augment import draw_jitter
from .batch import COVERAGE_CODES, BatchBuffers
from .conditioning import available_modalities, draw_dropout
from .config import DatasetConfig, LoaderConfig
from .crop import CropBox, crop_box
from .flow import pack_reference, pack_views
from .sensors.config import SensorInputError
from .views import TupleSource, ViewTuple


def fields_needed(members: set[str], flow_kind: str, is_ref: bool, want_doppler: bool) -> tuple[str, ...]:
    """Fields to decode for one view."""
    f = ["rgb", "mask"]
    if "depth.exr" in members:
        f.append("depth")
    moving = flow_kind in ("dense", "sparse")
    if moving and is_ref and "inst.png" in members and "depth.exr" in members:
        f.append("inst")
    if moving and "tracks.npz" in members:
        f.append("tracks")
    if want_doppler:
        f.append("doppler")
    return tuple(f)


def supervision(coverage, members: set[str], ds: DatasetConfig) -> dict[str, bool]:
    """Per-sample supervision flags from coverage (minus the dataset entry's drop_supervision)."""
    known = lambda q: coverage.get(q).kind != "absent"  # noqa: E731
    sup = {
        "depth": known("depth") and "depth.exr" in members,
        "rays": known("intrinsics"),
        "pose": known("pose"),
        "scene_flow": known("scene_flow"),
        "dynamic": known("dynamic_mask"),
    }
    for q in ds.drop_supervision:
        sup[q] = False
    return sup


def fill_sample(
    buf: BatchBuffers,
    b: int,
    tup: ViewTuple,
    source: TupleSource,
    ds: DatasetConfig,
    cfg: LoaderConfig,
    seeds: tuple[int, ...],
) -> list[tuple[CropBox, np.ndarray]]:
    """Write sample b of the packed batch. ``seeds`` = (seed, epoch, rank, worker, batch, slot, attempt).
    Returns each view's crop box and adjusted K (for tests and inspection)."""
    clip = tup.clip
    B, V, H, W = buf.shape
    metas = [clip.meta(i) for i in tup.frames]
    cov = metas[0]["coverage"]
    members = clip.fields()
    flow_kind = cov.get("scene_flow").kind
    drop = draw_dropout(
        cfg.conditioning, available_modalities(cov, members), V, seeding.rng(*seeds[:4], seeding.DROPOUT, *seeds[4:])
    )
    crop_rng = seeding.rng(*seeds[:4], seeding.CROP, *seeds[4:])
    aug_rng = seeding.rng(*seeds[:4], seeding.AUGMENT, *seeds[4:])
    sparse_rng = seeding.rng(*seeds[:4], seeding.DROPOUT, *seeds[4:], 1)
    world_from_ref = metas[0]["cam2world"]
    ref_from_world = geometry.invert_rigid(world_from_ref)
    sample_jitter = draw_jitter(cfg.augment, aug_rng)
    a = buf.arrays
    has = drop.has
    ref_from_view = np.empty((V, 4, 4))
    out, tracks = [], []
    ref = None
    for v, i in enumerate(tup.frames):
        m = metas[v]
        d = source.decode(i, fields_needed(members, flow_kind, v == 0, bool(has[v, 4])))
        box = crop_box(m["width"], m["height"], W, H, cfg.resolution, crop_rng)
        K = box.K(m["K"])
        if not np.array_equal(K[2], [0.0, 0.0, 1.0]):
            raise FormatError(
                f"{clip.shard}: {clip.keys[i]}: field 'frame.json': K's last row {m['K'][2].tolist()} is not 0 0 1"
            )
        jitter = draw_jitter(cfg.augment, aug_rng) if cfg.augment.per_view else sample_jitter
        if jitter is not None:
            a["jitter"][b, v] = jitter
            a["jitter_on"][b, v] = True
        mode = cfg.resolution.rgb_interpolation
        a["rgb_area"][b, v] = (box.sx < 1.0 and box.sy < 1.0) if mode == "auto" else mode == "area"
        a["crop"][b, v] = (box.x0, box.y0, box.cw, box.ch)
        buf.set_plane("src_rgb", b, v, d["rgb"])
        buf.set_plane("src_mask", b, v, d["mask"])
        if "depth" in d:
            buf.set_plane("src_depth_z", b, v, d["depth"])
        if "doppler" in d:
            buf.set_plane("src_doppler_vr", b, v, d["doppler"])
        a["K_pix"][b, v] = K
        ref_from_view[v] = np.eye(4) if v == 0 else ref_from_world @ m["cam2world"]  # the reference: exactly I
        if v == 0:
            if "inst" in d:
                buf.set_plane("src_inst", b, 0, d["inst"].view(np.int16))
            ref = pack_reference(flow_kind, box, "inst" in d, m["instance_poses"], ref_from_world, d.get("tracks"))
        tracks.append(d.get("tracks"))
        out.append((box, K))
    buf.ragged[b] = pack_views(ref, [m["instance_poses"] for m in metas], tracks)

    a["ref_from_view"][b] = ref_from_view
    a["gt_cam_quats"][b] = geometry.rotmat_to_quat(ref_from_view[:, :3, :3])
    a["gt_cam_trans"][b] = ref_from_view[:, :3, 3]
    for k, name in enumerate(("ray_dirs", "depth_along_ray", "cam_quats", "cam_trans", "doppler")):
        a[f"has_{name}"][b] = has[:, k]
    a["cond_cam_quats"][b] = np.where(has[:, 2:3], a["gt_cam_quats"][b], 0.0)
    a["cond_cam_trans"][b] = np.where(has[:, 3:4], a["gt_cam_trans"][b], 0.0)
    a["sparse_removal"][b] = drop.removal if drop.sparse_depth else 0.0
    a["sparse_seed"][b] = sparse_rng.integers(0, 1 << 32, V)
    a["has_dynamic"][b] = cov.get("dynamic_mask").kind != "absent"

    sup = supervision(cov, members, ds)
    for q, val in sup.items():
        a[f"sup_{q}"][b] = val
    a["is_metric"][b] = bool(cov.get("depth").metric) and sup["depth"]
    a["scene_flow_coverage"][b] = COVERAGE_CODES[flow_kind]
    buf.dataset[b] = ds.name
    buf.key[b] = tup.keys
    if ds.sensors is not None and ds.sensors.any():
        draw_sensors(buf, b, ds, metas, has, clip, tup, seeds)
    return out


def view_times(metas: list[dict], fallback_fps: float | None, where: str) -> np.ndarray:
    """(V,) seconds of each view from the reference (view 0): frame.json timestamps; else frame_index
    differences times the converter's declared frame interval (the ``doppler_dt_s`` extra of PointOdyssey,
    VKITTI2, DriveTrack); else frame_index differences / fallback_fps; none of these is a SensorInputError
    naming ``where``."""
    ts = [m.get("timestamp") for m in metas]
    if all(t is not None for t in ts):
        return np.array([float(t) - float(ts[0]) for t in ts])
    fi = [int(m["frame_index"]) for m in metas]
    dts = [m.get("doppler_dt_s") for m in metas]
    if all(isinstance(d, (int, float)) and d > 0 for d in dts):
        return np.array([(f - fi[0]) * float(dts[0]) for f in fi])
    if fallback_fps is None:
        raise SensorInputError(
            f"{where}: frames without a timestamp or a declared frame interval; the pose-drift "
            "simulation needs one (or set sensors.pose.fallback_fps)"
        )
    return np.array([(f - fi[0]) / fallback_fps for f in fi])


def draw_sensors(
    buf: BatchBuffers, b: int, ds: DatasetConfig, metas: list[dict], has: np.ndarray, clip, tup, seeds: tuple[int, ...]
) -> None:
    """The sample's simulated-sensor draws (``loaders.sensors``): whether they apply, a seed per view and
    the views' times; the simulation itself runs in ``loaders.expand``."""
    sens = ds.sensors
    a = buf.arrays
    r = seeding.rng(*seeds[:4], seeding.SENSORS, *seeds[4:])
    a["sensor_on"][b] = bool(r.random() < sens.probability)
    a["sensor_seed"][b] = r.integers(0, 1 << 32, len(metas))
    where = f"{clip.shard}: {tup.keys}"
    metric = bool(metas[0]["coverage"].get("depth").metric)
    in_metres = [
        n
        for n, on in (
            ("lidar", sens.lidar is not None),
            ("depth_camera", sens.depth_camera is not None),
            ("pose.translation_walk_m", sens.pose is not None and sens.pose.translation_walk_m > 0),
            ("radar", sens.radar is not None),
        )
        if on
    ]
    if in_metres and not metric:
        raise SensorInputError(
            f"{where}: dataset {ds.name!r} is not metric (coverage depth.metric false), but its "
            f"simulated sensors {in_metres} have noise in metres; drop them from its 'sensors'"
        )
    if sens.pose is not None:
        a["view_time"][b] = view_times(metas, sens.pose.fallback_fps, where)
    if sens.radar is not None and bool(has[:, 4].any()) and metas[0].get("doppler_units") != "m/s":
        raise SensorInputError(
            f"{where}: the radar simulation needs Doppler in m/s (its velocity noise is in m/s); "
            f"dataset {ds.name!r} declares doppler_units {metas[0].get('doppler_units')!r}"
        )
    buf.sensors[b] = sens
