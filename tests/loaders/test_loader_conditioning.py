"""Modality dropout and sparse depth: frequencies within binomial tolerance (4 sigma)."""

import numpy as np
import pytest

from datagen.format import Coverage
from loaders.conditioning import available_modalities, draw_dropout
from loaders.config import MODALITIES, ConditioningConfig
from loaders.expand import uniform_hash


def within(count, n, p, sigmas=4.0):
    return abs(count - n * p) <= sigmas * np.sqrt(n * p * (1 - p)) + 1e-9


@pytest.mark.parametrize(
    "cfg", [ConditioningConfig(), ConditioningConfig(any_probability=0.9, keep_doppler=0.2, view_dropout=0.25)]
)
def test_dropout_frequencies(cfg):
    n, V = 4000, 3
    avail = np.ones(5, bool)
    has = np.stack([draw_dropout(cfg, avail, V, np.random.default_rng([1, s])).has for s in range(n)])  # (n, V, 5)
    keep = cfg.keep_probabilities()
    for k, m in enumerate(MODALITIES):
        p = cfg.any_probability * keep[k] * (1 - cfg.view_dropout)
        assert within(int(has[:, 0, k].sum()), n, p), m
    p_none = (1 - cfg.any_probability) + cfg.any_probability * np.prod([1 - q * (1 - cfg.view_dropout) for q in keep])
    assert within(int((~has[:, 0].any(-1)).sum()), n, p_none)
    # without any conditioning, every modality of every view is off together
    if cfg.view_dropout == 0:
        assert np.all(has.any(-1).all(-1) == has.any(-1).any(-1))


def test_absent_modalities_are_never_given():
    cov = Coverage.of(rgb="dense", depth="dense", intrinsics="dense", pose="absent", doppler="absent")
    avail = available_modalities(cov, {"frame.json", "rgb.jpg", "mask.png", "depth.exr", "doppler.exr"})
    assert avail.tolist() == [True, True, False, False, False]
    assert available_modalities(cov, {"frame.json", "rgb.jpg", "mask.png"}).tolist()[1] is False  # no depth field
    cfg = ConditioningConfig(any_probability=1.0, keep_cam_quats=1.0, keep_cam_trans=1.0, keep_doppler=1.0)
    for s in range(200):
        h = draw_dropout(cfg, avail, 2, np.random.default_rng(s)).has
        assert not h[:, 2:].any()


def test_sparse_depth_pattern_is_uniform_deterministic_and_seeded():
    """The removal pattern of loaders.expand: a counter-based hash, uniform in [0, 1), the same for the
    same seed, different (and uncorrelated) for another seed and between neighbouring pixels."""
    import torch

    seeds = torch.tensor([[0, 1], [2**32 - 1, 123456789]], dtype=torch.int64)
    u = uniform_hash(seeds, 100_000)
    assert u.shape == (2, 2, 100_000) and u.dtype == torch.float32 and float(u.min()) >= 0 and float(u.max()) < 1
    assert torch.equal(u, uniform_hash(seeds, 100_000))
    for row in u.reshape(4, -1):
        for p in (0.3, 0.7, 0.99):
            assert within(int((row < p).sum()), 100_000, p)
        x = row.double() - 0.5
        assert abs(float((x[1:] * x[:-1]).mean())) < 4 * (1 / 12) / np.sqrt(100_000)  # neighbours uncorrelated
    a, b = u[0, 0].double() - 0.5, u[0, 1].double() - 0.5
    assert abs(float((a * b).mean())) < 4 * (1 / 12) / np.sqrt(100_000)  # seeds uncorrelated
    # hand-computed: seed 0, pixel 0 -> hash of (0 ^ mix32(0)) = mix32(0) = 0 -> u = 0
    assert float(uniform_hash(torch.tensor([0]), 1)[0, 0]) == 0.0


def test_sparse_depth_draw():
    cfg = ConditioningConfig(
        sparse_depth_probability=1.0, sparse_depth_removal=(0.2, 0.4), any_probability=1.0, keep_depth_along_ray=1.0
    )
    d = draw_dropout(cfg, np.ones(5, bool), 2, np.random.default_rng(3))
    assert d.sparse_depth and 0.2 <= d.removal <= 0.4
