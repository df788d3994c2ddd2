"""loaders.rays: rays through pixel centres against the pinhole model written out by hand."""

from __future__ import annotations

import torch

from loaders.rays import pixel_rays, unit_rays


def test_pixel_rays_are_the_pinhole_inverse_and_a_given_inverse_is_used():
    fx, fy, cx, cy, H, W = 50.0, 40.0, 3.5, 1.0, 3, 5
    K = torch.tensor([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=torch.float64).expand(1, 2, 3, 3)
    x, y = pixel_rays(K, H, W)
    assert x.shape == y.shape == (1, 2, H, W) and x.dtype == torch.float32
    u, v = torch.meshgrid(torch.arange(W, dtype=torch.float64), torch.arange(H, dtype=torch.float64), indexing="xy")
    torch.testing.assert_close(x[0, 1], ((u - cx) / fx).float(), rtol=0, atol=1e-7)
    torch.testing.assert_close(y[0, 0], ((v - cy) / fy).float(), rtol=0, atol=1e-7)
    assert abs(x[0, 0, 0, 0].item() + cx / fx) < 1e-7  # pixel (0, 0): the centre of the top-left pixel
    x2, y2 = pixel_rays(K, H, W, Kinv=torch.linalg.inv(2.0 * K))  # a given inverse is taken as given
    torch.testing.assert_close(x2, x / 2, rtol=0, atol=1e-7)
    unit, norm = unit_rays(x, y)
    torch.testing.assert_close(unit * norm[:, :, None], torch.stack([x, y, torch.ones_like(x)], 2))
    torch.testing.assert_close(unit.norm(dim=2), torch.ones_like(x))
