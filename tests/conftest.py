"""Suite-wide settings. Under pytest-xdist (``scripts/test.sh`` runs one worker per core) each worker and the
processes it starts use one intra-op thread: two workers with two threads each on two cores spend their
time waiting on each other's spinning OpenMP threads."""

from __future__ import annotations

import os

import pytest

if os.environ.get("PYTEST_XDIST_WORKER"):
    os.environ["OMP_NUM_THREADS"] = "1"  # subprocesses (CLIs, spawned loader workers, torchrun ranks)
    import torch

    torch.set_num_threads(1)


@pytest.hookimpl(tryfirst=True)  # before the -m selection
def pytest_collection_modifyitems(config, items):
    """Everything under tests/faults carries the ``faults`` mark (its own tier, see pyproject.toml)."""
    faults = os.path.join(os.path.dirname(__file__), "faults") + os.sep
    for item in items:
        if str(item.path).startswith(faults):
            item.add_marker(pytest.mark.faults)
