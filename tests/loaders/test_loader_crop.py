"""Crop + resize: K after the crop reprojects onto the same content; nearest keeps values; sizes."""

import numpy as np
import pytest

from datagen import geometry
from loaders.config import ResolutionConfig
from loaders.crop import crop_box, resize_nearest


@pytest.mark.parametrize(
    "src, out, seed",
    [
        ((64, 48), (56, 42), 0),
        ((64, 48), (42, 56), 1),
        ((160, 120), (28, 28), 2),
        ((160, 120), (56, 14), 3),
        ((50, 90), (56, 42), 4),
    ],
)
def test_crop_K_reprojects_onto_the_same_content(src, out, seed):
    W0, H0 = src
    W, H = out
    cfg = ResolutionConfig(sizes=(out,), crop_scale=(0.5, 1.0))
    box = crop_box(W0, H0, W, H, cfg, np.random.default_rng(seed))
    assert 0 <= box.x0 and box.x0 + box.cw <= W0 and 0 <= box.y0 and box.y0 + box.ch <= H0
    assert abs(box.cw / box.ch - W / H) <= 1.0 / min(box.cw, box.ch) + 1e-9  # aspect up to integer rounding
    K = geometry.make_K(50.0, 52.0, W0 / 2 - 0.3, H0 / 2 + 0.2)
    K2 = box.K(K)
    code = np.arange(W0 * H0, dtype=np.int64).reshape(H0, W0)  # each source pixel holds its own index
    got = resize_nearest(code, box)
    # a world point seen at output pixel (u', v') through K2 projects through K onto the source pixel whose
    # content nearest-resize put there
    v2, u2 = np.mgrid[0:H, 0:W].astype(np.float64)
    X = np.stack([u2, v2, np.ones_like(u2)], -1) @ np.linalg.inv(K2).T * 3.7
    uv, _ = geometry.project(X, K)
    col, row = np.floor(uv[..., 0] + 0.5 + 1e-9).astype(int), np.floor(uv[..., 1] + 0.5 + 1e-9).astype(int)
    np.testing.assert_array_equal(got, row * W0 + col)
    # and the uv map of tracks is the same map
    np.testing.assert_allclose(box.map_uv(uv), np.stack([u2, v2], -1), atol=1e-9)


def test_resize_keeps_dtypes_and_never_mixes_ids():
    ids = np.zeros((48, 64), np.uint16)
    ids[10:30, 20:40] = 7
    ids[30:, :] = 65535
    box = crop_box(64, 48, 42, 56, ResolutionConfig(sizes=((42, 56),)), np.random.default_rng(0))
    out = resize_nearest(ids, box)
    assert out.dtype == np.uint16 and out.shape == (56, 42) and set(np.unique(out)) <= {0, 7, 65535}


def test_centred_crop_without_jitter_is_the_largest_box():
    cfg = ResolutionConfig(sizes=((56, 42),), crop_scale=(1.0, 1.0), random_position=False)
    box = crop_box(160, 100, 56, 42, cfg, np.random.default_rng(0))
    assert (box.ch, box.cw) == (100, 133) and box.y0 == 0 and box.x0 == (160 - 133) // 2


def test_resolution_table_multiples_of_patch():
    assert ResolutionConfig().table()[:2] == ((518, 518), (518, 392)) and len(ResolutionConfig().table()) == 10
    for base in (56, 112, 224):
        t = ResolutionConfig(base_size=base).table()
        assert len(t) == len(set(t)) > 0
        assert all(w % 14 == 0 and h % 14 == 0 and w > 0 and h > 0 for w, h in t)
    with pytest.raises(ValueError, match="multiples of 14"):
        ResolutionConfig(sizes=((50, 42),))
