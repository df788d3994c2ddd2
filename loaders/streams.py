"""Per-dataset clip streams: shard lists, the split across ranks and workers, passes, shuffle buffer.

Every epoch permutes each dataset's shards with ``(seed, epoch, dataset)`` (the same permutation on
every rank and worker) and deals them to the ``world_size * num_workers`` slots: slot
``rank * num_workers + worker`` takes permuted shards ``slot, slot + n_slots, ...``, so slots read
disjoint shards. With fewer shards than slots, each shard is shared by several slots that keep
disjoint clips of it (every m-th clip), at the cost of each reading the whole shard. A slot that runs
out of shards starts another pass over the same ones (reordered with ``(seed, epoch, rank, worker,
dataset, pass)``): streams never end, the epoch length is set by the batch count. Clips then pass a
seeded shuffle buffer.

Verification (``streams.verify = "sha256"``, the default): every shard is checked against the sha256
that its dataset's index.json records. A local shard is hashed over its memory mapping (no copy) the
first time a process opens it, before any of its clips is used; the verdict is cached per process,
keyed by path, size, mtime and inode, so re-opening it (another pass, a resume's replay) costs nothing
and decides the same. A streamed shard (URL) is hashed as it is read: every byte the tar reader consumes
passes through the hash, the stream is read to its end after the last member, and the digest is
compared there -- so a corrupt streamed shard has already yielded its clips but the last when the
mismatch is raised (``raise``) or the rest of the shard skipped (``skip``). A stream abandoned before
its end (the epoch ends mid-shard) is not verified. Shards without a recorded digest (explicit
``shards`` lists) are read unchecked, with one warning per dataset and process.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import mmap
import os
import tarfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Mapping

from datagen.format import Clip, FormatError, iter_clips
from datagen.format.index import read_index

from . import seeding
from .config import DatasetConfig
from .errors import CORRUPT_SHARD_ERRORS, LoaderError, ShardDigestError, SkipCounter

log = logging.getLogger("loaders")


def _is_url(s: str) -> bool:
    return "://" in s or s.startswith("pipe:")


def _index_shards(ds: DatasetConfig, data_root: str | Path) -> list[tuple[str, str | None]]:
    """(URL, sha256 recorded in index.json or None) of each shard of a dataset."""

    def resolve(p: str) -> str:
        return p if _is_url(p) or Path(p).is_absolute() else str(Path(data_root) / p)

    if ds.shards:
        return [(resolve(s), None) for s in ds.shards]
    folder = resolve(ds.path)
    if _is_url(folder):  # a remote dataset folder: index.json through webdataset's gopen, shard URLs beside it
        import webdataset as wds

        base = folder.rstrip("/")
        with wds.gopen(f"{base}/index.json", "rb") as f:
            idx = json.load(f)
        out = [(f"{base}/{s['path']}", s.get("sha256")) for s in idx["shards"]]
    else:
        out = [(str(Path(folder) / s["path"]), s.get("sha256")) for s in read_index(folder)["shards"]]
    if not out:
        raise ValueError(f"dataset {ds.name!r}: {folder}/index.json lists no shards")
    return out


def resolve_shards(ds: DatasetConfig, data_root: str | Path = "") -> list[str]:
    """Shard URLs of a dataset: its explicit list, or the shards of the index.json in its folder."""
    return [u for u, _ in _index_shards(ds, data_root)]


_UNVERIFIED_WARNED: set[str] = set()


def resolve_dataset(
    ds: DatasetConfig, data_root: str | Path = "", verify: str = "sha256"
) -> tuple[list[str], dict[str, str]]:
    """The shard URLs of a dataset and, with ``verify`` "sha256", the digests to check them against (URL ->
    sha256 hex from index.json; ``{}`` with "none"). Shards without a recorded digest (an explicit ``shards``
    list) cannot be verified: they are read unchecked, and a warning says so once per dataset and process."""
    entries = _index_shards(ds, data_root)
    urls = [u for u, _ in entries]
    if verify == "none":
        return urls, {}
    digests = {u: d for u, d in entries if d}
    missing = len(urls) - len(digests)
    if missing and ds.name not in _UNVERIFIED_WARNED:
        _UNVERIFIED_WARNED.add(ds.name)
        log.warning(
            "dataset %r: %d of %d shard(s) have no sha256 in an index.json (an explicit shards list, or an "
            "index without digests): streams.verify cannot check them, they are read unchecked",
            ds.name,
            missing,
            len(urls),
        )
    return urls, digests


# -- verification ----------------------------------------------------------------------------------------
#: sha256 of local shards hashed by (or handed to) this process: (path, size, mtime_ns, inode) -> hex digest.
_LOCAL_DIGESTS: dict[tuple[str, int, int, int], str] = {}


def local_digests() -> dict[tuple[str, int, int, int], str]:
    """A copy of this process's digest cache (the ``Loader`` carries workers' entries across epochs)."""
    return dict(_LOCAL_DIGESTS)


def remember_local_digests(entries: Mapping[tuple[str, int, int, int], str]) -> None:
    """Add digests hashed elsewhere (another process of this run) to this process's cache. The key holds
    size, mtime and inode, so a shard changed since it was hashed is hashed again."""
    _LOCAL_DIGESTS.update({tuple(k): v for k, v in entries.items()})


def sha256_mapped(path: str | Path) -> str:
    """sha256 hex digest of a local file, hashed straight from a read-only memory mapping (no copy)."""
    with open(path, "rb") as f:
        if os.fstat(f.fileno()).st_size == 0:
            return hashlib.sha256().hexdigest()
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
            if hasattr(mm, "madvise") and hasattr(mmap, "MADV_SEQUENTIAL"):
                mm.madvise(mmap.MADV_SEQUENTIAL)
            return hashlib.sha256(mm).hexdigest()


def _mismatch(url: str, expected: str, actual: str, nbytes: int) -> ShardDigestError:
    return ShardDigestError(
        f"{url}: sha256 mismatch: index.json records {expected}, the shard's {nbytes} bytes hash "
        f"to {actual} (corrupt, or changed after conversion; python -m datagen.validate checks a "
        f"dataset)"
    )


def check_local_shard(path: str, expected: str) -> None:
    """Raise :class:`ShardDigestError` unless the local shard hashes to ``expected``; hashed once per process
    (per path, size, mtime and inode)."""
    st = os.stat(path)
    key = (str(path), st.st_size, st.st_mtime_ns, st.st_ino)
    actual = _LOCAL_DIGESTS.get(key)
    if actual is None:
        actual = _LOCAL_DIGESTS[key] = sha256_mapped(path)
    if actual != expected:
        raise _mismatch(path, expected, actual, st.st_size)


class _HashingReader:
    """A read-only stream whose every byte read passes through sha256."""

    def __init__(self, raw):
        self.raw = raw
        self.hash = hashlib.sha256()
        self.nbytes = 0

    def read(self, n: int = -1) -> bytes:
        data = self.raw.read(n)
        self.hash.update(data)
        self.nbytes += len(data)
        return data

    def drain(self) -> None:
        """Read (and hash) to the end of the stream: what follows the tar's end blocks belongs to the file."""
        while self.read(1 << 20):
            pass


def _verified_url_members(url: str, expected: str) -> Iterator[tuple[str, bytes]]:
    """(member name, bytes) of a streamed tar (webdataset's gopen + tarfile, as the reader streams URLs),
    hashed as read; after the last member the stream is read to its end and the digest compared (raising
    :class:`ShardDigestError`). A stream closed before its end is closed unverified."""
    import webdataset as wds

    raw = wds.gopen(url, "rb")
    src = _HashingReader(raw)
    try:
        with tarfile.open(fileobj=src, mode="r|*") as tf:
            for info in tf:
                if info.isfile():
                    yield info.name, tf.extractfile(info).read()
        src.drain()
    except BaseException:  # an error, or the consumer abandoning the stream (GeneratorExit)
        with contextlib.suppress(Exception):
            raw.close()
        raise
    raw.close()  # a pipe: URL's command failing raises here
    actual = src.hash.hexdigest()
    if actual != expected:
        raise _mismatch(url, expected, actual, src.nbytes)


def shard_clips(url: str, sha256: str | None = None) -> Iterator[Clip]:
    """Clips of one shard, checked against ``sha256`` when given (local: hashed before the first clip;
    streamed: as read, compared at the end of the stream)."""
    if sha256 is None:
        return iter_clips(url)
    if _is_url(url):
        return iter_clips(url, members=_verified_url_members(url, sha256))
    check_local_shard(url, sha256)
    return iter_clips(url)


@dataclass(frozen=True)
class ShardSlice:
    """The clips of one shard a slot reads: those at positions p with p % clip_mod == clip_rem."""

    url: str
    clip_mod: int = 1
    clip_rem: int = 0


def assign_shards(
    urls: list[str], seed: int, epoch: int, dataset_index: int, slot: int, num_slots: int
) -> list[ShardSlice]:
    """The shard slices of ``slot`` (0 <= slot < num_slots) this epoch; slots get disjoint clips."""
    if not 0 <= slot < num_slots:
        raise ValueError(f"slot {slot} outside [0, {num_slots})")
    n = len(urls)
    order = seeding.rng(seed, epoch, seeding.SHARD_ORDER, dataset_index).permutation(n)
    if n >= num_slots:
        return [ShardSlice(urls[i]) for i in order[slot::num_slots]]
    j = slot % n
    sharing = list(range(j, num_slots, n))
    return [ShardSlice(urls[order[j]], len(sharing), sharing.index(slot))]


def iter_slice(sl: ShardSlice, counter: SkipCounter, sha256: str | None = None) -> Iterator[Clip]:
    """Clips of a slice (its shard verified against ``sha256`` when given); an unreadable or corrupt shard
    raises (``raise``) or ends here, counted (``skip``)."""
    try:
        for pos, clip in enumerate(shard_clips(sl.url, sha256)):
            if pos % sl.clip_mod == sl.clip_rem:
                yield clip
    except CORRUPT_SHARD_ERRORS as e:
        err = (
            e
            if isinstance(e, (FormatError, LoaderError))
            else LoaderError(f"{sl.url}: unreadable shard: {type(e).__name__}: {e}")
        )
        counter.skip_shard(sl.url, err)


class ClipStream:
    """Endless, deterministic clips of one dataset for one (rank, logical worker); shards with an entry in
    ``digests`` (URL -> sha256) are verified."""

    def __init__(
        self,
        name: str,
        urls: list[str],
        dataset_index: int,
        seed: int,
        epoch: int,
        rank: int,
        worker: int,
        num_workers: int,
        world_size: int,
        buffer_size: int,
        counter: SkipCounter,
        digests: Mapping[str, str] | None = None,
    ):
        self.name = name
        self.digests = dict(digests or {})
        self.slices = assign_shards(
            urls, seed, epoch, dataset_index, rank * num_workers + worker, world_size * num_workers
        )
        self._key = (seed, epoch, rank, worker)
        self._d = dataset_index
        self.buffer_size = buffer_size
        self.counter = counter
        self._it = self._shuffled()

    def _passes(self) -> Iterator[Clip]:
        p = 0
        while True:
            order = (
                range(len(self.slices))
                if p == 0
                else seeding.rng(*self._key, seeding.PASS_ORDER, self._d, p).permutation(len(self.slices))
            )
            got = 0
            for i in order:
                sl = self.slices[i]
                for clip in iter_slice(sl, self.counter, self.digests.get(sl.url)):
                    got += 1
                    yield clip
            if got == 0:
                raise LoaderError(
                    f"dataset {self.name!r}: no readable clip in its {len(self.slices)} shard(s) for "
                    f"rank/worker {self._key[2]}/{self._key[3]}: {[s.url for s in self.slices]}"
                )
            p += 1

    def _shuffled(self) -> Iterator[Clip]:
        buf: list[Clip] = []
        k = 0
        for clip in self._passes():
            if len(buf) < self.buffer_size:
                buf.append(clip)
                continue
            j = int(seeding.rng(*self._key, seeding.SHUFFLE, self._d, k).integers(self.buffer_size))
            k += 1
            out, buf[j] = buf[j], clip
            yield out

    def __iter__(self) -> "ClipStream":
        return self

    def __next__(self) -> Clip:
        return next(self._it)
