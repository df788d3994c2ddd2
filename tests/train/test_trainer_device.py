"""The trainer's step path as it behaves on a GPU, checked on the CPU: no device value read on the host per
step (``sync_trap``: every batch tensor and the gradient norm raise on host reads), one read per
``log_every`` steps, and the logged numbers equal those of direct, settled steps."""

from __future__ import annotations

import inspect
import json
import os
import sys
from pathlib import Path

import pytest
import torch

from train.config import resolve_config
from train.trainer import CUBLAS_DETERMINISTIC, DistContext, Trainer, configure_determinism, wrap_ddp

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "loaders"))
from sync_trap import HostRead, HostReadTrap, trap  # noqa: E402  (after the path insert)

#: small: 56-px batches of 2 views, 3 steps in one epoch, a metrics line every 2 steps (and at the last)
SMALL = [
    "mixture_overrides.resolution.base_size=56",
    "mixture_overrides.views.max_views_per_gpu=2",
    "mixture_overrides.views.max_views=2",
    "progress=false",
    "epochs=1",
    "steps_per_epoch=3",
    "log_every=2",
    "checkpoint_every=100",
]
CPU = DistContext(0, 1, 0, torch.device("cpu"))
#: what a record holds besides the timing fields
NUMBERS = ("step", "epoch", "total", "terms", "lr", "grad_norm", "skipped")


def _numbers(records: list[dict]) -> str:
    """The records' numbers as JSON (NaN compares equal to NaN, as in metrics.jsonl)."""
    return json.dumps([{k: r[k] for k in NUMBERS} for r in records], sort_keys=True)


def _trainer(train_data, out):
    return Trainer(resolve_config("smoke", SMALL, data=str(train_data), out=str(out)), CPU)


def test_step_path_reads_no_device_value(train_data, tmp_path, monkeypatch):
    """train() with log_every=2 writes metrics lines at steps 2 and 3. A second trainer's steps on the same
    batches as HostReadTrap tensors, with the gradient norm a trap too, read nothing on the host (sync=False);
    settling them is the one read (the trap sees it), and gives the metrics lines' numbers bit for bit."""
    run = _trainer(train_data, tmp_path / "run")
    run.train()
    lines = [json.loads(s) for s in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in lines] == [2, 3] and not any(r["skipped"] for r in lines)
    assert all(set(r) >= {"views_per_s", "data_wait", "peak_mem_gib"} for r in lines)

    traced = _trainer(train_data, tmp_path / "traced")
    traced.loader.set_epoch(0)
    real_clip = torch.nn.utils.clip_grad_norm_
    monkeypatch.setattr(torch.nn.utils, "clip_grad_norm_", lambda *a, **k: trap(real_clip(*a, **k)))
    for _, b in zip(range(3), traced.loader):
        assert traced.train_step({k: trap(v) if torch.is_tensor(v) else v for k, v in b.items()}, sync=False) is None
    pending = list(traced._pending)
    with pytest.raises(HostRead):
        traced.settle()
    traced._pending = pending
    with HostReadTrap.disarmed():
        got = traced.settle()
    assert [r["step"] for r in got] == [1, 2, 3]
    assert _numbers(got[1:]) == _numbers(lines)


@pytest.fixture
def restore_determinism():
    saved = (
        torch.are_deterministic_algorithms_enabled(),
        torch.is_deterministic_algorithms_warn_only_enabled(),
        torch.backends.cudnn.deterministic,
        torch.backends.cudnn.benchmark,
    )
    yield
    torch.use_deterministic_algorithms(saved[0], warn_only=saved[1])
    torch.backends.cudnn.deterministic, torch.backends.cudnn.benchmark = saved[2:]


def test_deterministic_switch(restore_determinism, monkeypatch):
    """``deterministic``: a bool config key (the paper preset leaves it off); on sets deterministic algorithms
    (warn-only), cuDNN deterministic without autotuning and, on CUDA, CUBLAS_WORKSPACE_CONFIG; off clears them."""
    assert resolve_config("paper").deterministic is False
    assert resolve_config("smoke", ["deterministic=true"]).deterministic is True
    with pytest.raises(TypeError, match="deterministic"):
        resolve_config("smoke", {"deterministic": "yes"})
    monkeypatch.delenv("CUBLAS_WORKSPACE_CONFIG", raising=False)
    torch.backends.cudnn.benchmark = True
    configure_determinism(True, torch.device("cpu"))
    assert torch.are_deterministic_algorithms_enabled() and torch.is_deterministic_algorithms_warn_only_enabled()
    assert torch.backends.cudnn.deterministic and not torch.backends.cudnn.benchmark
    assert "CUBLAS_WORKSPACE_CONFIG" not in os.environ  # CPU: cuBLAS is not involved
    configure_determinism(True, torch.device("cuda"))
    assert os.environ["CUBLAS_WORKSPACE_CONFIG"] == CUBLAS_DETERMINISTIC == ":4096:8"
    monkeypatch.setenv("CUBLAS_WORKSPACE_CONFIG", ":16:8")
    configure_determinism(True, torch.device("cuda"))
    assert os.environ["CUBLAS_WORKSPACE_CONFIG"] == ":16:8", "a given setting is kept"
    configure_determinism(False, torch.device("cuda"))
    assert not torch.are_deterministic_algorithms_enabled() and not torch.backends.cudnn.deterministic


def test_paper_preset_memory_settings():
    """The paper preset checkpoints activations (#25: >= 81 GiB kept for backward at 24 views of 518 x 518
    without it); DDP wraps with gradient_as_bucket_view. (The fit against model/plan.py's estimate is the
    lead's to add once that module lands.)"""
    assert resolve_config("paper").gradient_checkpointing is True
    assert resolve_config("smoke").gradient_checkpointing is False
    src = inspect.getsource(wrap_ddp)
    assert "gradient_as_bucket_view=True" in src
    model = torch.nn.Linear(2, 2)
    assert wrap_ddp(model, CPU) is model  # one process: no DDP


def test_paper_preset_fits_80_gb_by_the_plan():
    """model.plan's estimate of the paper preset's step at 24 views of 518 x 518 (2, 3 and 4 views per sample,
    bf16, DDP's gradients in its buckets: gradient_as_bucket_view) fits 80 GB with 10 % headroom, and would not
    without the preset's gradient checkpointing."""
    from model.config import make_config
    from model.plan import plan_step

    tc = resolve_config("paper")
    cfg = make_config(tc.model, {**tc.model_overrides, "gradient_checkpointing": tc.gradient_checkpointing})
    budget = 80.0 * 0.9 * 2**30
    for n in (2, 3, 4):
        assert plan_step(cfg, 24, n, 518, 518, "bf16", None, False).peak_bytes <= budget, n
        assert plan_step(cfg, 24, n, 518, 518, "bf16", False, False).peak_bytes > budget, n
