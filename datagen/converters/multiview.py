"""Static multi-view sets -> clips of covisible views (``ClipSample`` kind ``multiview``).

Shared by the static multi-view converters (BlendedMVS, MegaDepth, ScanNet++). A converter supplies, per
scene, the views it has and a score between views (pair.txt scores, shared SfM points, depth
reprojection, ...); this module turns scores into neighbour lists, neighbour lists into view groups
(a reference view followed by its best neighbours), and stores each group's scores on its frames.

Scores stored in ``frame.json``'s ``covisibility`` must be in [0, 1] and mean roughly "fraction of this
view seen by the other" (the loader's covisibility walk thresholds them, default 0.1): say in the
converter which score it stores. Nothing here reads files; :func:`static_view` turns a view's decoded
image and depth into a resized FrameSample.
"""

from __future__ import annotations

import dataclasses
from collections import OrderedDict
from pathlib import Path
from typing import Callable, Hashable, Iterable, Mapping, Sequence

import numpy as np

from .. import geometry
from ..format import ClipSample, Coverage, FrameSample
from .base import ConversionError
from .common import resize_nearest, resize_rgb, scale_factors, target_size

Neighbours = Mapping[int, Sequence[tuple[int, float]]]


def static_coverage(metric: bool) -> Coverage:
    """Coverage of a static multi-view dataset: dense geometry and cameras; scene flow and the dynamic
    mask ``static_zero`` (known: nothing moves)."""
    return Coverage.of(
        metric=metric,
        rgb="dense",
        depth="dense",
        intrinsics="dense",
        pose="dense",
        scene_flow="static_zero",
        dynamic_mask="static_zero",
    )


def static_view(
    rgb: np.ndarray,
    depth: np.ndarray,
    depth_file: str | Path,
    K: np.ndarray | Callable[[int, int], np.ndarray],
    world_from_cam: np.ndarray,
    max_side: int,
    **frame: object,
) -> FrameSample:
    """One view of a static set, resized to ``max_side`` (common.target_size): ``rgb`` (H, W, 3) uint8 and
    ``depth`` (H, W) float32 at the native size with invalid values already 0 (a size mismatch fails,
    naming ``depth_file``); ``K`` the OpenCV pixel intrinsics of the native image, or a function of its
    (W, H) called after the size check. The mask is left None: FrameSample derives the valid bit from
    depth. ``frame`` holds the other FrameSample fields (frame_index, source_files, extra, ...)."""
    H, W = rgb.shape[:2]
    if depth.shape != (H, W):
        raise ConversionError(depth_file, f"depth is {depth.shape[1]}x{depth.shape[0]}, the image is {W}x{H}")
    if callable(K):
        K = K(W, H)
    size = target_size(W, H, max_side)
    sx, sy = scale_factors((W, H), size)
    return FrameSample(
        rgb=resize_rgb(rgb, size),
        K_pix=geometry.resize_K(K, sx, sy),
        world_from_cam=world_from_cam,
        depth_z=resize_nearest(depth, size),
        **frame,
    )


def shared_point_covisibility(points_by_view: Mapping[int, Iterable[int]]) -> dict[int, dict[int, float]]:
    """Covisibility from shared 3D points (COLMAP ``images.txt`` POINT3D_IDs, -1 = none):
    ``score[i][j] = |P_i & P_j| / |P_i|`` (fraction of i's points that j sees too; not symmetric; only
    pairs sharing at least one point are listed). Vectorised over tracks: cost ~ sum of squared track
    lengths, not views squared."""
    views = sorted(points_by_view)
    pos = {v: k for k, v in enumerate(views)}
    vi, pi = [], []
    for v in views:
        p = np.unique(np.asarray(list(points_by_view[v]), dtype=np.int64))
        p = p[p >= 0]
        vi.append(np.full(len(p), pos[v], np.int64))
        pi.append(p)
    if not views:
        return {}
    vi, pi = np.concatenate(vi), np.concatenate(pi)
    n_points = np.bincount(vi, minlength=len(views))
    order = np.lexsort((vi, pi))
    vi, pi = vi[order], pi[order]
    starts = np.flatnonzero(np.r_[True, pi[1:] != pi[:-1]]) if len(pi) else np.zeros(0, np.int64)
    lengths = np.diff(np.r_[starts, len(pi)])
    counts = np.zeros((len(views), len(views)), np.int64)
    for L in np.unique(lengths):
        if L < 2:
            continue
        tracks = vi[starts[lengths == L][:, None] + np.arange(L)]  # (n, L) view positions of each point
        a = np.broadcast_to(tracks[:, :, None], (len(tracks), L, L)).ravel()
        b = np.broadcast_to(tracks[:, None, :], (len(tracks), L, L)).ravel()
        np.add.at(counts, (a, b), 1)
    np.fill_diagonal(counts, 0)
    out: dict[int, dict[int, float]] = {}
    for i, v in enumerate(views):
        js = np.flatnonzero(counts[i])
        out[v] = {views[j]: float(counts[i, j] / n_points[i]) for j in js}
    return out


def neighbours_from_scores(
    scores: Mapping[int, Mapping[int, float]], min_score: float = 0.0
) -> dict[int, list[tuple[int, float]]]:
    """{view: [(other, score), ...]} sorted by score (descending, ties by id), keeping score > min_score."""
    return {
        v: sorted(((j, float(s)) for j, s in row.items() if j != v and s > min_score), key=lambda t: (-t[1], t[0]))
        for v, row in scores.items()
    }


def covisible_groups(
    neighbours: Neighbours, clip_length: int, cover: bool = True, min_views: int = 2
) -> list[list[int]]:
    """View groups: a reference view followed by up to ``clip_length - 1`` of its neighbours (in the order
    given, skipping views not in ``neighbours``). References are taken in id order; with ``cover`` a view
    already in an earlier group is not made a reference again (every view lands in at least one group,
    with far fewer duplicated frames than one group per view); without it, every view is a reference.
    Groups of fewer than ``min_views`` views are dropped."""
    if clip_length < 1 or min_views < 1:
        raise ValueError("covisible_groups: clip_length and min_views must be >= 1")
    known = set(neighbours)
    covered: set[int] = set()
    groups = []
    for ref in sorted(neighbours):
        if cover and ref in covered:
            continue
        group = [ref]
        for j, _ in neighbours[ref]:
            if len(group) >= clip_length:
                break
            if j in known and j not in group:
                group.append(j)
        if len(group) >= min_views:
            groups.append(group)
            covered.update(group)
    return groups


def group_scores(group: Sequence[int], score: Callable[[int, int], float | None]) -> list[dict[int, float]]:
    """Per position i of ``group``: {position k: score(group[i], group[k])} for k != i (None = unknown,
    left out), clipped to [0, 1]."""
    out = []
    for i, a in enumerate(group):
        row = {}
        for k, b in enumerate(group):
            if k != i:
                s = score(a, b)
                if s is not None:
                    row[k] = float(min(1.0, max(0.0, s)))
        out.append(row)
    return out


def multiview_clip(
    clip_id: int,
    frames: Sequence[FrameSample],
    covisibility: Sequence[dict[int, float]] | None = None,
    extra: Sequence[dict] | None = None,
) -> ClipSample:
    """A ``multiview`` clip of copies of ``frames`` (a frame may sit in several clips: its per-clip
    covisibility and extra must not leak between them), with per-frame covisibility and extra keys."""
    out = []
    for i, f in enumerate(frames):
        out.append(
            dataclasses.replace(
                f,
                covisibility=None if covisibility is None else dict(covisibility[i]),
                extra={**f.extra, **(extra[i] if extra is not None else {})},
            )
        )
    return ClipSample(clip_id, out, kind="multiview")


class ViewCache:
    """Least-recently-used cache of loaded views (``load(view) -> FrameSample``): groups overlap, so a
    view is usually needed by a few consecutive clips; a scene's views never all sit in memory."""

    def __init__(self, load: Callable[[Hashable], FrameSample], maxsize: int = 32):
        self._load, self._max = load, max(1, int(maxsize))
        self._items: OrderedDict = OrderedDict()
        self.loads = 0

    def __getitem__(self, view: Hashable) -> FrameSample:
        if view in self._items:
            self._items.move_to_end(view)
            return self._items[view]
        f = self._load(view)
        self.loads += 1
        self._items[view] = f
        if len(self._items) > self._max:
            self._items.popitem(last=False)
        return f
