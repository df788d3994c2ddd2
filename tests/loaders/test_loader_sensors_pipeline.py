"""Simulated sensors inside the loader: configuration (presets, suites, overrides, validation), what they
may change (only cond_*, only where has_* is set), determinism across runs and workers, the per-sample
draws of the worker, and CPU == CUDA draws (skipped without a GPU)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from loader_testlib import batch_digest, small_config

from loaders import build_loader
from loaders.config import LoaderConfig
from loaders.expand import COND_KEYS, expand_batch
from loaders.noise import normal_at, uniform_at
from loaders.sample import view_times
from loaders.sensors import SUITES, LidarConfig, PoseDriftConfig, RadarConfig, SensorsConfig

ALL_COND = {
    "any_probability": 1.0,
    "keep_ray_dirs": 1.0,
    "keep_depth_along_ray": 1.0,
    "keep_cam_quats": 1.0,
    "keep_cam_trans": 1.0,
    "keep_doppler": 1.0,
    "view_dropout": 0.2,
}


def _entry(**over):
    return {"name": "a", "path": "x", "weight": 1.0, **over}


def _cfg(sensors):
    return LoaderConfig.from_dict({"datasets": [_entry(sensors=sensors)], "batches_per_epoch": 1}).datasets[0].sensors


def test_sensors_config_by_suite_preset_and_overrides():
    assert _cfg("automotive") == SUITES["automotive"]
    s = _cfg({"lidar": "lidar128", "pose": {"preset": "vio_mono", "fallback_fps": 10}, "probability": 0.5})
    assert s.lidar.num_rings == 128 and s.pose.scale_sigma > 0 and s.pose.fallback_fps == 10.0 and s.probability == 0.5
    assert s.depth_camera is None and s.radar is None and s.any()
    s = _cfg({"radar": {"max_returns": 64, "velocity_noise": 0.2}})
    assert s.radar == RadarConfig(max_returns=64, velocity_noise=0.2)
    assert _cfg(None) is None
    assert not SensorsConfig().any()


@pytest.mark.parametrize(
    "bad, msg",
    [
        ("nope", "unknown preset 'nope'"),
        ({"lidar": "lidar9000"}, "unknown preset 'lidar9000'"),
        ({"lidar": {"preset": "lidar32", "rings": 3}}, "unknown key(s) ['rings']"),
        ({"lidar": "lidar32", "depth_camera": "stereo_d435"}, "at most one depth sensor"),
        ({"lidar": {"dropout": 1.5}}, "sensors.lidar.dropout"),
        ({"depth_camera": {"kind": "sonar"}}, "'sonar' not in"),
        ({"depth_camera": {"min_range_m": 5.0, "max_range_m": 1.0}}, "max_range_m"),
        ({"radar": {"max_returns": 0}}, "max_returns"),
        ({"pose": {"translation_walk_m": -1}}, "translation_walk_m"),
        ({"lidar": {"elevation_range_deg": [10, -10]}}, "elevation_range_deg"),
        ({"probability": 2}, "sensors.probability"),
    ],
)
def test_sensors_config_rejects(bad, msg):
    with pytest.raises(ValueError) as e:
        _cfg(bad)
    assert msg in str(e.value)


def test_lidar_elevations_even_or_given():
    assert LidarConfig(num_rings=3, elevation_range_deg=(-10.0, 10.0)).elevations() == (-10.0, 0.0, 10.0)
    assert LidarConfig(elevations_deg=(5.0, -2.0)).elevations() == (-2.0, 5.0)


def _with_sensors(cfg, sensors):
    return dataclasses.replace(cfg, datasets=tuple(dataclasses.replace(d, sensors=sensors) for d in cfg.datasets))


def _batches(cfg, **kw):
    return list(build_loader(cfg, **kw))


SUITE = dataclasses.replace(
    SUITES["automotive"],
    lidar=dataclasses.replace(SUITES["automotive"].lidar, num_rings=64, azimuth_resolution_deg=0.5),
    radar=dataclasses.replace(SUITES["automotive"].radar, ghost_probability=0.3),
)


def test_only_conditioning_changes_and_only_where_given(data_root):
    """Same seed with and without sensors: every target, flag and image is identical; the conditioning differs,
    and is still 0 wherever its has_* flag is False."""
    base = small_config(data_root, conditioning=ALL_COND, batches_per_epoch=3)
    exact = _batches(base)
    sim = _batches(_with_sensors(base, SUITE))
    changed = set()
    for e, s in zip(exact, sim):
        assert e.keys() == s.keys()
        for k, v in e.items():
            if k in COND_KEYS:
                if not torch.equal(v, s[k]):
                    changed.add(k)
            elif torch.is_tensor(v):
                assert torch.equal(v, s[k]), k
            else:
                assert v == s[k], k
        for m, k in (
            ("ray_dirs", "cond_ray_dirs"),
            ("depth_along_ray", "cond_depth_along_ray"),
            ("cam_quats", "cond_cam_quats"),
            ("cam_trans", "cond_cam_trans"),
            ("doppler", "cond_doppler"),
        ):
            off = ~s[f"has_{m}"]
            assert not bool(s[k][off].any()), k
        # LiDAR returns are a subset of the valid pixels, fewer than the dense depth
        got = s["cond_depth_along_ray"][:, :, 0] > 0
        assert not bool((got & ~s["gt_valid"]).any())
        assert int(got.sum()) < int((e["cond_depth_along_ray"] > 0).sum())
        # the reference pose stays the identity under drift
        given = s["has_cam_trans"][:, 0]
        assert not bool(s["cond_cam_trans"][:, 0][given].any())
    assert changed == set(COND_KEYS), changed


def test_exact_inputs_and_probability_zero(data_root):
    base = small_config(data_root, conditioning=ALL_COND, batches_per_epoch=2)
    exact = _batches(base)
    off = _batches(_with_sensors(base, dataclasses.replace(SUITE, probability=0.0)))
    assert [batch_digest(b) for b in exact] == [batch_digest(b) for b in off]
    # the packed form carries the configs; exact_inputs returns the unsimulated inputs beside the simulated ones
    for e, packed in zip(exact, build_loader(_with_sensors(base, SUITE), packed=True)):
        out = expand_batch(packed, exact_inputs=True)
        for k in COND_KEYS:
            assert torch.equal(out[f"exact_{k}"], e[k]), k
        assert not torch.equal(out["cond_depth_along_ray"], e["cond_depth_along_ray"])
        again = expand_batch(packed)  # expanding the same packed batch again: same result (nothing written into it)
        for k in COND_KEYS:
            assert torch.equal(again[k], out[k]), k


def test_same_seed_same_bytes_with_and_without_workers(data_root):
    cfg = _with_sensors(small_config(data_root, conditioning=ALL_COND, batches_per_epoch=2), SUITE)
    a = [batch_digest(b) for b in _batches(cfg)]
    assert a == [batch_digest(b) for b in _batches(cfg)]
    w = [batch_digest(b) for b in _batches(dataclasses.replace(cfg, num_workers=1))]
    assert a == w
    other = [batch_digest(b) for b in _batches(dataclasses.replace(cfg, seed=cfg.seed + 1))]
    assert a != other


def test_sample_probability_is_drawn_per_sample(data_root):
    cfg = _with_sensors(
        small_config(data_root, conditioning=ALL_COND, batches_per_epoch=6),
        SensorsConfig(probability=0.5, lidar=LidarConfig()),
    )
    on = torch.cat([p["sensor_on"] for p in build_loader(cfg, packed=True)])
    assert 0 < int(on.sum()) < len(on)


def test_view_times_from_timestamps_or_fallback_fps():
    metas = [
        {"timestamp": 10.5, "frame_index": 3},
        {"timestamp": 10.0, "frame_index": 2},
        {"timestamp": 11.5, "frame_index": 5},
    ]
    np.testing.assert_allclose(view_times(metas, None, "x"), [0.0, -0.5, 1.0])
    untimed = [{"timestamp": None, "frame_index": f} for f in (3, 2, 5)]
    np.testing.assert_allclose(view_times(untimed, 10.0, "x"), [0.0, -0.1, 0.2])
    declared = [{**m, "doppler_dt_s": 0.25} for m in untimed]  # the converter's frame interval wins over the fallback
    np.testing.assert_allclose(view_times(declared, 10.0, "x"), [0.0, -0.25, 0.5])
    with pytest.raises(ValueError, match="shard.tar: frames without a timestamp"):
        view_times(untimed, None, "shard.tar")


def test_pose_drift_grows_with_the_clip_time(data_root):
    """Loader level: the drifted translation error of a view grows with |t| (ratio of mean squared errors
    between far and near views over many samples ~ the ratio of times)."""
    cfg = _with_sensors(
        small_config(data_root, conditioning={**ALL_COND, "view_dropout": 0.0}, batches_per_epoch=12),
        SensorsConfig(pose=PoseDriftConfig(rotation_walk_deg=0.0, translation_walk_m=0.1, fallback_fps=10.0)),
    )
    errs, times = [], []
    for p in build_loader(cfg, packed=True):
        b = expand_batch(p)
        errs.append(((b["cond_cam_trans"] - b["gt_cam_trans"]) ** 2).sum(-1).flatten())
        times.append(p["view_time"].abs().flatten())
    e, t = torch.cat(errs).double(), torch.cat(times).double()
    assert float(e[t == 0].max()) == 0.0
    # E|err|^2 = 3 sigma^2 |t|: the regression slope through the origin is within 35 % (a few hundred views)
    slope = float((e * t).sum() / (t * t).sum())
    assert t.max() > 0 and 0.65 * 3 * 0.01 < slope < 1.35 * 3 * 0.01, slope


def test_counter_based_draws_match_their_index():
    """The draws are pure functions of (seed, index): a slice of indices gives the same values as the whole."""
    seed = torch.tensor([[7], [8]])
    idx = torch.arange(1000)
    u, n = uniform_at(seed, idx), normal_at(seed, idx)
    assert torch.equal(u[:, 500:], uniform_at(seed, idx[500:])) and torch.equal(
        n[:, 123:124], normal_at(seed, idx[123:124])
    )
    assert not torch.equal(u[0], u[1])
    assert abs(float(n.mean())) < 0.1 and abs(float(n.std()) - 1) < 0.05 and 0.45 < float(u.mean()) < 0.55


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device (run on a GPU machine)")
def test_cuda_sensor_draws_equal_cpu(data_root):
    """On a GPU: the same uniforms bit for bit, the same normals to float32 rounding of log/cos, and the
    simulated inputs of a batch equal the CPU's (return masks exactly where no rounding decides them)."""
    seed = torch.arange(16)[:, None]
    idx = torch.arange(4096)
    assert torch.equal(uniform_at(seed.cuda(), idx.cuda()).cpu(), uniform_at(seed, idx))
    torch.testing.assert_close(normal_at(seed.cuda(), idx.cuda()).cpu(), normal_at(seed, idx), rtol=1e-6, atol=1e-6)
    cfg = _with_sensors(small_config(data_root, conditioning=ALL_COND, batches_per_epoch=2), SUITE)
    for packed in build_loader(cfg, packed=True):
        cpu, gpu = expand_batch(packed), expand_batch(packed, "cuda")
        for k in COND_KEYS:
            diff = (gpu[k].cpu() - cpu[k]).abs()
            assert float((diff > 1e-3).float().mean()) < 1e-3, k


def test_metre_noise_on_a_non_metric_dataset_is_refused(data_root):
    """The static multi-view fixture is not metric: LiDAR (noise in metres) is refused with the shard named;
    an intrinsics error (no metres) is fine."""
    from loaders.sensors import IntrinsicsErrorConfig, SensorInputError

    cfg = small_config(
        data_root,
        conditioning=ALL_COND,
        batches_per_epoch=1,
        datasets=[{"name": "static", "path": "static", "weight": 1.0}],
    )
    with pytest.raises(SensorInputError, match=r"static.*not metric.*\['lidar'\]"):
        _batches(_with_sensors(cfg, SensorsConfig(lidar=LidarConfig())))
    b = _batches(_with_sensors(cfg, SensorsConfig(intrinsics=IntrinsicsErrorConfig(focal_rel=0.05))))
    assert not torch.equal(b[0]["cond_ray_dirs"], _batches(cfg)[0]["cond_ray_dirs"])
