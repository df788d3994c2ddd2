"""``python -m train.plot RUN_DIR [--out PNG] [--smooth N]``: loss curves of a run as one PNG.

Reads ``RUN_DIR/metrics.jsonl`` (one JSON object per optimizer step, written by rank 0 of the trainer:
``step``, ``epoch``, ``total``, ``terms`` {name: float}, ``lr`` {group: float}, ``grad_norm``,
``views_per_s``, ``data_wait``, ``peak_mem_gib``, ``skipped``) and writes ``RUN_DIR/loss.png``: one small
panel per loss term (total first, then each term present), x = step, a log y axis where every value of
the panel is > 0, the raw values thin and a trailing moving average (``--smooth`` steps, 1 = off) bold;
then a panel with the learning rate of each parameter group and, if logged, one with the data-wait
fraction. Steps the trainer skipped (non-finite loss) are marked on the total panel.

Robust to what a live or preempted run leaves behind: a line with a term missing (that point is left
out of that curve), a truncated or corrupt line (ignored, with a warning on stderr naming the line),
non-finite values (skipped), and a run resumed from an earlier checkpoint (when the step goes back, the
records the resumed run redoes supersede the old ones). An empty file is an error (exit code 2).

matplotlib is imported only to draw, through its object API (no pyplot, no global backend switch), so
``load_metrics`` works without it and the module is safe to import from a notebook.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

METRICS_FILE = "metrics.jsonl"
DEFAULT_PNG = "loss.png"
# The trainer's loss terms, in the order the panels are drawn; any other term follows, sorted by name.
TERM_ORDER = ("rays", "rot", "trans", "depth", "pointmap", "scene_flow", "scale", "mask")


class MetricsError(Exception):
    """The metrics file is missing or holds no usable record (the CLI exits with code 2)."""


def _warn(msg: str) -> None:
    print(f"train.plot: warning: {msg}", file=sys.stderr)


def load_metrics(path: str | os.PathLike) -> list[dict]:
    """The records of a metrics.jsonl, in file order.

    Blank lines are skipped silently; a line that is not a JSON object with an integer ``step``
    (typically the truncated last line of a run killed while writing) is skipped with a warning on
    stderr naming the file and line number. Values are returned as written (NaN/Infinity included).
    Raises ``MetricsError`` if the file does not exist.
    """
    path = Path(path)
    if not path.is_file():
        raise MetricsError(f"no metrics file at {path}")
    records: list[dict] = []
    with open(path, encoding="utf-8", errors="replace") as f:
        lines = f.read().split("\n")
    last = max((i for i, ln in enumerate(lines) if ln.strip()), default=-1)
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        where = f"{path}:{i + 1}"
        try:
            rec = json.loads(line)
        except json.JSONDecodeError as e:
            what = "truncated last line" if i == last else "unreadable line"
            _warn(f"{where}: ignoring {what} ({e.msg}): {_clip(line)}")
            continue
        step = rec.get("step") if isinstance(rec, dict) else None
        if isinstance(step, bool) or not isinstance(step, int):
            _warn(f"{where}: ignoring a record without an integer 'step': {_clip(line)}")
            continue
        records.append(rec)
    return records


def _clip(s: str, n: int = 60) -> str:
    s = s.strip()
    return repr(s if len(s) <= n else s[:n] + "...")


def latest_run(records: list[dict]) -> list[dict]:
    """Resolve restarts: when a record's step is not above the previous one (the run was resumed from
    an earlier checkpoint and appends again), the kept records at or after that step are dropped, so
    every step keeps the value of the last run that reached it."""
    kept: list[dict] = []
    for rec in records:
        step = rec["step"]
        if kept and step <= kept[-1]["step"]:
            while kept and kept[-1]["step"] >= step:
                kept.pop()
        kept.append(rec)
    return kept


def _finite(v) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def _series(records: list[dict], get) -> tuple[list[int], list[float]]:
    """(steps, values) of the finite values ``get(record)`` yields; missing/non-finite ones left out."""
    xs, ys = [], []
    for rec in records:
        try:
            v = _finite(get(rec))
        except (AttributeError, KeyError, TypeError):
            v = None
        if v is not None:
            xs.append(rec["step"])
            ys.append(v)
    return xs, ys


def moving_average(values: list[float], window: int) -> list[float]:
    """Centred mean over ``window`` neighbouring values (fewer at both ends); ``window <= 1`` is identity.

    Centred rather than trailing so that the bold curve lies on the raw one instead of lagging above a
    decaying loss."""
    if window <= 1:
        return list(values)
    cum = [0.0]
    for v in values:
        cum.append(cum[-1] + v)
    n, before, after = len(values), (window - 1) // 2, window // 2
    out = []
    for i in range(n):
        lo, hi = max(0, i - before), min(n, i + after + 1)
        out.append((cum[hi] - cum[lo]) / (hi - lo))
    return out


def _names(records: list[dict], key: str, order: tuple[str, ...] = ()) -> list[str]:
    seen: set[str] = set()
    for rec in records:
        d = rec.get(key)
        if isinstance(d, dict):
            seen.update(str(k) for k in d)
    return [n for n in order if n in seen] + sorted(seen - set(order))


def plot_metrics(records: list[dict], out_png: str | os.PathLike, title: str, smooth: int = 20) -> Path:
    """Draw the panels of ``records`` (as ``load_metrics`` returns them) into ``out_png``; returns its path.

    Restarts are resolved with ``latest_run`` first. Raises ``MetricsError`` if there is no record.
    The PNG is written to a temporary name and renamed, so a viewer never sees a half-written file.
    """
    if not records:
        raise MetricsError("no metrics records to plot")
    from matplotlib.figure import Figure  # the object API draws with Agg; no pyplot, no global backend

    records = latest_run(records)
    smooth = max(1, int(smooth))

    # (title, curves [(label, steps, values)], kind): "loss" raw + smoothed, "lr" raw only (a schedule,
    # smoothing would only shift it), "fraction" raw + smoothed on a linear axis from 0.
    panels: list[tuple[str, list[tuple[str, list[int], list[float]]], str]] = []
    panels.append(("total", [("total", *_series(records, lambda r: r.get("total")))], "loss"))
    for term in _names(records, "terms", TERM_ORDER):
        panels.append((term, [(term, *_series(records, lambda r, t=term: r["terms"][t]))], "loss"))
    groups = _names(records, "lr", ("network", "encoder", "flow_head"))
    if groups:
        panels.append(("learning rate", [(g, *_series(records, lambda r, g=g: r["lr"][g])) for g in groups], "lr"))
    wait = _series(records, lambda r: r.get("data_wait"))
    if wait[0]:
        mean = sum(wait[1]) / len(wait[1])
        panels.append((f"data-wait fraction (mean {mean:.3f})", [("data_wait", *wait)], "fraction"))

    ncols = min(4, len(panels))
    nrows = math.ceil(len(panels) / ncols)
    fig = Figure(figsize=(4.0 * ncols, 3.0 * nrows), dpi=100, layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    colors = [f"C{i}" for i in range(10)]
    steps = [r["step"] for r in records]
    for ax, (name, curves, kind) in zip(axes, panels):
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("step", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, alpha=0.3, which="both", linewidth=0.5)
        ax.set_xlim(min(steps), max(max(steps), min(steps) + 1))
        all_y = [y for _, _, ys in curves for y in ys]
        if not all_y:
            ax.text(0.5, 0.5, "no finite values", ha="center", va="center", transform=ax.transAxes, color="0.4")
            continue
        for k, (label, xs, ys) in enumerate(curves):
            c = colors[k % len(colors)]
            if smooth > 1 and kind != "lr":
                ax.plot(xs, ys, color=c, linewidth=0.6, alpha=0.35)
                ax.plot(xs, moving_average(ys, smooth), color=c, linewidth=1.8, label=label)
            else:
                ax.plot(xs, ys, color=c, linewidth=1.4 if kind == "lr" else 1.0, label=label)
        if kind == "fraction":
            ax.set_ylim(0, min(1.0, max(0.05, 1.15 * max(all_y))))
        elif min(all_y) > 0:
            ax.set_yscale("log")
        if len(curves) > 1:
            ax.legend(fontsize=7, loc="best")
        if name == "total":
            skipped = [r["step"] for r in records if r.get("skipped") is True]
            if skipped:
                for s in skipped:
                    ax.axvline(s, color="red", linewidth=0.6, alpha=0.5)
                ax.plot([], [], color="red", linewidth=0.6, label=f"skipped steps ({len(skipped)})")
                ax.legend(fontsize=7, loc="best")
    for ax in axes[len(panels) :]:
        ax.set_visible(False)
    last = records[-1]
    sub = f"step {last['step']}" + (f", epoch {last['epoch']}" if "epoch" in last else "")
    if smooth > 1:
        sub += f"; bold: moving average of {smooth} steps"
    fig.suptitle(f"{title}\n{sub}", fontsize=11)

    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_png.with_name(f".{out_png.name}.tmp")
    fig.savefig(tmp, format="png")
    os.replace(tmp, out_png)
    return out_png


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m train.plot", description=__doc__.split("\n\n")[0])
    p.add_argument("run_dir", type=Path, help=f"run folder holding {METRICS_FILE} (or the .jsonl file itself)")
    p.add_argument("--out", type=Path, default=None, help=f"PNG to write (default RUN_DIR/{DEFAULT_PNG})")
    p.add_argument("--smooth", type=int, default=20, help="moving-average window in steps (1 = off; default 20)")
    args = p.parse_args(argv)
    if args.smooth < 1:
        p.error("--smooth must be >= 1")
    run_dir: Path = args.run_dir
    metrics = run_dir if run_dir.is_file() else run_dir / METRICS_FILE
    run_dir = metrics.parent
    out = args.out if args.out is not None else run_dir / DEFAULT_PNG
    try:
        records = load_metrics(metrics)
        if not records:
            raise MetricsError(f"{metrics} holds no metrics records (empty file?)")
        written = plot_metrics(records, out, run_dir.resolve().name, args.smooth)
    except MetricsError as e:
        print(f"{p.prog}: error: {e}", file=sys.stderr)
        return 2
    print(f"{written}: {len(latest_run(records))} steps, up to step {records[-1]['step']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
