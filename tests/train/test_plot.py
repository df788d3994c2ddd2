"""train.plot: metrics.jsonl -> loss.png, robust to what a live or preempted run leaves behind."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
from PIL import Image

from train.plot import latest_run, load_metrics, moving_average

REPO = Path(__file__).resolve().parents[2]
TERMS = ("rays", "rot", "trans", "depth", "pointmap", "scene_flow", "scale", "mask")
N_STEPS = 200


def _record(step: int) -> dict:
    rng = np.random.default_rng(step)
    terms = {
        t: float((1.0 + k) * math.exp(-step / 80) * (1 + 0.1 * rng.standard_normal()) + 1e-3)
        for k, t in enumerate(TERMS)
    }
    return {
        "step": step,
        "epoch": (step - 1) // 100,
        "total": sum(terms.values()),
        "terms": terms,
        "lr": {
            "network": 1e-4 * min(1.0, step / 20),
            "encoder": 5e-6 * min(1.0, step / 20),
            "flow_head": 2e-4 * min(1.0, step / 20),
        },
        "grad_norm": float(1 + rng.random()),
        "views_per_s": 120.0,
        "data_wait": float(0.05 + 0.02 * rng.random()),
        "peak_mem_gib": 40.0,
        "skipped": False,
    }


def _write_run(run: Path) -> Path:
    """200 steps of decaying losses; step 50 lacks 'depth', step 120 has a NaN total and is marked
    skipped, and the file ends with a truncated line (a run killed while writing)."""
    run.mkdir(parents=True, exist_ok=True)
    lines = []
    for step in range(1, N_STEPS + 1):
        rec = _record(step)
        if step == 50:
            del rec["terms"]["depth"]
        if step == 120:
            rec["total"] = float("nan")
            rec["terms"]["rays"] = float("inf")
            rec["skipped"] = True
        lines.append(json.dumps(rec))  # Python writes NaN/Infinity, as the trainer's json.dumps would
    truncated = json.dumps(_record(N_STEPS + 1))[:37]
    path = run / "metrics.jsonl"
    path.write_text("\n".join(lines) + "\n" + truncated)
    return path


def _plot(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "train.plot", *args], cwd=REPO, capture_output=True, text=True, timeout=300
    )


def test_load_metrics_skips_truncated_line(tmp_path, capsys):
    path = _write_run(tmp_path / "run")
    records = load_metrics(path)
    assert len(records) == N_STEPS
    assert [r["step"] for r in records] == list(range(1, N_STEPS + 1))
    assert "depth" not in records[49]["terms"]
    assert math.isnan(records[119]["total"])
    err = capsys.readouterr().err
    assert f"metrics.jsonl:{N_STEPS + 1}" in err and "truncated" in err


def test_plot_cli_writes_a_drawn_png(tmp_path):
    run = tmp_path / "my_run"
    _write_run(run)
    res = _plot(str(run))
    assert res.returncode == 0, res.stderr
    assert f"metrics.jsonl:{N_STEPS + 1}" in res.stderr  # the truncated line is named
    png = run / "loss.png"
    assert png.is_file()
    with Image.open(png) as im:
        assert im.format == "PNG"
        w, h = im.size
        rgb = np.asarray(im.convert("RGB"))
    # 11 panels (total, 8 terms, lr, data wait) on a 4-column grid of 400x300 px panels.
    assert 800 <= w <= 4000 and 600 <= h <= 3000, (w, h)
    non_white = (rgb < 250).any(axis=2).mean()
    assert non_white > 0.03, non_white  # axes, text and curves, not a blank canvas
    colours = np.unique(rgb.reshape(-1, 3), axis=0)
    assert len(colours) > 50, len(colours)  # antialiased curves in several colours
    # The default matplotlib cycle's first colour (C0 = #1f77b4) drew the curves somewhere.
    near_c0 = (np.abs(rgb.astype(int) - [0x1F, 0x77, 0xB4]).sum(axis=2) < 40).sum()
    assert near_c0 > 500, near_c0


def test_plot_cli_out_and_smooth_off(tmp_path):
    run = tmp_path / "run"
    _write_run(run)
    out = tmp_path / "elsewhere" / "curves.png"
    res = _plot(str(run), "--out", str(out), "--smooth", "1")
    assert res.returncode == 0, res.stderr
    with Image.open(out) as im:
        assert im.format == "PNG"
    assert not (run / "loss.png").exists()


def test_plot_cli_empty_file_exits_2(tmp_path):
    run = tmp_path / "empty_run"
    run.mkdir()
    (run / "metrics.jsonl").write_text("")
    res = _plot(str(run))
    assert res.returncode == 2
    assert "no metrics records" in res.stderr and "metrics.jsonl" in res.stderr
    assert res.stderr.splitlines() == [
        f"python -m train.plot: error: {run / 'metrics.jsonl'} holds no metrics records (empty file?)"
    ]
    res = _plot(str(tmp_path / "missing_run"))  # no such run folder: one line too
    assert res.returncode == 2 and len(res.stderr.splitlines()) == 1
    assert res.stderr.startswith("python -m train.plot: error: "), res.stderr
    assert not (run / "loss.png").exists()


def test_plot_cli_missing_file_exits_2(tmp_path):
    res = _plot(str(tmp_path / "nowhere"))
    assert res.returncode == 2
    assert "no metrics file" in res.stderr


def test_latest_run_supersedes_records_of_a_preempted_run():
    # Logged to step 7, preempted, resumed from the checkpoint of step 4: steps 5.. are redone.
    recs = [{"step": s, "total": 1.0} for s in range(1, 8)] + [{"step": s, "total": 2.0} for s in range(5, 7)]
    out = latest_run(recs)
    assert [r["step"] for r in out] == [1, 2, 3, 4, 5, 6]
    assert [r["total"] for r in out] == [1.0] * 4 + [2.0] * 2


def test_moving_average():
    assert moving_average([1.0, 2.0, 3.0, 4.0], 3) == [1.5, 2.0, 3.0, 3.5]  # centred, shorter at both ends
    assert moving_average([1.0, 2.0, 3.0, 4.0], 2) == [1.5, 2.5, 3.5, 4.0]
    assert moving_average([1.0, 5.0], 1) == [1.0, 5.0]
