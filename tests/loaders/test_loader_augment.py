"""Colour jitter: no draw without probability, grey stays grey under saturation/hue, seeded, and the
batched torch matrices (what loaders.expand applies) equal the numpy reference."""

import numpy as np
import pytest
import torch

from loaders.augment import draw_jitter, jitter_matrices, jitter_matrix
from loaders.config import AugmentConfig


def test_no_jitter_draws_none():
    assert draw_jitter(AugmentConfig(probability=0.0), np.random.default_rng(0)) is None
    assert np.allclose(jitter_matrix(None, 0.3), np.concatenate([np.eye(3), np.zeros((3, 1))], 1))


def test_jitter_is_seeded_bounded_and_keeps_grey():
    cfg = AugmentConfig(probability=1.0, brightness=0.3, contrast=0.3, saturation=0.5, hue=0.2)
    p = draw_jitter(cfg, np.random.default_rng(5))
    assert p == draw_jitter(cfg, np.random.default_rng(5)) and p != draw_jitter(cfg, np.random.default_rng(6))
    b, c, s, h = p
    assert 0.7 <= b <= 1.3 and 0.7 <= c <= 1.3 and 0.5 <= s <= 1.5 and -0.2 <= h <= 0.2
    A = jitter_matrix((1.0, 1.0, s, h), 0.5)  # saturation and hue alone never colour a grey pixel
    np.testing.assert_allclose(A[:, :3] @ np.full(3, 0.4) + A[:, 3], np.full(3, 0.4), atol=1e-9)
    A = jitter_matrix((1.0, c, 1.0, 0.0), 0.25)  # contrast pivots on the mean luminance
    np.testing.assert_allclose(A[:, :3] @ np.full(3, 0.25) + A[:, 3], np.full(3, 0.25), atol=1e-9)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_batched_torch_matrices_equal_the_numpy_reference(dtype):
    rng = np.random.default_rng(3)
    params = np.stack([rng.uniform(0.7, 1.3, 7), rng.uniform(0.7, 1.3, 7), rng.uniform(0.5, 1.5, 7),
                       rng.uniform(-0.2, 0.2, 7)], -1)
    luma = rng.uniform(0, 1, 7)
    got = jitter_matrices(torch.tensor(params, dtype=dtype).view(7, 1, 4), torch.tensor(luma, dtype=dtype).view(7, 1))
    assert got.shape == (7, 1, 3, 4) and got.dtype == dtype
    for i in range(7):
        np.testing.assert_allclose(got[i, 0].numpy(), jitter_matrix(tuple(params[i]), luma[i]),
                                   atol=1e-12 if dtype == torch.float64 else 1e-6)
