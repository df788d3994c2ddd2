"""Seeded colour jitter on images only (geometry, masks and conditioning are never touched).

Brightness, contrast (around the mean luminance), saturation (towards the per-pixel luminance) and hue
(a rotation of the YIQ chroma plane) are all affine in RGB, so one jitter is a 3x4 matrix: the CPU draws
the four numbers, ``loaders.expand`` builds the matrix (:func:`jitter_matrices`, its contrast centre the
mean luminance of the resized view), applies it to the image on the device and clips to [0, 1].
"""

from __future__ import annotations

import numpy as np
import torch

from .config import AugmentConfig

_LUMA = np.array([0.299, 0.587, 0.114])
#: Luminance weights of R, G, B (the contrast centre and the saturation target).
LUMA = tuple(_LUMA.tolist())
_RGB_TO_YIQ = np.array([[0.299, 0.587, 0.114], [0.595716, -0.274453, -0.321263], [0.211456, -0.522591, 0.311135]])
_YIQ_TO_RGB = np.linalg.inv(_RGB_TO_YIQ)


def draw_jitter(cfg: AugmentConfig, rng: np.random.Generator) -> tuple[float, float, float, float] | None:
    """(brightness, contrast, saturation, hue turns), or None (no jitter). Always draws 5 numbers."""
    u = rng.random(5)
    if u[0] >= cfg.probability:
        return None
    return (
        1.0 + cfg.brightness * (2 * u[1] - 1),
        1.0 + cfg.contrast * (2 * u[2] - 1),
        1.0 + cfg.saturation * (2 * u[3] - 1),
        cfg.hue * (2 * u[4] - 1),
    )


def jitter_matrices(params: torch.Tensor, mean_luma: torch.Tensor) -> torch.Tensor:
    """The 3x4 affine maps of RGB in [0, 1] for params (..., 4) (brightness, contrast, saturation, hue
    turns) and the inputs' mean_luma (...,) (the contrast centre) -> (..., 3, 4), in the dtype and on the
    device of ``params``: M = brightness * contrast * YIQ^-1 hue_rotation YIQ saturation, offset
    (1 - contrast) brightness mean_luma; saturation and hue keep grey (r = g = b) fixed."""
    b, c, s, h = params.unbind(-1)
    dt, dev = params.dtype, params.device
    luma = torch.as_tensor(_LUMA, dtype=dt, device=dev)
    eye = torch.eye(3, dtype=dt, device=dev)
    sat = s[..., None, None] * eye + (1 - s)[..., None, None] * luma.expand(3, 3)
    a = 2 * torch.pi * h
    cos, sin = torch.cos(a), torch.sin(a)
    rot = torch.zeros(params.shape[:-1] + (3, 3), dtype=dt, device=dev)
    rot[..., 0, 0] = 1.0
    rot[..., 1, 1], rot[..., 1, 2], rot[..., 2, 1], rot[..., 2, 2] = cos, -sin, sin, cos
    to_yiq = torch.as_tensor(_RGB_TO_YIQ, dtype=dt, device=dev)
    from_yiq = torch.as_tensor(_YIQ_TO_RGB, dtype=dt, device=dev)
    M = from_yiq @ rot @ to_yiq @ sat
    offset = ((1 - c) * b * mean_luma)[..., None].expand(params.shape[:-1] + (3,))
    return torch.cat([M * (c * b)[..., None, None], offset[..., None]], -1)
