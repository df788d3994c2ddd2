"""Helpers shared by the loader tests (fixtures live in conftest.py)."""

from __future__ import annotations

from pathlib import Path

SMALL_SIZES = [[56, 42], [42, 56], [28, 28]]


def small_config(data_root: Path, **over):
    """A LoaderConfig on the fixtures with small images; nested overrides as dicts."""
    from loaders import load_mixture

    base = {
        "batches_per_epoch": 6,
        "resolution": {"sizes": SMALL_SIZES},
        "views": {"min_views": 2, "max_views": 3, "max_views_per_gpu": 6, "window": 3},
        "streams": {"shuffle_buffer": 2},
    }
    for k, v in over.items():
        base[k] = {**base[k], **v} if isinstance(v, dict) and isinstance(base.get(k), dict) else v
    return load_mixture("synthetic", data_root, base)


def batch_digest(batch: dict) -> str:
    import hashlib

    h = hashlib.sha256()
    for k in sorted(batch):
        v = batch[k]
        h.update(k.encode())
        h.update(repr(v).encode() if isinstance(v, list) else v.numpy().tobytes() + str(v.dtype).encode())
    return h.hexdigest()


def fill(data_root: Path, clip, frames, size, seed, buf=None, b=0, **over):
    """``fill_sample`` of one tuple (the clip's ``frames``) at ``size`` (W, H) into sample ``b`` of a new
    or given packed buffer, with ``small_config`` overrides; returns (buffer, the views' (box, K))."""
    from loaders.batch import BatchBuffers
    from loaders.sample import fill_sample
    from loaders.views import TupleSource, ViewTuple

    cfg = small_config(data_root, resolution={"sizes": [list(size)]}, seed=seed, **over)
    if buf is None:
        buf = BatchBuffers(1, len(frames), size[1], size[0])
    src = TupleSource.of_clip(clip, cfg.views)
    info = fill_sample(buf, b, ViewTuple(clip, frames, 0, 0), src, cfg.datasets[0], cfg, (seed, 0, 0, 0, 0, b, 0))
    return buf, info
