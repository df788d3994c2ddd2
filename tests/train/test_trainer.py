"""The trainer on the synthetic shards (CPU): overfitting, 2-process gloo runs, exact resume,
checkpoints, the consistent skip of non-finite steps, the launcher's checks and dry runs."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import torch.multiprocessing as mp

from loaders import build_loader, load_mixture
from train.checkpoint import latest_checkpoint, read_checkpoint
from train.config import TrainConfig, resolve_config
from train.trainer import DistContext, Trainer, lr_factor, param_groups

ROOT = Path(__file__).resolve().parents[2]
#: small and fast: 56-px batches, 2-3 views, 4-6 views per process
FAST = ["mixture_overrides.resolution.base_size=56", "progress=false"]


def launch(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    run = subprocess.run(
        [sys.executable, "-m", "train.launch", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
        timeout=600,
    )
    if check and run.returncode != 0:
        raise AssertionError(f"exit {run.returncode}\n{run.stdout[-3000:]}\n{run.stderr[-3000:]}")
    return run


def metrics(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def test_lr_schedule():
    assert lr_factor(0, 100, 10, 0.0) == pytest.approx(0.1)
    assert lr_factor(9, 100, 10, 0.0) == pytest.approx(1.0)
    assert lr_factor(10, 100, 10, 0.0) == pytest.approx(1.0)
    assert lr_factor(55, 100, 10, 0.0) == pytest.approx(0.5)  # half way through the cosine
    assert lr_factor(100, 100, 10, 0.01) == pytest.approx(0.01)


def test_parameter_groups_follow_the_paper():
    cfg = resolve_config("smoke", ["optim.weight_decay=0.05"])
    from model import build_model

    model = build_model("tiny")
    groups = param_groups(model, cfg)
    by_name = {}
    for g in groups:
        by_name.setdefault(g["name"], set()).update(id(p) for p in g["params"])
    assert by_name["encoder"] == {id(p) for p in model.encoder.parameters()}
    assert by_name["flow_head"] == {id(p) for p in model.flow_head.parameters()}
    assert sum(len(g["params"]) for g in groups) == len(list(model.parameters()))
    assert {g["name"]: g["lr"] for g in groups} == {"encoder": 1e-4, "flow_head": 3e-3, "network": 1e-3}
    paper = resolve_config("paper").optim
    assert (paper.lr, paper.encoder_lr, paper.flow_head_lr) == (1e-5, 5e-7, 1e-4)
    decayed = {id(p) for g in groups if g["weight_decay"] > 0 for p in g["params"]}
    assert id(model.transformer.scale_token) not in decayed and id(model.pose_head.proj.weight) in decayed


def test_overfit_one_batch(train_data):
    """The tiny model on one fixed batch: 100 steps take the total loss to at most half its start
    (losses, gradients and the learning-rate groups are wired)."""
    cfg = resolve_config("smoke", FAST, data=str(train_data), out="unused")
    torch.manual_seed(0)
    trainer = Trainer(cfg, DistContext(0, 1, 0, torch.device("cpu")))
    loader = build_loader(
        load_mixture(
            "synthetic",
            train_data,
            {"seed": 3, "resolution": {"base_size": 56}, "conditioning": {"any_probability": 0.0}},
        )
    )
    batch = next(iter(loader))
    trainer.total_steps, trainer.warmup_steps = 100, 5
    totals = [trainer.train_step(batch)["total"] for _ in range(100)]
    assert all(torch.isfinite(torch.tensor(totals)))
    assert min(totals[-5:]) <= 0.5 * totals[0], (totals[0], totals[-5:])


def test_two_process_run_and_exact_resume(train_data, tmp_path):
    """Run A: 20 steps with 2 gloo processes. Run B: the same, killed after step 10 (its checkpoint
    written), resumed with --resume auto to 20. B's losses at steps 11-20 equal A's bit for bit."""
    common = [
        "--preset",
        "smoke",
        "--data",
        str(train_data),
        "--nproc-per-node",
        "2",
        *FAST,
        "epochs=2",
        "steps_per_epoch=10",
        "checkpoint_every=5",
    ]
    a, b = tmp_path / "a", tmp_path / "b"
    launch(*common, "--out", str(a))
    rec_a = metrics(a)
    assert [r["step"] for r in rec_a] == list(range(1, 21))
    for r in rec_a:
        assert set(r) >= {
            "step",
            "epoch",
            "total",
            "terms",
            "lr",
            "grad_norm",
            "views_per_s",
            "data_wait",
            "peak_mem_gib",
        }
        assert all(map(lambda x: x == x and abs(x) != float("inf"), [r["total"], *r["terms"].values()]))
        assert set(r["lr"]) == {"network", "encoder", "flow_head"} and 0.0 <= r["data_wait"] <= 1.0
    assert rec_a[-1]["epoch"] == 1 and rec_a[0]["total"] != rec_a[-1]["total"]
    ckpt, skipped = latest_checkpoint(a)
    assert ckpt is not None and ckpt.step == 20 and not skipped
    assert len(ckpt.state["ranks"]) == 2 and (ckpt.path / "model.safetensors").exists()

    killed = launch(*common, "--out", str(b), "exit_after_step=10", check=False)
    assert killed.returncode != 0
    assert [r["step"] for r in metrics(b)] == list(range(1, 11))
    # resuming with another setting that changes the batches is refused, naming the key
    refused = launch(*common[:-1], "checkpoint_every=5", "seed=1", "--out", str(b), "--resume", "auto", check=False)
    assert refused.returncode == 2 and "seed" in refused.stderr
    launch(*common, "--out", str(b), "--resume", "auto")
    rec_b = metrics(b)
    assert [r["step"] for r in rec_b] == list(range(1, 21))
    for ra, rb in zip(rec_a, rec_b):
        assert (ra["total"], ra["terms"], ra["grad_norm"]) == (rb["total"], rb["terms"], rb["grad_norm"]), ra["step"]


def test_corrupt_checkpoint_is_skipped_by_resume_auto(train_data, tmp_path):
    run = tmp_path / "run"
    launch(
        "--preset",
        "smoke",
        "--data",
        str(train_data),
        "--out",
        str(run),
        "--nproc-per-node",
        "1",
        *FAST,
        "epochs=1",
        "steps_per_epoch=4",
        "checkpoint_every=2",
        "keep_checkpoints=3",
    )
    ckpts = sorted((run / "checkpoints").iterdir())
    assert [p.name for p in ckpts] == ["step_00000002", "step_00000004"]
    newest = read_checkpoint(ckpts[-1])
    blob = ckpts[-1] / "state.safetensors"
    data = bytearray(blob.read_bytes())
    data[len(data) // 2] ^= 0xFF
    blob.write_bytes(bytes(data))
    shutil.copytree(ckpts[0], run / "checkpoints" / ".tmp-step_00000006")  # an interrupted write
    ckpt, skipped = latest_checkpoint(run)
    assert ckpt is not None and ckpt.step == 2
    assert any("state.safetensors does not match its sha256" in s for s in skipped)
    assert any("incomplete" in s for s in skipped)
    assert newest.step == 4


def test_checkpoint_round_trip(train_data, tmp_path):
    """A trainer resumed from a checkpoint holds the same weights, optimiser state, step and loader
    position as the one that wrote it."""
    cfg = resolve_config(
        "smoke", FAST + ["steps_per_epoch=3", "epochs=1"], data=str(train_data), out=str(tmp_path / "r")
    )
    ctx = DistContext(0, 1, 0, torch.device("cpu"))
    first = Trainer(cfg, ctx)
    first.train()
    second = Trainer(cfg, ctx)
    second.resume("auto")
    assert second.step == first.step == 3
    for (n, p), q in zip(first.model.state_dict().items(), second.model.state_dict().values()):
        assert torch.equal(p, q), n
    s1, s2 = first.optimizer.state_dict(), second.optimizer.state_dict()
    assert s1["param_groups"] == s2["param_groups"]
    for k, st in s1["state"].items():
        for name, t in st.items():
            assert torch.equal(torch.as_tensor(t), torch.as_tensor(s2["state"][k][name])), (k, name)
    assert first.loader.state_dict() == second.loader.state_dict()


def _nan_worker(rank: int, cfg_dict: dict, port: int, result: str) -> None:
    """One of 2 gloo ranks: 6 steps, with NaN targets on rank 1 at steps 3 and 4."""
    os.environ.update(
        MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE="2", LOCAL_RANK=str(rank)
    )
    torch.set_num_threads(1)
    from train.trainer import setup_distributed

    trainer = Trainer(TrainConfig.from_dict(cfg_dict), setup_distributed("cpu"))
    batches = iter(trainer.loader)
    steps = []
    try:
        for _ in range(6):
            batch = next(batches)
            if rank == 1 and trainer.step + 1 in (3, 4):
                batch["gt_pts3d"] = batch["gt_pts3d"] * float("nan")
            before = [p.detach().clone() for p in trainer.model.parameters()]
            record = trainer.train_step(batch)
            changed = any(not torch.equal(a, p) for a, p in zip(before, trainer.model.parameters()))
            steps.append({"step": record["step"], "skipped": record["skipped"], "changed": changed})
        Path(result, f"rank{rank}.json").write_text(json.dumps(steps))
    finally:
        torch.distributed.destroy_process_group()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_non_finite_step_is_skipped_on_every_rank(train_data, tmp_path):
    """NaN in one rank's targets at steps 3 and 4: both ranks skip those optimiser steps (no deadlock,
    no update), and train normally before and after."""
    cfg = resolve_config("smoke", FAST + ["max_bad_steps=5"], data=str(train_data), out=str(tmp_path / "nan"))
    mp.spawn(_nan_worker, args=(cfg.to_dict(), _free_port(), str(tmp_path)), nprocs=2, join=True)
    per_rank = [json.loads((tmp_path / f"rank{r}.json").read_text()) for r in (0, 1)]
    assert per_rank[0] == per_rank[1]
    assert [r["skipped"] for r in per_rank[0]] == [False, False, True, True, False, False]
    assert [r["changed"] for r in per_rank[0]] == [True, True, False, False, True, True]


def test_too_many_bad_steps_stop_the_run(train_data, tmp_path):
    cfg = resolve_config("smoke", FAST + ["max_bad_steps=2"], data=str(train_data), out=str(tmp_path / "bad"))
    trainer = Trainer(cfg, DistContext(0, 1, 0, torch.device("cpu")))
    batch = next(iter(trainer.loader))
    batch["gt_pts3d"] = batch["gt_pts3d"] * float("nan")
    trainer.train_step(batch)
    with pytest.raises(FloatingPointError, match=r"step 2: 2 non-finite steps in a row .*pointmap"):
        trainer.train_step(batch)


def test_launch_dry_run_commands(tmp_path):
    eight = launch(
        "--preset", "paper", "--data", str(tmp_path), "--out", str(tmp_path / "p"), "--nproc-per-node", "8", "--dry-run"
    )
    assert (
        "--nproc-per-node=8" in eight.stdout and "--standalone" in eight.stdout and "-m train.trainer" in eight.stdout
    )
    cfg = json.loads(eight.stdout[: eight.stdout.index("\n# ")])
    assert cfg["model"] == "paper" and cfg["optim"]["encoder_lr"] == 5e-7 and cfg["epochs"] == 100
    two = launch(
        "--preset",
        "paper",
        "--data",
        str(tmp_path),
        "--out",
        str(tmp_path / "p"),
        "--nproc-per-node",
        "8",
        "--nnodes",
        "2",
        "--node-rank",
        "1",
        "--rdzv-endpoint",
        "node0:29500",
        "--dry-run",
        "optim.lr=2e-5",
    )
    line = two.stdout.strip().splitlines()[-1]
    for part in (
        "--nproc-per-node=8",
        "--nnodes=2",
        "--node-rank=1",
        "--rdzv-backend=c10d",
        "--rdzv-endpoint=node0:29500",
    ):
        assert part in line
    assert "# 16 processes (2 node(s) x 8)" in two.stdout and '"lr": 2e-05' in two.stdout


@pytest.mark.parametrize(
    "args,match",
    [
        (["--preset", "huge"], "unknown training preset 'huge'"),
        (["--preset", "smoke", "optim.learning_rate=1"], r"unknown key\(s\) \['learning_rate'\]"),
        (
            ["--preset", "smoke", "--data", "/nonexistent/data"],
            "data folder /nonexistent/data does not exist; make it with",
        ),
    ],
)
def test_launch_rejects_bad_input(args, match):
    run = launch(*args, check=False)
    assert run.returncode == 2 and __import__("re").search(match, run.stderr), run.stderr


def test_launch_names_the_missing_dataset(tmp_path):
    (tmp_path / "data").mkdir()
    run = launch("--preset", "smoke", "--data", str(tmp_path / "data"), check=False)
    assert run.returncode == 2
    assert "python -m datagen.convert --dataset synthetic --out" in run.stderr


def test_initialisation_from_official_and_dinov2_files(train_data, tmp_path):
    """init.official (a MapAnything file in the official layout, as the paper initialises) and
    init.dinov2 load with their strict reports; the Doppler encoder and the flow head keep their
    initialisation; a file that does not match stops before training."""
    sys.path.insert(0, str(ROOT / "tests" / "model"))
    from official_reference import dinov2_layout, random_official_state
    from safetensors.torch import save_file

    from model.config import make_config

    state = random_official_state(make_config("tiny"), "mapanything", seed=4, with_aliases=False)
    save_file({k: t.contiguous() for k, t in state.items()}, str(tmp_path / "mapanything.safetensors"))
    g = torch.Generator().manual_seed(5)
    dino = {k: torch.randn(s, generator=g) for k, s in dinov2_layout(32, 2, 128, 14, 4).items()}
    torch.save(dino, tmp_path / "dinov2.pth")
    over = FAST + [f"init.official={tmp_path / 'mapanything.safetensors'}", f"init.dinov2={tmp_path / 'dinov2.pth'}"]
    cfg = resolve_config("smoke", over, data=str(train_data), out=str(tmp_path / "run"))
    trainer = Trainer(cfg, DistContext(0, 1, 0, torch.device("cpu")))
    own = trainer.model.state_dict()
    assert torch.equal(
        own["transformer.blocks.1.attn.qkv.weight"], state["info_sharing.self_attention_blocks.1.attn.qkv.weight"]
    )
    assert torch.equal(own["pose_head.fc_trans.bias"], state["pose_head.fc_t.bias"])
    assert torch.equal(own["encoder.blocks.0.mlp.fc1.weight"], dino["blocks.0.mlp.fc1.weight"])  # DINOv2 loaded last
    torch.manual_seed(cfg.seed)
    fresh = Trainer(
        resolve_config("smoke", FAST, data=str(train_data), out=str(tmp_path / "fresh")),
        DistContext(0, 1, 0, torch.device("cpu")),
    ).model.state_dict()
    assert torch.equal(
        own["conditioning.doppler_encoder.conv_in.weight"], fresh["conditioning.doppler_encoder.conv_in.weight"]
    )
    bad = dict(state)
    bad.pop("pose_head.fc_rot.weight")
    save_file({k: t.contiguous() for k, t in bad.items()}, str(tmp_path / "bad.safetensors"))
    cfg = resolve_config(
        "smoke", FAST + [f"init.official={tmp_path / 'bad.safetensors'}"], data=str(train_data), out=str(tmp_path / "b")
    )
    with pytest.raises(ValueError, match=r"missing: pose_head\.fc_rot\.weight"):
        Trainer(cfg, DistContext(0, 1, 0, torch.device("cpu")))
