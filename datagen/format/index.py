"""Per-dataset ``index.json`` (shards, counts, sha256, coverage) and ``report.json`` (scene outcomes).

Both are derived from per-scene records ``scenes/<scene>.json`` that the convert driver writes when a
scene is complete, so several ``--part i/n`` runs into one output tree compose into one index.
"""

from __future__ import annotations

import json
from pathlib import Path

from . import storage
from .spec import FORMAT_VERSION, READABLE_FORMAT_VERSIONS


def json_bytes(obj) -> bytes:
    """The bytes :func:`write_json_atomic` writes (indent 1, sorted keys, a final newline)."""
    return (json.dumps(obj, indent=1, sort_keys=True) + "\n").encode()


def write_json_atomic(path: str | Path, obj) -> None:
    """Write JSON (:func:`json_bytes`) to a local path through a temporary file and a rename, or to an
    object-store URL in one whole-object PUT (``storage.write_bytes``): never a half-written file."""
    storage.write_bytes(str(path), json_bytes(obj))


def scene_record_path(out_dir: Path, scene: str) -> Path:
    return Path(out_dir) / "scenes" / f"{scene}.json"


def load_scene_records(out_dir: Path) -> list[dict]:
    d = Path(out_dir) / "scenes"
    if not d.is_dir():
        return []
    return [json.loads(p.read_text()) for p in sorted(d.glob("*.json"))]


def index_from_records(records, dataset: str, split: str | None, fields: list[str], coverage: dict) -> dict:
    """index.json content from scene records (the completed ones count; a shard entry is kept as recorded,
    its ``members`` table path included)."""
    done = [r for r in records if r.get("status") == "done"]
    shards = sorted((s for r in done for s in r["shards"]), key=lambda s: s["path"])
    return {
        "format_version": FORMAT_VERSION,
        "dataset": dataset,
        "split": split,
        "fields": sorted(fields),
        "coverage": coverage,
        "num_scenes": len(done),
        "num_shards": len(shards),
        "num_clips": sum(s["clips"] for s in shards),
        "num_frames": sum(s["frames"] for s in shards),
        "bytes": sum(s["bytes"] for s in shards),
        "shards": shards,
    }


def build_index(out_dir: Path, dataset: str, split: str | None, fields: list[str], coverage: dict) -> dict:
    """index.json content from the scene records of ``out_dir`` (read from ``scenes/``)."""
    return index_from_records(load_scene_records(out_dir), dataset, split, fields, coverage)


def read_index(out_dir: str | Path) -> dict:
    """index.json of a dataset folder (local, or an object-store URL: ``storage``), its version checked."""
    if storage.uses_fsspec(out_dir):
        p = storage.join(out_dir, "index.json")
        try:
            idx = json.loads(storage.read_bytes(p))
        except FileNotFoundError:
            raise FileNotFoundError(f"{p}: no index.json (is this a converted dataset folder?)") from None
        return _checked(idx, p)
    p = Path(out_dir) / "index.json"
    if not p.exists():
        raise FileNotFoundError(f"{p}: no index.json (is this a converted dataset folder?)")
    return _checked(json.loads(p.read_text()), p)


def _checked(idx: dict, p) -> dict:
    v = idx.get("format_version")
    if type(v) is not int or v not in READABLE_FORMAT_VERSIONS:
        raise ValueError(f"{p}: format_version {v!r}, expected one of {list(READABLE_FORMAT_VERSIONS)}")
    return idx
