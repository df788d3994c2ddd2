"""Rays through pixel centres, the one construction the exact inputs (``loaders.expand``) and the simulated
sensors (``loaders.sensors``) share. A low module: it imports nothing of the loader's, so both can use it.

Frames: OpenCV camera axes (x right, y down, z forward); a ray is (x, y, 1) at z = 1, through the centre
(u, v) = pixel index of the batch grid, r = K^-1 (u, v, 1) with K = ``K_pix`` (last row 0 0 1).
"""

from __future__ import annotations

import torch


def pixel_rays(K: torch.Tensor, H: int, W: int, Kinv: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """x and y (z = 1) of the rays through pixel centres, (B, V, H, W) float32, from K (B, V, 3, 3) float64.

    ``Kinv``: K's inverse (float64, on K's device) when the caller has it already (e.g. computed on the host:
    ``torch.linalg.inv`` on CUDA reads an error flag back); None: inverted here."""
    Kinv = torch.linalg.inv(K) if Kinv is None else Kinv
    u = torch.arange(W, device=K.device, dtype=torch.float64)
    v = torch.arange(H, device=K.device, dtype=torch.float64)

    def comp(k: int) -> torch.Tensor:  # Kinv[k, 0] u + (Kinv[k, 1] v + Kinv[k, 2]): row + column
        row = (Kinv[..., k, 0, None] * u).to(torch.float32)  # (B, V, W)
        col = (Kinv[..., k, 1, None] * v + Kinv[..., k, 2, None]).to(torch.float32)  # (B, V, H)
        return row[..., None, :] + col[..., :, None]

    return comp(0), comp(1)


def unit_rays(x: torch.Tensor, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(unit rays (B, V, 3, H, W), |r| (B, V, H, W)) of the rays (x, y, 1) (B, V, H, W)."""
    norm = torch.sqrt(x * x + y * y + 1.0)
    return torch.stack([x / norm, y / norm, 1.0 / norm], 2), norm
