"""Benchmark and threshold calibration of ``python -m datagen.audit``.

    python bench/audit.py [--width 518 --height 392 --frames 24 --clip-length 8] [--exr-compression zip|zstd]
                          [--baseline REV]  # speed
    python bench/audit.py --clean [--width 160 --height 120 --frames 12] [DATASET ...] # false alarms

Speed: one synthetic scene (rigid and non-rigid objects, tracks, instance poses: every check runs) is
converted with the synthetic converter (not timed), then audited in-process on one CPU (pinned, OpenCV on
one thread): frames/s per core of ``audit_scene`` (decoding depth, mask, inst and tracks included) in CPU
time (``time.process_time``: on a shared machine wall time counts the other processes' turns) and in wall
time, the same frames only decoded (the reader's share), where the time goes (CPU ms per frame of each
decoded field and each group of checks, best of ``--repeat``), then the top cProfile entries. The goal is
>= 200 frames/s per core at 518x392.

``--baseline REV``: the same scene also audited by the audit of git revision REV (its ``datagen`` extracted
with ``git archive``) and by this tree's, each in a fresh process with the same harness, alternately (two
rounds): the speed-up measured under the same load.

Clean: every converter's clean native fixture (``datagen.synthetic.native.catalog``) written, converted at
native size and audited; prints each check's largest value per dataset beside the rule's floor, and every
flag (the goal is none). These figures justify the floors in ``datagen.audit.thresholds`` (docs/audit.md).
"""

from __future__ import annotations

import argparse
import cProfile
import os
import platform
import pstats
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def _pin(n: int) -> None:
    if hasattr(os, "sched_setaffinity"):
        cpus = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, set(cpus[:n]))


def speed(args, base: Path) -> None:
    from datagen.audit.driver import audit_scene, scene_shards
    from datagen.convert import run
    from datagen.format import iter_clips

    out = base / "synthetic"
    t0 = time.perf_counter()
    argv = ["--dataset", "synthetic", "--out", str(out), "--no-progress", "--num-scenes", "1"]
    argv += ["--width", str(args.width), "--height", str(args.height), "--num-frames", str(args.frames)]
    argv += ["--clip-length", str(args.clip_length), "--exr-compression", args.exr_compression]
    assert run(argv) == 0
    t_fix = time.perf_counter() - t0
    _pin(1)
    import cv2

    cv2.setNumThreads(1)
    ((scene, shards),) = scene_shards(out).items()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    audit_scene(scene, shards)  # warm the page cache and the ray cache
    best_wall = best_cpu = best_dec = float("inf")
    for _ in range(args.repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        res = audit_scene(scene, shards)
        best_wall = min(best_wall, time.perf_counter() - t0)
        best_cpu = min(best_cpu, time.process_time() - c0)
        c0 = time.process_time()  # the same frames decoded only (the reader's share of the audit)
        for url in shards:
            for clip in iter_clips(url):
                for i in range(len(clip)):
                    clip.frame(i, [f for f in ("depth", "mask", "inst", "tracks") if clip.has(f)])
        best_dec = min(best_dec, time.process_time() - c0)
    n = res.frames
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} CPUs, python {platform.python_version()}; load before: {load:.2f}"
    )
    print(
        f"fixture: 1 synthetic scene, {n} frames at {args.width}x{args.height}, clips of {args.clip_length}, "
        f"{args.exr_compression.upper()} depth.exr (made in {t_fix:.1f} s, not timed)"
    )
    print(
        f"audit_scene on 1 CPU, best of {args.repeat}: {n / best_cpu:.1f} frames/s per core of CPU time "
        f"({n / best_wall:.1f} frames/s of wall time; {len(res.flags)} flags)"
    )
    print(
        f"decoding depth, mask, inst and tracks alone: {n / best_dec:.1f} frames/s per core "
        f"(the whole audit takes x{best_cpu / best_dec:.2f} the decoding time)"
    )
    stages(scene, shards, n, args.repeat)
    if args.baseline:
        compare(args.baseline, out, base, args.repeat)
    prof = cProfile.Profile()
    prof.enable()
    audit_scene(scene, shards)
    prof.disable()
    pstats.Stats(prof).sort_stats("tottime").print_stats(args.top)


#: Run by ``--baseline`` in a fresh process: argv = (the directory holding the datagen to time, the
#: converted dataset, repeats); prints the best CPU seconds of one audit_scene and the frame count.
_HARNESS = """
import os, sys, time
sys.path.insert(0, sys.argv[1])
import cv2
cv2.setNumThreads(1)
if hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
import datagen
from datagen.audit.driver import audit_scene, scene_shards
assert datagen.__file__.startswith(sys.argv[1]), datagen.__file__
((scene, shards),) = scene_shards(sys.argv[2]).items()
res = audit_scene(scene, shards)
best = float("inf")
for _ in range(int(sys.argv[3])):
    c0 = time.process_time()
    audit_scene(scene, shards)
    best = min(best, time.process_time() - c0)
print(best, res.frames)
"""


def compare(rev: str, out: Path, base: Path, repeat: int) -> None:
    """frames/s per core of REV's audit and this tree's on the converted dataset ``out``, alternately."""
    import subprocess

    repo = Path(__file__).resolve().parent.parent
    old = base / f"baseline-{rev}"
    old.mkdir(parents=True, exist_ok=True)
    tar = subprocess.run(["git", "-C", str(repo), "archive", rev, "datagen"], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(old)], input=tar, check=True)
    best = {rev: float("inf"), "this tree": float("inf")}
    n = 0
    for _ in range(2):
        for label, where in ((rev, old), ("this tree", repo)):
            r = subprocess.run(
                [sys.executable, "-c", _HARNESS, str(where), str(out), str(repeat)],
                check=True,
                capture_output=True,
                text=True,
            )
            t, n = r.stdout.split()[-2:]
            best[label], n = min(best[label], float(t)), int(n)
    print(
        f"baseline {rev}: {n / best[rev]:.1f} frames/s per core; this tree: {n / best['this tree']:.1f} "
        f"(x{best[rev] / best['this tree']:.2f}; fresh processes, alternately, best of 2 x {repeat})"
    )


def stages(scene: str, shards: list[str], n: int, repeat: int) -> None:
    """CPU ms per frame of each stage of ``audit_scene`` (best of ``repeat``): the reader's decode of each
    field in the audit (timed around ``Clip.frame``, split by field from a decode-only pass), and each group
    of checks (timed around its function in ``datagen.audit.checks``)."""
    from collections import Counter

    from datagen.audit import checks
    from datagen.audit.driver import audit_scene
    from datagen.format import iter_clips, reader

    groups = {
        "_prepare": "per frame: inverse pose, grid, tracks in the camera",
        "_pair_stats": "reprojection + depth_scale (per pair)",
        "_track_checks": "track_depth + track_projection",
        "_flow_pair": "flow_* + dynamic_mask (per consecutive pair)",
        "still_dynamic": "dynamic_still (per clip)",
        "_intrinsics": "principal_point, focal, pixel_aspect",
    }
    acc: Counter = Counter()
    saved = {name: getattr(checks, name) for name in groups}
    saved_frame = reader.Clip.frame

    def timed(label, fn):
        def w(*a, **k):
            c0 = time.process_time()
            try:
                return fn(*a, **k)
            finally:
                acc[label] += time.process_time() - c0

        return w

    best: dict = {}
    try:
        for name, fn in saved.items():
            setattr(checks, name, timed(name, fn))
        reader.Clip.frame = timed("decode", saved_frame)
        for _ in range(repeat):
            acc.clear()
            c0 = time.process_time()
            audit_scene(scene, shards)
            acc["total"] = time.process_time() - c0
            if not best or acc["total"] < best["total"]:
                best = dict(acc)
    finally:
        for name, fn in saved.items():
            setattr(checks, name, fn)
        reader.Clip.frame = saved_frame
    fields = {}
    clips = [clip for url in shards for clip in iter_clips(url)]
    t = float("inf")
    for _ in range(repeat):  # tar scan and frame.json parse (Clip.frame's first call of a frame parses it)
        c0 = time.process_time()
        for clip in [clip for url in shards for clip in iter_clips(url)]:
            for i in range(len(clip)):
                clip.meta(i)
        t = min(t, time.process_time() - c0)
    fields["scan+frame.json"] = t
    for clip in clips:
        for i in range(len(clip)):
            clip.meta(i)
    for f in ("depth", "mask", "inst", "tracks"):
        t = float("inf")
        for _ in range(repeat):
            c0 = time.process_time()
            for clip in clips:
                if clip.has(f):
                    for i in range(len(clip)):
                        clip.frame(i, [f])
            t = min(t, time.process_time() - c0)
        fields[f] = t
    ms = {k: 1e3 * v / n for k, v in best.items()}
    rest = ms["total"] - sum(v for k, v in ms.items() if k != "total")
    print(
        f"where the time goes (CPU ms per frame, best of {repeat}; total {ms['total']:.2f} = {1e3 / ms['total']:.0f} frames/s):"
    )
    print(
        f"  {ms['decode']:6.2f}  decode (Clip.frame, frame.json included); alone, one field at a time: "
        + ", ".join(f"{f} {1e3 * t / n:.2f}" for f, t in fields.items())
    )
    for name, what in groups.items():
        print(f"  {ms.get(name, 0.0):6.2f}  {name}: {what}")
    print(f"  {rest:6.2f}  the rest: tar scan, frame.json of frame 0, partners, pose jumps, bookkeeping")


def clean(args, base: Path) -> None:
    from datagen.audit.checks import CHECKS
    from datagen.audit.driver import audit_dataset
    from datagen.audit.thresholds import RULES
    from datagen.convert import run
    from datagen.synthetic.native.catalog import DATASETS, write_clean_fixture

    names = args.datasets or list(DATASETS)
    rows, flags = {}, []
    for ds in names:
        extra = write_clean_fixture(ds, base / ds / "root", 0, args.width, args.height, args.frames)
        argv = ["--dataset", ds, "--root", str(base / ds / "root"), "--out", str(base / ds / "out"), "--no-progress"]
        assert run(argv + ["--clip-length", str(args.clip_length or args.frames), *extra]) == 0, ds
        doc, _ = audit_dataset(base / ds / "out")
        rows[ds] = (doc["frames_checked"], {c: doc["per_check"][c]["max"] for c in CHECKS})
        flags += [(ds, f["frame_index"], f["check"], f["value"], f["threshold"]) for f in doc["flags"]]
    print(
        f"clean fixtures at {args.width}x{args.height}, {args.frames} frames; largest value per check (- = not computable)"
    )
    print("| dataset | frames | " + " | ".join(CHECKS) + " |")
    print("|---|---|" + "---|" * len(CHECKS))
    for ds, (n, mx) in rows.items():
        cells = ["-" if mx[c] is None else f"{mx[c]:.3g}" for c in CHECKS]
        print(f"| {ds} | {n} | " + " | ".join(cells) + " |")
    floors = [f"{RULES[c].floor:.3g}" + ("" if RULES[c].low is None else f" (low {RULES[c].low:.3g})") for c in CHECKS]
    print("| floor / bound | | " + " | ".join(floors) + " |")
    print(f"flags: {len(flags)}")
    for f in flags:
        print("  ", f)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--clean", action="store_true", help="calibration: audit every converter's clean fixture")
    p.add_argument("datasets", nargs="*", help="--clean: these datasets only")
    p.add_argument("--width", type=int, default=None)
    p.add_argument("--height", type=int, default=None)
    p.add_argument("--frames", type=int, default=None)
    p.add_argument("--clip-length", type=int, default=None)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--baseline", default=None, metavar="REV", help="speed: also time git revision REV's audit")
    p.add_argument("--top", type=int, default=15)
    p.add_argument(
        "--exr-compression", default="zip", choices=["zip", "zstd"], help="speed: the EXR codec of the timed shards"
    )
    p.add_argument("--keep", type=Path, default=None, help="write fixtures and outputs here instead of a temp dir")
    args = p.parse_args()
    defaults = (160, 120, 12, None) if args.clean else (518, 392, 24, 8)
    for k, v in zip(("width", "height", "frames", "clip_length"), defaults):
        if getattr(args, k) is None:
            setattr(args, k, v)
    with tempfile.TemporaryDirectory() as tmp:
        base = args.keep or Path(tmp)
        (clean if args.clean else speed)(args, base)


if __name__ == "__main__":
    main()
