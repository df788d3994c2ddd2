"""MapAnything, VGGT and point-tracker adapters: their keys, dtypes and conventions, a geometric round trip
against the synthetic ground truth computed independently here, and clear errors for bad requests."""

import numpy as np
import pytest
from interop_testlib import REL, close, peer_unproject, shard_crop_points

from loaders.interop import InteropError
from loaders.interop.mapanything import MapAnythingViews
from loaders.interop.trackers import TrackerClips
from loaders.interop.vggt import VGGTSequences


def test_mapanything_views(data_root, native_root):
    ds = MapAnythingViews(data_root / "synthetic", priors=("depth",))
    v = ds.get_views(0, 2, (48, 32), np.random.default_rng(0))
    assert ds.is_metric_scale is True and ds.is_synthetic is True
    for x in v:
        assert x["non_ambiguous_mask"].dtype == bool and x["non_ambiguous_mask"].shape == (32, 48)
        assert x["is_metric_scale"] is True and x["is_synthetic"] is True
        np.testing.assert_array_equal(x["prior_depth_z"], x["depthmap"])
    bm = MapAnythingViews(native_root / "blendedmvs")
    assert bm.is_metric_scale is False and bm.is_synthetic is False
    with pytest.raises(InteropError, match="is_synthetic"):
        MapAnythingViews(data_root / "static")  # a dataset name the table does not know
    st = MapAnythingViews(data_root / "static", is_synthetic=True)
    assert st.get_views(0, 2, (32, 24), np.random.default_rng(0))[0]["is_metric_scale"] is False
    with pytest.raises(InteropError, match="unknown priors"):
        MapAnythingViews(data_root / "synthetic", priors=("rays",))


def test_vggt_first_frame_world_and_truth(data_root, synth_scenes):
    ds = VGGTSequences(data_root / "synthetic")
    b = ds.get_data(2, 3, (48, 48), np.random.default_rng(3), tracks=True)
    S = 3
    shapes = {
        "images": (S, 3, 48, 48),
        "depths": (S, 48, 48),
        "extrinsics": (S, 3, 4),
        "intrinsics": (S, 3, 3),
        "cam_points": (S, 48, 48, 3),
        "world_points": (S, 48, 48, 3),
        "point_masks": (S, 48, 48),
    }
    for k, shp in shapes.items():
        assert b[k].shape == shp and b[k].dtype == (bool if k == "point_masks" else np.float32), k
    assert 0 <= b["images"].min() and b["images"].max() <= 1
    np.testing.assert_array_equal(b["extrinsics"][0], np.eye(4)[:3])
    assert b["tracks"].shape[:2] == b["track_masks"].shape and b["tracks"].shape[0] == S
    clip = ds.index.clip(2)
    truth = synth_scenes[clip.scene]
    t0 = clip.meta(int(b["ids"][0]))["frame_index"]
    cam0_from_world = np.linalg.inv(truth.world_from_cam[t0])
    for s in range(S):
        t = clip.meta(int(b["ids"][s]))["frame_index"]
        K = truth.K_pix[t] - np.array([[0, 0, 8], [0, 0, 0], [0, 0, 0]])  # hand crop: columns 8..55
        Xw, ok = peer_unproject(truth.depth_z[t][:, 8:56], K, truth.world_from_cam[t])
        X0 = Xw @ cam0_from_world[:3, :3].T + cam0_from_world[:3, 3]  # first camera as world
        np.testing.assert_array_equal(b["point_masks"][s], ok)
        scale = np.abs(X0[ok]).max()
        assert np.abs(b["world_points"][s][ok] - X0[ok]).max() <= REL * scale
        # extrinsics map the world points onto the cam points
        E = b["extrinsics"][s].astype(np.float64)
        cam = b["world_points"][s][ok].astype(np.float64) @ E[:, :3].T + E[:, 3]
        assert np.abs(cam - b["cam_points"][s][ok]).max() <= REL * scale
    with pytest.raises(InteropError, match="no tracks"):
        VGGTSequences(data_root / "static").get_data(0, 2, (32, 24), np.random.default_rng(0), tracks=True)


def test_tracker_sample(data_root, synth_scenes):
    ds = TrackerClips(data_root / "synthetic")
    s = ds.get_sample(1, np.random.default_rng(4), num_frames=3, num_tracks=20)
    T, N = 3, 20
    assert s["video"].shape == (T, 3, 48, 64) and s["video"].dtype == np.float32 and s["video"].max() > 1.5
    assert s["trajs_2d"].shape == (T, N, 2) and s["trajs_3d"].shape == (T, N, 3)
    assert s["visibility"].shape == (T, N) == s["valid"].shape and s["visibility"].dtype == bool
    assert s["visibility"].any(0).all()
    clip = ds.index.clip(1)
    truth = synth_scenes[clip.scene]
    start = next(k for k in range(len(clip)) if clip.meta(k)["frame_index"] == clip.meta(0)["frame_index"])
    # the 3D tracks project, through the sample's cameras, onto its 2D tracks where visible
    for t in range(T):
        E, K = s["extrinsics"][t].astype(np.float64), s["intrinsics"][t].astype(np.float64)
        cam = s["trajs_3d"][t].astype(np.float64) @ E[:3, :3].T + E[:3, 3]
        uv = cam @ K.T
        uv = uv[:, :2] / uv[:, 2:]
        vis = s["visibility"][t]
        np.testing.assert_allclose(uv[vis], s["trajs_2d"][t][vis], atol=1e-3)
    assert start == 0 and truth is not None
    with pytest.raises(InteropError, match="tracks asked"):
        ds.get_sample(1, np.random.default_rng(4), num_frames=3, num_tracks=100000)
    with pytest.raises(InteropError, match="num_frames"):
        ds.get_sample(1, np.random.default_rng(4), num_frames=9)
    with pytest.raises(InteropError, match="no tracks"):
        TrackerClips(data_root / "static").get_sample(0, np.random.default_rng(0))


def dataset_dir(name, data_root, native_root):
    return data_root / "synthetic" if name == "synthetic" else native_root / name


@pytest.mark.parametrize("name", ["synthetic", "blendedmvs", "pointodyssey"])
def test_vggt_and_mapanything_reproduce_shard_points(name, data_root, native_root):
    """Pure 48x48 crops: VGGT's world points are the shards' world points (peer unprojection of the shards'
    depth, K, cam2world) moved into camera 0's frame; MapAnything's views unproject (their way) onto the
    shards' world points, and their non-ambiguous mask is the crop of mask bits 4 and 8 being clear."""
    root = dataset_dir(name, data_root, native_root)
    vg, ma = VGGTSequences(root), MapAnythingViews(root)
    for idx in range(min(3, len(vg))):
        clip = vg.index.clip(idx)
        b = vg.get_data(idx, 3, (48, 48), np.random.default_rng(idx))
        cam0_from_world = np.linalg.inv(clip.meta(int(b["ids"][0]))["cam2world"])
        for s, pos in enumerate(b["ids"].tolist()):
            Xs, oks, _, _ = shard_crop_points(clip, pos, b["intrinsics"][s], 48, 48)
            X0 = Xs @ cam0_from_world[:3, :3].T + cam0_from_world[:3, 3]
            np.testing.assert_array_equal(b["point_masks"][s], oks)
            assert oks.sum() > 0.5 * oks.size
            assert close(b["world_points"][s][oks], X0[oks], np.abs(X0[oks]).max())
        for v in ma.get_views(idx, 3, (48, 48), np.random.default_rng(idx)):
            pos = clip.keys.index(v["instance"])
            Xs, oks, mask, _ = shard_crop_points(clip, pos, v["camera_intrinsics"], 48, 48)
            X, ok = peer_unproject(v["depthmap"], v["camera_intrinsics"], v["camera_pose"])
            np.testing.assert_array_equal(ok, oks)
            assert close(X[ok], Xs[ok], np.abs(Xs[oks]).max())
            np.testing.assert_array_equal(v["non_ambiguous_mask"], (mask & 12) == 0)
            assert v["is_metric_scale"] is (name != "blendedmvs")


def test_tracker_sample_on_native_dynamic_fixture(native_root):
    """PointOdyssey fixture (tracks from the native annotations): the sample's 2D tracks are the shards'
    uv where visible, its cameras the inverse of the shards' cam2world, and its 3D tracks project onto its
    2D tracks (pinhole written here) to the source's float16 precision."""
    ds = TrackerClips(native_root / "pointodyssey")
    s = ds.get_sample(0, np.random.default_rng(1), num_frames=3)
    clip = ds.index.clip(0)
    assert s["video"].shape[0] == 3
    offset = next(
        o
        for o in range(len(clip) - 2)
        if np.allclose(s["extrinsics"][0], np.linalg.inv(clip.meta(o)["cam2world"]), atol=1e-6)
    )
    for t in range(3):
        tr = clip.frame(offset + t, ("tracks",))["tracks"]
        rows = s["track_rows"]
        vis = s["visibility"][t]
        np.testing.assert_array_equal(vis, tr["visible"][rows])  # native size: inside the image = visible
        np.testing.assert_allclose(s["trajs_2d"][t][vis], tr["uv"][rows][vis], atol=1e-6)
        E, K = s["extrinsics"][t].astype(np.float64), s["intrinsics"][t].astype(np.float64)
        cam = s["trajs_3d"][t].astype(np.float64) @ E[:3, :3].T + E[:3, 3]
        uv = cam[:, :2] / cam[:, 2:] * K[[0, 1], [0, 1]] + K[:2, 2]
        # PointOdyssey's anno.npz is float16 (datagen/synthetic/native/pointodyssey.py): uv and xyz carry
        # its rounding (a uv step of 1/32 px at 32-64 px; xyz to 2^-11 relative), hence 0.1 px here
        np.testing.assert_allclose(uv[vis], s["trajs_2d"][t][vis], atol=0.1)
    assert s["visibility"].sum() > 0


def test_peer_bad_requests_fail_clearly(data_root):
    rng = np.random.default_rng(0)
    vg, ma = VGGTSequences(data_root / "synthetic"), MapAnythingViews(data_root / "synthetic")
    with pytest.raises(InteropError, match="5 views asked, the clip has 4 frames"):
        vg.get_data(0, 5, (48, 48), rng)
    with pytest.raises(InteropError, match="needs enlarging"):
        vg.get_data(0, 2, (64, 64), rng)
    with pytest.raises(InteropError, match="5 views asked"):
        ma.get_views(0, 5, (32, 24), rng)
    with pytest.raises(InteropError, match="needs enlarging"):
        ma.get_views(0, 2, (96, 64), rng)
    with pytest.raises(InteropError, match="no dynamic_mask"):
        MapAnythingViews(data_root / "static", is_synthetic=True, extras=("dynamic_mask",)).get_views(0, 2, 24, rng)
    with pytest.raises(InteropError, match="needs enlarging"):
        TrackerClips(data_root / "synthetic").get_sample(0, rng, num_frames=2, resolution=(96, 72))


def test_mapanything_takes_portrait_resolutions(data_root):
    """MapAnything's resolutions may be portrait (no W >= H rule, no swap): the view is exactly (W, H)."""
    v = MapAnythingViews(data_root / "synthetic").get_views(0, 2, (24, 32), np.random.default_rng(0))
    assert all(x["img"].size == (24, 32) and x["depthmap"].shape == (32, 24) for x in v)
    K = v[0]["camera_intrinsics"]
    assert abs(K[0, 2] - 11.5) < 1e-4 and abs(K[1, 2] - 15.5) < 1e-4  # principal point at the output's centre


def test_vggt_base_layout_composes_to_the_composed_layout(data_root):
    """``layout="base"`` through ComposedDataset's conversion (composed_dataset.py, facebookresearch/vggt
    e701e5e: np.stack, images permute(0, 3, 1, 2) / 255), written here, gives the composed layout."""
    ds = VGGTSequences(data_root / "synthetic")
    c = ds.get_data(1, 2, (48, 48), np.random.default_rng(7), tracks=True)
    b = ds.get_data(1, 2, (48, 48), np.random.default_rng(7), tracks=True, layout="base")
    assert b["images"].shape == (2, 48, 48, 3) and b["images"].max() > 1.5
    np.testing.assert_allclose(np.stack(b["images"]).transpose(0, 3, 1, 2) / 255, c["images"], rtol=1e-6)
    for k in ("depths", "extrinsics", "intrinsics", "cam_points", "world_points", "point_masks", "ids", "tracks"):
        np.testing.assert_array_equal(np.stack(b[k]), c[k])
    plain = ds.get_data(1, 2, (48, 48), np.random.default_rng(7), layout="base")
    assert plain["tracks"] is None and plain["track_masks"] is None
    with pytest.raises(InteropError, match="layout"):
        ds.get_data(1, 2, (48, 48), np.random.default_rng(7), layout="hwc")
