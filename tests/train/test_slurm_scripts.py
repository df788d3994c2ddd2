"""scripts/slurm/*.sbatch: bash syntax, and every flag they pass to datagen.convert / train.launch exists.

Beyond the static checks, each script is run under bash with stand-ins for srun, scontrol and python on
PATH and a faked Slurm environment, so the argv that would reach the Python entry points is checked as
the shell really expands it (quoting, $SLURM_NODEID taken per node, not in the batch script).
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SLURM = REPO / "scripts" / "slurm"
TRAIN = SLURM / "train.sbatch"
CONVERT = SLURM / "convert.sbatch"

# train.launch's command-line flags, hard-coded because the launcher is being written at the same time
# as these scripts (its agreed interface: --preset smoke|paper --data DIR --out RUN_DIR --nproc-per-node N
# --nnodes N --node-rank R --rdzv-endpoint HOST:PORT --resume auto --dry-run key=value...). Once
# train/launch.py exists this could parse `python -m train.launch --help` like datagen.convert below.
LAUNCH_FLAGS = {
    "--preset",
    "--data",
    "--out",
    "--nproc-per-node",
    "--nnodes",
    "--node-rank",
    "--rdzv-endpoint",
    "--resume",
    "--dry-run",
    "--max-restarts",
    "--shutdown-timeout",
}


def _convert_flags() -> set[str]:
    res = subprocess.run(
        [sys.executable, "-m", "datagen.convert", "--help"], cwd=REPO, capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0, res.stderr
    flags = set(re.findall(r"(?<![\w-])(--[a-z][a-z0-9-]*)", res.stdout))
    assert {"--dataset", "--out", "--part", "--resume", "--workers"} <= flags, flags
    return flags


def _commands(script: Path, module: str) -> list[str]:
    """The text of each `python -m MODULE ...` command in the script's code (comments dropped, line
    continuations joined), up to the end of the command."""
    code = []
    for line in script.read_text().splitlines():
        if line.lstrip().startswith("#"):
            continue
        code.append(line)
    text = re.sub(r"\\\n", " ", "\n".join(code))
    cmds = []
    # A command starts a line, follows exec / && / the quote of bash -c; not a mention inside a message.
    start = r"(?:^[ \t]*|\bexec[ \t]+|&&[ \t]*|')"
    for m in re.finditer(rf"{start}python3? -m {re.escape(module)}\b", text, flags=re.M):
        rest = text[m.end() :]
        cmds.append(re.split(r"[\n;|&']", rest, maxsplit=1)[0])
    return cmds


def _flags(cmd: str) -> set[str]:
    return set(re.findall(r"(?<![\w$-])(--[a-z][a-z0-9-]*)", cmd))


@pytest.mark.parametrize("script", [TRAIN, CONVERT], ids=lambda p: p.name)
def test_bash_syntax(script):
    res = subprocess.run(["bash", "-n", str(script)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    text = script.read_text()
    assert text.startswith("#!/usr/bin/env bash\n")
    assert "set -euo pipefail" in text
    # sbatch reads #SBATCH lines only before the first command: all of them must come before it.
    lines = text.splitlines()
    first_cmd = next(i for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#"))
    assert all(i < first_cmd for i, ln in enumerate(lines) if ln.startswith("#SBATCH"))


def test_convert_script_flags_exist():
    known = _convert_flags()
    cmds = _commands(CONVERT, "datagen.convert")
    assert len(cmds) == 1, cmds
    used = _flags(cmds[0])
    assert {"--dataset", "--root", "--out", "--workers", "--part", "--resume"} <= used, used
    assert used <= known, f"flags datagen.convert does not have: {sorted(used - known)}"
    text = CONVERT.read_text()
    for line in ("#SBATCH --array=0-63", "#SBATCH --requeue"):
        assert line in text
    # The flags the comments recommend for the final pass exist too.
    mentions = [m.group(1) for m in re.finditer(r"python -m datagen\.convert((?:\\\n#?|[^\n\"])*)", text)]
    assert "--resume" in mentions[0] and "--workers" in mentions[0], mentions  # the final pass
    for m in mentions:
        assert _flags(m) <= known, m


def test_train_script_flags_exist():
    cmds = _commands(TRAIN, "train.launch")
    assert len(cmds) == 1, cmds
    used = _flags(cmds[0])
    assert {
        "--preset",
        "--data",
        "--out",
        "--nnodes",
        "--node-rank",
        "--nproc-per-node",
        "--rdzv-endpoint",
        "--resume",
    } <= used, used
    assert used <= LAUNCH_FLAGS, f"flags train.launch does not have: {sorted(used - LAUNCH_FLAGS)}"
    text = TRAIN.read_text()
    for line in ("#SBATCH --ntasks-per-node=1", "#SBATCH --gpus-per-node=8", "#SBATCH --requeue"):
        assert line in text


def _stub(bin_dir: Path, name: str, body: str) -> None:
    p = bin_dir / name
    p.write_text("#!/usr/bin/env bash\n" + body)
    p.chmod(0o755)


def _fake_env(tmp_path: Path, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("SLURM_")}
    env["PATH"] = f"{tmp_path / 'bin'}:{env['PATH']}"
    env["ARGV_LOG"] = str(tmp_path / "argv.log")
    env.update(extra)
    return env


def _logged_argvs(tmp_path: Path) -> list[list[str]]:
    return [shlex.split(ln) for ln in (tmp_path / "argv.log").read_text().splitlines()]


def test_train_script_runs_with_stubbed_slurm(tmp_path):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    # python: record argv (one shell-quoted line per call).
    _stub(bin_dir, "python", 'printf "%q " "$@" >> "$ARGV_LOG"; echo >> "$ARGV_LOG"\n')
    _stub(bin_dir, "scontrol", '[ "$1 $2" = "show hostnames" ] && printf "gpu-a017\\ngpu-a018\\ngpu-b001\\n"\n')
    # srun: drop its options, then run the command once per node with that node's SLURM_NODEID.
    _stub(
        bin_dir,
        "srun",
        'while [[ "$1" == --* ]]; do shift; done\n'
        'for ((n = 0; n < SLURM_NNODES; n++)); do SLURM_NODEID=$n "$@" || exit; done\n',
    )
    run_dir = tmp_path / "runs" / "paper run"  # a space: the paths must stay quoted
    env = _fake_env(
        tmp_path,
        DATA=str(tmp_path / "data dir"),
        RUN_DIR=str(run_dir),
        SLURM_JOB_ID="4242",
        SLURM_NNODES="3",
        SLURM_JOB_NODELIST="gpu-a[017-018],gpu-b001",
        SLURM_CPUS_PER_TASK="96",
        SLURM_NODEID="0",
    )
    res = subprocess.run(
        ["bash", str(TRAIN), "optim.lr=1e-4"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 0, res.stdout + res.stderr
    assert run_dir.is_dir()
    argvs = _logged_argvs(tmp_path)
    assert len(argvs) == 3
    for rank, argv in enumerate(argvs):
        assert argv[:2] == ["-m", "train.launch"]
        args = argv[2:]
        opts = dict(zip(args[::2], args[1::2]))
        assert opts["--preset"] == "paper"
        assert opts["--data"] == str(tmp_path / "data dir") and opts["--out"] == str(run_dir)
        assert opts["--nnodes"] == "3" and opts["--nproc-per-node"] == "8"
        assert opts["--node-rank"] == str(rank)  # each node's own rank, not the batch script's 0
        assert opts["--rdzv-endpoint"] == "gpu-a017:29500"
        assert opts["--resume"] == "auto"
        assert args[-1] == "optim.lr=1e-4"  # sbatch arguments reach the launcher as overrides
        assert {a for a in args if a.startswith("--")} <= LAUNCH_FLAGS


@pytest.mark.parametrize("status", [75, 1])
def test_train_script_requeues_after_a_preemption_checkpoint(tmp_path, status):
    """The launcher's 75 (stopped by SIGUSR1 / SIGTERM with a checkpoint, train.lifecycle.EXIT_PREEMPTED)
    makes the script requeue its job and end with 0; any other failure is passed on, with no requeue."""
    from train.lifecycle import EXIT_PREEMPTED

    assert EXIT_PREEMPTED == 75
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    _stub(
        bin_dir,
        "scontrol",
        'if [ "$1 $2" = "show hostnames" ]; then echo gpu-a017; else echo "scontrol $*" >> "$ARGV_LOG"; fi\n',
    )
    _stub(bin_dir, "srun", f"exit {status}\n")
    env = _fake_env(
        tmp_path,
        DATA=str(tmp_path / "data"),
        RUN_DIR=str(tmp_path / "run"),
        SLURM_JOB_ID="4242",
        SLURM_NNODES="1",
        SLURM_JOB_NODELIST="gpu-a017",
        SLURM_CPUS_PER_TASK="96",
    )
    res = subprocess.run(
        ["bash", str(TRAIN)], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60, check=False
    )
    assert "#SBATCH --signal=USR1@120" in TRAIN.read_text()
    if status == 75:
        assert res.returncode == 0, res.stdout + res.stderr
        assert _logged_argvs(tmp_path) == [["scontrol", "requeue", "4242"]]
    else:
        assert res.returncode == status and not (tmp_path / "argv.log").exists(), res.stdout + res.stderr


def test_train_script_requires_data_and_run_dir(tmp_path):
    (tmp_path / "bin").mkdir()
    env = _fake_env(tmp_path)
    env.pop("DATA", None)
    env.pop("RUN_DIR", None)
    res = subprocess.run(["bash", str(TRAIN)], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    assert res.returncode != 0 and "DATA" in res.stderr


def test_convert_script_runs_with_stubbed_slurm(tmp_path):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    _stub(bin_dir, "python", 'printf "%q " "$@" >> "$ARGV_LOG"; echo >> "$ARGV_LOG"\n')
    base = dict(
        DATASET="pointodyssey",
        ROOT=str(tmp_path / "raw po"),
        OUT=str(tmp_path / "out po"),
        SLURM_ARRAY_TASK_MIN="0",
        SLURM_ARRAY_TASK_MAX="63",
        SLURM_ARRAY_TASK_COUNT="64",
        SLURM_CPUS_PER_TASK="16",
    )
    for task in (0, 17, 63):
        env = _fake_env(tmp_path, SLURM_ARRAY_TASK_ID=str(task), **base)
        res = subprocess.run(["bash", str(CONVERT)], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
        assert res.returncode == 0, res.stdout + res.stderr
    argvs = _logged_argvs(tmp_path)
    assert len(argvs) == 3
    from datagen.convert import build_parser

    for task, argv in zip((0, 17, 63), argvs):
        assert argv[:2] == ["-m", "datagen.convert"]
        args = build_parser("pointodyssey").parse_args(argv[2:])  # the real parser accepts it
        assert args.dataset == "pointodyssey" and str(args.root) == base["ROOT"] and str(args.out) == base["OUT"]
        assert args.workers == 16 and args.part == (task, 64) and args.resume

    # A sub-array would change the slicing: refused.
    env = _fake_env(
        tmp_path,
        SLURM_ARRAY_TASK_ID="17",
        **{**base, "SLURM_ARRAY_TASK_MIN": "5", "SLURM_ARRAY_TASK_MAX": "17", "SLURM_ARRAY_TASK_COUNT": "2"},
    )
    res = subprocess.run(["bash", str(CONVERT)], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "0-(n-1)" in res.stderr
    assert len(_logged_argvs(tmp_path)) == 3
