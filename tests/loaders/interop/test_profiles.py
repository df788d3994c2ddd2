"""The DUSt3R-family profiles (dust3r, monst3r, cut3r) and the zoom augmentations: views served through
stand-ins of each peer's base class (``peer_standins``: signature, asserts, what it computes, CUT3R's
model and loss reads), checked against the synthetic ground truth and hand-computed crops."""

import numpy as np
import peer_standins as peers
import pytest
from interop_testlib import close, frame_of, peer_unproject

from loaders.crop import CropBox
from loaders.interop import InteropError
from loaders.interop.common import principal_point_box
from loaders.interop.dust3r import CUT3R_KEYS, ClipViews
from loaders.interop.mapanything import MapAnythingViews


class StubClip:
    """One W x H frame with the principal point at the image centre (window = the whole frame)."""

    shard, dataset, scene, clip_id = "stub.tar", "stub", "s", 0

    def __init__(self, W, H):
        self.keys = ["stub/s/c00000_f00000"]
        self._m = {"width": W, "height": H, "K": np.array([[50.0, 0, W / 2], [0, 50.0, H / 2], [0, 0, 1]])}

    def meta(self, i):
        return self._m


def test_orientation_rules_and_zoom_known_answers():
    sq, tall = StubClip(40, 40), StubClip(30, 60)
    sizes = {
        (b.width, b.height)
        for s in range(16)
        for b in [principal_point_box(sq, 0, (32, 24), np.random.default_rng(s), "per_image")]
    }
    assert sizes == {(32, 24), (24, 32)}  # DUSt3R: near-square windows get a random orientation
    for orientation in ("landscape", "as_asked"):
        assert principal_point_box(sq, 0, (32, 24), np.random.default_rng(0), orientation) == CropBox(
            0, 5, 40, 30, 32, 24
        )
    # portrait window (h > 1.1 w): DUSt3R transposes, MonST3R's profile keeps landscape, CUT3R takes portrait as asked
    assert principal_point_box(tall, 0, (24, 16), None, "per_image") == CropBox(0, 7, 30, 45, 16, 24)
    assert principal_point_box(tall, 0, (24, 16), None, "landscape") == CropBox(0, 20, 30, 20, 24, 16)
    assert principal_point_box(tall, 0, (16, 24), None, "as_asked") == CropBox(0, 7, 30, 45, 16, 24)
    for orientation in ("per_image", "landscape"):
        with pytest.raises(InteropError, match=r"W >= H.*profile='cut3r'"):
            principal_point_box(tall, 0, (16, 24), None, orientation)
    # CUT3R's stock (288, 512) on a 1024x768 frame: the centred 432x768 columns, shrunk
    assert principal_point_box(StubClip(1024, 768), 0, (288, 512), None) == CropBox(296, 0, 432, 768, 288, 512)
    # aug_crop d = 8 on 64x48 -> (32, 24): the peers rescale to cover (40, 32) (scale 2/3: 42x32) and cut the
    # centred 32x24, i.e. 48x36 source pixels from x0 = 7.5 (5 / (2/3)); here at integer x0 = 8, y0 = 6
    frame = StubClip(64, 48)
    assert principal_point_box(frame, 0, (32, 24), None, zoom=(8, 1.0)) == CropBox(8, 6, 48, 36, 32, 24)
    # MonST3R's aug_focal keeping half the window: a 32x24 window, cut without resampling
    assert principal_point_box(frame, 0, (32, 24), None, zoom=(0, 0.5)) == CropBox(16, 12, 32, 24, 32, 24)
    with pytest.raises(InteropError, match=r"ask for at most 64x48.*allow_upscale=True"):
        principal_point_box(frame, 0, (128, 96), None)
    with pytest.raises(InteropError, match=r"after the zoom augmentation.*ask for at most 64x48"):
        principal_point_box(frame, 0, (64, 48), None, zoom=(4, 1.0))


def crop_truth(truth, t, x0, w):
    """The truth's depth, K, pose and masks of frame t cropped to columns x0 .. x0 + w (all rows)."""
    K = truth.K_pix[t] - np.array([[0, 0, x0], [0, 0, 0], [0, 0, 0]])
    cols = slice(x0, x0 + w)
    return truth.depth_z[t][:, cols], K, truth.world_from_cam[t], truth.sky[t][:, cols], truth.dynamic[t][:, cols]


class Cut3rShards(peers.CUT3RBase):
    """The docs' CUT3R subclass."""

    def __init__(self, *args, ROOT, img_ray_mask_p=(0.8, 0.15, 0.05), **kwargs):
        super().__init__(*args, **kwargs)
        self.views = ClipViews(ROOT, profile="cut3r", aug_crop=self.aug_crop, img_ray_mask_p=img_ray_mask_p)

    def __len__(self):
        return len(self.views)

    def _get_views(self, idx, resolution, rng, num_views):
        return self.views.get_views(idx, resolution=resolution, num_views=num_views, rng=rng)


def test_cut3r_portrait_sample_through_cut3r_base(data_root, synth_scenes):
    """CUT3R's stock portrait sizes: (36, 48) on the 64x48 frames is the hand-computed crop of columns
    14..49 (no resampling), every view of a sample in that orientation; CUT3R's base unprojects the views
    onto the truth's points, finds the truth's sky where the profile wrote depth -1, and its model and
    losses find every key they read."""
    ds = Cut3rShards(num_views=3, split="train", resolution=[(48, 36), (36, 48)], ROOT=data_root / "synthetic", seed=3)
    checked = 0
    for idx in range(len(ds)):
        views = ds[(idx, 1, 3)]
        reads = peers.cut3r_model_and_loss_reads(views)
        assert reads["imgs"].shape == (3, 3, 48, 36) and reads["ray_maps"].shape == (3, 48, 36, 6)
        assert reads["is_metric"] is True and reads["quantile"].dtype == np.float32 and float(reads["quantile"]) == 1.0
        assert not any(reads[k] for k in ("camera_only", "depth_only", "single_view")) and reads["reset"] == [False] * 3
        assert reads["img_mask"][0] and not reads["ray_mask"][0] and (reads["img_mask"] | reads["ray_mask"]).all()
        truth = synth_scenes[views[0]["label"]]
        for k, v in enumerate(views):
            assert set(CUT3R_KEYS) <= set(v) and v["is_video"] is True
            t, _ = frame_of(ds.views, idx, v)
            depth, K, pose, sky, _ = crop_truth(truth, t, 14, 36)
            Xt, okt = peer_unproject(depth, K, pose)
            np.testing.assert_array_equal(v["valid_mask"], okt & ~sky)
            np.testing.assert_array_equal(v["sky_mask"], sky)
            np.testing.assert_array_equal(reads["skys"][k], sky)
            assert close(v["pts3d"][okt], Xt[okt], np.abs(Xt[okt]).max())
            checked += int(sky.any())
    assert checked > 0  # the fixture's frames have sky
    with pytest.raises(InteropError, match="W >= H"):
        ClipViews(data_root / "synthetic").get_views(0, (36, 48), 2, np.random.default_rng(0))


def test_cut3r_key_values_follow_the_shards(data_root):
    """is_metric from the depth coverage (the static fixture is non-metric: image only, never a ray map),
    is_video from the clip kind (static: multiview clips) and the views' time order; img/ray masks as
    CUT3R's get_img_and_ray_masks with the given probabilities."""
    rng = np.random.default_rng(0)
    static = ClipViews(data_root / "static", profile="cut3r", img_ray_mask_p=(0, 1, 0)).get_views(0, (32, 24), 3, rng)
    assert [(v["is_metric"], v["is_video"], v["img_mask"], v["ray_mask"]) for v in static] == [
        (False, False, True, False)
    ] * 3
    assert all(v["depthmap"].min() >= 0 for v in static)  # no sky bit in the static fixture: no -1
    synth = data_root / "synthetic"
    rays = ClipViews(synth, profile="cut3r", img_ray_mask_p=(0, 1, 0)).get_views(0, (32, 24), 3, rng)
    assert [(v["img_mask"], v["ray_mask"]) for v in rays] == [(True, False), (False, True), (False, True)]
    both = ClipViews(synth, profile="cut3r", img_ray_mask_p=(0, 0, 1)).get_views(0, (32, 24), 3, rng, frames=[2, 0, 1])
    assert [(v["img_mask"], v["ray_mask"]) for v in both] == [(True, False), (True, True), (True, True)]
    assert all(v["is_video"] is False for v in both)  # not in time order
    with pytest.raises(InteropError, match="img_ray_mask_p"):
        ClipViews(synth, profile="cut3r", img_ray_mask_p=(0.5, 0.6, 0))


class Monst3rShards(peers.MonST3RBase):
    """The docs' MonST3R subclass."""

    def __init__(self, *args, ROOT, **kwargs):
        super().__init__(*args, **kwargs)
        self.views = ClipViews(ROOT, profile="monst3r", aug_crop=self.aug_crop, aug_focal=self.aug_focal)

    def __len__(self):
        return len(self.views)

    def _get_views(self, idx, resolution, rng):
        return self.views.get_views(idx, resolution=resolution, num_views=self.num_views, rng=rng)


def test_monst3r_profile_through_monst3r_base(data_root, synth_scenes):
    """MonST3R's base (z_far, its transpose that leaves dynamic_mask): the dynamic mask is the truth's,
    aligned with the depth after their step; z_far drops far depth from valid_mask; refusals name the fix."""
    ds = Monst3rShards(split="train", resolution=[(48, 48)], ROOT=data_root / "synthetic", z_far=8, seed=1)
    for idx in range(len(ds)):
        views = ds[(idx, 0)]
        truth = synth_scenes[views[0]["label"]]
        for v in views:
            t, _ = frame_of(ds.views, idx, v)
            depth, K, pose, _, dynamic = crop_truth(truth, t, 8, 48)
            np.testing.assert_array_equal(v["dynamic_mask"], dynamic)
            assert v["dynamic_mask"].shape == v["depthmap"].shape == v["img"].shape[1:]
            np.testing.assert_array_equal(v["valid_mask"], (depth > 0) & (depth < 8))
    assert any(v["dynamic_mask"].any() for v in views)
    with pytest.raises(AssertionError):  # MonST3R's own _set_resolutions: W >= H
        Monst3rShards(split="train", resolution=[(36, 48)], ROOT=data_root / "synthetic")
    with pytest.raises(InteropError, match=r"no dynamic_mask.*extras=\(\)"):
        ClipViews(data_root / "static", profile="monst3r").get_views(0, (32, 24), 2, np.random.default_rng(0))
    assert (
        "dynamic_mask"
        not in ClipViews(data_root / "static", profile="monst3r", extras=()).get_views(
            0, 24, 1, np.random.default_rng(0)
        )[0]
    )
    with pytest.raises(InteropError, match="aug_focal is MonST3R's"):
        ClipViews(data_root / "synthetic", aug_focal=0.9)
    with pytest.raises(InteropError, match="seq_aug_crop is CUT3R's"):
        ClipViews(data_root / "synthetic", profile="monst3r", seq_aug_crop=True)
    with pytest.raises(InteropError, match="profile 'vggt' not in"):
        ClipViews(data_root / "synthetic", profile="vggt")


def nearest_source_consistent(view, truth, t):
    """Every valid output pixel's depth is the truth's depth at the source pixel its own K and pose map it
    to (the nearest resampling's source pixel): the view's intrinsics describe its crop and zoom exactly."""
    X, ok = peer_unproject(view["depthmap"], view["camera_intrinsics"], view["camera_pose"])
    T = truth.world_from_cam[t]
    cam = (X[ok] - T[:3, 3]) @ T[:3, :3]
    uv = cam @ truth.K_pix[t].T
    uv = uv[:, :2] / uv[:, 2:]
    want = view["depthmap"][ok]
    hit = np.zeros(len(want), bool)
    for du in (-1e-4, 1e-4):
        for dv in (-1e-4, 1e-4):
            u = np.clip(np.floor(uv[:, 0] + 0.5 + du).astype(int), 0, truth.depth_z[t].shape[1] - 1)
            v = np.clip(np.floor(uv[:, 1] + 0.5 + dv).astype(int), 0, truth.depth_z[t].shape[0] - 1)
            hit |= np.abs(truth.depth_z[t][v, u] - want) <= 1e-6 * want
    return ok.sum() > 0 and hit.all()


def zoom_of(view, fx0=55.42562584):
    """The aug_crop d that gives the view's focal length: 64x48 -> (32, 24) with d > 0 scales the window by
    (24 + d) / 48 (the height binds: max((32 + d) / 64, (24 + d) / 48)), i.e. the focal by (24 + d) / 24
    over the unzoomed fx0 / 2."""
    return 24 * view["camera_intrinsics"][0, 0] / (fx0 / 2) - 24


def test_zoom_augmentations_draw_and_stay_exact(data_root, synth_scenes):
    """aug_crop, seq_aug_crop, aug_focal and MapAnything's aug_crop on the synthetic frames (64x48 ->
    32x24, unzoomed focal = half the source's): the focal length moves by the drawn zoom (d in [0, 16), s in
    [aug_focal, 1]), and every view still maps each output pixel onto the truth's depth through its K."""
    synth = data_root / "synthetic"
    rng = np.random.default_rng(11)
    dust = ClipViews(synth, aug_crop=16)
    ds = [zoom_of(v) for i in range(len(dust)) for v in dust.get_views(i, (32, 24), 4, rng)]
    assert min(ds) > -0.6 and max(ds) < 15.6 and len({round(d) for d in ds}) >= 5
    cut = ClipViews(synth, profile="cut3r", aug_crop=16, seq_aug_crop=True)
    per_sample = [{round(zoom_of(v), 3) for v in cut.get_views(i, (32, 24), 4, rng)} for i in range(len(cut))]
    assert all(len(s) == 1 for s in per_sample) and len(set().union(*per_sample)) > 1  # one draw per sample
    mon = ClipViews(synth, profile="monst3r", aug_focal=0.5, extras=())
    ma = MapAnythingViews(synth, aug_crop=16)
    fx0 = 55.42562584 * 32 / 64
    for i in range(len(mon)):
        clip = mon.clip(i)
        truth = synth_scenes[clip.scene]
        for v in mon.get_views(i, (32, 24), 2, rng):
            assert fx0 - 0.5 <= v["camera_intrinsics"][0, 0] <= fx0 / 0.5 + 0.5
            assert nearest_source_consistent(v, truth, frame_of(mon, i, v)[0])
        for v in [*ma.get_views(i, 2, (32, 24), rng), *dust.get_views(i, (32, 24), 2, rng)]:
            assert -0.6 < zoom_of(v) < 15.6
            assert nearest_source_consistent(v, truth, clip.meta(clip.keys.index(v["instance"]))["frame_index"])
    with pytest.raises(InteropError, match="aug_focal must be in"):
        ClipViews(synth, profile="monst3r", aug_focal=1.5)
    with pytest.raises(InteropError, match="aug_crop must be an int"):
        MapAnythingViews(synth, aug_crop=-1)


def test_every_converter_is_classed_rendered_or_captured():
    """MapAnythingViews looks is_synthetic up by dataset name: a converter registered without an entry would
    make its shards fail there (the lookup refuses unknown names)."""
    from datagen.converters import REGISTRY
    from loaders.interop.mapanything import SYNTHETIC

    assert set(SYNTHETIC) == set(REGISTRY)
    assert SYNTHETIC["blendedmvs"] is False and SYNTHETIC["tartanair"] is True and SYNTHETIC["stereo4d"] is False
