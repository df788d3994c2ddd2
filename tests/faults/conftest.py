"""Fault tests: real launcher, torchrun and trainer processes (2 gloo ranks on the CPU), real signals.

One uninterrupted reference run (session fixture) serves every test that compares final weights and
losses; it is started through the command ``train.launch --dry-run`` prints (so that command is tested too).
"""

from __future__ import annotations

import os
import shlex
from pathlib import Path

import pytest

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from faultlib import CONVERT_ARGS, cli, launch_argv, metrics


@pytest.fixture(scope="session")
def fault_data(tmp_path_factory) -> Path:
    """DATA_ROOT with ``synthetic/`` converted by ``CONVERT_ARGS`` (uninterrupted: the conversion tests'
    reference too)."""
    root = tmp_path_factory.mktemp("fault_data")
    from datagen.convert import run

    assert run([*CONVERT_ARGS, "--out", str(root / "synthetic")]) == 0
    return root


@pytest.fixture(scope="session")
def reference(fault_data, tmp_path_factory) -> Path:
    """The uninterrupted run, started with the torchrun command that ``train.launch --dry-run`` prints."""
    run = tmp_path_factory.mktemp("faults") / "reference"
    dry = cli(launch_argv(fault_data, run, "--dry-run"), timeout=120)
    assert dry.returncode == 0, dry.stderr
    assert (run / "config.json").exists()  # the dry run wrote the config the command reads
    cmd = dry.stdout.strip().splitlines()[-1]
    done = cli(shlex.split(cmd))
    assert done.returncode == 0, done.stderr[-4000:]
    assert [r["step"] for r in metrics(run)] == list(range(1, 11))
    return run
