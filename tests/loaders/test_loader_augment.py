"""Colour jitter: no draw without probability, seeded draws in range, and the jitter matrices (what
loaders.expand applies) against hand-computed maps of each component alone."""

import numpy as np
import pytest
import torch

from loaders.augment import LUMA, draw_jitter, jitter_matrices
from loaders.config import AugmentConfig


def _matrix(params, luma=0.5, dtype=torch.float64):
    return jitter_matrices(torch.tensor(params, dtype=dtype), torch.tensor(luma, dtype=dtype)).numpy()


def test_no_jitter_draws_none():
    assert draw_jitter(AugmentConfig(probability=0.0), np.random.default_rng(0)) is None


def test_draws_are_seeded_and_in_range():
    cfg = AugmentConfig(probability=1.0, brightness=0.3, contrast=0.3, saturation=0.5, hue=0.2)
    p = draw_jitter(cfg, np.random.default_rng(5))
    assert p == draw_jitter(cfg, np.random.default_rng(5)) and p != draw_jitter(cfg, np.random.default_rng(6))
    b, c, s, h = p
    assert 0.7 <= b <= 1.3 and 0.7 <= c <= 1.3 and 0.5 <= s <= 1.5 and -0.2 <= h <= 0.2


@pytest.mark.parametrize("dtype, atol", [(torch.float64, 1e-12), (torch.float32, 1e-6)])
def test_each_component_alone_is_the_hand_computed_map(dtype, atol):
    eye = np.concatenate([np.eye(3), np.zeros((3, 1))], 1)
    np.testing.assert_allclose(_matrix([1.0, 1.0, 1.0, 0.0], dtype=dtype), eye, atol=atol)  # neutral
    np.testing.assert_allclose(_matrix([1.0, 1.0, 1.0, 1.0], dtype=dtype), eye, atol=atol)  # a full hue turn
    np.testing.assert_allclose(_matrix([1.2, 1.0, 1.0, 0.0], dtype=dtype), 1.2 * eye, atol=atol)  # brightness
    want = np.concatenate([0.7 * np.eye(3), np.full((3, 1), 0.3 * 0.25)], 1)  # contrast 0.7 around luma 0.25
    np.testing.assert_allclose(_matrix([1.0, 0.7, 1.0, 0.0], 0.25, dtype), want, atol=atol)
    grey = np.concatenate([np.tile(LUMA, (3, 1)), np.zeros((3, 1))], 1)  # saturation 0: every channel = luma
    np.testing.assert_allclose(_matrix([1.0, 1.0, 0.0, 0.0], dtype=dtype), grey, atol=atol)


def test_saturation_and_hue_keep_grey_and_batches_broadcast():
    rng = np.random.default_rng(3)
    params = np.stack([np.ones(7), np.ones(7), rng.uniform(0.5, 1.5, 7), rng.uniform(-0.2, 0.2, 7)], -1)
    A = jitter_matrices(torch.tensor(params).view(7, 1, 4), torch.tensor(rng.uniform(0, 1, 7)).view(7, 1))
    assert A.shape == (7, 1, 3, 4) and A.dtype == torch.float64
    grey = A[..., :3] @ torch.full((3,), 0.4, dtype=torch.float64) + A[..., 3]
    assert torch.allclose(grey, torch.full_like(grey, 0.4), atol=1e-12)
    hue = A[:, 0, :, :3] @ torch.tensor([0.9, 0.2, 0.1], dtype=torch.float64)  # a colour does change
    assert (hue - torch.tensor([0.9, 0.2, 0.1], dtype=torch.float64)).abs().max() > 1e-3
