"""``python -m datagen.reindex DIR [--workers N] [--rebuild]``: member tables for the shards of a converted dataset.

For every shard index.json lists, the tar headers are scanned once (``tarscan.iter_member_spans``: headers
only, no member is read) and the member table (``datagen.format.members``, docs/format.md "Member
tables") is compared with, or written to, ``members/<shard file name>.json``; the shard's index.json
entry (and its scene record ``scenes/<scene>.json``, where there is one, so that a later index rebuild keeps
it) then names it. Use it for shards written before tables existed, or by another tool (plain ``tarfile``,
``tar``, webdataset's ``TarWriter``, whose header layouts put the members at other offsets than our
writer's). An existing table that disagrees with its tar is an error naming both files (``--rebuild``
overwrites it instead). Exit status 1 when any shard failed (its entry is left as it was), 2 on bad input.

DIR may be an object-store URL (``s3://bucket/prefix``, ``datagen.format.storage``): each shard is then
downloaded (ranged, retried) into a temporary file, scanned and deleted, its table written to the store;
the scene records are written next and index.json last, so that a reader never sees an entry naming a
table that is not there.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import sys
import tarfile
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from .cli import report_errors
from .format import storage
from .format.index import read_index, write_json_atomic
from .format.members import (
    MemberTable,
    MemberTableError,
    first_difference,
    table_bytes,
    table_from_spans,
    table_path_for,
)
from .format.reader import FormatError
from .format.tarscan import iter_member_spans


@dataclass
class ReindexReport:
    errors: list[str] = field(default_factory=list)
    written: int = 0  # tables written (new or rebuilt)
    checked: int = 0  # existing tables found to agree with their tar

    @property
    def ok(self) -> bool:
        return not self.errors


def _scan(path: str, entry: dict, dataset: str, size: int) -> MemberTable:
    """The table of the shard at ``path`` (local, or an object-store URL downloaded to a temporary file
    first; messages name the URL)."""
    if not storage.uses_fsspec(path):
        return table_from_spans(iter_member_spans(path), entry["path"], size, dataset, path)
    with tempfile.TemporaryDirectory(prefix="any4d-reindex-") as tmp:
        local = os.path.join(tmp, "shard.tar")
        storage.get_file(path, local)
        return table_from_spans(iter_member_spans(local, where=path), entry["path"], size, dataset, path)


def reindex_shard(
    root: str | Path, entry: dict, dataset: str, rebuild: bool = False
) -> tuple[str | None, str, str | None]:
    """Scan one shard and check or write its table: (table path relative to root or None, 'written' or
    'checked', error or None). ``root``: a folder or an object-store URL."""
    path = storage.join(str(root), entry["path"])
    try:
        size = storage.size(path)
    except OSError as e:
        index = storage.join(str(root), "index.json")
        return None, "", f"{path}: shard listed in {index} cannot be read ({getattr(e, 'strerror', None) or e})"
    if size != entry["bytes"]:
        return None, "", f"{path}: size {size} != index.json's {entry['bytes']}"
    try:
        scanned = _scan(path, entry, dataset, size)
    except (FormatError, tarfile.ReadError) as e:  # both messages name the shard
        return None, "", str(e)
    except OSError as e:
        return None, "", f"{path}: {e}"
    if (scanned.num_frames, scanned.num_clips) != (entry["frames"], entry["clips"]):
        return (
            None,
            "",
            f"{path}: holds {scanned.num_clips} clips / {scanned.num_frames} frames, index.json says "
            f"{entry['clips']} / {entry['frames']}",
        )
    rel = entry.get("members") or table_path_for(entry["path"])
    table_file = storage.join(str(root), rel)
    if storage.exists(table_file) and not rebuild:
        try:
            stored = MemberTable.from_json(json.loads(storage.read_bytes(table_file)), table_file)
        except (ValueError, MemberTableError) as e:
            return None, "", f"{table_file}: unreadable member table of {path} ({e}); --rebuild overwrites it"
        if stored.to_json() != scanned.to_json():
            return None, "", f"{table_file} disagrees with its shard {path}: {first_difference(stored, scanned)}"
        return rel, "checked", None
    storage.write_bytes(table_file, table_bytes(scanned))  # locally through a temporary file and a rename
    return rel, "written", None


def _work(args) -> tuple[int, str | None, str, str | None]:
    i, root, entry, dataset, rebuild = args
    return (i, *reindex_shard(root, entry, dataset, rebuild))


def reindex(root: str | Path, workers: int = 1, rebuild: bool = False) -> ReindexReport:
    """Check or write the member table of every shard of ``root`` (a folder or an object-store URL); update
    the scene records, then index.json."""
    root = str(root)
    index = read_index(root)
    entries = index["shards"]
    jobs = [(i, str(root), e, index["dataset"], rebuild) for i, e in enumerate(entries)]
    if workers <= 1 or len(jobs) <= 1:
        results = [_work(j) for j in jobs]
    else:
        with mp.get_context("spawn").Pool(workers) as pool:
            results = list(pool.imap_unordered(_work, jobs, chunksize=max(1, len(jobs) // (8 * workers))))
    rep = ReindexReport()
    named: dict[str, str] = {}
    for i, rel, how, err in sorted(results, key=lambda r: r[0]):
        if err is not None:
            rep.errors.append(err)
            continue
        rep.written += how == "written"
        rep.checked += how == "checked"
        named[entries[i]["path"]] = rel
    changed = False
    for e in entries:
        if e["path"] in named and e.get("members") != named[e["path"]]:
            e["members"] = named[e["path"]]
            changed = True
    if changed:
        _update_scene_records(root, named)
        write_json_atomic(storage.join(root, "index.json"), index)
    return rep


def _update_scene_records(root: str, named: dict[str, str]) -> None:
    """Name the tables in the scene records too (the convert driver rebuilds index.json from them)."""
    scenes = storage.join(root, "scenes")
    for name in storage.list_names(scenes):
        if not name.endswith(".json"):
            continue
        p = storage.join(scenes, name)
        rec = json.loads(storage.read_bytes(p))
        shards = rec.get("shards") if isinstance(rec, dict) else None
        if not isinstance(shards, list):
            continue
        dirty = False
        for s in shards:
            if isinstance(s, dict) and s.get("path") in named and s.get("members") != named[s["path"]]:
                s["members"] = named[s["path"]]
                dirty = True
        if dirty:
            write_json_atomic(p, rec)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m datagen.reindex", description=__doc__.split("\n\n")[0])
    p.add_argument("dir", help="converted dataset folder or object-store URL (holding index.json)")
    p.add_argument("--workers", type=int, default=1, help="parallel processes (shards are independent)")
    p.add_argument("--rebuild", action="store_true", help="overwrite existing tables instead of checking them")
    args = p.parse_args(argv)
    if args.workers < 1:
        p.error("--workers must be >= 1")
    index_file = storage.join(args.dir, "index.json")
    if not storage.is_file(index_file):
        p.exit(2, f"{p.prog}: error: {args.dir}: no index.json (is this a converted dataset folder?)\n")
    try:
        rep = reindex(args.dir, args.workers, args.rebuild)
    except (ValueError, KeyError) as e:  # an unreadable index.json: bad input
        p.exit(2, f"{p.prog}: error: {index_file}: {e}\n")
    print(f"{args.dir}: {rep.written} member tables written, {rep.checked} checked against their shards")
    return report_errors(rep.errors, rep.ok)


if __name__ == "__main__":
    # run the module's own copy, so that the worker functions pickle as datagen.reindex's, not __main__'s
    from datagen.reindex import main as _main

    sys.exit(_main())
