"""Helpers of the fault tests: launchers in their own session, waiting on a run's files, the run's
trainer processes (from /proc), metrics and final weights."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
#: 10 steps of the smoke preset at 56 px: 2 epochs x 5 steps, checkpoints at 3, 5, 6, 9, 10 (all kept)
RUN = [
    "mixture_overrides.resolution.base_size=56",
    "progress=false",
    "epochs=2",
    "steps_per_epoch=5",
    "checkpoint_every=3",
    "keep_checkpoints=5",
]
#: datagen.convert arguments of the session's data (without --out): 2 scenes of 16 frames at 64 x 48 in 4 shards
#: each (so a rank keeps readable shards when one is skipped, and a conversion can be killed inside a scene)
CONVERT_ARGS = [
    "--dataset",
    "synthetic",
    "--no-progress",
    "--num-scenes",
    "2",
    "--width",
    "64",
    "--height",
    "48",
    "--num-frames",
    "16",
    "--clip-length",
    "4",
    "--max-shard-mb",
    "0.25",
]
#: metrics.jsonl fields that do not depend on timing (views_per_s, data_wait, peak_mem_gib do)
DETERMINISTIC = ("step", "epoch", "total", "terms", "lr", "grad_norm", "skipped", "bad_shards")


def launch_argv(data: Path, out: Path, *extra: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "train.launch",
        "--preset",
        "smoke",
        "--data",
        str(data),
        "--out",
        str(out),
        "--nproc-per-node",
        "2",
        *RUN,
        *extra,
    ]


def cli(argv: list[str], timeout: float = 300) -> subprocess.CompletedProcess:
    """Run a command to its end (output captured; the caller checks the status)."""
    return subprocess.run(argv, cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=timeout, check=False)


class Proc:
    """A launcher in its own session (so the test can signal its process group), output in files."""

    def __init__(self, argv: list[str], log: Path):
        self.log = log
        self._out = open(log, "w")  # noqa: SIM115 (the launcher writes into it until wait() closes it)
        self.p = subprocess.Popen(
            argv, cwd=ROOT, env=ENV, stdout=self._out, stderr=subprocess.STDOUT, start_new_session=True
        )

    def wait(self, timeout: float = 300) -> int:
        try:
            return self.p.wait(timeout)
        finally:
            self._out.close()

    def text(self) -> str:
        return self.log.read_text()

    def kill_group(self) -> None:
        os.killpg(self.p.pid, signal.SIGKILL)


def wait_for(pred: Callable[[], bool], timeout: float, proc: Proc | None = None, what: str = "") -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return
        if proc is not None and proc.p.poll() is not None:
            raise AssertionError(f"the launcher ended ({proc.p.returncode}) before {what}:\n{proc.text()[-4000:]}")
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}" + (f":\n{proc.text()[-4000:]}" if proc else ""))


def metrics(run: Path) -> list[dict]:
    path = run / "metrics.jsonl"
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def steps_logged(run: Path) -> int:
    try:
        return sum(1 for line in (run / "metrics.jsonl").read_text().splitlines() if line.endswith("}"))
    except OSError:
        return 0


def deterministic(records: list[dict]) -> list[dict]:
    return [{k: r.get(k) for k in DETERMINISTIC} for r in records]


def final_weights(run: Path) -> dict:
    from safetensors.torch import load_file

    from train.checkpoint import latest_checkpoint

    ckpt, _ = latest_checkpoint(run)
    assert ckpt is not None, f"{run}: no checkpoint"
    return {"step": ckpt.step, **load_file(str(ckpt.path / "model.safetensors"))}


def same_weights(a: dict, b: dict) -> bool:
    import torch

    return a.keys() == b.keys() and a["step"] == b["step"] and all(torch.equal(a[k], b[k]) for k in a if k != "step")


def trainer_pids(run: Path) -> dict[int, int]:
    """rank -> pid of the live trainer processes of the run (found by their --config path)."""
    config = str(run / "config.json")
    out = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            argv = (d / "cmdline").read_bytes().split(b"\0")
            if b"train.trainer" not in argv or config.encode() not in argv:
                continue
            env = dict(e.split(b"=", 1) for e in (d / "environ").read_bytes().split(b"\0") if b"=" in e)
            state = (d / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except (OSError, ValueError):
            continue
        if state != "Z" and b"RANK" in env:  # torchrun's own process has the same arguments but no RANK
            out[int(env[b"RANK"])] = int(d.name)
    return out
