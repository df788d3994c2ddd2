"""Benchmark of a dataset converter through the real driver: frames/s on one worker, speed-up on N workers.

    python bench/convert.py --dataset pointodyssey [--scenes 4 --frames 24 --width 960 --height 540 --workers 2]

A native-layout fixture is rendered from synthetic scenes first (not timed), then ``datagen.convert.run``
converts it twice into fresh output folders: once with ``--workers 1`` pinned to one CPU (frames/s per
core), once with ``--workers N`` on N CPUs. Wall time includes the driver (index, report) and, for N > 1,
starting the worker processes. Finally one scene is converted in-process under cProfile and the top
entries are printed, with the scene's bytes per frame by field.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import platform
import pstats
import tempfile
import time
from pathlib import Path


def _pointodyssey_fixture(root: Path, n_scenes: int, frames: int, width: int, height: int) -> None:
    from datagen.synthetic import SceneConfig, generate_scene
    from datagen.synthetic.native.pointodyssey import write_pointodyssey

    for k in range(n_scenes):
        cfg = SceneConfig(seed=100 + k, width=width, height=height, num_frames=frames, fps=30.0)
        write_pointodyssey(generate_scene(cfg, f"bench{k:02d}"), root, "train")


#: dataset -> (fixture writer, extra converter arguments)
FIXTURES = {"pointodyssey": (_pointodyssey_fixture, [])}


def _pin(n: int) -> None:
    if hasattr(os, "sched_setaffinity"):
        cpus = sorted(os.sched_getaffinity(0) | set(range(os.cpu_count() or 1)))
        os.sched_setaffinity(0, set(cpus[:n]))


def _convert(dataset: str, root: Path, out: Path, workers: int, extra: list[str]) -> tuple[float, float]:
    """(wall seconds of the driver run, summed per-scene seconds inside the workers)."""
    from datagen import convert

    t0 = time.perf_counter()
    rc = convert.run(
        [
            "--dataset",
            dataset,
            "--root",
            str(root),
            "--out",
            str(out),
            "--workers",
            str(workers),
            "--no-progress",
            *extra,
        ]
    )
    wall = time.perf_counter() - t0
    if rc != 0:
        raise SystemExit(f"conversion failed (see {out}/report.json)")
    report = json.loads((out / "report.json").read_text())
    return wall, sum(c["seconds"] for c in report["converted"])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dataset", required=True, choices=sorted(FIXTURES))
    p.add_argument("--scenes", type=int, default=4)
    p.add_argument("--frames", type=int, default=24)
    p.add_argument("--width", type=int, default=960)
    p.add_argument("--height", type=int, default=540)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--top", type=int, default=18, help="cProfile entries to print")
    p.add_argument("--keep", type=Path, default=None, help="write the fixture and outputs here instead of a temp dir")
    args, extra = p.parse_known_args()
    writer, fixed = FIXTURES[args.dataset]
    extra = fixed + extra

    with tempfile.TemporaryDirectory() as tmp:
        base = args.keep or Path(tmp)
        root = base / "native"
        t0 = time.perf_counter()
        writer(root, args.scenes, args.frames, args.width, args.height)
        t_fix = time.perf_counter() - t0
        n = args.scenes * args.frames

        _pin(1)
        import cv2

        cv2.setNumThreads(1)
        load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
        wall1, in1 = _convert(args.dataset, root, base / "out1", 1, extra)
        _pin(args.workers)
        walln, inn = _convert(args.dataset, root, base / f"out{args.workers}", args.workers, extra)
        _pin(1)

        from datagen.convert import build_parser
        from datagen.converters import get_converter
        from datagen.format import SceneWriter

        cls = get_converter(args.dataset)
        parsed = build_parser(args.dataset).parse_args(["--dataset", args.dataset, "--out", str(base / "prof"), *extra])
        conv = cls(root, cls.Options.from_dict({f: getattr(parsed, f) for f in cls.Options.__dataclass_fields__}))
        scene = conv.scenes()[0]
        prof = cProfile.Profile()
        with SceneWriter(
            base / "prof",
            conv.name,
            conv.scene_name(scene),
            conv.fields(),
            conv.coverage(),
            extra_meta=conv.extra_meta(),
        ) as w:
            prof.enable()
            stats = conv.convert_scene(scene, w)
            prof.disable()
        rec = json.loads(next((base / "out1" / "scenes").glob("*.json")).read_text())

        print(
            f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} CPUs, python {platform.python_version()}"
        )
        print(
            f"fixture: {args.scenes} scenes x {args.frames} frames at {args.width}x{args.height} "
            f"(rendered and written in {t_fix:.1f} s, not timed); converter options: defaults {' '.join(extra)}"
        )
        print(f"load average before timing: {load:.2f} (other processes on these CPUs slow every figure below)")
        print(
            f"1 worker (1 CPU):   wall {wall1:6.2f} s = {n / wall1:6.1f} frames/s; inside scenes {n / in1:6.1f} frames/s per worker"
        )
        print(
            f"{args.workers} workers ({args.workers} CPUs): wall {walln:6.2f} s = {n / walln:6.1f} frames/s, speed-up x{wall1 / walln:.2f}; "
            f"inside scenes {n / inn:6.1f} frames/s per worker (x{args.workers * in1 / inn:.2f} aggregate; the rest of the "
            "wall time is process start-up and scheduling)"
        )
        print(f"output size {stats.get('size')}; bytes per frame by field: {rec['stats'].get('bytes_per_frame')}")
        print(f"\ncProfile of one scene ({stats.get('frames')} frames, in-process, 1 CPU), by internal time:")
        pstats.Stats(prof).sort_stats("tottime").print_stats(args.top)


if __name__ == "__main__":
    main()
