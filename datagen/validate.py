"""``python -m datagen.validate DIR``: check a converted dataset against the shard format (v1 or v2).

Checks, in order: index.json (version, shards exist, byte sizes and sha256); every sample's key and its
field set (the same for every sample of the dataset, equal to the index's); frame.json schema and
conventions block, cam2world, instance poses and covisibility (v2 lists or v1 objects), the version the
same as index.json's; every field decoded and held to the writer's own rules
(:meth:`ClipSample.problems`: shapes, dtypes, finiteness, pinhole K, mask bits, valid bit only where
depth > 0, tracks clip-aligned); coverage the same as in index.json; and geometric
self-consistency: static pixels of one frame, reprojected into another frame of the clip, must not land
in front of the surface that frame sees (free-space violations), and where they land on it their depth
must agree. Exits 1 when any error was found; a DIR that is not a converted dataset folder, or bad
options, is one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import geometry
from .format import MASK_DYNAMIC, MASK_VALID, ClipSample, FormatError, FrameSample, Tracks, iter_clips
from .format.index import read_index
from .format.reader import FIELD_MEMBERS
from .format.spec import REQUIRED_FIELDS, RGB_FIELDS
from .format.writer import sha256_file

REQUIRED_META = {
    "format_version": int,
    "dataset": str,
    "scene": str,
    "clip": int,
    "frame_in_clip": int,
    "clip_length": int,
    "clip_kind": str,
    "frame_index": int,
    "width": int,
    "height": int,
    "fields": list,
    "source_files": list,
}


@dataclass
class ValidationReport:
    errors: list[str] = field(default_factory=list)
    shards: int = 0
    clips: int = 0
    frames: int = 0
    pairs_checked: int = 0
    reprojection: list[dict] = field(default_factory=list)

    def error(self, msg: str) -> None:
        self.errors.append(msg)

    @property
    def ok(self) -> bool:
        return not self.errors


def _check_meta(where: str, m: dict, index: dict, rep: ValidationReport) -> None:
    for k, typ in REQUIRED_META.items():
        if k not in m or not isinstance(m[k], typ):
            rep.error(f"{where}: frame.json: field {k!r} missing or not {typ.__name__}")
    if m.get("format_version") != index["format_version"]:
        rep.error(
            f"{where}: frame.json format_version {m.get('format_version')!r} differs from index.json's "
            f"{index['format_version']!r} (a dataset is written in one version: reconvert it whole)"
        )
    if sorted(m.get("fields", [])) != sorted(index["fields"]):
        rep.error(f"{where}: frame.json fields {m.get('fields')} differ from index.json {index['fields']}")
    if m["coverage"].to_json() != index["coverage"]:
        rep.error(f"{where}: coverage differs from index.json")


#: Where each :class:`FrameSample` field is stored in a shard sample (``rgb``: the dataset's rgb member).
_STORED_AS = {
    "K_pix": "frame.json K",
    "world_from_cam": "frame.json cam2world",
    "timestamp": "frame.json timestamp",
    "instance_poses": "frame.json instance_poses",
    "covisibility": "frame.json covisibility",
    "depth_z": "depth.exr",
    "mask": "mask.png",
    "inst": "inst.png",
    "tracks": "tracks.npz",
    "doppler": "doppler.exr",
}


def _as_sample(d: dict) -> FrameSample:
    """A decoded frame (``Clip.frame``) as the :class:`FrameSample` it was written from."""
    m = d["meta"]
    return FrameSample(
        rgb=d["rgb"],
        K_pix=m["K"],
        world_from_cam=m["cam2world"],
        frame_index=m.get("frame_index"),
        timestamp=m.get("timestamp"),
        depth_z=d.get("depth"),
        mask=d["mask"],
        inst=d.get("inst"),
        instance_poses=m.get("instance_poses") or {},
        tracks=Tracks(**d["tracks"]) if "tracks" in d else None,
        doppler=d.get("doppler"),
        covisibility=m.get("covisibility"),
        source_files=m.get("source_files", []),
    )


def reprojection_check(a: dict, b: dict, rel_tol: float) -> dict:
    """Static valid pixels of frame a reprojected into frame b: fraction landing on b's valid depth,
    fraction violating b's free space (closer than every valid depth of b's 3x3 neighbourhood by more
    than rel_tol), and the median relative depth error (nearest pixel) of those that agree within
    5 rel_tol (occluded ones are excluded)."""
    ma, mb = a["meta"], b["meta"]
    static = (a["mask"] & MASK_VALID).astype(bool) & ~(a["mask"] & MASK_DYNAMIC).astype(bool)
    if "inst" in a:
        static &= a["inst"] == 0
    n = int(static.sum())
    if n == 0:
        return {"points": 0}
    Xw = geometry.unproject_depth_z(a["depth"], ma["K"], ma["cam2world"])[static]
    Hb, Wb = b["depth"].shape
    ok, row, col, z = geometry.reproject(Xw, mb["K"], mb["cam2world"], Hb, Wb)
    bvalid = np.zeros_like(ok)
    bvalid[ok] = (b["mask"][row[ok], col[ok]] & MASK_VALID).astype(bool)
    zb = np.zeros_like(z)
    zb[bvalid] = b["depth"][row[bvalid], col[bvalid]]
    rel = np.full_like(z, np.nan)
    rel[bvalid] = (z[bvalid] - zb[bvalid]) / zb[bvalid]
    landed = int(bvalid.sum())
    if landed == 0:
        return {"points": n, "landed": 0}
    # Free space: a point is a violation only if it lies in front of every valid surface sample of b's
    # 3x3 neighbourhood, so the check does not depend on the image resolution (at grazing angles one
    # pixel can span more than rel_tol of depth).
    dmin = _neighbourhood_min(b["depth"], (b["mask"] & MASK_VALID).astype(bool))
    violating = int(np.sum(z[bvalid] < (1 - rel_tol) * dmin[row[bvalid], col[bvalid]]))
    agree = bvalid & (np.abs(np.nan_to_num(rel, nan=np.inf)) <= 5 * rel_tol)
    med = float(np.median(np.abs(rel[agree]))) if agree.any() else float("nan")
    return {
        "points": n,
        "landed": landed,
        "violation_fraction": violating / landed,
        "agree_fraction": int(agree.sum()) / landed,
        "median_rel_error": med,
    }


def _neighbourhood_min(depth: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """3x3 minimum of the valid depths (invalid samples ignored; +inf where none is valid)."""
    import cv2

    d = np.where(valid, depth, np.inf).astype(np.float32)
    return cv2.erode(d, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE)


def validate_dataset(
    root: str | Path,
    rel_tol: float = 0.02,
    max_violation: float = 0.05,
    max_clips: int | None = None,
    pairs_per_clip: int = 3,
) -> ValidationReport:
    root = Path(root)
    rep = ValidationReport()
    try:
        index = read_index(root)
    except (FileNotFoundError, ValueError) as e:
        rep.error(str(e))
        return rep
    for s in index["shards"]:
        p = root / s["path"]
        if not p.is_file():
            rep.error(f"{p}: shard listed in index.json is missing")
            continue
        if p.stat().st_size != s["bytes"]:
            rep.error(f"{p}: size {p.stat().st_size} != index {s['bytes']}")
        elif sha256_file(p) != s["sha256"]:
            rep.error(f"{p}: sha256 differs from index.json")
        rep.shards += 1
        n_frames = n_clips = 0
        try:
            for clip in iter_clips(p):
                n_clips += 1
                n_frames += len(clip)
                if max_clips is None or rep.clips < max_clips:
                    _validate_clip(clip, index, rep, rel_tol, max_violation, pairs_per_clip)
                rep.clips += 1
        except FormatError as e:
            rep.error(str(e))
        if (n_frames, n_clips) != (s["frames"], s["clips"]):
            rep.error(f"{p}: holds {n_clips} clips / {n_frames} frames, index says {s['clips']} / {s['frames']}")
        rep.frames += n_frames
    return rep


def _validate_clip(clip, index, rep: ValidationReport, rel_tol, max_violation, pairs_per_clip) -> None:
    members = clip.fields()
    if sorted(members) != sorted(index["fields"]):
        rep.error(f"{clip.shard}: {clip.keys[0]}: fields {sorted(members)} differ from index.json {index['fields']}")
        return
    rgb = [f for f in RGB_FIELDS if f in members]
    if len(rgb) != 1 or any(f not in members for f in REQUIRED_FIELDS):
        rep.error(
            f"{clip.shard}: {clip.keys[0]}: fields {sorted(members)} must hold {', '.join(REQUIRED_FIELDS)} and "
            f"exactly one of {', '.join(RGB_FIELDS)}"
        )
        return
    names = [f for f in FIELD_MEMBERS if clip.has(f)]
    stored_as = dict(_STORED_AS, rgb=rgb[0])
    decoded = []
    broken = False
    for i in range(len(clip)):
        where = f"{clip.shard}: {clip.keys[i]}"
        try:
            d = clip.frame(i, names)
        except FormatError as e:
            rep.error(str(e))
            broken = True
            break
        m = d["meta"]
        _check_meta(where, m, index, rep)
        if m["clip_length"] != len(clip) or m["frame_in_clip"] != i or m["clip"] != clip.clip_id:
            rep.error(f"{where}: clip bookkeeping (clip, frame_in_clip, clip_length) inconsistent with the key")
        decoded.append(d)
    if decoded:  # the writer's array-level rules (ClipSample.problems) on what was read back
        sample = ClipSample(clip.clip_id, [_as_sample(d) for d in decoded], kind=decoded[0]["meta"].get("clip_kind"))
        for i, fieldname, msg in sample.problems():
            where = f"{clip.shard}: {clip.keys[0 if i is None else i]}"
            rep.error(
                f"{where}: {msg}" if fieldname is None else f"{where}: {stored_as.get(fieldname, fieldname)}: {msg}"
            )
    if broken or not clip.has("depth") or len(clip) < 2 or pairs_per_clip <= 0:
        return
    L = len(clip)
    pairs = [(i, j) for i in range(L) for j in range(L) if i != j]
    step = max(1, len(pairs) // pairs_per_clip)
    for i, j in pairs[::step][:pairs_per_clip]:
        r = reprojection_check(decoded[i], decoded[j], rel_tol)
        rep.pairs_checked += 1
        r.update(clip=clip.keys[0], src=i, tgt=j)
        rep.reprojection.append(r)
        if r.get("landed", 0) >= 50 and r["violation_fraction"] > max_violation:
            rep.error(
                f"{clip.shard}: {clip.keys[i]} -> frame {j}: {100 * r['violation_fraction']:.1f}% of static pixels land in "
                f"front of the surface seen there (tolerance {rel_tol:.0%}); poses, K or depth are inconsistent"
            )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m datagen.validate", description=__doc__.split("\n\n")[0])
    p.add_argument("dir", type=Path, help="converted dataset folder (holding index.json)")
    p.add_argument("--rel-tol", type=float, default=0.02, help="relative depth tolerance of the reprojection check")
    p.add_argument("--max-violation", type=float, default=0.05, help="allowed fraction of free-space violations")
    p.add_argument("--max-clips", type=int, default=None, help="decode and check at most this many clips")
    p.add_argument("--pairs-per-clip", type=int, default=3)
    args = p.parse_args(argv)
    if (
        not args.rel_tol > 0
        or not 0 <= args.max_violation <= 1
        or args.pairs_per_clip < 0
        or (args.max_clips is not None and args.max_clips < 1)
    ):
        p.error("--rel-tol must be > 0, --max-violation in [0, 1], --pairs-per-clip >= 0, --max-clips >= 1")
    if not args.dir.is_dir():  # bad input, not a failed validation: one line, status 2
        p.exit(2, f"{p.prog}: error: {args.dir}: no such directory\n")
    if not (args.dir / "index.json").is_file():
        p.exit(2, f"{p.prog}: error: {args.dir}: no index.json (is this a converted dataset folder?)\n")
    rep = validate_dataset(args.dir, args.rel_tol, args.max_violation, args.max_clips, args.pairs_per_clip)
    meds = [
        r["median_rel_error"]
        for r in rep.reprojection
        if r.get("median_rel_error") == r.get("median_rel_error") and "median_rel_error" in r
    ]
    viol = [r["violation_fraction"] for r in rep.reprojection if "violation_fraction" in r]
    print(
        f"{args.dir}: {rep.shards} shards, {rep.clips} clips, {rep.frames} frames; {rep.pairs_checked} frame pairs reprojected"
        + (
            f" (median rel. depth error {np.median(meds):.2e}, worst violation {max(viol):.2%})"
            if meds and viol
            else ""
        )
    )
    for e in rep.errors[:50]:
        print(f"ERROR {e}")
    if len(rep.errors) > 50:
        print(f"... {len(rep.errors) - 50} more errors")
    print("OK" if rep.ok else f"FAILED with {len(rep.errors)} errors")
    return 0 if rep.ok else 1


if __name__ == "__main__":
    sys.exit(main())
