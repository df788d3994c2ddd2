"""Shard assignment and clip streams: disjoint across slots, permuted by epoch, deterministic."""

import itertools

import pytest
from loader_testlib import small_config

from datagen.format import iter_clips
from loaders.config import ErrorConfig
from loaders.errors import SkipCounter
from loaders.streams import ClipStream, assign_shards, resolve_shards


@pytest.mark.parametrize("n_shards, n_slots", [(8, 4), (9, 4), (8, 8), (3, 4), (2, 6), (1, 3)])
def test_slots_read_disjoint_clips_covering_everything(n_shards, n_slots):
    urls = [f"s{i}.tar" for i in range(n_shards)]
    clips_per_shard = 6
    seen = []
    for slot in range(n_slots):
        for sl in assign_shards(urls, 0, 0, 0, slot, n_slots):
            seen += [(sl.url, c) for c in range(clips_per_shard) if c % sl.clip_mod == sl.clip_rem]
    assert len(seen) == len(set(seen)) == n_shards * clips_per_shard
    with pytest.raises(ValueError):
        assign_shards(urls, 0, 0, 0, n_slots, n_slots)


def test_shard_order_depends_on_seed_and_epoch_only():
    urls = [f"s{i}.tar" for i in range(16)]
    a = [s.url for s in assign_shards(urls, 0, 0, 0, 1, 4)]
    assert a == [s.url for s in assign_shards(urls, 0, 0, 0, 1, 4)]
    assert a != [s.url for s in assign_shards(urls, 0, 1, 0, 1, 4)]
    assert a != [s.url for s in assign_shards(urls, 1, 0, 0, 1, 4)]


def test_clip_stream_is_endless_deterministic_and_shuffled(data_root):
    cfg = small_config(data_root)
    urls = resolve_shards(cfg.datasets[0], data_root)
    assert len(urls) == 8
    all_ids = {(c.scene, c.clip_id) for u in urls for c in iter_clips(u)}

    def take(seed, buffer, n=20):
        s = ClipStream("synthetic", urls, 0, seed, 0, 0, 0, 1, 1, buffer, SkipCounter(ErrorConfig(), "t"))
        return [(c.scene, c.clip_id) for c in itertools.islice(s, n)]

    a = take(0, 4)
    assert a == take(0, 4) and set(a[:8]) <= all_ids and len(a) == 20  # endless: more than one pass
    assert a != take(1, 4)
    assert (
        take(0, 1)[:7]
        == [(c.scene, c.clip_id) for u in (s.url for s in assign_shards(urls, 0, 0, 0, 0, 1)) for c in iter_clips(u)][
            :7
        ]
    )  # buffer 1: the permuted shard order itself


def test_shards_open_through_webdataset_urls(data_root):
    """pipe: URLs (the object-store route) read the same clips as local paths."""
    from loaders import DatasetConfig

    urls = resolve_shards(DatasetConfig("s", path="synthetic", weight=1.0), data_root)
    piped = resolve_shards(DatasetConfig("s", shards=tuple(f"pipe:cat {u}" for u in urls[:2]), weight=1.0), data_root)
    assert piped[0].startswith("pipe:")

    def ids(us):
        s = ClipStream("s", us, 0, 0, 0, 0, 0, 1, 1, 1, SkipCounter(ErrorConfig(), "t"))
        return [(c.scene, c.clip_id, len(c), c.raw[0]["depth.exr"]) for c in itertools.islice(s, 3)]

    assert ids(piped) == ids(urls[:2])
