"""Member tables: where every member of a shard lies, so that no reader has to scan tar headers.

One table per shard, a JSON file ``<out>/members/<shard file name>.json`` (docs/format.md "Member
tables"), named by the shard's ``members`` entry in index.json. Not in ``shards/``: Hugging Face's
webdataset builder opens every file of its ``data_files`` as a tar (``datasets`` 5.2,
``packaged_modules/webdataset/webdataset.py`` ``_split_generators``: ``dl_manager.iter_archive`` per
file), so a ``.json`` beside the tars would break ``load_dataset("webdataset", data_dir=".../shards")``.

In memory a table is a few NumPy arrays and no Python string per member: ``offset`` / ``size`` (F, M)
int64 (frame rows in tar order, columns in ``fields`` order, byte offsets of the member *data* from the
start of the tar), and per clip ``clip_scene`` (index into ``scenes``), ``clip_id``, ``clip_start``
(first frame row) and ``clip_frames``. A member's name is derived: ``{dataset}/{scene}/c{clip:05d}_f{j:05d}.{field}``.

Tables are written by the writer (:class:`datagen.format.SceneWriter`) from the offsets it wrote, and by
``python -m datagen.reindex`` from a header scan of shards written by older versions or other tools.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import numpy as np

from . import storage
from .reader import FormatError
from .spec import parse_key

#: Version of the member-table file (its ``member_table_version``); readers refuse other versions.
MEMBER_TABLE_VERSION = 1
#: Folder of the tables, relative to the dataset's output folder.
MEMBERS_DIR = "members"
BLOCK = 512
_KEYS = {
    "member_table_version",
    "shard",
    "bytes",
    "dataset",
    "scenes",
    "fields",
    "clips",
    "offset",
    "size",
}


class MemberTableError(FormatError):
    """A member table is malformed, or disagrees with its shard or with index.json (the message names both)."""


class MemberTableMissing(MemberTableError):
    """index.json names a member table that is not there (e.g. a copy of the dataset made without
    ``members/``): readers fall back to a header scan of the shard, validate notes it."""


def table_path_for(shard_path: str) -> str:
    """The table's path relative to the dataset folder for a shard path relative to it (``shards/x.tar``)."""
    return f"{MEMBERS_DIR}/{shard_path.rpartition('/')[2]}.json"  # (index.json paths are POSIX)


@dataclass
class MemberTable:
    """The member layout of one shard (see the module docstring for the arrays' meaning)."""

    shard: str  # path of the shard relative to the dataset folder
    bytes: int  # the shard's file size
    dataset: str
    scenes: tuple[str, ...]
    fields: tuple[str, ...]
    clip_scene: np.ndarray  # (C,) int64
    clip_id: np.ndarray  # (C,) int64
    clip_start: np.ndarray  # (C,) int64, first frame row
    clip_frames: np.ndarray  # (C,) int64
    offset: np.ndarray  # (F, M) int64
    size: np.ndarray  # (F, M) int64

    @property
    def num_clips(self) -> int:
        return len(self.clip_id)

    @property
    def num_frames(self) -> int:
        return len(self.offset)

    def clip_members(self, c: int) -> list[tuple[str, int, int]]:
        """(member name, data offset, size) of clip c, frames in order, fields in ``fields`` order."""
        scene = self.scenes[int(self.clip_scene[c])]
        cid, r0, n = int(self.clip_id[c]), int(self.clip_start[c]), int(self.clip_frames[c])
        off, size = self.offset[r0 : r0 + n].tolist(), self.size[r0 : r0 + n].tolist()
        out = []
        for j in range(n):
            key = f"{self.dataset}/{scene}/c{cid:05d}_f{j:05d}"
            out.extend((f"{key}.{f}", o, s) for f, o, s in zip(self.fields, off[j], size[j]))
        return out

    def spans(self) -> list[tuple[str, int, int]]:
        """Every member as (name, offset, size), in offset order (the order of the tar)."""
        rows = [m for c in range(self.num_clips) for m in self.clip_members(c)]
        return sorted(rows, key=lambda r: r[1])

    # -- JSON ----------------------------------------------------------------------------------------
    def to_json(self) -> dict:
        return {
            "member_table_version": MEMBER_TABLE_VERSION,
            "shard": self.shard,
            "bytes": int(self.bytes),
            "dataset": self.dataset,
            "scenes": list(self.scenes),
            "fields": list(self.fields),
            "clips": np.stack([self.clip_scene, self.clip_id, self.clip_frames], 1).astype(np.int64).tolist()
            if self.num_clips
            else [],
            "offset": self.offset.reshape(-1).tolist(),
            "size": self.size.reshape(-1).tolist(),
        }

    @classmethod
    def from_json(cls, d, where: str) -> "MemberTable":
        """Parse and check a table file's content; MemberTableError naming ``where`` (the file)."""
        if not isinstance(d, dict) or set(d) != _KEYS:
            keys = sorted(d) if isinstance(d, dict) else type(d).__name__
            raise MemberTableError(f"{where}: member table keys {keys}, expected {sorted(_KEYS)}")
        if d["member_table_version"] != MEMBER_TABLE_VERSION:
            raise MemberTableError(
                f"{where}: member_table_version {d['member_table_version']!r}, this reader reads {MEMBER_TABLE_VERSION}"
            )
        fields = tuple(d["fields"])
        try:
            clips = np.asarray(d["clips"], dtype=np.int64).reshape(-1, 3)
            offset = np.asarray(d["offset"], dtype=np.int64).reshape(-1, len(fields))
            size = np.asarray(d["size"], dtype=np.int64).reshape(-1, len(fields))
        except (ValueError, TypeError, OverflowError) as e:
            raise MemberTableError(f"{where}: clips/offset/size are not integer tables of {len(fields)} fields ({e})")
        frames = clips[:, 2]
        starts = np.zeros(len(frames), np.int64)
        np.cumsum(frames[:-1], out=starts[1:])
        t = cls(
            shard=str(d["shard"]),
            bytes=int(d["bytes"]),
            dataset=str(d["dataset"]),
            scenes=tuple(d["scenes"]),
            fields=fields,
            clip_scene=clips[:, 0],
            clip_id=clips[:, 1],
            clip_start=starts,
            clip_frames=frames,
            offset=offset,
            size=size,
        )
        t.check(where)
        return t

    def check(self, where: str) -> None:
        """Self-consistency, without the tar: clip rows cover the frames, members lie inside the file on
        block boundaries after their header, and do not overlap."""
        if not self.fields or len(set(self.fields)) != len(self.fields):
            raise MemberTableError(f"{where}: fields {list(self.fields)} empty or repeated")
        if self.offset.shape != self.size.shape:
            raise MemberTableError(f"{where}: offset and size tables differ in shape")
        if self.num_clips == 0:
            if self.num_frames:
                raise MemberTableError(f"{where}: clips hold 0 frames, the offset table {self.num_frames}")
            return
        # (few numpy calls: a table is checked for every shard of an index-level validation)
        cf, cs = self.clip_frames, self.clip_scene
        if int(cf.sum()) != self.num_frames or int(cf.min()) <= 0:
            raise MemberTableError(f"{where}: clips hold {int(cf.sum())} frames, the offset table {self.num_frames}")
        if int(cs.min()) < 0 or int(cs.max()) >= len(self.scenes):
            raise MemberTableError(f"{where}: a clip names a scene outside scenes[0:{len(self.scenes)}]")
        o, s = self.offset.reshape(-1), self.size.reshape(-1)
        ends = o + (s + BLOCK - 1) // BLOCK * BLOCK
        gaps = o[1:] - ends[:-1]  # >= one header block between members in offset order
        if int(gaps.min(initial=BLOCK)) < BLOCK:  # not in offset order (another tool's), or overlapping
            order = np.argsort(o, kind="stable")
            o, s, ends = o[order], s[order], ends[order]
            gaps = o[1:] - ends[:-1]
        if int(s.min()) < 0 or int(o[0]) < BLOCK or int((o % BLOCK).max()):
            raise MemberTableError(f"{where}: a member offset is not after a header on a 512-byte boundary")
        if int(gaps.min(initial=BLOCK)) < BLOCK:
            raise MemberTableError(f"{where}: two members overlap (or lack a header between them)")
        if ends[-1] + 2 * BLOCK > self.bytes:
            raise MemberTableError(
                f"{where}: members reach byte {int(ends[-1])}, past the end of the {self.bytes}-byte shard"
            )


def table_from_spans(
    spans: Iterable[tuple[str, int, int]], shard: str, nbytes: int, dataset: str, where: str
) -> MemberTable:
    """A table from the (member name, data offset, size) rows of a tar in order (a header scan or the
    writer's own record). Names must follow the format (``{key}.{field}``, frames of a clip contiguous and
    in order, every frame with the same fields); MemberTableError naming ``where`` otherwise."""
    scenes: dict[str, int] = {}
    fields: tuple[str, ...] | None = None
    clips: list[tuple[int, int, int]] = []  # scene index, clip id, frames
    rows: list[dict[str, tuple[int, int]]] = []
    cur_key = cur_clip = None
    for name, off, size in spans:
        head, _, last = name.rpartition("/")
        stem, dot, field = last.partition(".")
        if not dot:
            raise MemberTableError(f"{where}: member {name!r} has no field suffix")
        key = f"{head}/{stem}" if head else stem
        try:
            ds, scene, cid, frame = parse_key(key)
        except ValueError as e:
            raise MemberTableError(f"{where}: {e}") from None
        if ds != dataset:
            raise MemberTableError(f"{where}: member {name!r} belongs to dataset {ds!r}, not {dataset!r}")
        if key != cur_key:
            if (ds, scene, cid) != cur_clip:
                if frame != 0:
                    raise MemberTableError(f"{where}: {key}: a clip must start at frame f00000")
                cur_clip = (ds, scene, cid)
                clips.append((scenes.setdefault(scene, len(scenes)), cid, 0))
            elif frame != clips[-1][2]:
                raise MemberTableError(f"{where}: {key}: frames of a clip must be contiguous and in order")
            clips[-1] = (clips[-1][0], cid, clips[-1][2] + 1)
            rows.append({})
            cur_key = key
        if field in rows[-1]:
            raise MemberTableError(f"{where}: member {name!r} appears twice")
        rows[-1][field] = (int(off), int(size))
    for i, r in enumerate(rows):
        if fields is None:
            fields = tuple(sorted(r))
        elif tuple(sorted(r)) != fields:
            raise MemberTableError(f"{where}: frame row {i} has fields {sorted(r)}, the first frame {list(fields)}")
    fields = fields or ()
    offset = np.array([[r[f][0] for f in fields] for r in rows], np.int64).reshape(-1, len(fields))
    size = np.array([[r[f][1] for f in fields] for r in rows], np.int64).reshape(-1, len(fields))
    c = np.array(clips, np.int64).reshape(-1, 3)
    t = MemberTable(
        shard=shard,
        bytes=int(nbytes),
        dataset=dataset,
        scenes=tuple(scenes),
        fields=fields,
        clip_scene=c[:, 0].copy(),
        clip_id=c[:, 1].copy(),
        clip_start=np.concatenate([[0], np.cumsum(c[:, 2])[:-1]]).astype(np.int64),
        clip_frames=c[:, 2].copy(),
        offset=offset,
        size=size,
    )
    if rows:
        t.check(where)
    return t


def first_difference(table: MemberTable, scanned: MemberTable) -> str:
    """What differs between a stored table and the one scanned from the tar (for the error message)."""
    for what in ("shard", "bytes", "dataset", "scenes", "fields"):
        if getattr(table, what) != getattr(scanned, what):
            return f"{what} {getattr(table, what)!r} in the table, {getattr(scanned, what)!r} in the tar"
    a, b = table.spans(), scanned.spans()
    for x, y in zip(a, b):
        if x != y:
            return f"member {x[0]!r} at offset {x[1]} (+{x[2]}) in the table, {y[0]!r} at {y[1]} (+{y[2]}) in the tar"
    return f"{len(a)} members in the table, {len(b)} in the tar"


def table_bytes(table: MemberTable) -> bytes:
    """A table file's bytes (compact JSON and a final newline)."""
    return (json.dumps(table.to_json(), separators=(",", ":")) + "\n").encode()


def write_table(root: Path, table: MemberTable, rel_path: str | None = None) -> str:
    """Write ``table`` to ``root / rel_path`` (default :func:`table_path_for`) through a rename; the path."""
    rel = rel_path or table_path_for(table.shard)
    storage.write_bytes(str(Path(root) / rel), table_bytes(table))
    return rel


def read_table(root: Path, entry: dict, index_path: str | Path) -> MemberTable:
    """The table of an index.json shard entry (with ``members``), checked against the entry: the same
    shard, bytes, frames and clips. MemberTableError naming the table and index.json."""
    p = os.path.join(root, entry["members"])
    try:
        if storage.uses_fsspec(p):  # a dataset in an object store: one GET, retried
            d = json.loads(storage.read_bytes(p))
        else:
            with open(p, "rb") as f:
                d = json.loads(f.read())
    except FileNotFoundError:
        raise MemberTableMissing(
            f"{p}: member table named by {index_path} is missing (rebuild: python -m datagen.reindex {root})"
        ) from None
    except ValueError as e:
        raise MemberTableError(f"{p}: not JSON ({e})") from None
    t = MemberTable.from_json(d, p)
    check_against_entry(t, entry, p, str(index_path))
    return t


def check_against_entry(t: MemberTable, entry: dict, table_file: str, index_path: str) -> None:
    """The table describes the shard the index.json entry lists (path, bytes, frames, clips)."""
    want = (entry["path"], entry["bytes"], entry["frames"], entry["clips"])
    got = (t.shard, t.bytes, t.num_frames, t.num_clips)
    if want != got:
        raise MemberTableError(
            f"{table_file}: describes (shard, bytes, frames, clips) {got}, {index_path} lists {want}"
        )


def header_mismatch(buf, names: list[str], offsets: np.ndarray, sizes: np.ndarray) -> str | None:
    """Why the tar headers in front of some members' data (the block at ``offset - 512`` of the mapped
    shard ``buf``) do not describe members ``names`` of ``sizes`` bytes, or None when they all do. Cheap
    (one block per member, checksums summed at once): the reader runs it on every member it serves from
    a table, so a table that disagrees with its tar is caught when read rather than returning other bytes."""
    offsets, sizes = np.asarray(offsets, np.int64), np.asarray(sizes, np.int64)
    n = len(buf)
    outside = (offsets < BLOCK) | (offsets + sizes > n)
    if outside.any():
        i = int(np.argmax(outside))
        return f"member {names[i]!r} at {int(offsets[i])} (+{int(sizes[i])}) lies outside the {n}-byte file"
    hb = b"".join([buf[o - BLOCK : o] for o in offsets.tolist()])  # (a fancy-indexed gather is ~4x slower)
    h = np.frombuffer(hb, np.uint8).reshape(-1, BLOCK)
    sums = h.sum(1, dtype=np.int64) - h[:, 148:156].sum(1, dtype=np.int64) + 8 * 32
    # fast path: every header holds the bytes Python's tarfile (and GNU tar) write for it; any other
    # spelling of a valid header is judged member by member below
    want_name = np.array([n.encode("utf-8", "surrogateescape") for n in names], "S100").view(np.uint8)
    want_size = np.array([b"%011o\0" % v for v in sizes.tolist()], "S12").view(np.uint8)
    want_sum = np.array([b"%06o\0 " % v for v in sums.tolist()], "S8").view(np.uint8)
    if (
        np.array_equal(h[:, 0:100].reshape(-1), want_name)
        and np.array_equal(h[:, 124:136].reshape(-1), want_size)
        and np.array_equal(h[:, 148:156].reshape(-1), want_sum)
        and ((h[:, 156] == 48) | (h[:, 156] == 0) | (h[:, 156] == 55)).all()  # types "0", NUL, "7"
    ):
        return None
    sums = sums.tolist()
    for i, name in enumerate(names):
        blk = hb[i * BLOCK : (i + 1) * BLOCK]
        off, size = int(offsets[i]), int(sizes[i])
        stored = blk[148:156].split(b"\0", 1)[0].strip(b" ")
        try:
            ok = int(stored, 8) == sums[i]
        except ValueError:
            ok = False
        if not ok:
            return f"no tar header in front of member {name!r} at offset {off}"
        if blk[156:157] not in (b"0", b"\0", b"7"):
            return f"the header in front of offset {off} is not a regular file's (type {blk[156:157]!r})"
        raw = blk[0:100]
        encoded = name.encode("utf-8", "surrogateescape")
        if raw.split(b"\0", 1)[0] != encoded:
            field_name = raw.split(b"\0", 1)[0]
            prefix = blk[345:500].split(b"\0", 1)[0] if blk[257:262] == b"ustar" else b""
            full = prefix + b"/" + field_name if prefix else field_name
            # a name that does not fit the header is in a PAX or GNU long-name record before it, the
            # header holding its first 100 bytes
            if not (full == encoded or (b"\0" not in raw and encoded.startswith(raw))):
                return (
                    f"the header at offset {off - BLOCK} names {full.decode('utf-8', 'replace')!r}, the table {name!r}"
                )
        raw_size = blk[124:136]
        if not raw_size[0] & 0x80:  # (base-256 sizes are only for members of 8 GiB and more)
            digits = raw_size.split(b"\0", 1)[0].strip(b" ")
            try:
                got = int(digits, 8) if digits else 0
            except ValueError:
                return f"the header of {name!r} has a bad size field {raw_size!r}"
            if got != size:
                return f"the header of {name!r} says {got} bytes, the table {size}"
    return None
