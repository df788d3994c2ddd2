"""Benchmark of the simulated sensors (loaders.sensors) at 518x392, one process on one core.

    python bench/sensors.py [--frames 24 --batches 12 --views 4 --repeat 5 --suite automotive_hd
                             --expand-device cpu|cuda --work DIR]

Reports, alternating the configurations within each run (the machine is shared and noisy; the summary
gives the median and range over runs):

(w) the worker-side loader: CPU time per view of making the packed batches (``build_loader(packed=True)``,
    what a DataLoader worker does: read, decode, crop boxes, tables, draws), every modality given, without
    sensors and with the suite's simulators on. The simulation itself runs in the expansion, so the worker
    only adds the per-sample draws (target: within 5 % of the exact-input figure);
(e) the expansion (``loaders.expand.expand_batch``) per view, exact inputs vs each simulator alone vs the
    whole suite, on ``--expand-device`` (CPU time on the CPU, 1 thread; synchronised wall time on a GPU,
    after a warm-up, host-to-device copy included).
The fixture is one synthetic scene converted to shards (datagen.synthetic, 518x392, clips of 8).
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from loader import H, W, pin_one_core, synthetic_shards, time_expand  # noqa: E402  (bench/loader.py: the same fixture and timer)

BLOCKS = ("intrinsics", "lidar", "depth_camera", "pose", "radar")


def _with(cfg, sensors):
    return dataclasses.replace(cfg, datasets=tuple(dataclasses.replace(d, sensors=sensors) for d in cfg.datasets))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=24)
    p.add_argument("--batches", type=int, default=12)
    p.add_argument("--views", type=int, default=4, help="views per sample (batch size = 8 // views)")
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--suite", default="automotive_hd", help="loaders.sensors.SUITES name for 'all'")
    p.add_argument("--expand-device", default="cpu")
    p.add_argument("--work", type=Path, default=None, help="keep the fixture here (default: a temporary folder)")
    args = p.parse_args()
    pin_one_core()
    from loaders import build_loader, load_mixture
    from loaders.sensors import PRESETS, SUITES, DepthCameraConfig, SensorsConfig

    tmp = tempfile.TemporaryDirectory() if args.work is None else None
    work = Path(tmp.name) if tmp else args.work
    synthetic_shards(work, args.frames)
    all_on = {
        "any_probability": 1.0,
        "view_dropout": 0.0,
        "sparse_depth_probability": 0.0,
        **{f"keep_{m}": 1.0 for m in ("ray_dirs", "depth_along_ray", "cam_quats", "cam_trans", "doppler")},
    }
    over = {
        "batches_per_epoch": args.batches,
        "num_workers": 0,
        "resolution": {"sizes": [[W, H]]},
        "views": {"min_views": args.views, "max_views": args.views, "max_views_per_gpu": 8},
        "conditioning": all_on,
        "streams": {"verify": "none"},
    }
    base = load_mixture("synthetic", work / "data", over)
    suite = SUITES[args.suite]
    configs = {"exact": None, "all": suite}
    for blk in BLOCKS:
        val = getattr(suite, blk)
        if blk == "depth_camera" and val is None:
            val = PRESETS[DepthCameraConfig]["stereo_d435"]
        if val is not None:
            configs[blk] = SensorsConfig(**{blk: val})
    list(build_loader(base, packed=True))  # warm-up (page cache, imports)
    rows = []
    for rep in range(args.repeat):
        r = {}
        for name in ("exact", "all") if rep % 2 == 0 else ("all", "exact"):
            t0 = time.process_time()
            packed = list(build_loader(_with(base, configs[name]), packed=True))
            views = sum(b["shape"][0] * b["shape"][1] for b in packed)
            r[f"w_{name}"] = (time.process_time() - t0) / views
        order = list(configs) if rep % 2 == 0 else list(configs)[::-1]
        for name in order:
            kept = list(build_loader(_with(base, configs[name]), packed=True))[:4]
            r[f"e_{name}"] = time_expand(kept, args.expand_device)
        rows.append(r)
        print(
            f"run {rep}: worker exact {1e3 * r['w_exact']:.2f} / with sensors {1e3 * r['w_all']:.2f} ms/view | expand "
            + ", ".join(f"{n} {1e3 * r[f'e_{n}']:.2f}" for n in configs)
            + " ms/view",
            flush=True,
        )

    def stat(f):
        v = sorted(f(r) for r in rows)
        return f"{np.median(v):.2f} (range {v[0]:.2f}-{v[-1]:.2f})" if len(v) > 1 else f"{v[0]:.2f}"

    where = (
        "this CPU (1 thread, CPU time)" if args.expand_device == "cpu" else f"{args.expand_device} (wall, synchronised)"
    )
    print(
        f"\nmachine: {platform.processor() or platform.machine()}, pinned to 1 core; {W}x{H}, {args.views} views/sample, "
        f"every modality given; suite {args.suite!r}; {len(rows)} runs"
    )
    print(f"(w) worker, exact inputs    : {stat(lambda r: 1e3 * r['w_exact'])} ms/view")
    print(
        f"(w) worker, sensors on      : {stat(lambda r: 1e3 * r['w_all'])} ms/view, "
        f"{stat(lambda r: 100 * (r['w_all'] - r['w_exact']) / r['w_exact'])} % vs exact   target within 5 %"
    )
    for n in configs:
        extra = "" if n == "exact" else f", +{stat(lambda r: 1e3 * (r[f'e_{n}'] - r['e_exact']))} ms/view vs exact"
        print(f"(e) expansion, {n:13s}: {stat(lambda r: 1e3 * r[f'e_{n}'])} ms/view on {where}{extra}")
    if tmp:
        tmp.cleanup()


if __name__ == "__main__":
    main()
