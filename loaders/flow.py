"""Scene flow targets, packed on the CPU: a motion index on the reference grid, per-view motion tables and
track splats. ``loaders.expand`` turns them into ``gt_scene_flow`` / ``gt_flow_valid`` on the device.

Never resampled from a flow image: the reference's resized depth (nearest) and adjusted K give its
points X; rigid instance motion moves them exactly (the rule of ``geometry.rigid_scene_flow``), and
tracks, whose uv went through the same crop and resize, are splatted (the winners of
``geometry.track_pixel_winners``, as ``geometry.track_scene_flow``) where no rigid motion is known and
the image is valid -- the same rules as ``Clip.scene_flow`` on the native grid. Instance poses are
expressed in the reference camera frame (ref_from_object = ref_from_world world_from_object), so for
M = P(view t) P(ref t)^-1 the flow of a reference pixel is M X - X = (M - I) X in that frame directly.

Packing (no image-sized work on the CPU): each reference pixel has a row of the sample's motion table,
chosen on the device from the resized instance ids, the mask and the coverage (``loaders.expand.motion_rows``): row 0
"no rigid flow known" (invalid geometry, coverage absent, no instance ids, or an instance without a pose
at the reference time), row 1 static world (flow 0), row 2 + s the instance ``inst_ids[s]`` (the ids with a
pose at the reference time, ascending). Per view, row r holds M - I (3 x 4, computed in float64; exactly
0 for the reference view and for rows 0 and 1) and whether it is known (an instance needs a pose at
both times). Tracks add, per view, the flat pixels and flows of the winning tracks; the device splats
those that no known rigid row covers and whose image is valid. Coverage ``static_zero``: every valid
pixel is row 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen import geometry

#: scene_flow coverage kinds that move pixels with instance poses and tracks.
MOVING_KINDS = ("dense", "sparse")


@dataclass
class RefFlow:
    """What every view's flow needs from the reference view, computed once per sample.

    kind: scene_flow coverage kind; size (W, H) of the output grid; inst_ids (S,) int64 ids with a pose at
    the reference time, ascending; poses {id: ref_from_object (4, 4)} at the reference time; tracks: the
    reference's track slice with uv on the output grid, xyz in the reference camera frame and ``usable`` =
    visible & valid, or None; ref_from_world (4, 4) maps the views' track xyz."""

    kind: str
    size: tuple[int, int]
    inst_ids: np.ndarray
    poses: dict
    tracks: dict | None
    ref_from_world: np.ndarray


def pack_reference(
    kind: str, box, has_inst: bool, instance_poses: dict, ref_from_world: np.ndarray, tracks: dict | None
) -> RefFlow:
    """The per-sample part of the flow: ``box`` the reference's crop (``loaders.crop.CropBox``), ``has_inst``
    whether its instance ids go to the device, ``instance_poses`` world_from_object at the reference time,
    ``tracks`` its decoded track slice (or None)."""
    moving = kind in MOVING_KINDS
    ids = (
        np.array(sorted(k for k in instance_poses if k != 0), np.int64)
        if moving and has_inst
        else np.zeros(0, np.int64)
    )
    if len(ids) and (ids.max() > np.iinfo(np.uint16).max or ids.min() < 0):
        raise ValueError(f"instance ids {ids.tolist()} outside inst.png's uint16 range")
    poses = {int(k): ref_from_world @ instance_poses[k] for k in ids}
    tr = None
    if moving and tracks is not None:
        tr = {
            "uv": box.map_uv(tracks["uv"]),
            "xyz": geometry.transform_points(ref_from_world, tracks["xyz"]),
            "usable": tracks["visible"] & tracks["valid"],
        }
    return RefFlow(kind, (box.width, box.height), ids, poses, tr, ref_from_world)


def pack_views(ref: RefFlow, view_poses: list[dict], view_tracks: list[dict | None]) -> dict[str, np.ndarray]:
    """Motion tables and track splats of every view: inst_ids (S - 2,) int32, motion (V, S, 3, 4) float32,
    motion_valid (V, S), track_pix (V, T) int32 (-1 padding), track_flow (V, T, 3) float32; view 0 is the
    reference. ``view_poses[v]`` world_from_object at view v's time, ``view_tracks[v]`` its decoded tracks
    (or None)."""
    V, S = len(view_poses), 2 + len(ref.inst_ids)
    motion = np.zeros((V, S, 3, 4), np.float32)
    motion_valid = np.zeros((V, S), np.bool_)
    motion_valid[:, 1] = True
    for v, world_poses in enumerate(view_poses):
        for s, k in enumerate(ref.inst_ids.tolist()):
            if k not in world_poses:
                continue  # no pose at the view's time: no rigid flow for this instance
            motion_valid[v, 2 + s] = True
            if v > 0:  # the reference view: identity motion, exactly 0
                M = (ref.ref_from_world @ world_poses[k]) @ geometry.invert_rigid(ref.poses[k])
                M[:3, :3] -= np.eye(3)
                motion[v, 2 + s] = M[:3]
    pix_list, flow_list = [], []
    if ref.tracks is not None:
        W, H = ref.size
        t = ref.tracks
        for v, tgt in enumerate(view_tracks):
            if tgt is None:
                pix_list.append(np.zeros(0, np.int32))
                flow_list.append(np.zeros((0, 3), np.float32))
                continue
            winners, pix = geometry.track_pixel_winners(t["uv"], t["usable"] & tgt["valid"], H, W)
            if v == 0:
                f = np.zeros((len(pix), 3), np.float32)
            else:
                f = (geometry.transform_points(ref.ref_from_world, tgt["xyz"][winners]) - t["xyz"][winners]).astype(
                    np.float32
                )
            pix_list.append(pix.astype(np.int32))
            flow_list.append(f)
    T = max((len(p) for p in pix_list), default=0)
    track_pix = np.full((V, T), -1, np.int32)
    track_flow = np.zeros((V, T, 3), np.float32)
    for v, (p, f) in enumerate(zip(pix_list, flow_list)):
        track_pix[v, : len(p)] = p
        track_flow[v, : len(p)] = f
    return {
        "inst_ids": ref.inst_ids.astype(np.int32),
        "motion": motion,
        "motion_valid": motion_valid,
        "track_pix": track_pix,
        "track_flow": track_flow,
    }
