"""The ``--video`` export: a clip's frames with its tracks drawn on them, as an H.264 MP4 (imageio-ffmpeg).

One video frame per clip frame, in clip order. Each frame is the rgb image, upscaled by an integer factor
(nearest) until it is at least ``min_width`` px wide, then padded with black on the right and bottom to a
multiple of 16 px (what H.264's macroblocks and yuv420p need; the image keeps its top-left origin, so a
pixel (u, v) of the frame is at ((u + 0.5) k - 0.5, (v + 0.5) k - 0.5) in the video). On it, every track row
visible (and valid) at that frame is a filled dot in the track's colour (:func:`.colors.id_color`, the
same colours as the contact sheet's dots and the viewer's), with a dark outline; its trail is a polyline
through its positions at the previous ``trail`` frames where it was valid and visible, each segment
blended into the image with an opacity falling linearly from 1 (newest) to 0 (oldest). The frame rate
is 1 / (median timestamp step) when the clip has timestamps, else ``fps``. Needs the optional extra
``viz`` (imageio-ffmpeg, which ships its own ffmpeg binary).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..format.reader import Clip
from .colors import id_color

MACRO_BLOCK = 16


def video_scale(width: int, min_width: int) -> int:
    """The integer upscale factor of a frame ``width`` px wide (at least 1)."""
    return max(1, -(-min_width // width))


def padded_size(height: int, width: int, k: int) -> tuple[int, int]:
    """(H, W) of a video frame: the upscaled frame rounded up to a multiple of :data:`MACRO_BLOCK`."""
    return tuple(-(-(n * k) // MACRO_BLOCK) * MACRO_BLOCK for n in (height, width))


def clip_fps(clip: Clip, default: float) -> float:
    ts = [clip.meta(i).get("timestamp") for i in range(len(clip))]
    if len(ts) > 1 and all(t is not None for t in ts):
        dt = float(np.median(np.diff(np.asarray(ts, np.float64))))
        if dt > 0:
            return 1.0 / dt
    return default


def track_frames(clip: Clip, trail: int = 10, min_width: int = 640) -> list[np.ndarray]:
    """The video frames (module doc): a list of (H, W, 3) uint8 RGB, one per clip frame."""
    m0 = clip.meta(0)
    H, W = int(m0["height"]), int(m0["width"])
    k = video_scale(W, min_width)
    ph, pw = padded_size(H, W, k)
    has_tracks = clip.has("tracks")
    r = max(3, (W * k) // 160)
    history: list[np.ndarray] = []  # per past frame: (N, 2) video pixel positions, NaN where not shown
    frames = []
    for i in range(len(clip)):
        d = clip.frame(i, ["rgb"] + ["tracks"] * has_tracks)
        canvas = np.zeros((ph, pw, 3), np.uint8)
        canvas[: H * k, : W * k] = np.repeat(np.repeat(d["rgb"], k, axis=0), k, axis=1)
        if has_tracks:
            t = d["tracks"]
            shown = t["visible"] & t["valid"] & np.all(np.isfinite(t["uv"]), axis=1)
            pos = np.where(shown[:, None], (t["uv"].astype(np.float64) + 0.5) * k - 0.5, np.nan)
            history = (history + [pos])[-(trail + 1) :]
            colors = id_color(np.arange(len(pos)))
            n_seg = len(history) - 1
            for s in range(n_seg):  # oldest segment first, so newer ones are drawn over it
                a, b = history[s], history[s + 1]
                alpha = (s + 1) / n_seg if n_seg else 1.0
                ok = np.flatnonzero(np.all(np.isfinite(a), 1) & np.all(np.isfinite(b), 1) & shown)
                if ok.size == 0:
                    continue
                layer = canvas.copy()
                for n in ok:
                    p0 = tuple(int(round(x)) for x in a[n])
                    p1 = tuple(int(round(x)) for x in b[n])
                    cv2.line(layer, p0, p1, tuple(int(c) for c in colors[n]), max(1, r // 2), cv2.LINE_AA)
                canvas = cv2.addWeighted(layer, alpha, canvas, 1.0 - alpha, 0.0)
            for n in np.flatnonzero(shown):
                c = tuple(int(round(x)) for x in pos[n])
                cv2.circle(canvas, c, r + 1, (0, 0, 0), -1, cv2.LINE_AA)
                cv2.circle(canvas, c, r, tuple(int(x) for x in colors[n]), -1, cv2.LINE_AA)
        frames.append(canvas)
    return frames


def write_video(path: str | Path, frames: list[np.ndarray], fps: float) -> None:
    """Encode RGB frames (all the same size, multiples of 16) as H.264 / yuv420p MP4 at ``fps``."""
    try:
        import imageio_ffmpeg
    except ImportError:
        raise ImportError("--video needs imageio-ffmpeg: pip install -e .[viz]") from None
    h, w = frames[0].shape[:2]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = imageio_ffmpeg.write_frames(
        str(path),
        (w, h),
        fps=fps,
        codec="libx264",
        pix_fmt_in="rgb24",
        pix_fmt_out="yuv420p",
        macro_block_size=MACRO_BLOCK,
        quality=8,
        ffmpeg_log_level="error",
    )
    writer.send(None)
    for f in frames:
        writer.send(np.ascontiguousarray(f))
    writer.close()
