"""The paper's ablations as runs of the evaluation, each writing its table in the paper's layout.

* :func:`inputs_sweep` (``--inputs-sweep``): the multi-modal table (paper ``tab:multi_modal``, "Auxiliary inputs
  improve the 4D motion estimation"): rows Images Only / Images + Geometry / Images + Doppler / Images + Geometry
  + Doppler (our ``--inputs`` images / geometry / doppler / all; "Geometry" = depth, intrinsics (rays) and
  poses, the paper's caption), columns per benchmark (Kubric-4D static camera, LSFOdyssey): Dynamic Points EPE,
  APD and Scene Flow EPE, tau (``scoring.point_scores``). Written to ``OUT/inputs_sweep.md`` / ``.json``.
* :func:`views_sweep` (``--views-sweep 2,4,8,16,32,64``): the multi-view figure (paper
  ``fig:multi_view_ablation``, "EPE at higher number of input views"): EPE of the points after motion against
  the number of views per window, ``OUT/views_sweep.csv``, ``.png`` and ``.md``. The paper does not name the
  figure's benchmark; the requested benchmarks are used (default: the multi-modal table's two).

Runtime: every row carries ``seconds_per_50_frames`` and ``runtime_device`` (the paper's runtime column is
"computed on a H100 using 50 frames as input"; ours names the device the forward ran on).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from collections.abc import Callable
from pathlib import Path

from .manifest import Benchmark
from .options import EvalOptions
from .report import _fmt

#: --inputs name -> the row label of the paper's multi-modal table
INPUT_ROWS = {
    "images": "Images Only",
    "geometry": "Images + Geometry",
    "doppler": "Images + Doppler",
    "all": "Images + Geometry + Doppler",
}
#: the multi-modal table's benchmarks (its column groups), in the paper's order
SWEEP_BENCHMARKS = ("kubric4d_static", "lsfodyssey")
#: the multi-modal table's columns of one benchmark: Dynamic Points (EPE, APD), Scene Flow (EPE, tau)
SWEEP_METRICS = ("epe", "apd", "flow_epe", "flow_inliers")
SWEEP_HEADERS = ("Dynamic Points EPE (m) ↓", "Dynamic Points APD (%) ↑", "Scene Flow EPE (m) ↓", "Scene Flow τ (%) ↑")

#: evaluate(bench, opts) -> a runner.evaluate result (the model and hook bound by the caller)
Evaluate = Callable[[Benchmark, EvalOptions], dict]


def parse_views(text: str) -> tuple[int, ...]:
    """'2,4,8' -> (2, 4, 8); ValueError unless every entry is an int >= 1 (duplicates dropped, order kept)."""
    try:
        views = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise ValueError(f"--views-sweep: expected comma-separated integers like 2,4,8, got {text!r}") from None
    if not views or any(v < 1 for v in views):
        raise ValueError(f"--views-sweep: every number of views must be >= 1, got {text!r}")
    return tuple(dict.fromkeys(views))


def _sweep_bench(bench: Benchmark) -> Benchmark:
    return dataclasses.replace(bench, metrics=SWEEP_METRICS)


def inputs_sweep(benches: list[Benchmark], opts: EvalOptions, run: Evaluate) -> dict[str, dict[str, dict]]:
    """{inputs: {benchmark: result}} of every :data:`INPUT_ROWS` input set on every benchmark (motion tasks)."""
    return {
        inputs: {b.name: run(_sweep_bench(b), dataclasses.replace(opts, inputs=inputs)) for b in benches}
        for inputs in INPUT_ROWS
    }


def inputs_table(results: dict[str, dict[str, dict]]) -> str:
    """The multi-modal table as markdown: one row per input set, four columns per benchmark, plus the
    runtime (seconds per 50 frames and the device) of each row's first benchmark."""
    names = list(next(iter(results.values())))
    head = ["Any4D Inputs"] + [f"{n}: {h}" for n in names for h in SWEEP_HEADERS] + ["s / 50 frames", "device"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for inputs, per in results.items():
        cells = [_fmt(k, per[n]["mean"].get(k)) for n in names for k in SWEEP_METRICS]
        first = per[names[0]]
        sec = first.get("seconds_per_50_frames")
        cells += ["-" if sec is None else f"{sec:.3f}", first.get("runtime_device") or "-"]
        lines.append(f"| {INPUT_ROWS[inputs]} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_inputs_sweep(out: Path, label: str, results: dict[str, dict[str, dict]]) -> Path:
    """``out/inputs_sweep.md`` (the table, titled with the run label) and ``out/inputs_sweep.json``."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "inputs_sweep.json").write_text(
        json.dumps({"checkpoint": label, "results": results}, indent=1, default=float)
    )
    md = out / "inputs_sweep.md"
    md.write_text(
        f"# Multi-modal inputs ({label})\n\nThe paper's tab:multi_modal layout; fractions in %.\n\n"
        + inputs_table(results)
    )
    return md


def views_sweep(benches: list[Benchmark], views: tuple[int, ...], opts: EvalOptions, run: Evaluate) -> dict:
    """{views: {benchmark: result}}: each benchmark evaluated with windows of each number of views."""
    return {v: {b.name: run(_sweep_bench(b), dataclasses.replace(opts, views=v)) for b in benches} for v in views}


def views_rows(results: dict) -> list[dict]:
    """One CSV row per (views, benchmark): the sweep metrics, windows, runtime and device."""
    rows = []
    for v, per in results.items():
        for name, r in per.items():
            windows = sum(s.get("windows", 0) for s in r["per_sequence"].values())
            rows.append(
                {
                    "views": v,
                    "benchmark": name,
                    **{k: r["mean"].get(k) for k in SWEEP_METRICS},
                    "windows": windows,
                    "seconds_per_50_frames": r.get("seconds_per_50_frames"),
                    "device": r.get("runtime_device") or "",
                }
            )
    return rows


def write_views_sweep(out: Path, label: str, results: dict) -> tuple[Path, Path]:
    """``out/views_sweep.csv``, ``out/views_sweep.md`` and ``out/views_sweep.png`` (EPE in metres against the
    number of views, one line per benchmark, log2 axis); returns (csv, png)."""
    out.mkdir(parents=True, exist_ok=True)
    rows = views_rows(results)
    cpath = out / "views_sweep.csv"
    with open(cpath, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    head = ["views", "benchmark", *SWEEP_HEADERS, "windows", "s / 50 frames", "device"]
    md = [f"# EPE against the number of views ({label})", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        sec = r["seconds_per_50_frames"]
        md.append(
            f"| {r['views']} | {r['benchmark']} | "
            + " | ".join(_fmt(k, r[k]) for k in SWEEP_METRICS)
            + f" | {r['windows']} | {'-' if sec is None else f'{sec:.3f}'} | {r['device'] or '-'} |"
        )
    (out / "views_sweep.md").write_text("\n".join(md) + "\n")
    ppath = out / "views_sweep.png"
    plot_views(rows, ppath, label)
    return cpath, ppath


def plot_views(rows: list[dict], path: Path, title: str) -> Path:
    """EPE (m) against views, one line per benchmark (matplotlib's object API, no pyplot)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.0, 3.5), dpi=100, layout="constrained")
    ax = fig.subplots()
    for name in dict.fromkeys(r["benchmark"] for r in rows):
        pts = [
            (r["views"], r["epe"])
            for r in rows
            if r["benchmark"] == name and r["epe"] is not None and not math.isnan(r["epe"])
        ]
        if pts:
            ax.plot(*zip(*pts), marker="o", label=name)
    ax.set_xscale("log", base=2)
    ax.set_xlabel("number of views")
    ax.set_ylabel("EPE (m)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend()
    fig.savefig(path)
    return path
