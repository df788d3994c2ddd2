"""Benchmark evaluation of an Any4D checkpoint: ``python -m train.evaluate --ckpt CKPT --benchmark NAME``.

The command line of the ``train.evaluation`` package (``train.evaluation.cli``); the package's public names
are re-exported here for existing callers (``from train import evaluate as ev; ev.selection(...)``).
Protocol, manifest, metrics and outputs: docs/evaluation.md.
"""

from __future__ import annotations

from train.evaluation import *  # noqa: F403 (the package's public names, listed in __all__)
from train.evaluation import __all__ as _package_all
from train.evaluation.cli import build_parser, main, run
from train.evaluation.model_loading import load_checkpoint
from train.evaluation.report import run_label, write_results

__all__ = list(_package_all) + ["build_parser", "load_checkpoint", "main", "run", "run_label", "write_results"]

if __name__ == "__main__":
    main()
