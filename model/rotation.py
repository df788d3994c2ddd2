"""Quaternion helpers used inside the model (torch, batched over leading dims).

Quaternions are (x, y, z, w), unit norm, canonical with w >= 0.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def canonical_quat(quat: torch.Tensor) -> torch.Tensor:
    """(..., 4) any quaternion -> unit quaternion with w >= 0 (q and -q are the same rotation)."""
    quat = F.normalize(quat, dim=-1, eps=1e-8)
    return torch.where(quat[..., 3:] < 0, -quat, quat)


def quat_to_rotmat(quat: torch.Tensor) -> torch.Tensor:
    """(..., 4) unit quaternion (x, y, z, w) -> (..., 3, 3) rotation matrix R with v' = R v."""
    x, y, z, w = quat.unbind(-1)
    rows = (
        1 - 2 * (y * y + z * z),
        2 * (x * y - z * w),
        2 * (x * z + y * w),
        2 * (x * y + z * w),
        1 - 2 * (x * x + z * z),
        2 * (y * z - x * w),
        2 * (x * z - y * w),
        2 * (y * z + x * w),
        1 - 2 * (x * x + y * y),
    )
    return torch.stack(rows, dim=-1).reshape(*quat.shape[:-1], 3, 3)
