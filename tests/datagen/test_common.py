"""Shared converter building blocks: centre-consistent nearest resize, output size, uv mapping."""

import numpy as np

from datagen import geometry
from datagen.converters.common import resize_nearest, resize_uv, target_size
from datagen.geometry import nearest_indices


def test_nearest_resize_takes_the_pixel_under_the_output_centre():
    img = np.arange(9, dtype=np.float32)[None, :].repeat(2, 0)
    out = resize_nearest(img, (3, 2))
    np.testing.assert_array_equal(out[0], [1, 4, 7])  # centres of 3-pixel blocks (OpenCV INTER_NEAREST: 0, 3, 6)
    assert out.dtype == np.float32


def test_nearest_resize_agrees_with_resize_K_for_arbitrary_factors():
    for src, dst in [(375, 100), (100, 37), (48, 24), (24, 64)]:
        idx = nearest_indices(src, dst)
        K = geometry.make_K(10, 10, 0, 0)  # pixel u of the source sits at u + K[0,2]
        centre_in_src = (np.arange(dst) - geometry.resize_K(K, dst / src)[0, 2]) * src / dst
        assert np.all(np.abs(idx - centre_in_src) <= 0.5 + 1e-9), (src, dst)


def test_nearest_indices_are_exact_at_ties():
    """floor((i + 1/2) src / dst) in rationals, ties (a centre on a pixel boundary) to the right/lower pixel;
    float arithmetic gets about 2 % of (src, dst) pairs below 700 wrong at such ties (e.g. 2 -> 49, 300 -> 394)."""
    from fractions import Fraction

    for src, dst in [(6, 3), (7, 10), (13, 5), (301, 43), (518, 392), (2, 49), (300, 394), (300, 483)]:
        want = [int(Fraction(2 * i + 1, 2) * src // dst) for i in range(dst)]
        np.testing.assert_array_equal(nearest_indices(src, dst), want, err_msg=f"{src} -> {dst}")
    assert nearest_indices(6, 3).tolist() == [1, 3, 5]  # every centre on a boundary: the right pixel


def test_target_size_and_uv_mapping():
    assert target_size(960, 540, 640) == (640, 360)
    assert target_size(100, 50, 0) == (100, 50)
    K = geometry.make_K(100, 100, 479.5, 269.5)
    uv = np.array([[479.5, 269.5], [0.0, 0.0]])
    s = 640 / 960
    np.testing.assert_allclose(resize_uv(uv, s, s)[0], geometry.resize_K(K, s)[:2, 2])
