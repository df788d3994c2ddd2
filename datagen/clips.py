"""Clip construction shared by all converters: frame windows and per-clip track selection."""

from __future__ import annotations

import hashlib

import numpy as np

from .format.sample import Tracks


def clip_windows(num_frames: int, length: int, stride: int = 1, min_length: int = 2) -> list[list[int]]:
    """Non-overlapping clips of ``length`` frames taken every ``stride`` frames.

    Clip k holds frames ``k*length*stride + j*stride`` (j < length) for each phase offset, so that with
    stride > 1 every frame still lands in exactly one clip. A shorter tail is kept if it has at least
    ``min_length`` frames. Returns lists of source frame indices.
    """
    if length < 1 or stride < 1:
        raise ValueError(f"clip length {length} and stride {stride} must be >= 1")
    clips = []
    span = length * stride
    for start in range(0, num_frames, span):
        for phase in range(stride):
            idx = list(range(start + phase, min(start + span, num_frames), stride))
            if len(idx) >= min(min_length, length):
                clips.append(idx)
    return clips


def stable_seed(*parts) -> int:
    """A 63-bit seed from strings/ints, independent of Python's hash randomisation."""
    h = hashlib.sha256("\x1f".join(str(p) for p in parts).encode()).digest()
    return int.from_bytes(h[:8], "little") >> 1


def select_tracks(
    xyz: np.ndarray, visible: np.ndarray, valid: np.ndarray, cap: int | None, seed: int, moving_fraction: float = 0.5
) -> np.ndarray:
    """Choose which tracks a clip stores.

    xyz (L, N, 3), visible / valid (L, N) over the clip's frames. Candidates are tracks visible in at least
    one frame where they are also valid, and valid in at least two frames (the only ones that can
    supervise flow: a flow source must be visible and valid, its target valid; a frame where a track is
    visible but not valid counts as not visible, as :func:`clip_tracks` stores it). If more than ``cap``
    remain, ``moving_fraction`` of the cap goes to the tracks that move most (displacement range within
    the clip), the rest is drawn uniformly from the others with ``np.random.default_rng(seed)``. Returns
    sorted indices (int64).
    """
    visible = np.asarray(visible, bool)
    valid = np.asarray(valid, bool)
    cand = np.nonzero((visible & valid).any(0) & (valid.sum(0) >= 2))[0]
    if cap is None or len(cand) <= cap:
        return cand.astype(np.int64)
    x = np.where(valid[..., None], np.asarray(xyz, np.float64), np.nan)[:, cand]
    with np.errstate(invalid="ignore"):
        motion = np.nan_to_num(np.linalg.norm(np.nanmax(x, 0) - np.nanmin(x, 0), axis=-1), nan=0.0)
    n_moving = int(round(cap * moving_fraction))
    order = np.lexsort((cand, -motion))  # most moving first, ties by index: deterministic
    moving = order[:n_moving]
    rest = order[n_moving:]
    rng = np.random.default_rng(seed)
    others = rng.choice(rest, size=cap - n_moving, replace=False) if cap - n_moving > 0 else np.array([], np.int64)
    return np.sort(cand[np.concatenate([moving, others]).astype(np.int64)])


def clip_tracks(
    xyz: np.ndarray, uv: np.ndarray, visible: np.ndarray, valid: np.ndarray, rows: np.ndarray
) -> list[Tracks]:
    """Per-frame :class:`Tracks` of a clip for the chosen rows: xyz (L, N, 3), uv (L, N, 2), visible/valid
    (L, N), cast to the format's float32/bool. ``visible`` is forced to imply ``valid``; xyz of invalid
    rows is written as 0 (the format promises finite xyz only where valid, uv only where visible)."""
    out = []
    for t in range(xyz.shape[0]):
        v = np.asarray(valid[t, rows], bool)
        vis = np.asarray(visible[t, rows], bool) & v
        x = np.asarray(xyz[t, rows], np.float32)
        u = np.asarray(uv[t, rows], np.float32)
        x = np.where(v[:, None] & np.isfinite(x), x, np.float32(0)).astype(np.float32)
        u = np.where(np.isfinite(u), u, np.float32(np.nan)).astype(np.float32)
        out.append(Tracks(xyz=x, uv=u, visible=vis, valid=v))
    return out
