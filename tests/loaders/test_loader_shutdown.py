"""A 2-worker loader abandoned mid-epoch shuts its workers down cleanly (issue 13, part 6).

The abort this guards against ("DataLoader worker (pid N) is killed by signal: Aborted", seen while
``test_exact_resume_with_two_workers`` dropped its first loader): a spawned worker finalized its
interpreter while its result queue's feeder thread was still moving a batch's tensors into shared memory
or freeing them, with the GIL released in torch's C++ code; re-taking the GIL during finalization ends the
daemon thread with ``pthread_exit``, whose unwinding through that C++ frame calls ``std::terminate``
(SIGABRT). Fixed in ``loaders.pipeline._join_queue_feeders`` (workers wait for their feeder at exit).

The race is short with the fixture's tiny batches, so each batch here also carries a ballast tensor
outside shared memory (in ``_progress``, which the Loader drops): the feeder then spends tens of
milliseconds on every batch, and a worker shut down right after its last ``put`` is almost always
finalizing while its feeder is still at work. Without the fix nearly every cycle aborts a worker (seen:
1-2 of 2 workers per cycle); a cycle spawns two workers (a few seconds of imports each), so the cycles
run until ``CYCLES`` or ``BUDGET_S`` (at least ``MIN_CYCLES``), whichever comes first.
"""

from __future__ import annotations

import gc
import multiprocessing
import os
import time

import pytest
import torch
from loader_testlib import small_config

from loaders import Loader, build_loader
from loaders.pipeline import MixtureDataset

CYCLES = int(os.environ.get("ANY4D_SHUTDOWN_CYCLES", "20"))
BUDGET_S = float(os.environ.get("ANY4D_SHUTDOWN_BUDGET_S", "12"))
MIN_CYCLES = 3
BALLAST_BYTES = 64 << 20


class BallastDataset(MixtureDataset):
    """The loader's dataset, each batch also carrying a fresh (not shared) float32 tensor of BALLAST_BYTES
    in ``_progress``. Imported by the spawned workers from this module."""

    def __iter__(self):
        for batch in super().__iter__():
            batch["_progress"]["ballast"] = torch.ones(BALLAST_BYTES // 4)
            yield batch


def ballast_loader(cfg) -> Loader:
    loader = build_loader(cfg)

    def dataset() -> MixtureDataset:  # the loader's own dataset (whatever its fields), as a BallastDataset
        ds = object.__new__(BallastDataset)
        ds.__dict__.update(Loader.dataset(loader).__dict__)
        return ds

    loader.dataset = dataset
    return loader


def abandon(loader: Loader, n_batches: int) -> list[int | None]:
    """Take ``n_batches`` from a fresh iterator of ``loader``, drop the iterator (the DataLoader shuts its
    workers down), and return the workers' exit codes (None: still running after 30 s)."""
    before = set(multiprocessing.active_children())
    it = iter(loader)
    for _ in range(n_batches):
        next(it)
    workers = [p for p in multiprocessing.active_children() if p not in before]
    it.close()
    del it
    gc.collect()
    for w in workers:
        w.join(30)
    assert len(workers) == 2, f"expected 2 DataLoader workers, found {workers}"
    return [w.exitcode for w in workers]


@pytest.mark.filterwarnings("error::pytest.PytestUnraisableExceptionWarning")
def test_abandoned_two_worker_loader_workers_exit_cleanly(data_root):
    cfg = small_config(data_root, num_workers=2, batches_per_epoch=8)
    assert cfg.worker_start_method == "spawn"  # the default, the one whose workers finalize (forkserver's _exit)
    t0, results = time.monotonic(), []
    for cycle in range(CYCLES):
        if cycle >= MIN_CYCLES and time.monotonic() - t0 > BUDGET_S:
            break
        codes = abandon(ballast_loader(cfg), 1 + cycle % 3)
        results.append(codes)
        assert codes == [0, 0], (
            f"cycle {cycle}: worker exit codes {codes} (negative: killed by that signal, "
            f"-6 = SIGABRT); all cycles so far: {results}"
        )
    assert len(results) >= MIN_CYCLES
    print(f"{len(results)} abandon cycles in {time.monotonic() - t0:.1f} s, worker exit codes {results}")
