"""Targets and conditioning of one sample against the synthetic ground truth, computed independently
with numpy from the scene's native depth, cameras and analytic flow."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from loader_testlib import fill, small_config

from datagen import geometry
from datagen.format import iter_clips
from loaders.batch import BatchBuffers
from loaders.expand import expand_batch
from loaders.sample import fill_sample
from loaders.streams import resolve_shards
from loaders.views import TupleSource, ViewTuple

ALL_COND = {
    "any_probability": 1.0,
    "keep_ray_dirs": 1.0,
    "keep_depth_along_ray": 1.0,
    "keep_cam_quats": 1.0,
    "keep_cam_trans": 1.0,
    "keep_doppler": 1.0,
    "view_dropout": 0.0,
    "sparse_depth_probability": 0.0,
}


def moving_clip(data_root):
    """The first clip whose reference frame shows a moving rigid instance."""
    cfg = small_config(data_root)
    for url in resolve_shards(cfg.datasets[0], data_root):
        for clip in iter_clips(url):
            inst = clip.frame(0, ["inst"])["inst"]
            if (inst > 0).sum() > 20:
                return clip
    raise AssertionError("fixture has no clip with instances")


def run_sample(data_root, clip, frames, size, seed, **over):
    """One sample with every modality given and no jitter, expanded: (contract arrays, views' (box, K))."""
    buf, info = fill(data_root, clip, frames, size, seed, conditioning=ALL_COND, augment={"probability": 0.0}, **over)
    return expanded(buf), info


def expanded(buf):
    """The contract batch of a filled packed buffer, expanded on the CPU, as numpy arrays."""
    return {k: v.numpy() if isinstance(v, torch.Tensor) else v for k, v in expand_batch(buf.to_torch()).items()}


def nearest(img, box):
    """Centre-aligned nearest resize written out in numpy (exact rationals; ties take the next pixel)."""
    from fractions import Fraction

    cols = [int((Fraction(2 * u + 1, 2) * box.cw) // box.width) + box.x0 for u in range(box.width)]
    rows = [int((Fraction(2 * v + 1, 2) * box.ch) // box.height) + box.y0 for v in range(box.height)]
    cols, rows = np.array(cols), np.array(rows)
    return img[rows[:, None], cols[None, :]]


def camera_points(depth, K):
    H, W = depth.shape
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    return np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K).T * depth[..., None]


@pytest.mark.parametrize("size, seed", [((56, 42), 0), ((42, 56), 1), ((28, 28), 2)])
def test_geometry_targets_match_ground_truth(data_root, synth_scenes, size, seed):
    clip = moving_clip(data_root)
    frames = [1, 0, 3]
    a, info = run_sample(data_root, clip, frames, size, seed)
    sc = synth_scenes[clip.scene]
    ts = [clip.meta(i)["frame_index"] for i in frames]
    ref_from_world = np.linalg.inv(sc.world_from_cam[ts[0]])
    for v, (t, (box, K)) in enumerate(zip(ts, info)):
        np.testing.assert_allclose(K, geometry.resize_K(geometry.crop_K(sc.K_pix[t], box.x0, box.y0), box.sx, box.sy))
        depth = nearest(sc.depth_z[t], box).astype(np.float64)
        valid = depth > 0
        np.testing.assert_array_equal(a["gt_valid"][0, v], valid)
        np.testing.assert_array_equal(a["gt_dynamic"][0, v], nearest(sc.dynamic[t], box))
        X = camera_points(depth, K)
        pts = X @ (ref_from_world @ sc.world_from_cam[t])[:3, :3].T + (ref_from_world @ sc.world_from_cam[t])[:3, 3]
        np.testing.assert_allclose(a["gt_pts3d"][0, v].transpose(1, 2, 0)[valid], pts[valid], rtol=1e-5, atol=1e-5)
        assert np.all(a["gt_pts3d"][0, v][:, ~valid] == 0)
        np.testing.assert_allclose(
            a["gt_depth_along_ray"][0, v, 0][valid], np.linalg.norm(X, axis=-1)[valid], rtol=1e-5
        )
        if v == 0:  # the reference view's mean point distance (Doppler normalisation of the official model)
            assert valid.any()
            np.testing.assert_allclose(a["ref_point_scale"][0], np.linalg.norm(X, axis=-1)[valid].mean(), rtol=1e-5)
        rays = a["gt_ray_dirs"][0, v].transpose(1, 2, 0)
        np.testing.assert_allclose(rays, geometry.ray_directions(K, *size[::-1]), atol=1e-6)
        rel = ref_from_world @ sc.world_from_cam[t]
        np.testing.assert_allclose(geometry.quat_to_rotmat(a["gt_cam_quats"][0, v]), rel[:3, :3], atol=1e-6)
        assert a["gt_cam_quats"][0, v, 3] >= 0
        np.testing.assert_allclose(a["gt_cam_trans"][0, v], rel[:3, 3], atol=1e-6)
        # conditioning = targets when nothing is dropped
        np.testing.assert_array_equal(a["cond_ray_dirs"][0, v], a["gt_ray_dirs"][0, v])
        np.testing.assert_array_equal(a["cond_depth_along_ray"][0, v], a["gt_depth_along_ray"][0, v])
        np.testing.assert_array_equal(a["cond_cam_quats"][0, v], a["gt_cam_quats"][0, v])
        dop = nearest(clip.frame(frames[v], ["doppler"])["doppler"], box)
        want = np.nan_to_num(geometry.doppler_vector(dop, geometry.ray_directions(K, *size[::-1])), nan=0.0)
        np.testing.assert_allclose(a["cond_doppler"][0, v].transpose(1, 2, 0), want, atol=1e-6)
    assert a["has_doppler"].all() and a["is_metric"][0] and a["sup_scene_flow"][0] and a["scene_flow_coverage"][0] == 2


@pytest.mark.parametrize("size, seed", [((56, 42), 0), ((42, 56), 3), ((28, 28), 4)])
def test_scene_flow_equals_analytic_flow_after_crop(data_root, synth_scenes, size, seed):
    clip = moving_clip(data_root)
    frames = [0, 2, 3]
    a, info = run_sample(data_root, clip, frames, size, seed)
    sc = synth_scenes[clip.scene]
    ts = [clip.meta(i)["frame_index"] for i in frames]
    box, K = info[0]
    depth = nearest(sc.depth_z[ts[0]], box)
    inst = nearest(sc.inst[ts[0]], box)
    R_ref_from_world = np.linalg.inv(sc.world_from_cam[ts[0]])[:3, :3]
    rigid = np.isin(inst, [0, *sc.model.rigid_ids]) & (depth > 0)
    moving_rigid = rigid & (inst > 0)
    assert moving_rigid.sum() > 10
    for v, t in enumerate(ts):
        flow_w, fvalid = sc.model.scene_flow(ts[0], t, depth, inst, sc.world_from_cam[ts[0]], K)
        want = flow_w @ R_ref_from_world.T
        got = a["gt_scene_flow"][0, v].transpose(1, 2, 0)
        ok = a["gt_flow_valid"][0, v]
        np.testing.assert_array_equal(ok[rigid], fvalid[rigid])  # every rigid valid pixel is supervised
        err = np.abs(got - want)[rigid & fvalid].max()
        assert err <= 1e-3, f"view {v}: max flow error {err} m at rigid pixels"
        if v > 0:
            assert np.abs(want[moving_rigid]).max() > 1e-2, "the test needs real motion"
        else:
            assert np.all(got == 0)


def test_track_flow_splats_tracks_through_the_crop(data_root, synth_scenes):
    clip = moving_clip(data_root)
    frames = [0, 3]
    a, info = run_sample(data_root, clip, frames, (56, 42), 5)
    sc = synth_scenes[clip.scene]
    t0, t1 = (clip.meta(i)["frame_index"] for i in frames)
    box, K = info[0]
    inst = nearest(sc.inst[t0], box)
    nonrigid = np.isin(inst, sc.model.nonrigid_ids)
    ok = a["gt_flow_valid"][0, 1] & nonrigid
    assert ok.sum() > 0, "some deforming pixels get flow from tracks"
    tr = sc.tracks
    usable = tr.visible[t0] & tr.valid[t0] & tr.valid[t1]
    u = (tr.uv[t0, :, 0] - box.x0 + 0.5) * box.sx - 0.5
    v = (tr.uv[t0, :, 1] - box.y0 + 0.5) * box.sy - 0.5
    R = np.linalg.inv(sc.world_from_cam[t0])[:3, :3]
    got = a["gt_scene_flow"][0, 1].transpose(1, 2, 0)
    for r, c in zip(*np.nonzero(ok)):
        cand = np.nonzero(usable & (np.rint(u) == c) & (np.rint(v) == r))[0]
        assert len(cand), f"pixel {(r, c)} has flow but no track lands there"
        flows = (tr.xyz[t1, cand] - tr.xyz[t0, cand]) @ R.T
        assert np.abs(flows - got[r, c]).max(axis=1).min() < 1e-5
    assert not a["gt_flow_valid"][0, 1][nonrigid & ~ok].any()


def test_static_multiview_gives_static_zero_and_no_doppler(data_root):
    cfg = small_config(data_root, conditioning=ALL_COND)
    from loaders import DatasetConfig, LoaderConfig

    cfg = LoaderConfig.from_dict({**cfg.to_dict(), "datasets": [{"name": "static", "path": "static", "weight": 1.0}]})
    clip = next(iter_clips(resolve_shards(cfg.datasets[0], data_root)[0]))
    buf = BatchBuffers(1, 3, 42, 56)
    src = TupleSource.of_clip(clip, cfg.views)
    fill_sample(
        buf, 0, ViewTuple(clip, [0, 1, 2], 0, 0), src, DatasetConfig("static", path="static", weight=1.0), cfg, (0,) * 7
    )
    a = expanded(buf)
    assert np.all(a["gt_scene_flow"] == 0)
    np.testing.assert_array_equal(a["gt_flow_valid"][0], np.broadcast_to(a["gt_valid"][0, 0], (3, 42, 56)))
    assert a["gt_valid"][0, 0].any()
    assert not a["has_doppler"].any() and np.all(a["cond_doppler"] == 0)
    assert a["has_depth_along_ray"].all() and a["sup_scene_flow"][0] and a["scene_flow_coverage"][0] == 3
    assert not a["is_metric"][0] and not a["sup_dynamic"][0] and not a["gt_dynamic"].any()


def test_drop_supervision_forces_flags_off(data_root):
    clip = moving_clip(data_root)
    a, _ = run_sample(
        data_root,
        clip,
        [0, 1],
        (28, 28),
        0,
        datasets=[{"name": "synthetic", "path": "synthetic", "weight": 1.0, "drop_supervision": ["scene_flow"]}],
    )
    assert not a["sup_scene_flow"][0] and a["sup_depth"][0] and a["sup_pose"][0]
