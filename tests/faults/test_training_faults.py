"""Preemption, a killed rank, a killed launcher, a busy run folder, bad shards and a full disk, on real
processes with real signals (2 gloo ranks on the CPU); docs/training.md, "What survives what"."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import random
import re
import shutil
import signal
import time
from pathlib import Path

import pytest
import torch
from faultlib import (
    Proc,
    cli,
    deterministic,
    final_weights,
    launch_argv,
    metrics,
    same_weights,
    steps_logged,
    trainer_pids,
    wait_for,
)

from train.checkpoint import CheckpointWriteError, latest_checkpoint, read_checkpoint
from train.lifecycle import EXIT_PREEMPTED, PREEMPTED_FILE, RunLock


def test_sigterm_checkpoints_the_step_and_resume_is_exact(fault_data, reference, tmp_path):
    """SIGTERM to the launcher at a random step (and again 0.2 s later, during the write): every rank stops
    after one agreed step with its checkpoint, exit 75; --resume auto ends bit-identical to the reference."""
    run = tmp_path / "run"
    at = random.SystemRandom().randint(1, 7)
    proc = Proc(launch_argv(fault_data, run), tmp_path / "a.log")
    wait_for(lambda: steps_logged(run) >= at, 120, proc, f"step {at}")
    proc.p.send_signal(signal.SIGTERM)
    time.sleep(0.2)
    proc.p.send_signal(signal.SIGTERM)
    rc = proc.wait()
    log = proc.text()
    assert rc == EXIT_PREEMPTED, f"SIGTERM after step {at}: exit {rc}\n{log[-4000:]}"
    stopped = json.loads((run / PREEMPTED_FILE).read_text())
    assert stopped["signal"] == "SIGTERM" and at <= stopped["step"] < 10, stopped
    ckpt, skipped = latest_checkpoint(run)
    assert ckpt is not None and ckpt.step == stopped["step"] and not skipped, (stopped, skipped)
    assert metrics(run)[-1]["step"] == stopped["step"]
    assert not trainer_pids(run)

    resumed = cli(launch_argv(fault_data, run, "--resume", "auto"))
    assert resumed.returncode == 0, resumed.stderr[-4000:]
    assert deterministic(metrics(run)) == deterministic(metrics(reference)), f"SIGTERM after step {at}"
    assert same_weights(final_weights(run), final_weights(reference))


def test_killed_rank_then_hung_rank_restart_from_the_checkpoint(fault_data, reference, tmp_path):
    """SIGKILL of rank 1 after the checkpoint of step 3: torchrun restarts the group and the ranks resume from
    the newest verified checkpoint. Then SIGSTOP of the new rank 1 after the checkpoint of step 6: rank 0's
    watchdog ends it after hang_timeout_s, naming rank 1 and its last step; torchrun restarts the group again.
    No human step (--max-restarts 2), and the run ends as the reference did."""
    run = tmp_path / "run"
    argv = launch_argv(fault_data, run, "--max-restarts", "2", "--shutdown-timeout", "2", "hang_timeout_s=8")
    proc = Proc(argv, tmp_path / "k.log")
    wait_for(lambda: (run / "checkpoints" / "step_00000003").is_dir() and steps_logged(run) >= 4, 120, proc, "step 3")
    first = trainer_pids(run)
    assert set(first) == {0, 1}, first
    os.kill(first[1], signal.SIGKILL)

    def restarted() -> dict[int, int]:
        now = trainer_pids(run)
        return now if set(now) == {0, 1} and not set(now.values()) & set(first.values()) else {}

    wait_for(lambda: bool(restarted()) and steps_logged(run) >= 7, 180, proc, "step 7 after the restart")
    second = restarted()
    assert (run / "checkpoints" / "step_00000006").is_dir()
    os.kill(second[1], signal.SIGSTOP)
    try:
        rc = proc.wait()
    finally:
        for pid in second.values():  # nothing left stopped if the test fails
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
    log = proc.text()
    assert rc == 0, log[-4000:]
    assert log.count("resumed from") == 2, log[-4000:]
    assert re.search(
        r"rank 0: no step completed for \d+ s \(hang_timeout_s=8\); rank 1 is behind \(last completed "
        r"step \d+; its process stopped responding \d+ s ago\)",
        log,
    ), log[-4000:]
    assert deterministic(metrics(run)) == deterministic(metrics(reference))
    assert same_weights(final_weights(run), final_weights(reference))


def test_killed_launcher_leaves_no_trainer_and_a_busy_folder_is_refused(fault_data, tmp_path):
    """A second launch on a folder in use is refused (exit 2) naming the holder; SIGKILL of the launcher's
    process group leaves no trainer process after 5 s; the stale lock is then taken over with a warning."""
    run = tmp_path / "run"
    proc = Proc(launch_argv(fault_data, run, "epochs=20"), tmp_path / "l.log")
    wait_for(lambda: steps_logged(run) >= 1, 120, proc, "the first step")
    second = cli(launch_argv(fault_data, run, "epochs=20", "--resume", "auto"), timeout=120)
    assert second.returncode == 2, second.stderr
    line = second.stderr.strip().splitlines()[-1]
    assert line.startswith("python -m train.launch: error: ") and f"pid {proc.p.pid} on " in line, second.stderr
    assert "started 20" in line and "Traceback" not in second.stderr
    assert len(trainer_pids(run)) == 2
    proc.kill_group()
    proc.wait()
    time.sleep(5)
    assert not trainer_pids(run), "trainer processes outlived their launcher"
    warnings: list[str] = []
    lock = RunLock.acquire(run, warnings.append)
    assert len(warnings) == 1 and f"stale lock of pid {proc.p.pid}" in warnings[0], warnings
    lock.release()
    assert not (run / "run.lock").exists()


def _corrupt_first_shard(data: Path, dest: Path) -> str:
    """A copy of the data with one byte flipped in the first shard rank 0 reads in epoch 0; its path."""
    from loaders import load_mixture
    from loaders.streams import assign_shards, resolve_shards

    shutil.copytree(data, dest)
    mix = load_mixture("synthetic", dest, {"seed": 0})
    urls = resolve_shards(mix.datasets[0], dest)
    assert len(urls) >= 4, urls
    first = assign_shards(urls, 0, 0, 0, slot=0, num_slots=2)[0].url
    blob = bytearray(Path(first).read_bytes())
    blob[len(blob) // 3] ^= 0x01
    Path(first).write_bytes(bytes(blob))
    return first


def test_flipped_byte_shard_under_fail_and_skip(fault_data, tmp_path):
    """bad_data=fail: the run stops naming the shard, both digests and the batch. bad_data=skip: the shard is
    skipped and counted (metrics.jsonl, report.json) the same on every rank; resuming from a checkpoint
    written after the skip continues exactly (same losses and weights as the uninterrupted skip run)."""
    data = tmp_path / "data"
    bad = _corrupt_first_shard(fault_data, data)
    failed = cli(launch_argv(data, tmp_path / "fail", "epochs=1"))
    assert failed.returncode != 0
    assert "BadDataError" in failed.stderr and "rank 0, step 1 (batch 0 of epoch 0)" in failed.stderr, failed.stderr[
        -4000:
    ]
    assert f"{bad}: sha256 mismatch: index.json records" in failed.stderr
    assert not latest_checkpoint(tmp_path / "fail")[0]

    a = tmp_path / "skip"
    done = cli(launch_argv(data, a, "bad_data=skip"))
    assert done.returncode == 0, done.stderr[-4000:]
    rec = metrics(a)
    assert [r["step"] for r in rec] == list(range(1, 11)) and all(r["bad_shards"] == 1 for r in rec), rec
    report = json.loads((a / "report.json").read_text())
    assert report["bad_shards"] == [bad] and report["steps"] == 10
    assert f"corrupt shard skipped for the rest of the epoch: {bad}" in done.stderr
    assert "1 corrupt shard(s) skipped" in done.stderr
    # resume from step 6 of a copy of that run: the loader replays the skip, the count is restored
    b = tmp_path / "skip_resumed"
    shutil.copytree(a, b)
    for p in (b / "checkpoints").iterdir():
        if p.name > "step_00000006":
            shutil.rmtree(p)
    again = cli(launch_argv(data, b, "bad_data=skip", "--resume", "auto"))
    assert again.returncode == 0, again.stderr[-4000:]
    assert "resumed from" in again.stderr and "step_00000006" in again.stderr
    assert deterministic(metrics(b)) == deterministic(rec)
    assert same_weights(final_weights(b), final_weights(a))
    assert json.loads((b / "report.json").read_text())["bad_shards"] == [bad]


def test_full_disk_at_checkpoint_time(fault_data, tmp_path, monkeypatch):
    """ENOSPC while writing a checkpoint (injected into the tensor-file write): a clear error naming the
    reason and the intact checkpoints, nothing partial left, the older checkpoint still verifies."""
    from train.config import resolve_config
    from train.trainer import DistContext, Trainer

    cfg = resolve_config(
        "smoke",
        [
            "mixture_overrides.resolution.base_size=56",
            "progress=false",
            "epochs=1",
            "steps_per_epoch=3",
            "checkpoint_every=2",
        ],
        data=str(fault_data),
        out=str(tmp_path / "r"),
    )
    trainer = Trainer(cfg, DistContext(0, 1, 0, torch.device("cpu")))
    batches = iter(trainer.loader)
    for _ in range(2):
        trainer.train_step(next(batches))
    trainer.save(wait=True)
    trainer.train_step(next(batches))

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    import model.checkpoint

    monkeypatch.setattr(model.checkpoint, "save_file", full)
    trainer.save()  # returns at once: the write runs on the writer's thread
    trainer.writer._thread.join()  # the next step ends after the write failed (as on a real, slower disk)
    with pytest.raises(
        CheckpointWriteError,
        match=r"checkpoint of step 3: writing .*\.tmp-step_00000003 failed: No "
        r"space left on device; .* untouched: \['step_00000002'\]",
    ):
        trainer._after_step()
    assert sorted(p.name for p in (tmp_path / "r" / "checkpoints").iterdir()) == ["step_00000002"]
    assert read_checkpoint(tmp_path / "r" / "checkpoints" / "step_00000002").step == 2
    ckpt, skipped = latest_checkpoint(tmp_path / "r")
    assert ckpt.step == 2 and not skipped
