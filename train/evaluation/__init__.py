"""Benchmark evaluation of Any4D checkpoints (``python -m train.evaluate``), one module per purpose:

* ``manifest``: ``manifests/benchmarks.yaml`` as typed dataclasses (``Benchmark``, ``SequenceRule``);
* ``selection``: the held-out sequences of a converted dataset, one camera's video clips, windows;
* ``batches``: a window's batch from the loader's public ``loaders.window.window_batch`` and its GT motion;
* ``scoring``: the metrics of one window (``train.metrics``);
* ``runner``: one benchmark: sequences -> windows -> forward -> scores -> means (``EvalOptions`` in);
* ``report``: results.json / results.md;
* ``cli``: the command line (flags parsed in one place).

Protocol, metrics and sources: docs/evaluation.md.
"""

from .batches import gt_after_motion, loader_after_motion, make_batch, track_mask
from .errors import ManifestError, MissingDataError, NoSequenceError, NoWindowError
from .manifest import (
    DEPTH_ALIGN,
    DEPTH_METRICS,
    FLOW_METRICS,
    INPUTS,
    MANIFEST,
    NOT_REPORTED,
    POINT_METRICS,
    POINTS,
    RULES,
    TASKS,
    TRACK_METRICS,
    Benchmark,
    SequenceRule,
    load_benchmarks,
    parse_benchmarks,
)
from .options import EvalOptions
from .runner import evaluate, evaluate_sequence
from .scoring import point_scores, tapvid3d_apd
from .selection import (
    conversion_hint,
    dataset_scenes,
    scene_clips,
    scene_index,
    scene_motion,
    selection,
    sequence_clips,
    windows,
)

__all__ = [
    "DEPTH_ALIGN",
    "DEPTH_METRICS",
    "FLOW_METRICS",
    "INPUTS",
    "MANIFEST",
    "NOT_REPORTED",
    "POINTS",
    "POINT_METRICS",
    "RULES",
    "TASKS",
    "TRACK_METRICS",
    "Benchmark",
    "EvalOptions",
    "ManifestError",
    "MissingDataError",
    "NoSequenceError",
    "NoWindowError",
    "SequenceRule",
    "conversion_hint",
    "dataset_scenes",
    "evaluate",
    "evaluate_sequence",
    "gt_after_motion",
    "load_benchmarks",
    "loader_after_motion",
    "make_batch",
    "parse_benchmarks",
    "point_scores",
    "scene_clips",
    "scene_index",
    "scene_motion",
    "selection",
    "sequence_clips",
    "tapvid3d_apd",
    "track_mask",
    "windows",
]
