"""The audit driver: a dataset's scenes (optionally a deterministic slice ``part = (i, n)``), each audited in
isolation (``workers`` processes), gathered into the audit.json document.

A scene is the unit of work because its thresholds are statistics of its own frames. Which shards hold a
scene comes from index.json (the writer's shards hold one scene each and name it); shards whose entry names
no scene (tars indexed by ``datagen.reindex``) are scanned for the scenes of their clips (member names only,
nothing decoded). The dataset may be local or in an object store (``s3://...``: ``datagen.format.storage``).
"""

from __future__ import annotations

import multiprocessing as mp
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..format import FormatError, iter_clips, storage
from ..format.index import read_index
from .checks import CHECKS, ClipResiduals, clip_residuals
from .thresholds import check_statistics, scene_flags


@dataclass
class SceneAudit:
    """One scene's outcome: its flags, thresholds, and per-clip values (for the statistics and plots)."""

    scene: str
    frames: int
    flags: list[dict]
    thresholds: dict[str, float]
    clips: list[ClipResiduals]


def scene_shards(root: str | Path, index: dict | None = None) -> dict[str, list[str]]:
    """{scene (as in the keys): [shard paths or URLs]} of a converted dataset, in index.json's shard order:
    from each shard entry's ``scene`` (nothing but index.json is read), or, for an entry without one, from
    the scenes of the shard's clips (its member names scanned; nothing decoded). ``index``: index.json
    already read."""
    out: dict[str, list[str]] = {}
    for s in (read_index(root) if index is None else index)["shards"]:
        p = storage.join(str(root), s["path"])
        named = s.get("scene")
        scenes = [named] if isinstance(named, str) else list(dict.fromkeys(c.scene for c in iter_clips(p)))
        for scene in scenes:
            lst = out.setdefault(scene, [])
            if not lst or lst[-1] != p:
                lst.append(p)
    return out


def audit_scene(scene: str, shards: list[str], strict: bool = False) -> SceneAudit:
    """Every clip of one scene checked, then flagged against the scene's own statistics. ``strict``: the
    shards were assigned to the scene by index.json, so a clip of another scene in them, or a shard without
    a clip of the scene, is an index / shard disagreement (FormatError naming the shard); otherwise clips of
    other scenes are passed over (a shard holding several)."""
    clips, dataset = [], ""
    for url in shards:
        found = False
        for clip in iter_clips(url):
            if clip.scene != scene:
                if strict:
                    raise FormatError(f"{url}: holds a clip of scene {clip.scene!r}; index.json names {scene!r}")
                continue
            found = True
            dataset = clip.dataset
            clips.append(clip_residuals(clip))
        if strict and not found:
            raise FormatError(f"{url}: no clip of scene {scene!r}, which index.json names for it")
    flags, thr = scene_flags(dataset, scene, clips)
    return SceneAudit(scene, sum(len(c.keys) for c in clips), flags, thr, clips)


def _audit_one(args: tuple[str, list[str], bool]) -> SceneAudit:
    import cv2

    cv2.setNumThreads(1)  # one scene per process
    return audit_scene(*args)


def audit_dataset(root: str | Path, workers: int = 1, part: tuple[int, int] = (0, 1)) -> tuple[dict, list[SceneAudit]]:
    """Audit the scenes ``i, i + n, ...`` (sorted by name) of the converted dataset in ``root``. Returns
    (the audit.json document, the per-scene outcomes). ``root``: a folder or an object-store URL."""
    index = read_index(root)
    i, n = part
    scenes = scene_shards(root, index)
    strict = all(isinstance(s.get("scene"), str) for s in index["shards"])
    todo = [(s, scenes[s], strict) for s in sorted(scenes)[i::n]]
    if workers > 1 and len(todo) > 1:
        with mp.get_context("spawn").Pool(min(workers, len(todo))) as pool:
            results = pool.map(_audit_one, todo, chunksize=1)
    else:
        results = [audit_scene(*t) for t in todo]
    flags = [f for r in results for f in r.flags]
    values = {c: [cl.values[c] for r in results for cl in r.clips] for c in CHECKS}
    doc = {
        "dataset": index["dataset"],
        "scenes": len(results),
        "frames_checked": sum(r.frames for r in results),
        "part": f"{i}/{n}",
        "flags": flags,
        "per_check": check_statistics(values, flags),
        "flagged_frames": len({f["key"] for f in flags}),
        "thresholds": {r.scene: r.thresholds for r in results if r.flags},
    }
    return doc, results


def flagged_series(result: SceneAudit) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{check: (frame_index (F,), value (F,))} of a scene, frames sorted, for the checks that flagged it."""
    flagged = {f["check"] for f in result.flags}
    out = {}
    for c in CHECKS:
        if c not in flagged:
            continue
        fi = np.concatenate([np.asarray(cl.frame_index, np.float64) for cl in result.clips])
        v = np.concatenate([cl.values[c] for cl in result.clips])
        o = np.argsort(fi, kind="stable")
        out[c] = (fi[o], v[o])
    return out


def merge_parts(docs: list[dict]) -> dict:
    """One audit.json from the documents of parts ``0/n .. n-1/n`` of one dataset (``--part``): scenes,
    frames and flags add up, each check's frame and flag counts add and its maximum is the largest;
    its median and 95th percentile are those of the frame-weighted parts only where one part has frames
    (None otherwise: the parts' values are not kept). ValueError unless the parts are exactly 0..n-1 of
    one n and one dataset."""
    if not docs:
        raise ValueError("no audit parts to merge")
    parts = sorted(tuple(int(x) for x in d.get("part", "0/1").split("/")) for d in docs)
    n = parts[0][1]
    if parts != [(i, n) for i in range(n)] or len({d["dataset"] for d in docs}) != 1:
        raise ValueError(
            f"audit parts {[f'{i}/{k}' for i, k in parts]} of {sorted({d['dataset'] for d in docs})} are not one complete set"
        )
    flags = [f for d in docs for f in d["flags"]]
    per_check = {}
    for c in docs[0]["per_check"]:
        stats = [d["per_check"][c] for d in docs]
        with_frames = [s for s in stats if s["frames"]]
        merged = dict(stats[0])
        merged.update(
            frames=sum(s["frames"] for s in stats),
            flagged=sum(s["flagged"] for s in stats),
            max=max((s["max"] for s in with_frames), default=None),
            median=with_frames[0]["median"] if len(with_frames) == 1 else None,
            p95=with_frames[0]["p95"] if len(with_frames) == 1 else None,
        )
        per_check[c] = merged
    return {
        "dataset": docs[0]["dataset"],
        "scenes": sum(d["scenes"] for d in docs),
        "frames_checked": sum(d["frames_checked"] for d in docs),
        "part": "0/1",
        "merged_parts": n,
        "flags": flags,
        "per_check": per_check,
        "flagged_frames": len({f["key"] for f in flags}),
        "thresholds": {k: v for d in docs for k, v in d.get("thresholds", {}).items()},
    }
