"""An active depth camera registered to the RGB camera (stereo or time of flight), per pixel of the grid.

Stereo: disparity d = f b / z; measured d' = d + sigma_d n, n ~ N(0, 1), rounded to the disparity step q;
z' = f b / d' (so sigma_z ~ z^2 sigma_d / (f b) to first order, and the depth levels are the
quantised disparities: a step q gives depth steps ~ z^2 q / (f b)). A non-positive d' is a hole.
ToF: z' = z + (sigma_0 + sigma_1 z) n, rounded to the quantum.
Holes (depth 0) where the geometry is invalid, where the true z is outside [min_range, max_range], at
depth discontinuities (the 3 x 3 z spread exceeds ``edge_threshold`` times the nearest z: stereo
occlusion shadows, ToF flying pixels) and at random with ``dropout``. Draws are indexed by (the view's
seed, the pixel of the batch grid).
"""

from __future__ import annotations

import torch

from ..noise import normal_at, substream, uniform_at
from .config import DepthCameraConfig
from .grid import neighbour_min_max

_NOISE, _DROP = 201, 202


def simulate_depth_camera(
    cfg: DepthCameraConfig, depth_z: torch.Tensor, valid: torch.Tensor, fx: torch.Tensor, seed: torch.Tensor
) -> torch.Tensor:
    """Measured z depth (N, H, W) float32, 0 = hole. depth_z (N, H, W) true z (0 where invalid), valid
    (N, H, W), fx (N,) the grid's focal length in pixels (used when ``focal_px`` is None), seed (N,)."""
    N, H, W = depth_z.shape
    dev = depth_z.device
    f32 = torch.float32
    z = depth_z.to(f32)
    idx = torch.arange(H * W, device=dev, dtype=torch.int64).view(1, H, W)
    sd = seed.to(torch.int64)[:, None, None]
    n = normal_at(substream(sd, _NOISE), idx)
    zs = z.clamp_min(1e-12)
    if cfg.kind == "stereo":
        f = torch.full((N,), float(cfg.focal_px), dtype=f32, device=dev) if cfg.focal_px is not None else fx.to(f32)
        fb = (f * cfg.baseline_m)[:, None, None]
        d = fb / zs + cfg.disparity_noise_px * n
        if cfg.disparity_step_px > 0:
            d = torch.round(d / cfg.disparity_step_px) * cfg.disparity_step_px
        zm = torch.where(d > 0, fb / torch.where(d > 0, d, torch.ones_like(d)), torch.zeros_like(d))
    else:
        zm = z + (cfg.tof_noise_m + cfg.tof_noise_rel * z) * n
        if cfg.quantum_m > 0:
            zm = torch.round(zm / cfg.quantum_m) * cfg.quantum_m
    ok = valid & (z >= cfg.min_range_m) & (z <= cfg.max_range_m) & (zm > 0)
    if cfg.edge_threshold > 0:
        zmin, zmax = neighbour_min_max(z, valid)
        ok &= ~(zmax - zmin > cfg.edge_threshold * zmin)
    if cfg.dropout > 0:
        ok &= uniform_at(substream(sd, _DROP), idx) >= cfg.dropout
    return torch.where(ok, zm, torch.zeros_like(zm))
