"""Modality dropout of the conditioning inputs and the sparse-depth draw (the removal pattern itself is
made on the device: ``loaders.expand.uniform_hash``).

A sample receives conditioning with probability ``any_probability``; given that, each modality is kept
with its own probability; a kept modality is then dropped per view with ``view_dropout``. A modality
the dataset lacks (coverage absent, or no such field) is never given. The draws are the same in number
whatever is available, so availability never shifts other random choices.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen.format import Coverage

from .config import MODALITIES, ConditioningConfig


def available_modalities(coverage: Coverage, members: set[str]) -> np.ndarray:
    """(5,) bool in MODALITIES order: what the dataset can give as conditioning."""
    known = lambda q: coverage.get(q).kind != "absent"  # noqa: E731
    return np.array(
        [
            known("intrinsics"),
            known("depth") and "depth.exr" in members,
            known("pose"),
            known("pose"),
            known("doppler") and "doppler.exr" in members,
        ]
    )


@dataclass(frozen=True)
class DropoutDraw:
    """has (V, 5) bool in MODALITIES order; sparse depth: whether, and the removal fraction."""

    has: np.ndarray
    sparse_depth: bool
    removal: float

    def flag(self, name: str) -> np.ndarray:
        return self.has[:, MODALITIES.index(name)]


def draw_dropout(
    cfg: ConditioningConfig, available: np.ndarray, num_views: int, rng: np.random.Generator
) -> DropoutDraw:
    """One sample's conditioning flags."""
    u_any = rng.random()
    u_keep = rng.random(len(MODALITIES))
    u_view = rng.random((num_views, len(MODALITIES)))
    u_sparse = rng.random()
    lo, hi = cfg.sparse_depth_removal
    removal = float(lo + (hi - lo) * rng.random())
    has = (
        (u_any < cfg.any_probability)
        & (u_keep < np.array(cfg.keep_probabilities()))[None]
        & (u_view >= cfg.view_dropout)
        & np.asarray(available, bool)[None]
    )
    return DropoutDraw(
        has=has, sparse_depth=bool(u_sparse < cfg.sparse_depth_probability) and bool(has[:, 1].any()), removal=removal
    )
