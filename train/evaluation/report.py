"""Outputs of a run: ``results.json`` (merged with an existing file) and ``results.md`` (one table per
benchmark, one row per run label; rows of other runs already in the file are kept)."""

from __future__ import annotations

import json
import math
from pathlib import Path

from .options import EvalOptions


def _fmt(k: str, v) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if k in ("apd", "inliers", "delta_1.25", "apd_tapvid3d", "flow_inliers"):
        return f"{100 * v:.1f}"
    return f"{v:.4f}"


LABELS = {"epe": "EPE (m) ↓", "apd": "APD (%) ↑", "inliers": "Inliers (%) ↑",
          "apd_tapvid3d": "APD TAPVid-3D (%) ↑", "abs_rel": "AbsRel ↓", "flow_epe": "flow EPE (m) ↓",
          "flow_inliers": "flow τ<0.1 m (%) ↑",
          "delta_1.25": "δ<1.25 (%) ↑"}


def _read_md(path: Path) -> dict[str, tuple[str, dict[str, str]]]:
    """benchmark -> (header lines, {checkpoint: row}) of an existing results.md."""
    tables: dict[str, tuple[str, dict[str, str]]] = {}
    if not path.is_file():
        return tables
    cur = None
    for line in path.read_text().splitlines():
        if line.startswith("## "):
            cur = line[3:].strip()
            tables[cur] = ("", {})
        elif cur and line.startswith("|"):
            head, rows = tables[cur]
            if not head:
                tables[cur] = (line, rows)
            elif not set(line) <= set("|-: "):
                rows[line.split("|")[1].strip()] = line
    return tables


def run_label(ckpt: str, opts: EvalOptions) -> str:
    """The name of a run in results.json and results.md: the checkpoint's file name (``oracle``), then
    ``+offsetD`` (``--perturb-offset``), ``@INPUTS`` unless the inputs are ``images`` and ``+sensors:SUITE``
    (``--sensors``), so the runs of an ablation sit side by side instead of replacing each other."""
    name = "oracle" if opts.oracle else Path(ckpt).name
    if opts.perturb_offset:
        name += f"+offset{opts.perturb_offset:g}"
    if opts.inputs != "images":
        name += f"@{opts.inputs}"
    if opts.sensors:
        name += f"+sensors:{opts.sensors}"
    return name


def write_results(out: Path, ckpt_name: str, results: dict) -> None:
    out.mkdir(parents=True, exist_ok=True)
    jpath = out / "results.json"
    allres = json.loads(jpath.read_text()) if jpath.is_file() else {}
    allres.setdefault(ckpt_name, {}).update(results)
    jpath.write_text(json.dumps({c: {"checkpoint": c, **({k: v for k, v in r.items() if k != "checkpoint"})}
                                 for c, r in allres.items()}, indent=1, default=float))
    mpath = out / "results.md"
    tables = _read_md(mpath)
    for name, r in results.items():
        keys = list(r["mean"])
        head = "| checkpoint | inputs | sensors | " + " | ".join(LABELS.get(k, k) for k in keys) + " | s / 50 frames | device |"
        row = (f"| {ckpt_name} | {r['config']['inputs']}{' (oracle)' if r['config']['oracle'] else ''} | "
               f"{r['config'].get('sensors') or 'exact'} | "
               + " | ".join(_fmt(k, r["mean"][k]) for k in keys) + " | "
               + (f"{r['seconds_per_50_frames']:.3f}" if r["seconds_per_50_frames"] is not None else "-") + " | "
               + (r.get("runtime_device") or "-") + " |")
        old_head, rows = tables.get(name, (head, {}))
        if old_head != head:
            rows = {}
        rows[ckpt_name] = row
        tables[name] = (head, rows)
    lines = ["# Any4D evaluation", ""]
    for name, (head, rows) in tables.items():
        ncol = head.count("|") - 1
        lines += [f"## {name}", "", head, "|" + "---|" * ncol, *rows.values(), ""]
    mpath.write_text("\n".join(lines))
