"""Map-style random access to the clips of one converted dataset (the shared index of the interop adapters).

Most peers' loaders (DUSt3R family, MapAnything, VGGT, CoTracker) are map-style: ``dataset[idx]`` for any
idx, in any order. Our shards are streams of tar members, so :class:`ClipIndex` builds, once, the position
of every member of every clip from ``index.json``'s shard list (headers only: ``tarscan.iter_member_spans``,
nothing is decoded or even read) and then serves ``clip(idx)`` as a :class:`datagen.format.Clip` whose
members are zero-copy views of the memory-mapped shard (``datagen.format.iter_clips`` with the members
given), so only the fields a caller decodes are ever read from disk.

Clip order: index.json's shard order (sorted by path), then the clips' order in each shard. Every shard's
size and member layout is checked when the index is built; a shard that changed since (size) fails when it
is opened, naming it.
"""

from __future__ import annotations

import mmap
import os
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datagen.format import Clip, FormatError, iter_clips, parse_key
from datagen.format.index import read_index
from datagen.format.tarscan import iter_member_spans

#: Shard mappings kept open per process (an mmap holds one file descriptor).
OPEN_SHARDS = 64


@dataclass(frozen=True)
class ClipEntry:
    """Where clip ``clip_id`` of ``scene`` lies: shard number, member names and (offset, size) rows."""

    shard: int
    scene: str
    clip_id: int
    num_frames: int
    names: tuple[str, ...]
    spans: np.ndarray  # (M, 2) int64 offset, size


class ClipIndex:
    """The clips of the converted dataset folder ``dataset_dir`` (with ``index.json``), by position.

    ``len(index)`` clips; ``index.clip(i)`` the i-th as a :class:`Clip` (lazily decoded); ``index.entry(i)``
    its :class:`ClipEntry`; ``index.info`` the parsed index.json (dataset, coverage, fields)."""

    def __init__(self, dataset_dir: str | Path):
        self.root = Path(dataset_dir)
        self.info = read_index(self.root)
        self.dataset = self.info["dataset"]
        self.shards = [self.root / s["path"] for s in self.info["shards"]]
        self._sizes: list[int] = []
        self.entries: list[ClipEntry] = []
        for k, path in enumerate(self.shards):
            self._sizes.append(os.path.getsize(path))
            self._scan(k, path)
        self._maps: OrderedDict[int, memoryview] = OrderedDict()
        self._pid = os.getpid()

    def _scan(self, k: int, path: Path) -> None:
        current, names, spans, frames = None, [], [], set()

        def close():
            if current is not None:
                self.entries.append(
                    ClipEntry(
                        k, current[1], current[2], len(frames), tuple(names), np.asarray(spans, np.int64).reshape(-1, 2)
                    )
                )

        for name, offset, size in iter_member_spans(path):
            head, _, last = name.rpartition("/")
            key = f"{head}/{last.partition('.')[0]}"
            try:
                dataset, scene, clip_id, frame = parse_key(key)
            except ValueError as e:
                raise FormatError(f"{path}: {e}") from None
            if dataset != self.dataset:
                raise FormatError(
                    f"{path}: member {name!r} belongs to dataset {dataset!r}, index.json says {self.dataset!r}"
                )
            if current != (dataset, scene, clip_id):
                close()
                current, names, spans, frames = (dataset, scene, clip_id), [], [], set()
            names.append(name)
            spans.append((offset, size))
            frames.add(frame)
        close()

    def __len__(self) -> int:
        return len(self.entries)

    def entry(self, idx: int) -> ClipEntry:
        if not (isinstance(idx, (int, np.integer)) and -len(self) <= idx < len(self)):
            raise IndexError(f"{self.root}: clip index {idx!r} outside [0, {len(self)})")
        return self.entries[int(idx)]

    def _buffer(self, k: int) -> memoryview:
        if os.getpid() != self._pid:  # a forked worker maps its own files (mappings are not shared state)
            self._maps, self._pid = OrderedDict(), os.getpid()
        if k in self._maps:
            self._maps.move_to_end(k)
            return self._maps[k]
        path = self.shards[k]
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            if size != self._sizes[k]:
                raise FormatError(f"{path}: shard is {size} bytes, it was {self._sizes[k]} when the index was built")
            buf = memoryview(mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ))
        self._maps[k] = buf
        while len(self._maps) > OPEN_SHARDS:
            self._maps.popitem(last=False)
        return buf

    def clip(self, idx: int) -> Clip:
        """The idx-th clip (members are views of the mapped shard; decode with ``clip.frame``)."""
        e = self.entry(idx)
        buf = self._buffer(e.shard)
        members = [(n, buf[o : o + s]) for n, (o, s) in zip(e.names, e.spans.tolist())]
        clips = list(iter_clips(self.shards[e.shard], members=members))
        if len(clips) != 1 or len(clips[0]) != e.num_frames:
            raise FormatError(f"{self.shards[e.shard]}: clip {e.scene}/c{e.clip_id:05d} did not read back as one clip")
        return clips[0]

    def __getstate__(self):  # picklable for spawn-started workers: the mappings are reopened there
        state = dict(self.__dict__)
        state["_maps"] = OrderedDict()
        return state
