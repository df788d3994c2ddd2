"""Synthetic scene -> shards (through the real converter and driver) -> reader, against the generator's
ground truth: lossless fields bit-exact, JPEG PSNR, exact cameras, scene flow, tracks and Doppler."""

import numpy as np
import pytest

from datagen import convert, geometry
from datagen.format import MASK_DYNAMIC, MASK_SKY, MASK_VALID, iter_clips
from datagen.format.index import read_index
from datagen.synthetic import SceneConfig, generate_scene

OPTS = dict(width=80, height=60, num_frames=6, fps=10.0, num_rigid=3, num_nonrigid=1)


def _convert(out, *extra):
    args = ["--dataset", "synthetic", "--out", str(out), "--num-scenes", "1", "--clip-length", "6", "--no-progress"]
    for k, v in OPTS.items():
        args += [f"--{k.replace('_', '-')}", str(v)]
    assert convert.run(args + list(extra)) == 0
    idx = read_index(out)
    return [c for s in idx["shards"] for c in iter_clips(out / s["path"])]


@pytest.fixture(scope="module")
def truth():
    return generate_scene(SceneConfig(seed=0, **OPTS), name="synth0000")


@pytest.fixture(scope="module")
def clips_jpg(tmp_path_factory):
    # at the training resolution: at 80x60 the checker textures alias into per-pixel noise
    return _convert(
        tmp_path_factory.mktemp("jpg"), "--width", "518", "--height", "392", "--num-frames", "2", "--clip-length", "2"
    )


@pytest.fixture(scope="module")
def clips_png(tmp_path_factory):
    return _convert(tmp_path_factory.mktemp("png"), "--rgb-lossless")


def psnr(a, b):
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return 10 * np.log10(255.0**2 / mse)


def test_lossless_fields_bit_exact_and_cameras_exact(clips_png, truth):
    (clip,) = clips_png
    assert len(clip) == 6
    for i in range(len(clip)):
        d = clip.frame(i, ["rgb", "depth", "mask", "inst"])
        m = d["meta"]
        t = m["frame_index"]
        np.testing.assert_array_equal(d["rgb"], truth.rgb[t])
        np.testing.assert_array_equal(d["depth"], truth.depth_z[t])
        np.testing.assert_array_equal(d["inst"], truth.inst[t])
        np.testing.assert_array_equal((d["mask"] & MASK_VALID) > 0, truth.depth_z[t] > 0)
        np.testing.assert_array_equal((d["mask"] & MASK_DYNAMIC) > 0, truth.dynamic[t])
        np.testing.assert_array_equal((d["mask"] & MASK_SKY) > 0, truth.sky[t])
        np.testing.assert_array_equal(m["K"], truth.K_pix[t])  # float64 through JSON repr: exact
        np.testing.assert_array_equal(m["cam2world"], truth.world_from_cam[t])
        for k, P in truth.instance_poses.items():
            np.testing.assert_array_equal(m["instance_poses"][k], P[t])
        assert m["timestamp"] == truth.timestamps[t]


def test_jpeg_psnr_at_least_40db(clips_jpg):
    (clip,) = clips_jpg
    truth = generate_scene(SceneConfig(seed=0, **dict(OPTS, width=518, height=392, num_frames=2)))
    worst = min(psnr(clip.frame(i, ["rgb"])["rgb"], truth.rgb[i]) for i in range(len(clip)))
    assert worst >= 40.0, f"JPEG q95 PSNR {worst:.1f} dB"


def test_scene_flow_from_shards_equals_analytic(clips_png, truth):
    (clip,) = clips_png
    rng = np.random.default_rng(0)
    pairs = [(0, 5), (5, 0)] + [tuple(rng.choice(6, 2, replace=False)) for _ in range(4)]
    rigid_ids = set(truth.model.rigid_ids) | {0}
    checked_rigid = checked_tracks = 0
    for s, t in pairs:
        flow, valid, tidx = clip.scene_flow(int(s), int(t), with_track_index=True)
        gt, gt_valid = truth.scene_flow(int(s), int(t))
        rigid_px = gt_valid & np.isin(truth.inst[s], list(rigid_ids))
        assert valid[rigid_px].all(), "every rigid/static valid pixel must have flow from the shards"
        err = np.abs(flow[rigid_px] - gt[rigid_px]).max()
        assert err <= 1e-4, f"rigid flow {s}->{t}: max error {err:.2e} m"
        checked_rigid += int(rigid_px.sum())
        # non-rigid pixels: the flow is the displacement of the generator's track that defined the pixel
        ts = clip.frame(int(s), ["tracks"])["tracks"]
        gen_s = truth.tracks.xyz[clip.meta(int(s))["frame_index"]].astype(np.float32)
        gen_t = truth.tracks.xyz[clip.meta(int(t))["frame_index"]].astype(np.float32)
        nonrigid_px = valid & (tidx >= 0) & ~np.isin(truth.inst[s], list(rigid_ids))
        for r, c in zip(*np.nonzero(nonrigid_px)):
            n = tidx[r, c]
            row = int(np.argmin(np.abs(gen_s - ts["xyz"][n]).sum(1)))  # the generator row of stored track n
            np.testing.assert_array_equal(gen_s[row], ts["xyz"][n])
            np.testing.assert_array_equal(flow[r, c], gen_t[row].astype(np.float64) - gen_s[row])
            checked_tracks += 1
    assert checked_rigid > 1000 and checked_tracks > 0


def test_tracks_are_the_generators_tracks(clips_png, truth):
    (clip,) = clips_png
    d0 = clip.frame(0, ["tracks"])["tracks"]
    # match stored rows to generator rows by their world position at frame 0 (float32 rounding)
    gen_xyz0 = truth.tracks.xyz[0].astype(np.float32)
    rows = [int(np.argmin(np.abs(gen_xyz0 - x).sum(1))) for x in d0["xyz"][d0["valid"]]]
    for i in range(len(clip)):
        d = clip.frame(i, ["tracks"])["tracks"]
        t = clip.meta(i)["frame_index"]
        sel = d0["valid"]
        np.testing.assert_array_equal(
            d["xyz"][sel][d["valid"][sel]], truth.tracks.xyz[t][rows][d["valid"][sel]].astype(np.float32)
        )
        np.testing.assert_array_equal(d["visible"][sel], truth.tracks.visible[t][rows])


def test_doppler_equals_analytic_radial_velocity(clips_png, truth):
    (clip,) = clips_png
    dt = 1.0 / OPTS["fps"]
    for i in range(len(clip) - 1):
        vr = clip.frame(i, ["doppler"])["doppler"]
        gt_flow, gt_valid = truth.scene_flow(i, i + 1)
        # independent: camera points at t and t+1 written out explicitly
        X = geometry.unproject_depth_z(truth.depth_z[i], truth.K_pix[i], truth.world_from_cam[i])
        p_t = geometry.transform_points(np.linalg.inv(truth.world_from_cam[i]), X)
        p_t1 = geometry.transform_points(np.linalg.inv(truth.world_from_cam[i + 1]), X + gt_flow)
        expected = np.sum(p_t * (p_t1 - p_t), -1) / np.linalg.norm(p_t, axis=-1) / dt
        ok = gt_valid & (truth.depth_z[i] > 0)
        np.testing.assert_allclose(vr[ok], expected[ok], rtol=1e-5, atol=1e-5)
        assert np.all(np.isnan(vr[~ok]))
    assert np.all(np.isnan(clip.frame(len(clip) - 1, ["doppler"])["doppler"])), "last frame has no next frame"


def test_same_seed_same_bytes(tmp_path):
    a = _convert(tmp_path / "a")
    b = _convert(tmp_path / "b")
    assert [c.raw for c in a] == [c.raw for c in b]
    c = _convert(tmp_path / "c", "--seed", "1")
    assert [x.raw for x in c] != [x.raw for x in a]


def test_zstd_exr_option_keeps_depth_and_doppler_bit_exact(tmp_path, clips_png):
    (zclip,) = _convert(tmp_path / "zstd", "--rgb-lossless", "--exr-compression", "zstd")
    (clip,) = clips_png
    for i in range(len(clip)):
        a, b = clip.frame(i, ["depth", "doppler"]), zclip.frame(i, ["depth", "doppler"])
        np.testing.assert_array_equal(a["depth"], b["depth"])
        np.testing.assert_array_equal(a["doppler"], b["doppler"])
    assert sum(len(r["depth.exr"]) for r in zclip.raw) < sum(len(r["depth.exr"]) for r in clip.raw)
