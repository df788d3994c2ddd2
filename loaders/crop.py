"""Aspect-matching crop of one view, with K carried through ``geometry.crop_K``/``resize_K``.

A view of W0 x H0 pixels becomes W x H: the largest box of aspect W/H inside the image is scaled by a
random factor (``crop_scale``), placed at random (or centred), cut out at integer pixels (x0, y0,
cw, ch) and resized by (sx, sy) = (W / cw, H / ch). The pixel-centre convention of the format makes
the map u' = (u - x0 + 0.5) sx - 0.5, exactly what ``resize_K(crop_K(K, x0, y0), sx, sy)`` does to
the principal point. The box is drawn here, on the CPU; the resampling runs batched on the device
(``loaders.expand.resample_views``): RGB bilinear with the same pixel-centre alignment (anti-aliased
when shrinking in both axes, ``rgb_interpolation`` 'auto'); depth, masks, ids and Doppler with
centre-aligned nearest neighbour: output pixel u' takes source pixel x0 + floor((u' + 0.5) cw / W),
computed in integers (a tie -- the output centre exactly on a source pixel boundary -- takes the
right/lower pixel; OpenCV's INTER_NEAREST is offset by half a pixel and INTER_NEAREST_EXACT breaks such
ties by fixed-point rounding). :func:`resize_nearest` is the same pick in numpy (for references and
inspection).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen import geometry

from .config import ResolutionConfig


@dataclass(frozen=True)
class CropBox:
    """Integer crop (x0, y0, cw, ch) of a source image and the output size (W, H)."""

    x0: int
    y0: int
    cw: int
    ch: int
    width: int
    height: int

    @property
    def sx(self) -> float:
        return self.width / self.cw

    @property
    def sy(self) -> float:
        return self.height / self.ch

    def K(self, K_pix: np.ndarray) -> np.ndarray:
        """Intrinsics of the output image."""
        return geometry.resize_K(geometry.crop_K(K_pix, self.x0, self.y0), self.sx, self.sy)

    def map_uv(self, uv: np.ndarray) -> np.ndarray:
        """Source pixel coordinates (..., 2) -> output pixel coordinates."""
        uv = np.asarray(uv, dtype=np.float64)
        return np.stack(
            [(uv[..., 0] - self.x0 + 0.5) * self.sx - 0.5, (uv[..., 1] - self.y0 + 0.5) * self.sy - 0.5], -1
        )


def crop_box(
    src_w: int, src_h: int, width: int, height: int, cfg: ResolutionConfig, rng: np.random.Generator
) -> CropBox:
    """Random aspect-matching crop of a src_w x src_h image for a width x height output."""
    aspect = width / height
    if src_w / src_h > aspect:
        bw, bh = src_h * aspect, float(src_h)
    else:
        bw, bh = float(src_w), src_w / aspect
    lo, hi = cfg.crop_scale
    s = float(rng.uniform(lo, hi))
    cw = int(min(src_w, max(1, round(bw * s))))
    ch = int(min(src_h, max(1, round(bh * s))))
    if cfg.random_position:
        x0 = int(rng.integers(0, src_w - cw + 1))
        y0 = int(rng.integers(0, src_h - ch + 1))
    else:
        x0, y0 = (src_w - cw) // 2, (src_h - ch) // 2
    return CropBox(x0, y0, cw, ch, width, height)


def nearest_indices(box: CropBox) -> tuple[np.ndarray, np.ndarray]:
    """Source rows (H,) and columns (W,) picked by :func:`resize_nearest` (``geometry.nearest_indices``
    of the crop, offset by its corner)."""
    return (geometry.nearest_indices(box.ch, box.height) + box.y0, geometry.nearest_indices(box.cw, box.width) + box.x0)


def resize_nearest(img: np.ndarray, box: CropBox) -> np.ndarray:
    """(H0, W0) any dtype -> (H, W), centre-aligned nearest neighbour (no value is ever mixed): the numpy
    form of what ``loaders.expand.resample_views`` does on the device."""
    rows, cols = nearest_indices(box)
    return img[rows[:, None], cols[None, :]]
