"""Map-style random access to the clips of one converted dataset (the shared index of the interop adapters).

Most peers' loaders (DUSt3R family, MapAnything, VGGT, CoTracker) are map-style: ``dataset[idx]`` for any
idx, in any order. Our shards are streams of tar members, so :class:`ClipIndex` finds a clip from
``index.json`` alone (each shard's clip count gives the clip -> shard map) and the member table of that
shard (``datagen.format.members``: every member's offset and size), read the first time the shard is
used. ``clip(idx)`` is then a :class:`datagen.format.Clip` whose members are zero-copy views of the
memory-mapped shard (``datagen.format.iter_clips`` with the members given), so only the fields a caller
decodes are ever read from disk, and no tar header is scanned.

Compact: the index holds NumPy arrays per shard (paths as one bytes array, sizes, clip offsets), no Python
object per member or clip, and pickles in a few MB for spawn-started DataLoader workers (the cached
tables and mappings are not pickled: each worker reads the tables it needs). A shard whose index.json
entry has no ``members`` (written before tables existed, or by another tool) is scanned once, when first
used (``tarscan.iter_member_spans``); ``python -m datagen.reindex`` writes its table.

Checks, when a shard is first used: the table describes the shard index.json lists (path, bytes, frames,
clips) and the shard's size is the listed one; every member served is checked against the tar header
in front of it (``members.header_mismatch``); a disagreement raises :class:`FormatError` naming the table
and the shard. Clip order: index.json's shard order (sorted by path), then the clips' order in each shard.

``dataset_dir`` may be an object-store URL (``s3://BUCKET/PREFIX/DATASET``, ``datagen.format.storage``):
index.json and the member tables are read from it, the shard's size is one HEAD request when the shard is
first used, and ``clip(i)`` is one ranged GET (``fs.cat_file(path, start, end)``, retried) from the first
member's tar header to the last member's end: the clip's bytes only, with the headers checked as for a
mapped shard. A remote shard without a member table is refused (``python -m datagen.reindex`` the dataset's
URL writes the tables in the store): scanning it would read the whole object.
"""

from __future__ import annotations

import mmap
import os
import warnings
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datagen.format import Clip, FormatError, storage
from datagen.format.index import read_index
from datagen.format.members import (
    MemberTable,
    MemberTableError,
    MemberTableMissing,
    header_mismatch,
    read_table,
    table_from_spans,
    table_path_for,
)
from datagen.format.tarscan import iter_member_spans

#: Shard mappings kept open per process (an mmap holds one file descriptor).
OPEN_SHARDS = 64
#: Member tables kept in memory per process (a table of a 24-frame, 5-field shard is about 2 KB).
CACHED_TABLES = 4096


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
    its :class:`ClipEntry`; ``index.info`` index.json without its ``shards`` list (dataset, coverage,
    fields, counts); ``index.shards`` the shard paths."""

    def __init__(self, dataset_dir: str | Path):
        self._remote = storage.uses_fsspec(dataset_dir)
        self.root = str(dataset_dir).rstrip("/") if self._remote else Path(dataset_dir)
        self._root_str = str(self.root)
        self._sized: set[int] = set()  # remote shards whose size was checked in this process
        info = read_index(self.root)
        entries = info.pop("shards")
        self.info = info
        self.dataset = info["dataset"]
        n = len(entries)
        self._paths = np.array([e["path"].encode() for e in entries], dtype=np.bytes_)
        tables = [e.get("members") or "" for e in entries]
        if all(t in ("", table_path_for(e["path"])) for t, e in zip(tables, entries)):
            # the writer's and reindex's names: one flag per shard instead of a second path (half the pickle)
            self._has_table, self._tables = np.array([bool(t) for t in tables], bool), None
        else:
            self._has_table, self._tables = None, np.array([t.encode() for t in tables], dtype=np.bytes_)
        counts = np.array([(e["bytes"], e["frames"], e["clips"]) for e in entries], np.int64).reshape(n, 3)
        self._bytes, self._frames = counts[:, 0].copy(), counts[:, 1].copy()
        self._clip_start = np.concatenate([[0], np.cumsum(counts[:, 2])]).astype(np.int64)
        self._cache: OrderedDict[int, MemberTable] = OrderedDict()
        self._maps: OrderedDict[int, memoryview] = OrderedDict()
        self._pid = os.getpid()
        self._warned = False

    @property
    def shards(self) -> list[Path] | list[str]:
        if self._remote:
            return [storage.join(self._root_str, p.decode()) for p in self._paths]
        return [self.root / p.decode() for p in self._paths]

    def _table_rel(self, k: int) -> str:
        """The member table's path of shard k relative to the root ('' if index.json names none)."""
        if self._tables is not None:
            return self._tables[k].decode()
        return table_path_for(self._paths[k].decode()) if self._has_table[k] else ""

    def _shard_path(self, k: int) -> str:
        return os.path.join(self._root_str, self._paths[k].decode())

    def __len__(self) -> int:
        return int(self._clip_start[-1])

    def _locate(self, idx) -> tuple[int, int]:
        if not (isinstance(idx, (int, np.integer)) and -len(self) <= idx < len(self)):
            raise IndexError(f"{self._root_str}: clip index {idx!r} outside [0, {len(self)})")
        i = int(idx) % len(self)
        k = int(np.searchsorted(self._clip_start, i, side="right")) - 1
        return k, i - int(self._clip_start[k])

    def table(self, k: int) -> MemberTable:
        """The member table of shard k (read, or for a shard without one scanned, on first use; cached)."""
        self._check_pid()
        t = self._cache.get(k)
        if t is not None:
            self._cache.move_to_end(k)
            return t
        entry = {
            "path": self._paths[k].decode(),
            "bytes": int(self._bytes[k]),
            "frames": int(self._frames[k]),
            "clips": int(self._clip_start[k + 1] - self._clip_start[k]),
        }
        index_path = os.path.join(self._root_str, "index.json")
        rel = self._table_rel(k)
        t = None
        if rel:
            try:
                t = read_table(self.root, dict(entry, members=rel), index_path)
            except MemberTableMissing as e:  # a copy made without members/: readable, only slower
                if not self._warned:
                    warnings.warn(f"{e}; scanning the tar headers of shards without their table", stacklevel=2)
                    self._warned = True
        if t is None and self._remote:
            raise FormatError(
                f"{self._shard_path(k)}: no member table in the store (python -m datagen.reindex {self.root} "
                f"writes them there): a remote shard is not scanned"
            )
        if t is None:  # no table (an older writer, another tool, a copy without members/): scan once
            path = self._shard_path(k)
            t = table_from_spans(iter_member_spans(path), entry["path"], os.path.getsize(path), self.dataset, str(path))
            if (t.num_frames, t.num_clips) != (entry["frames"], entry["clips"]):
                raise FormatError(
                    f"{path}: holds {t.num_clips} clips / {t.num_frames} frames, {index_path} lists "
                    f"{entry['clips']} / {entry['frames']}"
                )
        self._cache[k] = t
        while len(self._cache) > CACHED_TABLES:
            self._cache.popitem(last=False)
        return t

    def entry(self, idx: int) -> ClipEntry:
        k, c = self._locate(idx)
        t = self.table(k)
        rows = t.clip_members(c)
        return ClipEntry(
            k,
            t.scenes[int(t.clip_scene[c])],
            int(t.clip_id[c]),
            int(t.clip_frames[c]),
            tuple(r[0] for r in rows),
            np.array([r[1:] for r in rows], np.int64).reshape(-1, 2),
        )

    def _check_pid(self) -> None:
        if os.getpid() != self._pid:  # a forked worker maps its own files (mappings are not shared state)
            self._maps, self._cache, self._pid = OrderedDict(), OrderedDict(), os.getpid()
            self._sized = set()

    def _buffer(self, k: int) -> memoryview:
        self._check_pid()
        if k in self._maps:
            self._maps.move_to_end(k)
            return self._maps[k]
        path = self._shard_path(k)
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            if size != self._bytes[k]:
                raise FormatError(
                    f"{path}: shard is {size} bytes, {os.path.join(self._root_str, 'index.json')} lists "
                    f"{int(self._bytes[k])}"
                )
            buf = memoryview(mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ))
        self._maps[k] = buf
        while len(self._maps) > OPEN_SHARDS:
            self._maps.popitem(last=False)
        return buf

    def _remote_span(self, k: int, off: np.ndarray, size: np.ndarray) -> tuple[memoryview, np.ndarray]:
        """One ranged read of a remote shard: from the first member's header to the last member's end; the
        bytes and the members' offsets into them. The shard's size is checked on its first use."""
        path = self._shard_path(k)
        self._check_pid()
        if k not in self._sized:
            got = storage.size(path)
            if got != self._bytes[k]:
                raise FormatError(
                    f"{path}: shard is {got} bytes, {os.path.join(self._root_str, 'index.json')} lists "
                    f"{int(self._bytes[k])}"
                )
            self._sized.add(k)
        lo = max(0, int(off.min()) - 512)
        hi = int((off + size).max())
        return memoryview(storage.read_bytes(path, lo, hi)), off - lo

    def clip(self, idx: int) -> Clip:
        """The idx-th clip (members are views of the mapped shard, or of one ranged read of a remote one;
        decode with ``clip.frame``)."""
        k, c = self._locate(idx)
        t = self.table(k)
        path = self._shard_path(k)
        scene, cid = t.scenes[int(t.clip_scene[c])], int(t.clip_id[c])
        r0, n = int(t.clip_start[c]), int(t.clip_frames[c])
        off, size = t.offset[r0 : r0 + n], t.size[r0 : r0 + n]
        if self._remote:
            buf, off = self._remote_span(k, off, size)
        else:
            buf = self._buffer(k)
        keys = [f"{self.dataset}/{scene}/c{cid:05d}_f{j:05d}" for j in range(n)]
        bad = header_mismatch(buf, [f"{key}.{f}" for key in keys for f in t.fields], off.reshape(-1), size.reshape(-1))
        if bad is not None:
            rel = self._table_rel(k)
            source = f"member table {os.path.join(self._root_str, rel)}" if rel else "the header scan"
            raise MemberTableError(f"{source} disagrees with its shard {path}: {bad}")
        # the table's rows are a clip by construction (what iter_clips would check on a stream of members)
        clip = Clip(str(path), self.dataset, scene, cid)
        for key, o_row, s_row in zip(keys, off.tolist(), size.tolist()):
            clip.keys.append(key)
            clip.raw.append({f: buf[o : o + s] for f, o, s in zip(t.fields, o_row, s_row)})
        return clip.finish()

    def __getstate__(self):  # picklable for spawn-started workers: tables and mappings are reopened there
        state = dict(self.__dict__)
        state["_maps"] = OrderedDict()
        state["_cache"] = OrderedDict()
        return state

    def __repr__(self) -> str:
        return f"ClipIndex({str(self.root)!r}: {len(self)} clips in {len(self._paths)} shards)"
