"""DUSt3R-family views: the contract their BaseStereoViewDataset reads, and a geometric round trip computed
their way (depthmap_to_absolute_camera_coordinates, written here independently) against the synthetic
ground truth and the shards of two native-layout fixtures (static BlendedMVS, dynamic PointOdyssey)."""

import json

import numpy as np
import pytest
from interop_testlib import close, frame_of, peer_unproject
from PIL import Image

from loaders.interop import InteropError
from loaders.interop.dust3r import ClipViews


@pytest.fixture(scope="module")
def synth(data_root):
    return ClipViews(data_root / "synthetic")


def test_view_contract(synth, data_root):
    assert len(synth) == json.loads((data_root / "synthetic" / "index.json").read_text())["num_clips"]
    views = synth.get_views(
        1,
        resolution=(48, 32),
        num_views=3,
        rng=np.random.default_rng(0),
        extras=("dynamic_mask", "scene_flow", "tracks"),
    )
    assert len(views) == 3
    keys = {
        "img",
        "depthmap",
        "camera_pose",
        "camera_intrinsics",
        "dataset",
        "label",
        "instance",
        "dynamic_mask",
        "scene_flow_to_ref",
        "scene_flow_valid",
        "track_uv",
        "track_xyz",
        "track_visible",
        "track_valid",
    }
    clip = synth.clip(1)
    for v in views:
        assert set(v) == keys and "pts3d" not in v and "valid_mask" not in v
        assert isinstance(v["img"], Image.Image) and v["img"].mode == "RGB" and v["img"].size == (48, 32)
        assert (
            v["depthmap"].shape == (32, 48) and v["depthmap"].dtype == np.float32 and np.isfinite(v["depthmap"]).all()
        )
        assert v["camera_pose"].shape == (4, 4) and v["camera_pose"].dtype == np.float32
        assert v["camera_intrinsics"].shape == (3, 3) and v["camera_intrinsics"].dtype == np.float32
        assert v["dataset"] == "synthetic" and v["label"] == clip.scene and v["instance"] in clip.keys
        assert v["dynamic_mask"].dtype == bool and v["scene_flow_to_ref"].dtype == np.float32
        n = v["track_uv"].shape[0]
        assert v["track_xyz"].shape == (n, 3) and v["track_visible"].shape == (n,) == v["track_valid"].shape
        # DUSt3R's is_good_type: str/int/tuple, or one of these dtypes
        for k, x in v.items():
            assert isinstance(x, (str, Image.Image)) or x.dtype in (np.float32, bool, np.int32, np.int64, np.uint8), k
    # the reference view's flow to itself is zero where known (to the rounding of T(t) T(t)^-1)
    assert np.abs(views[0]["scene_flow_to_ref"][views[0]["scene_flow_valid"]]).max() < 1e-9
    # same seed, same views, in any access order (map-style)
    again = [synth.get_views(i, (48, 32), 3, np.random.default_rng(0)) for i in (3, 1)][1]
    assert [v["instance"] for v in again] == [v["instance"] for v in views]
    np.testing.assert_array_equal(again[2]["depthmap"], views[2]["depthmap"])


def test_world_points_and_flow_match_synthetic_truth(synth, synth_scenes):
    """64x48 frames, principal point at the centre: a 48x48 request is the hand-computed crop of columns
    8..55, all rows, without resampling, so the views reproduce the truth's points and flow exactly."""
    checked = 0
    for idx in range(len(synth)):
        views = synth.get_views(idx, (48, 48), 3, np.random.default_rng(idx), extras=("scene_flow",))
        truth = synth_scenes[views[0]["label"]]
        ref, _ = frame_of(synth, idx, views[0])
        for v in views:
            t, _ = frame_of(synth, idx, v)
            X, ok = peer_unproject(v["depthmap"], v["camera_intrinsics"], v["camera_pose"])
            Xt, okt = peer_unproject(
                truth.depth_z[t][:, 8:56],
                truth.K_pix[t] - np.array([[0, 0, 8], [0, 0, 0], [0, 0, 0]]),
                truth.world_from_cam[t],
            )
            np.testing.assert_array_equal(ok, okt)
            scale = np.abs(Xt[okt]).max()
            assert close(X[ok], Xt[ok], scale)
            F, Fok = truth.scene_flow(t, ref)
            F, Fok = F[:, 8:56], Fok[:, 8:56]
            rigid = np.isin(truth.inst[t][:, 8:56], [0, *truth.instance_poses])  # non-rigid flow: sparse tracks
            both = v["scene_flow_valid"] & Fok & rigid & ok
            assert both.sum() > 0.5 * ok.sum()
            assert close(v["scene_flow_to_ref"][both], F[both], scale)
            checked += 1
    assert checked == 3 * len(synth)


def test_resized_intrinsics_project_truth(synth, synth_scenes):
    """A 32x24 request halves the whole 64x48 frame: a truth point seen at source pixel (u, v) projects,
    through the view's pose and K, to ((u + 0.5) / 2 - 0.5, (v + 0.5) / 2 - 0.5)."""
    v = synth.get_views(0, (32, 24), 1, np.random.default_rng(5))[0]
    t, _ = frame_of(synth, 0, v)
    truth = synth_scenes[v["label"]]
    Xt, okt = peer_unproject(truth.depth_z[t], truth.K_pix[t], truth.world_from_cam[t])
    cam = (Xt[okt] - v["camera_pose"][:3, 3].astype(np.float64)) @ v["camera_pose"][:3, :3].astype(np.float64)
    uv = cam @ v["camera_intrinsics"].astype(np.float64).T
    uv = uv[:, :2] / uv[:, 2:]
    vv, uu = np.nonzero(okt)
    np.testing.assert_allclose(uv, np.stack([(uu + 0.5) / 2 - 0.5, (vv + 0.5) / 2 - 0.5], -1), atol=2e-4)
    assert v["img"].size == (32, 24) and v["depthmap"].shape == (24, 32)


def track_flow_checks(clip, pos, ref, view, offset, scale):
    """The view's flow at the pixels of frame ``pos``'s visible tracks (one track per pixel, valid at the
    reference) against the tracks' own 3D positions from tracks.npz: xyz(ref) - xyz(pos). Returns the
    number of pixels checked."""
    a, b = (clip.frame(k, ("tracks",))["tracks"] for k in (pos, ref))
    use = a["visible"] & a["valid"] & b["valid"]
    px = np.round(a["uv"][use]).astype(int) - offset
    inside = (px[:, 0] >= 0) & (px[:, 0] < 48) & (px[:, 1] >= 0) & (px[:, 1] < 48)
    rows, px = np.nonzero(use)[0][inside], px[inside]
    flat = px[:, 1] * 48 + px[:, 0]
    single = np.isin(flat, np.unique(flat)[np.bincount(flat, minlength=48 * 48)[np.unique(flat)] == 1])
    rows, px = rows[single], px[single]
    known = view["scene_flow_valid"][px[:, 1], px[:, 0]]
    want = b["xyz"][rows].astype(np.float64) - a["xyz"][rows].astype(np.float64)
    if known.any():
        assert close(view["scene_flow_to_ref"][px[:, 1], px[:, 0]][known], want[known], scale)
    return int(known.sum())


@pytest.mark.parametrize("name", ["blendedmvs", "pointodyssey"])
def test_native_fixtures_reproduce_shard_points_and_flow(native_root, name):
    """Pure crops of the converted fixtures reproduce the shards' own world points (their depth, K and
    cam2world unprojected the peer's way at the same source pixels) and, for the dynamic one, the shards'
    scene flow (Clip.scene_flow on the native grid) and, independently of it, at the pixels of the visible
    tracks the tracks' own displacement to the reference frame."""
    ds = ClipViews(native_root / name)
    extras = ("scene_flow", "dynamic_mask") if name == "pointodyssey" else ()
    tracked = 0
    for idx in range(len(ds)):
        clip = ds.clip(idx)
        views = ds.get_views(idx, (48, 48), 3, np.random.default_rng(idx), extras=extras)
        for v in views:
            _, pos = frame_of(ds, idx, v)
            m = clip.meta(pos)
            f = clip.frame(pos, ("depth", "mask"))
            x0, y0 = np.round(m["K"][:2, 2] - v["camera_intrinsics"][:2, 2]).astype(int)
            depth = np.where(f["mask"] & 1, f["depth"], 0)[y0 : y0 + 48, x0 : x0 + 48]
            Ks = m["K"].copy()
            Ks[:2, 2] -= (x0, y0)
            Xs, oks = peer_unproject(depth, Ks, m["cam2world"])
            X, ok = peer_unproject(v["depthmap"], v["camera_intrinsics"], v["camera_pose"])
            np.testing.assert_array_equal(ok, oks)
            assert ok.sum() > 0.5 * ok.size
            scale = np.abs(Xs[oks]).max()
            assert close(X[ok], Xs[ok], scale)
            if name == "pointodyssey":
                F, Fok = clip.scene_flow(pos, int(views[0]["instance"][-5:]))
                np.testing.assert_array_equal(v["scene_flow_valid"], Fok[y0 : y0 + 48, x0 : x0 + 48])
                assert close(
                    v["scene_flow_to_ref"][Fok[y0 : y0 + 48, x0 : x0 + 48]],
                    F[y0 : y0 + 48, x0 : x0 + 48][Fok[y0 : y0 + 48, x0 : x0 + 48]],
                    scale,
                )
                np.testing.assert_array_equal(v["dynamic_mask"], (f["mask"] & 2)[y0 : y0 + 48, x0 : x0 + 48] > 0)
                tracked += track_flow_checks(clip, pos, frame_of(ds, idx, views[0])[1], v, (x0, y0), scale)
    if name == "pointodyssey":
        assert any(v["dynamic_mask"].any() for v in views)
        assert tracked > 20


def test_bad_requests_fail_clearly(synth, data_root):
    rng = np.random.default_rng(0)
    with pytest.raises(InteropError, match="needs enlarging"):
        synth.get_views(0, (128, 96), 2, rng)
    with pytest.raises(InteropError, match="W >= H"):
        synth.get_views(0, (24, 32), 2, rng)
    with pytest.raises(InteropError, match="5 views asked, the clip has 4 frames"):
        synth.get_views(0, (32, 24), 5, rng)
    with pytest.raises(IndexError):
        synth.get_views(len(synth), (32, 24), 2, rng)
    static = ClipViews(data_root / "static")
    with pytest.raises(InteropError, match="no tracks"):
        static.get_views(0, (32, 24), 2, rng, extras=("tracks",))
    with pytest.raises(InteropError, match="no dynamic_mask"):
        static.get_views(0, (32, 24), 2, rng, extras=("dynamic_mask",))
    with pytest.raises(InteropError, match="unknown extras"):
        static.get_views(0, (32, 24), 2, rng, extras=("normals",))
    with pytest.raises(TypeError, match="Generator"):
        static.get_views(0, (32, 24), 2, rng=0)
    # upscaling only when asked
    up = ClipViews(data_root / "synthetic", allow_upscale=True).get_views(0, (128, 96), 1, rng)[0]
    assert up["img"].size == (128, 96)
