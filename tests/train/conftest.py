"""Session fixture of the training tests: a small converted synthetic dataset (the embedded default)."""

from __future__ import annotations

import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def train_data(tmp_path_factory) -> Path:
    """DATA_ROOT with ``synthetic/`` converted: 2 scenes of 16 frames at 64 x 48 (the ``synthetic`` mixture)."""
    root = tmp_path_factory.mktemp("train_data")
    from datagen.convert import run

    argv = [
        "--dataset",
        "synthetic",
        "--out",
        str(root / "synthetic"),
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
    ]
    assert run(argv) == 0
    return root
