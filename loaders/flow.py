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
chosen on the device from the resized instance ids, the mask and the coverage (:func:`motion_rows`): row 0
"no rigid flow known" (invalid geometry, coverage absent, no instance ids, or an instance without a pose
at the reference time), row 1 static world (flow 0), row 2 + s the instance ``inst_ids[s]`` (the ids with a
pose at the reference time, ascending). Per view, row r holds M - I (3 x 4, computed in float64; exactly
0 for the reference view and for rows 0 and 1) and whether it is known (an instance needs a pose at
both times). Tracks add, per view, the flat pixels and flows of the winning tracks that no rigid row
covers and whose image is valid. Coverage ``static_zero``: every valid pixel is row 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen import geometry
from datagen.format import MASK_IMAGE_INVALID, MASK_VALID

#: scene_flow_coverage codes (loaders.batch.COVERAGE_CODES) that move pixels with instance poses and tracks.
MOVING_KINDS = ("dense", "sparse")


def motion_rows(kind: str, valid: np.ndarray, inst: np.ndarray | None, inst_ids: np.ndarray) -> np.ndarray:
    """Motion rows (int64, shaped like ``valid``) of reference pixels with geometry validity ``valid`` and
    instance ids ``inst`` (None: no ids), for ``inst_ids`` ascending. The rule ``loaders.expand`` applies
    on the device; here it is evaluated at the few pixels tracks land on."""
    if kind == "static_zero":
        return valid.astype(np.int64)
    if kind not in MOVING_KINDS or inst is None:
        return np.zeros(valid.shape, np.int64)
    pos = np.searchsorted(inst_ids, inst)
    found = inst_ids[np.minimum(pos, len(inst_ids) - 1)] == inst if len(inst_ids) else np.zeros(inst.shape, bool)
    rows = np.where(inst == 0, 1, np.where(found, pos + 2, 0))
    return rows * valid


@dataclass
class RefFlow:
    """What every view's flow needs from the reference view, computed once per sample.

    kind: scene_flow coverage kind; mask (H0, W0) uint8 mask bits and inst (H0, W0) instance ids (or None)
    of the reference as decoded, with rows (H,) and cols (W,) the source pixels of the output grid
    (``loaders.crop.nearest_indices``); inst_ids (S,) int64 ids with a pose at the reference time,
    ascending; poses {id: ref_from_object (4, 4)} at the reference time; tracks: the reference's track
    slice with uv on the output grid, xyz in the reference camera frame and ``usable`` = visible & valid,
    or None; ref_from_world (4, 4) maps the views' track xyz."""

    kind: str
    mask: np.ndarray
    inst: np.ndarray | None
    rows: np.ndarray
    cols: np.ndarray
    inst_ids: np.ndarray
    poses: dict
    tracks: dict | None
    ref_from_world: np.ndarray

    def at(self, pix: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Mask bits and instance ids (or None) of flat output pixels ``pix``, through the nearest pick."""
        W = len(self.cols)
        r, c = self.rows[pix // W], self.cols[pix % W]
        return self.mask[r, c], (self.inst[r, c].astype(np.int64) if self.inst is not None else None)


def pack_reference(kind: str, box, picks: tuple[np.ndarray, np.ndarray], mask: np.ndarray, inst: np.ndarray | None,
                   instance_poses: dict, ref_from_world: np.ndarray, tracks: dict | None) -> RefFlow:
    """The per-sample part of the flow: ``box`` the reference's crop (``loaders.crop.CropBox``), ``picks``
    its (rows, cols) nearest source pixels, ``mask`` and ``inst`` the decoded mask bits and ids (None: no
    ids), ``instance_poses`` world_from_object at the reference time, ``tracks`` its decoded track slice
    (or None)."""
    moving = kind in MOVING_KINDS
    ids = np.array(sorted(k for k in instance_poses if k != 0), np.int64) if moving and inst is not None else np.zeros(0, np.int64)
    if len(ids) and (ids.max() > np.iinfo(np.uint16).max or ids.min() < 0):
        raise ValueError(f"instance ids {ids.tolist()} outside inst.png's uint16 range")
    poses = {int(k): ref_from_world @ instance_poses[k] for k in ids}
    tr = None
    if moving and tracks is not None:
        tr = {"uv": box.map_uv(tracks["uv"]), "xyz": geometry.transform_points(ref_from_world, tracks["xyz"]),
              "usable": tracks["visible"] & tracks["valid"]}
    return RefFlow(kind, mask, inst, picks[0], picks[1], ids, poses, tr, ref_from_world)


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
        H, W = len(ref.rows), len(ref.cols)
        t = ref.tracks
        for v, tgt in enumerate(view_tracks):
            if tgt is None:
                pix_list.append(np.zeros(0, np.int32))
                flow_list.append(np.zeros((0, 3), np.float32))
                continue
            winners, pix = geometry.track_pixel_winners(t["uv"], t["usable"] & tgt["valid"], H, W)
            m, ids = ref.at(pix)
            valid = (m & (MASK_VALID | MASK_IMAGE_INVALID)) == MASK_VALID
            rows = motion_rows(ref.kind, valid, ids, ref.inst_ids)
            keep = ~motion_valid[v][rows] & ((m & MASK_IMAGE_INVALID) == 0)
            winners, pix = winners[keep], pix[keep]
            if v == 0:
                f = np.zeros((len(pix), 3), np.float32)
            else:
                f = (geometry.transform_points(ref.ref_from_world, tgt["xyz"][winners]) - t["xyz"][winners]).astype(np.float32)
            pix_list.append(pix.astype(np.int32))
            flow_list.append(f)
    T = max((len(p) for p in pix_list), default=0)
    track_pix = np.full((V, T), -1, np.int32)
    track_flow = np.zeros((V, T, 3), np.float32)
    for v, (p, f) in enumerate(zip(pix_list, flow_list)):
        track_pix[v, :len(p)] = p
        track_flow[v, :len(p)] = f
    return {"inst_ids": ref.inst_ids.astype(np.int32), "motion": motion, "motion_valid": motion_valid,
            "track_pix": track_pix, "track_flow": track_flow}
