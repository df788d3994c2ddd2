"""Building blocks every converter shares: output size, resizing with K and uv kept consistent,
Doppler from tracks, a lazily built frame list, and turning a converted video into clips with
clip-aligned tracks.

Resizing rule (one place): the output keeps the aspect ratio and its longer side is at most
``max_side``; rgb uses area interpolation (linear when upsampling), everything that is a label or a
measurement at a pixel (depth, masks, ids, Doppler) uses nearest neighbour; K and pixel coordinates map
through ``c -> (c + 0.5) s - 0.5`` (geometry.resize_K).
"""

from __future__ import annotations

from typing import Callable, Iterator, Sequence

import cv2
import numpy as np

from .. import geometry
from ..clips import clip_tracks, clip_windows, select_tracks, stable_seed
from ..format import ClipSample, FrameSample
from .base import ConvertOptions


def target_size(width: int, height: int, max_side: int) -> tuple[int, int]:
    """(w, h) after limiting the longer side to ``max_side`` (0 = unchanged), aspect kept, rounded."""
    if not max_side or max(width, height) <= max_side:
        return width, height
    s = max_side / max(width, height)
    return max(1, round(width * s)), max(1, round(height * s))


def scale_factors(src_wh: tuple[int, int], dst_wh: tuple[int, int]) -> tuple[float, float]:
    return dst_wh[0] / src_wh[0], dst_wh[1] / src_wh[1]


def resize_rgb(rgb: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(H, W, 3) uint8 -> size (w, h): area when shrinking, linear when enlarging."""
    if (rgb.shape[1], rgb.shape[0]) == tuple(size):
        return rgb
    interp = cv2.INTER_AREA if size[0] < rgb.shape[1] else cv2.INTER_LINEAR
    return cv2.resize(rgb, size, interpolation=interp)


def resize_nearest(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Nearest-neighbour resize (depth, masks, ids, Doppler) to size (w, h), centre-consistent with the
    K mapping (``geometry.nearest_indices``); dtype kept, values copied exactly."""
    if (img.shape[1], img.shape[0]) == tuple(size):
        return img
    rows = geometry.nearest_indices(img.shape[0], size[1])
    cols = geometry.nearest_indices(img.shape[1], size[0])
    return img[rows[:, None], cols[None, :]]


def resize_uv(uv: np.ndarray, sx: float, sy: float) -> np.ndarray:
    """Pixel coordinates (..., 2) under a resize by (sx, sy), OpenCV centres."""
    uv = np.asarray(uv, dtype=np.float64)
    return np.stack([(uv[..., 0] + 0.5) * sx - 0.5, (uv[..., 1] + 0.5) * sy - 0.5], axis=-1)


def doppler_from_tracks(
    depth_z: np.ndarray,
    K_pix: np.ndarray,
    world_from_cam_t: np.ndarray,
    world_from_cam_next: np.ndarray,
    uv_t: np.ndarray,
    xyz_t: np.ndarray,
    xyz_next: np.ndarray,
    usable: np.ndarray,
    dt: float | None,
) -> np.ndarray:
    """Sparse Doppler (H, W) float32 of frame t at its track pixels, NaN elsewhere.

    The image equals ``geometry.doppler_from_flow`` applied to the tracks' flow to the next source frame
    splatted by ``geometry.track_scene_flow`` (tested), but is evaluated only at the pixels a track wins
    (``geometry.track_pixel_winners``): each winner's camera point is its pixel's ray (z = 1) times t's
    depth there, moved by the track's displacement. About 50x cheaper than the dense path at 640x360.
    """
    H, W = depth_z.shape
    winners, pix = geometry.track_pixel_winners(uv_t, usable, H, W)
    out = np.full(H * W, np.nan, np.float32)
    d = depth_z.reshape(-1)[pix].astype(np.float64)
    keep = d > 0
    winners, pix, d = winners[keep], pix[keep], d[keep]
    if len(pix):
        row, col = np.divmod(pix, W)
        rays = (
            np.stack([col, row, np.ones_like(col)], axis=-1).astype(np.float64)
            @ np.linalg.inv(np.asarray(K_pix, np.float64)).T
        )
        p = rays / rays[:, 2:3] * d[:, None]
        X = geometry.transform_points(world_from_cam_t, p)
        flow = np.asarray(xyz_next, np.float64)[winners] - np.asarray(xyz_t, np.float64)[winners]
        ego = geometry.egocentric_scene_flow(X, X + flow, world_from_cam_t, world_from_cam_next)
        out[pix] = geometry.doppler_radial_velocity(p, ego, dt).astype(np.float32)
    return out.reshape(H, W)


class LazyFrames(Sequence):
    """``n`` frames, frame t built by ``build(t)`` on every access and not kept: ``video_clips`` touches each
    frame once (its clips do not overlap) and a clip holds its frames only until it is written, so a scene
    of thousands of frames never sits in memory. Each access returns a new object, so a frame that sits in
    two clips (e.g. a video clip and a multi-view clip) is never shared between them."""

    def __init__(self, n: int, build: Callable[[int], FrameSample]):
        self._n, self._build = n, build

    def __len__(self) -> int:
        return self._n

    def __getitem__(self, t: int) -> FrameSample:
        t = int(t)
        if not -self._n <= t < self._n:
            raise IndexError(t)
        return self._build(t % self._n)


def video_clips(
    scene: str,
    frames: Sequence[FrameSample],
    options: ConvertOptions,
    tracks: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> Iterator[ClipSample]:
    """Clips of a converted video: windows of ``options.clip_length`` frames at ``options.clip_stride``;
    with ``tracks`` = (xyz (T, N, 3) world, uv (T, N, 2) output pixels, visible (T, N), valid (T, N)), each
    clip stores only its selected tracks (``options.track_cap``, seeded by (seed, scene, clip)), aligned
    across its frames. Frames are shared, not copied; their ``tracks`` attribute is set per clip."""
    for clip_id, idx in enumerate(clip_windows(len(frames), options.clip_length, options.clip_stride)):
        chosen = [frames[i] for i in idx]
        if tracks is not None:
            xyz, uv, vis, val = (a[idx] for a in tracks)
            rows = select_tracks(xyz, vis, val, options.track_cap or None, stable_seed(options.seed, scene, clip_id))
            per_frame = clip_tracks(xyz, uv, vis, val, rows)
            chosen = [_with_tracks(f, t) for f, t in zip(chosen, per_frame)]
        yield ClipSample(clip_id, chosen, kind="video")


def set_covisibility(clip: ClipSample, static_only: bool = True) -> ClipSample:
    """Fill each frame's ``covisibility`` {other frame in clip: score} by depth reprojection
    (geometry.covisibility_score), restricted to static pixels (inst == 0 and not dynamic) when the frames
    have instance ids and ``static_only``. Frames without depth get None. Returns the clip (modified).

    Each frame is unprojected once (geometry.covisibility_points) and scored against every other frame
    with geometry.covisible_fraction: the same numbers as covisibility_score per pair, without redoing
    frame a's ray grid and unprojection for each of the L - 1 partners."""
    from ..format import MASK_DYNAMIC

    for j, f in enumerate(clip.frames):
        if f.depth_z is None:
            f.covisibility = None
            continue
        static = None
        if static_only:
            static = np.ones(f.depth_z.shape, bool)
            if f.inst is not None:
                static &= f.inst == 0
            if f.mask is not None:
                static &= (f.mask & MASK_DYNAMIC) == 0
        points = geometry.covisibility_points(f.depth_z, f.K_pix, f.world_from_cam, static)
        f.covisibility = {
            k: geometry.covisible_fraction(points, g.depth_z, g.K_pix, g.world_from_cam)
            for k, g in enumerate(clip.frames)
            if k != j
        }
    return clip


def _with_tracks(f: FrameSample, t) -> FrameSample:
    import dataclasses

    return dataclasses.replace(f, tracks=t)
