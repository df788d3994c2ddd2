"""A spinning multi-beam LiDAR rendered from the view's depth: which pixels return, and with what range.

Beams: ring k at elevation e_k (up = -y of the OpenCV camera), azimuth a_j = j * da (a = 0 straight
ahead, positive to the right), direction d = (cos e sin a, -sin e, cos e cos a) in camera axes, from the
scanner centre o = ``offset_m``. A beam is traced through the depth map by fixed-point iteration:
X_i = o + s_i d, p_i = the nearest pixel of K X_i (clamped to the image), s_{i+1} = |Q(p_i) - o| with Q(p)
the surface point of pixel p (its ray times its z depth), kept at s_i where p_i is invalid. With o = 0
one step is exact (p is the pixel nearest to d). With an offset, s_0 is the view's median valid z and
12 steps are taken; the beam returns only if it has converged (o + s d projects back into the image, to
the final pixel), which resolves the parallax for surfaces smooth at the scale of the offset.
Occlusions seen from the scanner but not from the camera are not modelled: only what the camera sees
can return.

A beam returns when its pixel has valid geometry, its true range s lies in [min_range, max_range], it
survives the dropout draw and its measured range is positive. At a depth edge (the 3 x 3 spread of range around the pixel exceeds
``edge_threshold`` times the nearest range) the return is, with ``mixed_pixel_probability``, a mixed pixel
with range s = r_min + w (r_max - r_min), w ~ U(0, 1): the beam's footprint straddles the edge. The
measured range is s + (a + b s) n, n ~ N(0, 1). Two beams landing in one pixel keep the nearer measured
range (the first return). The conditioning depth along the camera ray of the pixel is |o + s_meas (Q - o)
/ |Q - o||, which is s_meas when o = 0.

Every draw is indexed by (the view's seed, the beam's ring and azimuth index over the full turn), so a
beam's noise does not depend on the image size, the crop or the batch.
"""

from __future__ import annotations

import math

import torch

from ..noise import normal_at, substream, uniform_at
from .config import LidarConfig
from .grid import direction, nearest_pixel, neighbour_min_max

_NOISE, _DROP, _MIX, _MIXW = 101, 102, 103, 104
_ITERATIONS_WITH_OFFSET = 12


def simulate_lidar(
    cfg: LidarConfig,
    depth_z: torch.Tensor,
    valid: torch.Tensor,
    x: torch.Tensor,
    y: torch.Tensor,
    K: torch.Tensor,
    seed: torch.Tensor,
) -> torch.Tensor:
    """LiDAR depth along the camera ray (N, H, W) float32, 0 where no return.

    depth_z, valid, x, y: (N, H, W) z depth (0 where invalid), validity and the ray's x and y at z = 1
    through each pixel centre (true intrinsics); K (N, 3, 3) float64 the grid's intrinsics; seed (N,)
    int64 32-bit seeds, one per view."""
    N, H, W = depth_z.shape
    dev = depth_z.device
    f64 = torch.float64
    HW = H * W
    el = torch.tensor(cfg.elevations(), dtype=f64, device=dev) * (math.pi / 180.0)  # (R,)
    da = math.radians(cfg.azimuth_resolution_deg)
    n_turn = int(math.ceil(2.0 * math.pi / da - 1e-9))
    o = torch.tensor(cfg.offset_m, dtype=f64, device=dev)
    has_offset = any(c != 0 for c in cfg.offset_m)  # from the config: no device sync
    # azimuth window: the image's horizontal extent (the azimuth of ray (x, y, 1) is atan(x), monotonic in x),
    # widened by the parallax of the offset at the nearest valid depth; the three numbers it needs come to the
    # host in one transfer (the window sets the beam count), and no full-resolution float64 plane is made
    far = torch.full_like(depth_z, float("inf"))
    lims = torch.stack([torch.where(valid, depth_z, far).amin().to(f64), x.amin().to(f64), x.amax().to(f64)])
    zmin, x_lo, x_hi = lims.tolist()
    zmin = zmin if math.isfinite(zmin) else 1.0
    margin = 2 + (
        int(math.ceil(math.atan(math.hypot(cfg.offset_m[0], cfg.offset_m[2]) / max(zmin, 1e-3)) / da))
        if has_offset
        else 0
    )
    j0 = math.floor(math.atan(x_lo) / da) - margin
    j1 = math.ceil(math.atan(x_hi) / da) + margin
    j1 = min(j1, j0 + n_turn - 1)
    j = torch.arange(j0, j1 + 1, device=dev, dtype=torch.int64)
    az = j.to(f64) * da
    d = direction(el[:, None].expand(-1, len(j)), az[None].expand(len(el), -1)).reshape(-1, 3)  # (M = R J, 3)
    M = d.shape[0]
    beam_id = (torch.arange(len(el), device=dev)[:, None] * n_turn + torch.remainder(j, n_turn)[None]).reshape(-1)
    Kd = K.to(f64)

    # float32 planes, gathered at the beams' pixels and only then widened to float64 (exact: the same values)
    z, xs, ys = depth_z.reshape(N, HW), x.reshape(N, HW), y.reshape(N, HW)
    vflat = valid.reshape(N, HW)
    if has_offset:  # first guess: the view's median valid z (the parallax of a far guess is small: o / s)
        zv = torch.where(valid, depth_z, torch.full_like(depth_z, float("nan"))).reshape(N, HW)
        s_cur = torch.nan_to_num(torch.nanmedian(zv, dim=1).values, nan=1.0).to(f64)[:, None].expand(N, M)
    else:
        s_cur = torch.ones((N, M), dtype=f64, device=dev)
    X = o + s_cur[..., None] * d[None]
    pix, inb = nearest_pixel(Kd, X, H, W)
    iters = _ITERATIONS_WITH_OFFSET if has_offset else 1
    for it in range(iters):
        zq = torch.gather(z, 1, pix).to(f64)
        Q = torch.stack([torch.gather(xs, 1, pix).to(f64) * zq, torch.gather(ys, 1, pix).to(f64) * zq, zq], -1)
        s = torch.linalg.vector_norm(Q - o, dim=-1)
        if it + 1 < iters:
            # an invalid pixel keeps the current range; a pixel clamped to the border steers the beam back in
            s_cur = torch.where(torch.gather(vflat, 1, pix), s, s_cur)
            pix, inb = nearest_pixel(Kd, o + s_cur[..., None] * d[None], H, W)
    hit = inb & torch.gather(vflat, 1, pix)
    if has_offset:  # converged: the beam at the range found projects back to its pixel (else no return)
        pix2, inb2 = nearest_pixel(Kd, o + s[..., None] * d[None], H, W)
        hit &= inb2 & (pix2 == pix)

    sd = seed.to(torch.int64)[:, None]
    if cfg.mixed_pixel_probability > 0:  # mixed pixels at depth edges, from the range seen by the scanner (float32)
        o32 = o.to(torch.float32)
        z32 = depth_z.reshape(N, HW)
        P = torch.stack([x.reshape(N, HW) * z32, y.reshape(N, HW) * z32, z32], -1)
        r_pix = torch.linalg.vector_norm(P - o32 if has_offset else P, dim=-1).reshape(N, H, W)
        rmin, rmax = neighbour_min_max(r_pix, valid)
        bmin = torch.gather(rmin.reshape(N, HW), 1, pix).to(f64)
        bmax = torch.gather(rmax.reshape(N, HW), 1, pix).to(f64)
        edge = torch.isfinite(bmin) & (bmax - bmin > cfg.edge_threshold * bmin)
        mixed = edge & (uniform_at(substream(sd, _MIX), beam_id[None]) < cfg.mixed_pixel_probability)
        w = uniform_at(substream(sd, _MIXW), beam_id[None]).to(f64)
        s_true = torch.where(mixed, bmin + w * (bmax - bmin), s)
    else:
        s_true = s
    sigma = cfg.range_noise_m + cfg.range_noise_rel * s_true
    s_meas = s_true + sigma * normal_at(substream(sd, _NOISE), beam_id[None]).to(f64)
    keep = hit & (s >= cfg.min_range_m) & (s_meas > 0)
    if cfg.max_range_m is not None:
        keep &= s <= cfg.max_range_m
    if cfg.dropout > 0:
        keep &= uniform_at(substream(sd, _DROP), beam_id[None]) >= cfg.dropout
    if has_offset:
        Qm = o + (Q - o) * (s_meas / s.clamp_min(1e-12))[..., None]
        value = torch.linalg.vector_norm(Qm, dim=-1)
    else:
        value = s_meas
    out = torch.full((N * HW,), float("inf"), dtype=torch.float32, device=dev)
    flat = (torch.arange(N, device=dev)[:, None] * HW + pix)[keep]
    out.scatter_reduce_(0, flat, value[keep].to(torch.float32), reduce="amin", include_self=True)
    return torch.where(torch.isinf(out), torch.zeros_like(out), out).view(N, H, W)
