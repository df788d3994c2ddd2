"""audit.md: the per-check statistics, the flagged frames, and a plot per flagged scene (PNG beside it:
each flagged check's value per frame with the scene's threshold). matplotlib's object API (no pyplot, no
global backend switch).

At scale (a plot costs ~0.17 s) ``max_plots`` bounds it: the ``max_plots`` scenes with the most flagged
frames get a plot and their flags' table, every other flagged scene one summary row (its flagged frames and
checks); audit.json keeps every flag. By default every flagged scene is plotted."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .driver import SceneAudit, flagged_series


def _fmt(x) -> str:
    if x is None:
        return "-"
    if isinstance(x, str):
        return x
    return f"{x:.4g}"


def plot_scene(result: SceneAudit, path: Path) -> None:
    """One panel per flagged check: the value of every frame (by frame_index), the threshold, the flags."""
    from matplotlib.figure import Figure

    series = flagged_series(result)
    fig = Figure(figsize=(7, 1.9 * len(series) + 0.6))
    axes = fig.subplots(len(series), 1, squeeze=False)[:, 0]
    for ax, (check, (fi, v)) in zip(axes, series.items()):
        ax.plot(fi, v, ".-", lw=0.8, ms=3, label=check)
        thr = result.thresholds[check]
        ax.axhline(thr, color="C3", lw=1, ls="--", label=f"threshold {thr:.3g}")
        bad = [f["frame_index"] for f in result.flags if f["check"] == check]
        sel = np.isin(fi, bad)
        ax.plot(fi[sel], np.nan_to_num(v[sel], posinf=thr * 2), "x", color="C3", ms=7, label="flagged")
        ax.set_ylabel(check, fontsize=8)
        ax.legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("frame_index")
    fig.suptitle(result.scene, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)


def write_report(doc: dict, results: list[SceneAudit], path: str | Path, max_plots: int | None = None) -> list[Path]:
    """Write audit.md to ``path`` and ``<stem>_<scene>.png`` beside it for every flagged scene, or, with
    ``max_plots``, for the ``max_plots`` flagged scenes with the most flagged frames (ties: by name) and a
    summary row for every other; returns the PNG paths."""
    if max_plots is not None and max_plots < 0:
        raise ValueError(f"max_plots must be >= 0, got {max_plots}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [
        f"# Audit of {doc['dataset']}",
        "",
        f"{doc['scenes']} scenes, {doc['frames_checked']} frames checked (part {doc.get('part', '0/1')}); "
        f"{doc.get('flagged_frames', len({f['key'] for f in doc['flags']}))} frames flagged, {len(doc['flags'])} flags.",
        "",
        "| check | frames | flagged | median | p95 | max | floor | k |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c, s in doc["per_check"].items():
        floor = _fmt(s["floor"]) + ("" if s["low"] is None else " (low " + _fmt(s["low"]) + ")")
        lines.append(
            f"| {c} | {s['frames']} | {s['flagged']} | {_fmt(s['median'])} | {_fmt(s['p95'])} | {_fmt(s['max'])} | "
            f"{floor} | {_fmt(s['k'])} |"
        )
    pngs = []

    def n_frames(r: SceneAudit) -> int:
        return len({f["key"] for f in r.flags})

    flagged = sorted((r for r in results if r.flags), key=lambda r: (-n_frames(r), r.scene))
    shown, rest = (flagged, []) if max_plots is None else (flagged[:max_plots], flagged[max_plots:])
    if flagged:
        lines += ["", "## Flagged scenes", ""]
    if rest:
        lines += [
            f"{len(flagged)} scenes have flags; the {len(shown)} with the most flagged frames are plotted below, "
            f"the other {len(rest)} are summarised at the end (audit.json lists every flag).",
            "",
        ]
    for r in shown:
        png = path.with_name(f"{path.stem}_{r.scene}.png")
        plot_scene(r, png)
        pngs.append(png)
        lines += [
            f"### {r.scene}",
            "",
            f"![{r.scene}]({png.name})",
            "",
            "| key | frame_index | check | value | threshold |",
        ]
        lines.append("|---|---|---|---|---|")
        for f in sorted(r.flags, key=lambda f: (f["frame_index"], f["check"])):
            lines.append(
                f"| {f['key']} | {f['frame_index']} | {f['check']} | {_fmt(f['value'])} | {_fmt(f['threshold'])} |"
            )
        lines.append("")
    if rest:
        lines += ["## Other flagged scenes", "", "| scene | flagged frames | checks |", "|---|---|---|"]
        for r in rest:
            lines.append(f"| {r.scene} | {n_frames(r)} | {', '.join(sorted({f['check'] for f in r.flags}))} |")
        lines.append("")
    path.write_text("\n".join(lines) + "\n")
    return pngs
