"""The sensor simulators of loaders.sensors against their analytic expectations on hand-built scenes
(sensors_testlib.py: pinhole K, rays through integer pixel centres, planes, a sphere of constant range
around the camera, step edges, ramps). The ground truth is always computed here from the geometry
(beam directions projected by hand, ranges from the scene's formula), never from the simulators.

Statistical tolerances: each std / variance check states its relative tolerance and asserts that it is
at least 3.5 standard errors for the sample size used (``std_rel_tol_ok``), so the checks are not
flaky for other seeds; means and fractions are checked to 4 standard errors (clutter counts: 3, as
asked). The draws are counter-based, so every result here is deterministic anyway.
"""

from __future__ import annotations

import itertools
import math
from collections import Counter

import numpy as np
import pytest
import torch
from sensors_testlib import (
    CX,
    CY,
    FX,
    FY,
    H,
    Views,
    W,
    azimuth_steps_in_fov,
    beam_pixels,
    binomial_tol,
    pinhole,
    plane,
    quat_conj,
    quat_mul_np,
    ramp,
    random_unit_quats,
    rotvec_from_quat,
    seeds,
    sphere,
    std_rel_tol_ok,
    step_edge,
)

from loaders.sensors import (
    DepthCameraConfig,
    IntrinsicsErrorConfig,
    LidarConfig,
    PoseDriftConfig,
    RadarConfig,
    perturb_intrinsics,
    simulate_depth_camera,
    simulate_lidar,
    simulate_pose,
    simulate_radar,
)
from loaders.sensors.camera import drift_walk

# 60 rings 1 degree apart and 0.5 degree azimuth steps: coarser than the pixel pitch (0.29 degrees at the
# centre of the 200 px focal grid), so every beam has a pixel of its own (checked against the analytic
# beam set) and pixel statistics are beam statistics.
DENSE_RINGS = tuple(float(e) for e in range(-30, 30))
COARSE_AZ = 0.5


def lidar(cfg: LidarConfig, v: Views, seed: torch.Tensor) -> np.ndarray:
    return simulate_lidar(cfg, **v.t(), seed=seed).numpy().astype(np.float64)


def depth_cam(cfg: DepthCameraConfig, v: Views, seed: torch.Tensor) -> np.ndarray:
    t = v.t()
    fx = torch.tensor(v.K[:, 0, 0], dtype=torch.float64)
    return simulate_depth_camera(cfg, t["depth_z"], t["valid"], fx, seed).numpy().astype(np.float64)


def radar(cfg: RadarConfig, v: Views, vr: np.ndarray, seed: torch.Tensor):
    t = v.t()
    vm, ret = simulate_radar(
        cfg, t["depth_z"], t["valid"], torch.tensor(vr, dtype=torch.float32), t["x"], t["y"], t["K"], seed
    )
    return vm.numpy().astype(np.float64), ret.numpy()


def assert_std(sample: np.ndarray, expected: float, rel: float, what: str):
    n = sample.size
    assert std_rel_tol_ok(n, rel), f"{what}: {n} samples too few for a {rel:.0%} std tolerance"
    s = float(np.std(sample))
    assert abs(s / expected - 1.0) <= rel, f"{what}: std {s:.6g} vs expected {expected:.6g} (n = {n})"


def assert_mean(sample: np.ndarray, expected: float, sigma: float, what: str, k: float = 4.0):
    n = sample.size
    m = float(np.mean(sample))
    assert abs(m - expected) <= k * sigma / math.sqrt(n), f"{what}: mean {m:.6g} vs {expected:.6g} (n = {n})"


def assert_var(sample: np.ndarray, expected: float, rel: float, what: str):
    """Variance of zero-mean Gaussian draws about 0 (known mean): relative SE sqrt(2 / n)."""
    n = sample.size
    assert rel >= 3.5 * math.sqrt(2.0 / n), f"{what}: {n} samples too few for a {rel:.0%} variance tolerance"
    var = float(np.mean(sample * sample))
    assert abs(var / expected - 1.0) <= rel, f"{what}: variance {var:.6g} vs expected {expected:.6g} (n = {n})"


def pixel_set(mask2d: np.ndarray) -> set:
    return set(zip(*(a.tolist() for a in np.nonzero(mask2d))))


# ------------------------------------------------------------------------------------------------
# LiDAR


def test_lidar_beams_land_on_their_analytic_pixels():
    """No offset: the returned pixels are exactly the projections of the configured beam directions
    (one return per beam: the beams are coarser than the pixels), on a sphere of constant range."""
    cfg = LidarConfig(elevations_deg=DENSE_RINGS, azimuth_resolution_deg=COARSE_AZ, range_noise_m=0.0)
    beams = beam_pixels(DENSE_RINGS, COARSE_AZ)
    pix = [b["pix"] for b in beams]
    assert len(set(pix)) == len(pix), "test setup: two beams share a pixel"
    out = lidar(cfg, sphere(8.0), seeds(1))[0]
    assert pixel_set(out > 0) == set(pix)
    np.testing.assert_allclose(out[out > 0], 8.0, rtol=1e-6)


@pytest.mark.parametrize(
    "a,b,R", [(0.05, 0.0, 8.0), (0.0, 0.01, 8.0), (0.0, 0.01, 3.0)], ids=["pure_a", "pure_b_8m", "pure_b_3m"]
)
def test_lidar_range_noise_constant_range(a, b, R):
    """Sphere of radius R around the camera (true range exactly R on every ray): std of return - R
    within 5 % of a + b R, mean 0 within 4 standard errors; 2 views x ~8900 beams."""
    cfg = LidarConfig(
        elevations_deg=DENSE_RINGS,
        azimuth_resolution_deg=COARSE_AZ,
        range_noise_m=a,
        range_noise_rel=b,
        mixed_pixel_probability=0.0,
    )
    v = sphere(R, n=2)
    out = lidar(cfg, v, seeds(2, base=7))
    m = out > 0
    n_beams = len(beam_pixels(DENSE_RINGS, COARSE_AZ))
    assert m.sum() == 2 * n_beams  # every beam returns (noise << R), one per pixel
    res = out[m] - R
    sigma = a + b * R
    assert_std(res, sigma, 0.05, "range noise")
    assert_mean(res, 0.0, sigma, "range noise mean")


def test_lidar_range_noise_grows_with_range_on_a_plane():
    """Fronto-parallel plane z = 4: the range along the ray goes from 4 (centre) to ~5.1 (corners); the
    residual normalised by a + b r (r the true range of the pixel's ray) has unit std in the near and
    the far half of the returns alike (a mis-scaled b would split them)."""
    a, b = 0.005, 0.02
    cfg = LidarConfig(elevations_deg=DENSE_RINGS, azimuth_resolution_deg=COARSE_AZ, range_noise_m=a, range_noise_rel=b)
    v = plane(4.0, n=3)
    out = lidar(cfg, v, seeds(3, base=99))
    m = out > 0
    r = v.range[m]
    zres = (out[m] - r) / (a + b * r)
    near = r < np.median(r)
    assert_std(zres[near], 1.0, 0.05, "normalised noise, near half")
    assert_std(zres[~near], 1.0, 0.05, "normalised noise, far half")
    assert_mean(zres, 0.0, 1.0, "normalised noise mean")
    # and unnormalised: the far half is noisier by the ratio of the mean sigmas
    ratio = np.std(out[m][~near] - r[~near]) / np.std(out[m][near] - r[near])
    expect = np.sqrt(np.mean((a + b * r[~near]) ** 2) / np.mean((a + b * r[near]) ** 2))
    assert abs(ratio / expect - 1) < 0.08


RING_ELEVATIONS = (-45.0, -35.0, -20.0, -5.0, 0.0, 3.0, 15.0, 28.0, 33.0, 50.0)
# vertical FOV of the grid: |elevation| < atan(120.5 / 200) = 31.07 deg at the centre column
RINGS_IN_FOV = (-20.0, -5.0, 0.0, 3.0, 15.0, 28.0)


def test_lidar_ring_count_rows_and_azimuth_steps():
    az = 0.7
    cfg = LidarConfig(elevations_deg=RING_ELEVATIONS, azimuth_resolution_deg=az, range_noise_m=0.0)
    v = plane(6.0)
    out = lidar(cfg, v, seeds(1))[0]
    rows, cols = np.nonzero(out > 0)
    x, y = v.x[0][rows, cols], v.y[0][rows, cols]
    el = np.degrees(np.arctan2(-y, np.hypot(x, 1.0)))
    cfg_el = np.array(RING_ELEVATIONS)
    nearest = cfg_el[np.abs(el[:, None] - cfg_el[None]).argmin(1)]
    # half a pixel (0.14 deg) of elevation quantisation
    assert np.abs(el - nearest).max() < 0.2
    seen = sorted(set(nearest.tolist()))
    assert seen == list(RINGS_IN_FOV)
    assert math.degrees(math.atan(120.5 / FY)) < 33.0 and math.degrees(math.atan(120.5 / FY)) > 28.0
    # the ring at elevation 0 is the horizon row v = cy (y = 0), including the centre column
    ring0 = nearest == 0.0
    assert set(rows[ring0].tolist()) == {int(CY)}
    assert out[int(CY), int(CX)] > 0
    # returns per ring: the azimuth steps within the horizontal FOV, for every ring that stays inside
    # the image over the whole horizontal FOV (|tan e| / cos(a_max) fy < 119.5)
    n_az = azimuth_steps_in_fov(az)
    a_max = math.atan(160.5 / FX)
    per_ring = Counter(nearest.tolist())
    for e in RINGS_IN_FOV:
        if abs(math.tan(math.radians(e))) / math.cos(a_max) * FY < 119.5:
            assert per_ring[e] == n_az, (e, per_ring[e], n_az)
    assert per_ring[28.0] < n_az  # clipped by the top of the image at the sides
    assert n_az == sum(
        1
        for j in range(-200, 201)
        if 0 <= math.floor(CX + FX * math.tan(math.radians(j * az)) + 0.5) < W and abs(j * az) < 90
    )


def test_lidar_evenly_spaced_rings_from_range():
    """num_rings over elevation_range_deg: 7 rings over (-30, 30) = every 10 deg; those inside the
    vertical FOV (+-31 deg: all 7) are seen, at the analytic rows of the centre column."""
    cfg = LidarConfig(num_rings=7, elevation_range_deg=(-30.0, 30.0), azimuth_resolution_deg=1.0, range_noise_m=0.0)
    out = lidar(cfg, plane(5.0), seeds(1))[0]
    col = out[:, int(CX)]
    rows = sorted(np.nonzero(col > 0)[0].tolist())
    expect = sorted(math.floor(CY - FY * math.tan(math.radians(e)) + 0.5) for e in (-30, -20, -10, 0, 10, 20, 30))
    assert rows == expect


def test_lidar_dropout_fraction():
    """Dropout p: the kept returns are a subset of the no-dropout returns (same values: the noise is
    indexed by beam), and the kept fraction is 1 - p within 4 binomial standard errors."""
    p = 0.3
    base = LidarConfig(elevations_deg=DENSE_RINGS, azimuth_resolution_deg=COARSE_AZ, range_noise_m=0.02)
    v = sphere(8.0, n=2)
    sd = seeds(2, base=5)
    full = lidar(base, v, sd)
    drop = lidar(LidarConfig(**{**base.__dict__, "dropout": p}), v, sd)
    n0 = int((full > 0).sum())
    assert not ((drop > 0) & ~(full > 0)).any()
    np.testing.assert_array_equal(drop[drop > 0], full[drop > 0])
    frac = (drop > 0).sum() / n0
    assert abs(frac - (1 - p)) <= binomial_tol(n0, p)


def test_lidar_max_and_min_range():
    cfg = LidarConfig(
        elevations_deg=DENSE_RINGS,
        azimuth_resolution_deg=COARSE_AZ,
        range_noise_m=0.0,
        min_range_m=1.0,
        max_range_m=10.0,
    )
    n_beams = len(beam_pixels(DENSE_RINGS, COARSE_AZ))
    assert (lidar(cfg, sphere(12.0), seeds(1)) == 0).all()  # beyond max_range: nothing
    assert (lidar(cfg, plane(10.5), seeds(1)) == 0).all()  # every ray's range >= 10.5
    assert (lidar(cfg, sphere(0.8), seeds(1)) == 0).all()  # nearer than min_range
    assert int((lidar(cfg, sphere(9.9), seeds(1)) > 0).sum()) == n_beams
    # a plane at z = 8.1: the range 8.1 |ray| crosses 10 inside the image; returns exactly at the beam
    # pixels whose ray range is <= 10 (none is within 1e-4 of 10: no float32 ties)
    v = plane(8.1)
    out = lidar(cfg, v, seeds(1))[0]
    beams = {b["pix"] for b in beam_pixels(DENSE_RINGS, COARSE_AZ)}
    assert min(abs(v.range[0][p] - 10.0) for p in beams) > 1e-4
    expect = {p for p in beams if v.range[0][p] <= 10.0}
    assert 0 < len(expect) < len(beams)
    assert pixel_set(out > 0) == expect


def _edge_cfg(prob: float, **kw) -> LidarConfig:
    return LidarConfig(
        **{
            "elevations_deg": (0.0,),
            "azimuth_resolution_deg": 0.1,
            "range_noise_m": 0.0,
            "mixed_pixel_probability": prob,
            "edge_threshold": 0.1,
            **kw,
        }
    )


def test_lidar_mixed_pixels_at_a_step_edge():
    """Planes at z = 5 (u < 160) and z = 10 (u >= 160), one ring on the horizon, 0.1 deg azimuth (every
    column hit, several beams per pixel), no noise. The columns next to the edge (159, 160) are mixed
    pixels strictly between the two depths with probability 1 and exact surface depths with
    probability 0; every other column is always exact."""
    edge = 160
    v = step_edge(5.0, 10.0, edge, n=8)
    sd = seeds(8, base=3)
    row = int(CY)
    cols = np.arange(W)
    adjacent = (cols == edge - 1) | (cols == edge)
    truth_z = np.where(cols < edge, 5.0, 10.0)
    norm = v.norm[0][row]
    for prob in (0.0, 1.0):
        out = lidar(_edge_cfg(prob), v, sd)
        assert (out[:, row] > 0).all()  # every column of the horizon row returns
        others = np.delete(np.arange(H), row)
        assert (out[:, others] == 0).all()
        z = out[:, row] / norm  # z of the return along the pixel's ray
        np.testing.assert_allclose(
            z[:, ~adjacent], np.broadcast_to(truth_z[~adjacent], z[:, ~adjacent].shape), rtol=1e-6
        )
        if prob == 0.0:
            np.testing.assert_allclose(
                z[:, adjacent], np.broadcast_to(truth_z[adjacent], z[:, adjacent].shape), rtol=1e-6
            )
        else:
            za = z[:, adjacent]
            assert ((za > 5.0 + 1e-6) & (za < 10.0 - 1e-6)).all(), za
            assert len(np.unique(np.round(za, 4))) == za.size  # a spread, not a fixed value


def test_lidar_mixed_pixel_probability_fraction():
    """Probability 0.5, one beam per pixel (0.5 deg, 60 rings): the beam in the edge column 160 of each
    ring is mixed (strictly between 5 and 10) in half the cases within 4 binomial standard errors
    (60 views x 60 rings: +-0.033)."""
    edge = 160
    n = 60
    v = step_edge(5.0, 10.0, edge, n=n)
    out = lidar(_edge_cfg(0.5, elevations_deg=DENSE_RINGS, azimuth_resolution_deg=COARSE_AZ), v, seeds(n, base=11))
    got = out[:, :, edge][out[:, :, edge] > 0]
    r_true = v.range[:, :, edge][out[:, :, edge] > 0]  # z = 10 on the ray of the pixel
    norm = v.norm[:, :, edge][out[:, :, edge] > 0]
    assert got.size >= 50 * n
    # a mixed range lies between the foreground's and the background's ranges of the 3 x 3 footprint,
    # whose rays' norms differ from the pixel's by < 1 %
    exact = np.isclose(got, r_true, rtol=1e-6)
    mixed = ~exact & (got > 0.99 * 5.0 * norm) & (got < 1.01 * 10.0 * norm)
    assert (mixed | exact).all()
    assert abs(mixed.mean() - 0.5) <= binomial_tol(got.size, 0.5)


OFFSET = (0.5, 0.3, 0.0)
OFFSET_RINGS = (-20.0, -10.0, 0.0, 10.0)


def test_lidar_offset_returns_lie_on_the_plane():
    """Scanner 0.5 m right, 0.3 m down of the camera, plane z = 5, no noise: every return's depth along
    the camera ray is the pixel's true depth along the ray (the returned point is on the surface)."""
    cfg = LidarConfig(elevations_deg=OFFSET_RINGS, azimuth_resolution_deg=COARSE_AZ, offset_m=OFFSET, range_noise_m=0.0)
    v = plane(5.0)
    out = lidar(cfg, v, seeds(1))[0]
    m = out > 0
    assert m.sum() > 100
    np.testing.assert_allclose(out[m], v.range[0][m], rtol=1e-6)


def test_lidar_offset_parallax_resolved():
    """The same scene: the returns are the beams from the scanner centre o, hitting the plane at
    o + s d with s = (5 - o_z) / d_z, at that point's pixel. Hence every analytic beam that lands in the
    image returns, at its own pixel (beams within 0.15 px of a rounding boundary are not compared), and
    the ring at elevation 0 is the row cy + fy o_y / z = 132."""
    cfg = LidarConfig(elevations_deg=OFFSET_RINGS, azimuth_resolution_deg=COARSE_AZ, offset_m=OFFSET, range_noise_m=0.0)
    v = plane(5.0)
    out = lidar(cfg, v, seeds(1))[0]
    beams = beam_pixels(OFFSET_RINGS, COARSE_AZ, offset=OFFSET, plane_z=5.0)
    sure = {b["pix"] for b in beams if b["margin"] > 0.15}
    # a beam within 0.15 px of a rounding boundary may land on either neighbour (the fixed point uses
    # the surface point of the pixel centre)
    unsure = {
        (r + dr, c + dc)
        for b in beams
        if b["margin"] <= 0.15
        for r, c in [b["pix"]]
        for dr in (-1, 0, 1)
        for dc in (-1, 0, 1)
    }
    got = pixel_set(out > 0)
    missing, extra = sure - got, got - sure - unsure
    assert not missing and not extra, f"{len(missing)} beams missing, {len(extra)} returns at no beam's pixel"
    ring0 = {p for b in beams if b["ring"] == 2 for p in [b["pix"]]}
    assert {r for r, _ in ring0} == {int(CY + FY * OFFSET[1] / 5.0)}


# ------------------------------------------------------------------------------------------------
# depth camera


@pytest.mark.parametrize(
    "z,focal,b,sd_px",
    [(2.0, None, 0.05, 0.05), (3.0, 430.0, 0.05, 0.08), (6.0, None, 0.12, 0.05)],
    ids=["grid_fx_2m", "focal_430_3m", "grid_fx_6m"],
)
def test_stereo_depth_noise(z, focal, b, sd_px):
    """Plane at z, no disparity quantisation: std(z' - z) within 5 % of z^2 sigma_d / (f b); the mean
    bias is the second-order z (sigma_d / d)^2 of 1 / disparity (checked to 4 standard errors)."""
    cfg = DepthCameraConfig(
        kind="stereo",
        baseline_m=b,
        focal_px=focal,
        disparity_noise_px=sd_px,
        disparity_step_px=0.0,
        min_range_m=0.1,
        max_range_m=20.0,
        edge_threshold=0.05,
        dropout=0.0,
    )
    v = plane(z, n=2)
    out = depth_cam(cfg, v, seeds(2, base=21))
    assert (out > 0).all()
    f = FX if focal is None else focal
    d = f * b / z
    sigma = z * z * sd_px / (f * b)
    assert sd_px / d < 0.02  # the small-noise regime of the first-order formula
    res = out.ravel() - z
    assert_std(res, sigma, 0.05, "stereo depth noise")
    assert_mean(res, z * (sd_px / d) ** 2, sigma, "stereo depth bias")


def test_stereo_disparity_quantisation():
    """No noise, step q = 0.25 px: every z' is f b / (k q) with k = round(f b / (z q)) (nearest level)."""
    q, b = 0.25, 0.05
    cfg = DepthCameraConfig(
        kind="stereo",
        baseline_m=b,
        disparity_noise_px=0.0,
        disparity_step_px=q,
        min_range_m=0.1,
        max_range_m=20.0,
        edge_threshold=0.0,
    )
    v = ramp(0.5, 8.0)
    out = depth_cam(cfg, v, seeds(1))[0]
    assert (out > 0).all()
    fb = FX * b
    k = fb / (out * q)
    np.testing.assert_allclose(k, np.round(k), atol=1e-4)
    np.testing.assert_array_equal(np.round(k), np.round(fb / (v.z[0] * q)))
    assert len(np.unique(np.round(k))) > 30  # many levels along the ramp


@pytest.mark.parametrize("kind", ["stereo", "tof"])
def test_depth_camera_range_holes(kind):
    """Ramp z 0.1 .. 12, no noise, no edge holes: holes exactly where z < 0.3 or z > 10. With the edge
    threshold 0.05 the ramp's 3 x 3 spread 2 x 11.9 / 319 exceeds 0.05 z only where z < 1.49: edge holes
    exactly there (a smooth surface is an edge once its slope is steep enough)."""
    cfg = DepthCameraConfig(
        kind=kind,
        disparity_noise_px=0.0,
        disparity_step_px=0.0,
        tof_noise_rel=0.0,
        quantum_m=0.0,
        min_range_m=0.3,
        max_range_m=10.0,
        edge_threshold=0.0,
    )
    v = ramp(0.1, 12.0)
    out = depth_cam(cfg, v, seeds(1))[0]
    z = v.z[0]
    inside = (z >= 0.3) & (z <= 10.0)
    assert inside.any() and (~inside).any()
    np.testing.assert_array_equal(out > 0, inside)
    np.testing.assert_allclose(out[inside], z[inside], rtol=1e-5)
    # invalid geometry is a hole too
    valid = np.ones_like(z, bool)
    valid[100:140, 100:200] = False
    out2 = depth_cam(cfg, Views(z, valid), seeds(1))[0]
    assert (out2[~valid] == 0).all()
    out3 = depth_cam(DepthCameraConfig(**{**cfg.__dict__, "edge_threshold": 0.05}), v, seeds(1))[0]
    slope = 11.9 / (W - 1)
    cols = np.arange(W)
    # 3 x 3 spread of column u: z(u + 1) - z(u - 1) = 2 slope inside, one slope at the image borders
    spread = np.where((cols == 0) | (cols == W - 1), slope, 2 * slope)
    zmin = z[0] - np.where(cols > 0, slope, 0.0)
    edge = spread > 0.05 * zmin
    assert 5 < edge.sum() < 100
    np.testing.assert_array_equal(out3 > 0, inside & ~edge[None])


@pytest.mark.parametrize("kind", ["stereo", "tof"])
def test_depth_camera_edge_holes(kind):
    """Step 2 m | 3 m at column 160 (spread 1 m > 0.05 x 2 m): holes in columns 159 and 160 only; a step
    2 m | 2.08 m (spread 0.08 < 0.1) makes no holes."""
    cfg = DepthCameraConfig(
        kind=kind,
        disparity_noise_px=0.0,
        disparity_step_px=0.0,
        tof_noise_rel=0.0,
        quantum_m=0.0,
        min_range_m=0.2,
        max_range_m=10.0,
        edge_threshold=0.05,
    )
    out = depth_cam(cfg, step_edge(2.0, 3.0, 160), seeds(1))[0]
    hole_cols = np.nonzero((out == 0).any(0))[0].tolist()
    assert hole_cols == [159, 160]
    assert (out[:, [159, 160]] == 0).all()
    out = depth_cam(cfg, step_edge(2.0, 2.08, 160), seeds(1))[0]
    assert (out > 0).all()


@pytest.mark.parametrize("kind", ["stereo", "tof"])
def test_depth_camera_dropout_fraction(kind):
    p = 0.2
    cfg = DepthCameraConfig(kind=kind, dropout=p, min_range_m=0.2, max_range_m=10.0)
    out = depth_cam(cfg, plane(2.0, n=2), seeds(2, base=8))
    frac = float((out == 0).mean())
    assert abs(frac - p) <= binomial_tol(out.size, p)


@pytest.mark.parametrize("z,a,b", [(1.0, 0.005, 0.01), (4.0, 0.005, 0.01), (3.0, 0.02, 0.0)])
def test_tof_depth_noise(z, a, b):
    """ToF without quantum: std(z' - z) within 5 % of tof_noise_m + tof_noise_rel z, mean 0."""
    cfg = DepthCameraConfig(
        kind="tof", tof_noise_m=a, tof_noise_rel=b, quantum_m=0.0, min_range_m=0.1, max_range_m=10.0
    )
    out = depth_cam(cfg, plane(z, n=2), seeds(2, base=31))
    assert (out > 0).all()
    sigma = a + b * z
    res = out.ravel() - z
    assert_std(res, sigma, 0.05, "tof noise")
    assert_mean(res, 0.0, sigma, "tof noise mean")


def test_tof_quantum():
    """quantum 1 cm: every z' is a multiple of 1 cm; the std is that of the Gaussian plus the rounding's
    q^2 / 12 (Sheppard) within 5 %."""
    q, z, a = 0.01, 2.0, 0.02
    cfg = DepthCameraConfig(
        kind="tof", tof_noise_m=a, tof_noise_rel=0.0, quantum_m=q, min_range_m=0.1, max_range_m=10.0
    )
    out = depth_cam(cfg, plane(z, n=2), seeds(2, base=41))
    k = out / q
    np.testing.assert_allclose(k, np.round(k), atol=1e-3)
    assert len(np.unique(np.round(k))) > 8
    assert_std(out.ravel() - z, math.sqrt(a * a + q * q / 12), 0.05, "quantised tof noise")


# ------------------------------------------------------------------------------------------------
# pose drift

N_POSE = 20000  # samples: per-axis variance relative SE sqrt(2 / 20000) = 1 %; tolerance 5 % = 5 SE
TIMES_FWD = [0.0, 0.5, 1.0, 2.0, 4.0]
TIMES_MIXED = [1.0, -2.0, 0.0, 3.0, -0.5]  # both sides of the reference, unsorted


def _pose_run(cfg: PoseDriftConfig, times, n=N_POSE, seed_base=1000):
    rng = np.random.default_rng(0)
    V = len(times)
    q = random_unit_quats((n, V), rng)
    t = rng.normal(size=(n, V, 3))
    ref = np.asarray(times) == 0
    q[:, ref] = [0.0, 0.0, 0.0, 1.0]
    t[:, ref] = 0.0
    tt = torch.tensor(np.broadcast_to(np.asarray(times, dtype=np.float64), (n, V)).copy())
    qo, to = simulate_pose(
        cfg, torch.tensor(q, dtype=torch.float32), torch.tensor(t, dtype=torch.float32), tt, seeds(n, base=seed_base)
    )
    q32 = torch.tensor(q, dtype=torch.float32).double().numpy()
    t32 = torch.tensor(t, dtype=torch.float32).double().numpy()
    return q32, t32, qo.double().numpy(), to.double().numpy()


@pytest.mark.parametrize("times", [TIMES_FWD, TIMES_MIXED], ids=["forward", "both_sides"])
def test_pose_drift_variance_grows_linearly(times):
    """Translation error t' - t and rotation error rotvec(q' q^-1) (drift on the left, in the reference
    frame): per-axis variance sigma^2 |t_k| within 5 % (20000 samples); the covariance of two views on
    the same side is sigma^2 min(|t_i|, |t_j|) (Wiener: increments independent of earlier values), views
    on opposite sides are uncorrelated; the reference view is exactly the identity."""
    rot_deg, tr = 3.0, 0.02
    cfg = PoseDriftConfig(rotation_walk_deg=rot_deg, translation_walk_m=tr)
    q, t, qo, to = _pose_run(cfg, times)
    ref = times.index(0.0)
    np.testing.assert_array_equal(qo[:, ref], np.broadcast_to([0.0, 0.0, 0.0, 1.0], qo[:, ref].shape))
    np.testing.assert_array_equal(to[:, ref], 0.0)
    np.testing.assert_allclose(np.linalg.norm(qo, axis=-1), 1.0, atol=1e-6)
    assert (qo[..., 3] >= 0).all()
    errs = {
        "translation": (to - t, tr),
        "rotation": (rotvec_from_quat(quat_mul_np(qo, quat_conj(q))), math.radians(rot_deg)),
    }
    for name, (e, sigma) in errs.items():
        for k, tk in enumerate(times):
            if tk == 0:
                continue
            for ax in range(3):
                assert_var(e[:, k, ax], sigma**2 * abs(tk), 0.05, f"{name} t={tk} axis {ax}")
        for i, ti in enumerate(times):
            for j, tj in enumerate(times):
                if i >= j or ti == 0 or tj == 0:
                    continue
                cov = np.mean(e[:, i] * e[:, j], axis=0)  # per axis
                expect = sigma**2 * min(abs(ti), abs(tj)) if ti * tj > 0 else 0.0
                # SE of a product-moment of two Gaussians: sigma^2 sqrt(|ti||tj| + min^2) / sqrt(n)
                se = sigma**2 * math.sqrt(abs(ti) * abs(tj) + min(abs(ti), abs(tj)) ** 2) / math.sqrt(N_POSE)
                assert np.all(np.abs(cov - expect) <= 4.5 * se), (name, ti, tj, cov, expect)
    # increments between two views on the same side are uncorrelated with the earlier values
    e = to - t
    pos = sorted((tk, k) for k, tk in enumerate(times) if tk > 0)
    for (t1, k1), (t2, k2) in itertools.pairwise(pos):
        inc = e[:, k2] - e[:, k1]
        for ax in range(3):
            c = np.corrcoef(inc[:, ax], e[:, k1, ax])[0, 1]
            assert abs(c) < 4.0 / math.sqrt(N_POSE), (t1, t2, ax, c)
            assert_var(inc[:, ax], tr**2 * (t2 - t1), 0.05, f"increment {t1}->{t2}")


def test_drift_walk_direct():
    """drift_walk with sigma 1: Var W(t) = |t| per axis, opposite sides independent, W(0) = 0, and a view's
    value unchanged when views further from the reference are appended (it depends only on the views
    between it and the reference)."""
    n = N_POSE
    times = torch.tensor([[-1.5, 0.0, 0.25, 1.0, -0.5]], dtype=torch.float64).expand(n, 5)
    w = drift_walk(1.0, times, seeds(n, base=77), 301).numpy()
    np.testing.assert_array_equal(w[:, 1], 0.0)
    for k, tk in enumerate(times[0].tolist()):
        if tk != 0:
            assert_var(w[:, k].ravel(), abs(tk), 0.05, f"W({tk})")
    c = np.corrcoef(w[:, 0, 0], w[:, 3, 0])[0, 1]
    assert abs(c) < 4.0 / math.sqrt(n)
    c = np.corrcoef(w[:, 4, 1], w[:, 2, 1])[0, 1]
    assert abs(c) < 4.0 / math.sqrt(n)


def test_pose_scale_drift():
    """Walks 0, scale_sigma 0.05: log(|t'| / |t|) has std 0.05 within 5 % and mean 0; every view of a
    sample shares the one scale; rotations are untouched."""
    s = 0.05
    cfg = PoseDriftConfig(rotation_walk_deg=0.0, translation_walk_m=0.0, scale_sigma=s)
    q, t, qo, to = _pose_run(cfg, TIMES_MIXED, n=8000)
    moving = [k for k, tk in enumerate(TIMES_MIXED) if tk != 0]
    ratio = np.linalg.norm(to[:, moving], axis=-1) / np.linalg.norm(t[:, moving], axis=-1)  # (n, 4)
    np.testing.assert_allclose(ratio, ratio[:, :1] * np.ones((1, len(moving))), rtol=2e-6)
    # the scale multiplies the whole vector: the direction is unchanged
    np.testing.assert_allclose(to[:, moving], t[:, moving] * ratio[..., None], atol=2e-6)
    logs = np.log(ratio[:, 0])
    assert_std(logs, s, 0.05, "log scale")
    assert_mean(logs, 0.0, s, "log scale mean")
    qs = np.where(q[..., 3:] < 0, -q, q)
    np.testing.assert_allclose(qo, qs, atol=1e-6)


# ------------------------------------------------------------------------------------------------
# intrinsics error


def _K_batch(n, V):
    fx = np.linspace(150.0, 600.0, V)
    K = np.zeros((n, V, 3, 3))
    K[..., 0, 0], K[..., 1, 1] = fx, fx * 1.1
    K[..., 0, 2], K[..., 1, 2], K[..., 2, 2] = 160.0, 120.0, 1.0
    return K


@pytest.mark.parametrize("per_view", [False, True])
def test_intrinsics_error(per_view):
    """fx'/fx - 1 has std focal_rel, cx' - cx and cy' - cy std principal_point_px (each within 5 %,
    n = 20000 draws); fy'/fy - fx'/fx has std aspect_rel; per_view False: one K' error for all views of
    a sample, True: independent per view."""
    n, V = 20000, 3
    fr, ar, pp = 0.01, 0.004, 2.0
    cfg = IntrinsicsErrorConfig(focal_rel=fr, aspect_rel=ar, principal_point_px=pp, per_view=per_view)
    K = _K_batch(n, V)
    sd = seeds(n * V, base=555).view(n, V)
    Kp = perturb_intrinsics(cfg, torch.tensor(K), sd).numpy()
    ef = Kp[..., 0, 0] / K[..., 0, 0] - 1
    ea = Kp[..., 1, 1] / K[..., 1, 1] - Kp[..., 0, 0] / K[..., 0, 0]
    ex, ey = Kp[..., 0, 2] - K[..., 0, 2], Kp[..., 1, 2] - K[..., 1, 2]
    for k in range(V):
        assert_std(ef[:, k], fr, 0.05, f"focal view {k}")
        assert_std(ea[:, k], ar, 0.05, f"aspect view {k}")
        assert_std(ex[:, k], pp, 0.05, f"cx view {k}")
        assert_std(ey[:, k], pp, 0.05, f"cy view {k}")
        assert_mean(ef[:, k], 0.0, fr, "focal mean")
    np.testing.assert_array_equal(Kp[..., 2, :], K[..., 2, :])
    np.testing.assert_array_equal(Kp[..., 1, 0], 0.0)
    np.testing.assert_array_equal(Kp[..., 0, 1], 0.0)
    if not per_view:
        for e in (ef, ea, ex, ey):
            np.testing.assert_allclose(e, e[:, :1] * np.ones((1, V)), atol=1e-12)
    else:
        for e in (ef, ex, ey):
            assert (e[:, 0] != e[:, 1]).all()
            assert abs(np.corrcoef(e[:, 0], e[:, 2])[0, 1]) < 4.0 / math.sqrt(n)


# ------------------------------------------------------------------------------------------------
# radar


def _cells(v: Views, mask: np.ndarray, cfg: RadarConfig) -> np.ndarray:
    """My binning of returned pixels (N, H, W mask) into (view, range, azimuth, elevation) cells, from the
    pixel's true 3D point: a = atan2(X, Z), e = atan2(-Y, hypot(X, Z)), round(a / da), round(e / de),
    floor(r / dr)."""
    n, r, c = np.nonzero(mask)
    z = v.z[n, r, c]
    X, Y = v.x[n, r, c] * z, v.y[n, r, c] * z
    rng = np.sqrt(X * X + Y * Y + z * z)
    a, e = np.arctan2(X, z), np.arctan2(-Y, np.hypot(X, z))
    ia = np.round(a / math.radians(cfg.azimuth_resolution_deg)).astype(np.int64)
    ie = np.round(e / math.radians(cfg.elevation_resolution_deg)).astype(np.int64)
    ir = np.floor(rng / cfg.range_resolution_m).astype(np.int64)
    return np.stack([n, ir, ia, ie], 1)


def test_radar_velocity_noise():
    """Constant radial velocity 3 on a sphere of radius 10; 40 views x 300 returns: std(v' - 3) within 5 %
    of velocity_noise, mean 3."""
    n = 40
    cfg = RadarConfig(
        max_returns=300,
        range_resolution_m=0.4,
        azimuth_resolution_deg=1.6,
        elevation_resolution_deg=2.0,
        velocity_noise=0.1,
        snap_to_cell=False,
    )
    v = sphere(10.0, n=n)
    vm, ret = radar(cfg, v, np.full(v.z.shape, 3.0), seeds(n, base=61))
    assert (ret.sum((1, 2)) == 300).all()
    res = vm[ret] - 3.0
    assert_std(res, 0.1, 0.05, "radar velocity noise")
    assert_mean(res, 0.0, 0.1, "radar velocity mean")


def _radar_scene(n=6):
    """A tilted floor-like scene: a ramp in depth (2 .. 40 m) so many range cells are occupied."""
    return ramp(2.0, 40.0, n=n)


def test_radar_one_return_per_cell_and_max_returns():
    """snap_to_cell False (returns at their scatterer's pixel): no two returns share a cell of my
    binning; with max_returns above the number of occupied cells every cell returns once, below it
    exactly max_returns do."""
    n = 6
    v = _radar_scene(n)
    vr = np.full(v.z.shape, -1.5)
    base = {
        "range_resolution_m": 0.5,
        "azimuth_resolution_deg": 2.0,
        "elevation_resolution_deg": 3.0,
        "velocity_noise": 0.0,
        "snap_to_cell": False,
    }
    occupied = _cells(v, v.valid, RadarConfig(**base))
    n_cells = np.array([len({tuple(c[1:]) for c in occupied[occupied[:, 0] == i]}) for i in range(n)])
    assert (n_cells > 500).all()
    for max_ret in (100, 5000):
        cfg = RadarConfig(max_returns=max_ret, **base)
        vm, ret = radar(cfg, v, vr, seeds(n, base=62))
        cells = _cells(v, ret, cfg)
        for i in range(n):
            ci = [tuple(c[1:]) for c in cells[cells[:, 0] == i]]
            assert len(ci) == len(set(ci)), "two returns in one resolution cell"
            assert len(ci) == min(max_ret, n_cells[i])
        np.testing.assert_allclose(vm[ret], -1.5, atol=1e-6)
        assert (vm[~ret] == 0).all()


def test_radar_candidates_detection_probability_and_max_range():
    """Unknown velocity (NaN) and ranges beyond max_range never return; detection probability 0.5 reports
    half the occupied cells (4 binomial SE)."""
    n = 6
    v = _radar_scene(n)
    vr = np.full(v.z.shape, 2.0)
    vr[:, :, :100] = np.nan
    base = {
        "max_returns": 100000,
        "range_resolution_m": 0.5,
        "azimuth_resolution_deg": 2.0,
        "elevation_resolution_deg": 3.0,
        "max_range_m": 30.0,
        "snap_to_cell": False,
    }
    _vm, ret = radar(RadarConfig(**base), v, vr, seeds(n, base=63))
    cand = np.isfinite(vr) & v.valid & (v.range <= 30.0)
    assert ret.any() and not (ret & ~cand).any()
    n_cells = len({tuple(c) for c in _cells(v, cand, RadarConfig(**base))})
    assert ret.sum() == n_cells
    _, ret_half = radar(RadarConfig(**{**base, "detection_probability": 0.5}), v, vr, seeds(n, base=63))
    assert not (ret_half & ~ret).any()
    assert abs(ret_half.sum() / n_cells - 0.5) <= binomial_tol(n_cells, 0.5)


def test_radar_2d_returns_on_the_horizon():
    """elevation_resolution 180 deg (a 2D radar) with snap_to_cell: every true return is on the horizon row
    v = cy (y = 0), at a column round(cx + fx tan(i da)) of an azimuth cell centre."""
    n = 4
    cfg = RadarConfig(
        max_returns=500,
        range_resolution_m=0.5,
        azimuth_resolution_deg=1.6,
        elevation_resolution_deg=180.0,
        snap_to_cell=True,
    )
    v = _radar_scene(n)
    _vm, ret = radar(cfg, v, np.full(v.z.shape, 1.0), seeds(n, base=64))
    rows = np.nonzero(ret)[1]
    assert ret.sum() > 4 * 40 and set(rows.tolist()) == {int(CY)}
    da = math.radians(1.6)
    centre_cols = {math.floor(CX + FX * math.tan(i * da) + 0.5) for i in range(-60, 61)}
    assert set(np.nonzero(ret)[2].tolist()) <= centre_cols


def test_radar_snapped_returns_at_cell_centres():
    """A 4D radar (elevation 3 deg) with snap_to_cell: every return is at the pixel of an (azimuth,
    elevation) cell centre direction (cos e sin a, -sin e, cos e cos a)."""
    n = 3
    cfg = RadarConfig(
        max_returns=2000,
        range_resolution_m=0.5,
        azimuth_resolution_deg=2.0,
        elevation_resolution_deg=3.0,
        snap_to_cell=True,
    )
    v = _radar_scene(n)
    _, ret = radar(cfg, v, np.full(v.z.shape, 1.0), seeds(n, base=65))
    da, de = math.radians(2.0), math.radians(3.0)
    centres = set()
    for ia in range(-40, 41):
        for ie in range(-20, 21):
            a, e = ia * da, ie * de
            d = (math.cos(e) * math.sin(a), -math.sin(e), math.cos(e) * math.cos(a))
            u, vv = math.floor(CX + FX * d[0] / d[2] + 0.5), math.floor(CY + FY * d[1] / d[2] + 0.5)
            if 0 <= u < W and 0 <= vv < H:
                centres.add((vv, u))
    got = {(r, c) for _, r, c in zip(*np.nonzero(ret))}
    assert len(got) > 200 and got <= centres


def test_radar_clutter_on_empty_views():
    """All-invalid views: only clutter. The mean count over 400 views is clutter_per_frame within 3 SE
    (Poisson-binomial: var ~ lambda), velocities within [-5, 5] and uniform (mean 0, variance 25 / 3
    within 10 %, quarters of the range equally filled within 4 SE)."""
    n, lam, cv = 400, 5.0, 5.0
    h, w = 60, 80  # the expected count per frame does not depend on the grid
    cfg = RadarConfig(clutter_per_frame=lam, clutter_velocity=cv)
    v = Views(np.zeros((n, h, w)), K=pinhole(50.0, 50.0, 40.0, 30.0))
    vm, ret = radar(cfg, v, np.full(v.z.shape, np.nan), seeds(n, base=66))
    counts = ret.sum((1, 2))
    p = lam / (h * w)
    se = math.sqrt(h * w * p * (1 - p) / n)
    assert abs(counts.mean() - lam) <= 3 * se, counts.mean()
    vel = vm[ret]
    assert (np.abs(vel) <= cv).all()
    m = vel.size
    assert abs(vel.mean()) <= 4 * cv / math.sqrt(3 * m)
    assert abs(np.mean(vel**2) / (cv * cv / 3) - 1) < 0.1
    hist = np.histogram(vel, bins=4, range=(-cv, cv))[0]
    assert (np.abs(hist - m / 4) <= 4 * math.sqrt(m * 0.25 * 0.75)).all(), hist
    # clutter sits anywhere in the image: both halves of the rows and the columns get some
    r, c = np.nonzero(ret)[1:]
    assert (r < h / 2).mean() == pytest.approx(0.5, abs=0.1) and (c < w / 2).mean() == pytest.approx(0.5, abs=0.1)


def test_radar_clutter_never_replaces_a_true_return():
    """Heavy clutter (2000 per frame): every true return keeps its pixel and value."""
    n = 8
    base = {
        "max_returns": 300,
        "range_resolution_m": 0.5,
        "azimuth_resolution_deg": 2.0,
        "elevation_resolution_deg": 3.0,
        "snap_to_cell": False,
        "velocity_noise": 0.1,
    }
    v = _radar_scene(n)
    vr = np.full(v.z.shape, 3.0)
    sd = seeds(n, base=67)
    vm0, ret0 = radar(RadarConfig(**base), v, vr, sd)
    vm1, ret1 = radar(RadarConfig(**base, clutter_per_frame=2000.0, clutter_velocity=20.0), v, vr, sd)
    assert not (ret0 & ~ret1).any()
    np.testing.assert_array_equal(vm1[ret0], vm0[ret0])
    extra = ret1 & ~ret0
    # clutter fills the other pixels at rate 2000 / HW: mean count per view within 4 SE (sqrt(2000 / n))
    assert abs(extra.sum() / n - 2000.0 * (1 - ret0.sum() / ret0.size)) < 4 * math.sqrt(2000.0 / n)


def test_radar_ghosts_at_mirrored_rows():
    """Ground 1 m below the radar (mirror y -> 2 h - y), scatterers on a plane z = 10 in rows 50 .. 89
    (above the horizon), ghost probability 1, snap_to_cell False: each true return at (v, u) has a ghost
    at row cy + fy (2 h - Y) / z = 280 - v in the same column with the same velocity, and nothing else
    returns; with probability 0.5 half of them do."""
    n, h, Z = 4, 1.0, 10.0
    z = np.zeros((n, H, W))
    z[:, 50:90] = Z
    v = Views(z)
    vr = np.full(z.shape, np.nan)
    vr[:, 50:90] = np.linspace(-2.0, 2.0, W)[None, None]
    base = {
        "max_returns": 400,
        "range_resolution_m": 0.5,
        "azimuth_resolution_deg": 1.0,
        "elevation_resolution_deg": 1.0,
        "velocity_noise": 0.05,
        "snap_to_cell": False,
        "mount_height_m": h,
    }
    sd = seeds(n, base=68)
    vm0, ret0 = radar(RadarConfig(**base), v, vr, sd)
    vm, ret = radar(RadarConfig(**base, ghost_probability=1.0), v, vr, sd)
    np.testing.assert_array_equal(ret[:, 50:90], ret0[:, 50:90])
    np.testing.assert_array_equal(vm[:, 50:90], vm0[:, 50:90])
    mirror = round(2 * CY + 2 * FY * h / Z)  # 280
    gh = np.zeros_like(ret)
    gh[:, mirror - 89 : mirror - 49] = ret0[:, 50:90][:, ::-1]
    np.testing.assert_array_equal(ret & ~ret0, gh)
    gv = np.zeros_like(vm)
    gv[:, mirror - 89 : mirror - 49] = vm0[:, 50:90][:, ::-1]
    np.testing.assert_array_equal(vm[gh], gv[gh])
    _, ret_half = radar(RadarConfig(**base, ghost_probability=0.5), v, vr, sd)
    n_true = int(ret0.sum())
    n_ghost = int((ret_half & ~ret0).sum())
    assert abs(n_ghost / n_true - 0.5) <= binomial_tol(n_true, 0.5)


# ------------------------------------------------------------------------------------------------
# determinism and independence from the batch


SMALL_H, SMALL_W = 120, 160


def _three_views():
    """Three different views (geometry, K) of a 160 x 120 grid for the batch-independence checks."""
    h, w = SMALL_H, SMALL_W
    Ks = np.stack(
        [
            pinhole(100.0, 100.0, 80.0, 60.0),
            pinhole(fx=75.0, fy=75.0, cx=75.0, cy=55.0),
            pinhole(fx=130.0, fy=125.0, cx=80.0, cy=60.0),
        ]
    )
    z0 = step_edge(4.0, 9.0, 70, h=h, w=w).z[0]
    z1 = np.full((h, w), 1.2)  # a much nearer view: widens the LiDAR's offset margin
    z2 = ramp(3.0, 30.0, h=h, w=w).z[0]
    return Views(np.stack([z0, z1, z2]), K=Ks)


def _sims():
    lid_kw = {
        "elevations_deg": DENSE_RINGS,
        "azimuth_resolution_deg": 0.4,
        "range_noise_m": 0.02,
        "range_noise_rel": 0.01,
        "dropout": 0.1,
        "mixed_pixel_probability": 0.5,
        "max_range_m": 25.0,
    }
    lid = LidarConfig(**lid_kw)
    lid_off = LidarConfig(**lid_kw, offset_m=(0.3, -0.1, 0.05))
    dc = DepthCameraConfig(kind="stereo", dropout=0.05)
    tof = DepthCameraConfig(kind="tof", dropout=0.05)
    rad = RadarConfig(max_returns=200, elevation_resolution_deg=3.0, clutter_per_frame=20.0, ghost_probability=0.3)

    def run_lidar(v, sd):
        return [lidar(lid, v, sd)]

    def run_lidar_offset(v, sd):
        return [lidar(lid_off, v, sd)]

    def run_dc(v, sd):
        return [depth_cam(dc, v, sd), depth_cam(tof, v, sd)]

    def run_radar(v, sd):
        vr = np.broadcast_to(np.linspace(-3, 3, v.w), v.z.shape)
        return list(radar(rad, v, vr, sd))

    return {"lidar": run_lidar, "lidar_offset": run_lidar_offset, "depth_camera": run_dc, "radar": run_radar}


def _sub(v: Views, idx) -> Views:
    return Views(v.z[idx], v.valid[idx], v.K[idx])


@pytest.mark.parametrize("name", ["lidar", "lidar_offset", "depth_camera", "radar"])
def test_image_simulators_deterministic_and_batch_independent(name):
    run = _sims()[name]
    v = _three_views()
    sd = seeds(3, base=900)
    a, b = run(v, sd), run(v, sd)
    for x, y in zip(a, b):
        assert x.tobytes() == y.tobytes()
    c = run(v, sd + 1)
    assert any(x.tobytes() != y.tobytes() for x, y in zip(a, c))
    for i in range(3):
        alone = run(_sub(v, [i]), sd[i : i + 1])
        for x, y in zip(a, alone):
            assert x[i : i + 1].tobytes() == y.tobytes(), f"view {i} depends on the batch"
        # and the same view in another position of another batch
        order = [(i + 1) % 3, i, (i + 2) % 3]
        other = run(_sub(v, order), sd[order])
        for x, y in zip(a, other):
            assert x[i].tobytes() == y[1].tobytes()


def test_pose_and_intrinsics_deterministic_and_batch_independent():
    rng = np.random.default_rng(3)
    n, V = 3, 4
    q = torch.tensor(random_unit_quats((n, V), rng), dtype=torch.float32)
    t = torch.tensor(rng.normal(size=(n, V, 3)), dtype=torch.float32)
    times = torch.tensor([[0.0, 0.3, -0.7, 1.5], [0.0, 5.0, 9.0, -20.0], [2.0, 0.0, -1.0, 0.5]], dtype=torch.float64)
    cfg = PoseDriftConfig(rotation_walk_deg=0.5, translation_walk_m=0.05, scale_sigma=0.02)
    sd = seeds(n, base=901)
    a = simulate_pose(cfg, q, t, times, sd)
    b = simulate_pose(cfg, q, t, times, sd)
    c = simulate_pose(cfg, q, t, times, sd + 1)
    for x, y, w in zip(a, b, c):
        assert x.numpy().tobytes() == y.numpy().tobytes()
        assert x.numpy().tobytes() != w.numpy().tobytes()
    for i in range(n):
        alone = simulate_pose(cfg, q[i : i + 1], t[i : i + 1], times[i : i + 1], sd[i : i + 1])
        for x, y in zip(a, alone):
            assert x[i : i + 1].numpy().tobytes() == y.numpy().tobytes(), f"sample {i} depends on the batch"
    K = torch.tensor(_K_batch(n, V))
    sdv = seeds(n * V, base=902).view(n, V)
    for per_view in (False, True):
        icfg = IntrinsicsErrorConfig(focal_rel=0.01, aspect_rel=0.01, principal_point_px=1.0, per_view=per_view)
        ka, kb = perturb_intrinsics(icfg, K, sdv), perturb_intrinsics(icfg, K, sdv)
        assert ka.numpy().tobytes() == kb.numpy().tobytes()
        assert ka.numpy().tobytes() != perturb_intrinsics(icfg, K, sdv + 1).numpy().tobytes()
        for i in range(n):
            assert (
                perturb_intrinsics(icfg, K[i : i + 1], sdv[i : i + 1]).numpy().tobytes()
                == ka[i : i + 1].numpy().tobytes()
            )
