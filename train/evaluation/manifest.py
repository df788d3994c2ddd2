"""The benchmark manifest (``manifests/benchmarks.yaml``) as typed dataclasses; unknown keys are rejected.

Format and meaning of every key: the manifest's header and docs/evaluation.md ("Manifest").
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

import cfg

from .errors import ManifestError

MANIFEST = Path(__file__).resolve().parents[2] / "manifests" / "benchmarks.yaml"
TASKS = ("tracking3d", "scene_flow", "video_depth")
RULES = ("all", "list", "uniform", "motion")
#: counted points: all | dynamic (mask bit 2) | tracks (the dataset's track queries) | dynamic_tracks (both) |
#: moving_tracks (tracks whose GT allocentric motion in the window is non-zero, > STATIC_MOTION_M: the paper's
#: "filter out static points" for datasets without a dynamic mask, LSFOdyssey)
POINTS = ("all", "dynamic", "tracks", "dynamic_tracks", "moving_tracks")
#: metres of GT motion over a window below which a point counts as static (float32 noise of a point at rest)
STATIC_MOTION_M = 1e-6
#: --inputs name -> the conditioning modalities given to the model (``loaders.window.MODALITIES``)
INPUTS = {
    "images": (),
    "geometry": ("ray_dirs", "depth_along_ray", "cam_quats", "cam_trans"),
    "doppler": ("doppler",),
    "all": ("ray_dirs", "depth_along_ray", "cam_quats", "cam_trans", "doppler"),
}
POINT_METRICS = ("epe", "apd", "inliers")
TRACK_METRICS = (*POINT_METRICS, "apd_tapvid3d")
#: the paper's "Scene Flow" columns (EPE and tau of the flow vectors P_t - P_ref), computed for every motion
#: benchmark and kept per sequence; reported in the mean when a benchmark's ``metrics`` names them
FLOW_METRICS = ("flow_epe", "flow_inliers")
#: TAPVid-3D metrics this harness does not report, and why (written to results.json for tracking3d).
NOT_REPORTED = {
    "aj_tapvid3d": "3D-AJ needs a predicted visibility (occlusion) per point; the Any4D model predicts none",
    "oa_tapvid3d": "OA (occlusion accuracy) needs a predicted visibility (occlusion) per point; the Any4D "
    "model predicts none",
}
DEPTH_METRICS = ("abs_rel", "delta_1.25")
DEPTH_ALIGN = ("scale&shift", "scale", "scale_lstsq", "median", "metric")


def _mapping(d: Any, where: str) -> dict:
    if not isinstance(d, dict):
        raise ManifestError(f"{where}: expected a mapping, got {type(d).__name__}")
    return d


def _benchmark(name: str, entry: Any) -> "Benchmark":
    """One manifest entry as a Benchmark (:func:`cfg.from_dict`: unknown keys rejected with their path, lists to
    tuples; the values are checked by the dataclasses), every error a ManifestError."""
    where = f"benchmark {name!r}"
    d = dict(_mapping(entry, where))
    if "name" in d:
        raise ManifestError(f"{where}: unknown key(s) ['name']")
    d["sequences"] = _mapping(d.get("sequences") or {}, f"{where}: sequences")
    try:
        return cfg.from_dict(Benchmark, {**d, "name": name}, where, strict=False)
    except cfg.UnknownKeyError as e:
        raise ManifestError(f"{e.path}: unknown key(s) {e.unknown}; allowed: {e.known}") from None
    except TypeError as e:  # a missing field, or a value of the wrong kind
        raise ManifestError(f"{where}: {e}") from e


@dataclass(frozen=True)
class SequenceRule:
    """Which sequences (scenes) are held out."""

    rule: str = "all"
    names: tuple[str, ...] = ()
    count: int | None = None
    seed: int = 0
    min_motion: float = 0.0
    prefix: str = ""
    min_index: int | None = None

    def __post_init__(self):
        if self.rule not in RULES:
            raise ManifestError(f"sequences.rule: {self.rule!r} not in {RULES}")
        if self.rule == "list" and not self.names:
            raise ManifestError("sequences: rule 'list' needs names")
        if self.rule != "list" and self.names:
            raise ManifestError(f"sequences: names only with rule 'list', not {self.rule!r}")
        if self.rule == "uniform" and self.count is None:
            raise ManifestError("sequences: rule 'uniform' needs count")
        if self.count is not None and (not isinstance(self.count, int) or self.count < 1):
            raise ManifestError(f"sequences.count must be a positive int, got {self.count!r}")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool):
            raise ManifestError(f"sequences.seed must be an int, got {self.seed!r}")
        if not isinstance(self.min_motion, (int, float)) or self.min_motion < 0:
            raise ManifestError(f"sequences.min_motion must be >= 0, got {self.min_motion!r}")
        if self.min_index is not None and (not isinstance(self.min_index, int) or isinstance(self.min_index, bool)):
            raise ManifestError(f"sequences.min_index must be an int or null, got {self.min_index!r}")


@dataclass(frozen=True)
class Benchmark:
    name: str
    dataset: str
    task: str
    convert: str = ""
    sequences: SequenceRule = field(default_factory=SequenceRule)
    frames: int | None = None
    points: str = "all"
    metric: bool = True
    depth_align: str = "scale&shift"
    max_depth: float | None = None
    post_clip_max: float | None = None
    metrics: tuple[str, ...] = ()
    resolution: tuple[int, int] = (518, 392)
    camera: str | int | None = None
    verified: bool = False
    note: str = ""
    #: the protocol choices the paper's appendix ("Benchmarking Setup Details") leaves open, each with the rule
    #: we use instead (docs/evaluation.md "What is assumed"); empty where the paper fixes everything we use
    assumed: tuple[str, ...] = ()

    def __post_init__(self):
        w = f"benchmark {self.name!r}"
        if not isinstance(self.dataset, str) or not self.dataset:
            raise ManifestError(f"{w}: dataset must be a folder name")
        if self.task not in TASKS:
            raise ManifestError(f"{w}: task {self.task!r} not in {TASKS}")
        if self.frames is not None and (not isinstance(self.frames, int) or self.frames < 1):
            raise ManifestError(f"{w}: frames must be a positive int or null, got {self.frames!r}")
        if self.points not in POINTS:
            raise ManifestError(f"{w}: points {self.points!r} not in {POINTS}")
        if self.depth_align not in DEPTH_ALIGN:
            raise ManifestError(f"{w}: depth_align {self.depth_align!r} not in {DEPTH_ALIGN}")
        allowed = {"video_depth": DEPTH_METRICS, "tracking3d": TRACK_METRICS + FLOW_METRICS}.get(
            self.task, POINT_METRICS + FLOW_METRICS
        )
        bad = [m for m in self.metrics if m not in allowed]
        if bad:
            raise ManifestError(f"{w}: metrics {bad} not available for task {self.task!r} (allowed {allowed})")
        if len(self.resolution) != 2 or any(not isinstance(x, int) or x <= 0 or x % 14 for x in self.resolution):
            raise ManifestError(
                f"{w}: resolution must be [W, H], positive multiples of 14, got {list(self.resolution)}"
            )
        for k in ("metric", "verified"):
            if not isinstance(getattr(self, k), bool):
                raise ManifestError(f"{w}: {k} must be true or false")
        if any(not isinstance(a, str) or not a for a in self.assumed):
            raise ManifestError(f"{w}: assumed must be a list of non-empty strings")
        if self.camera is not None and (not isinstance(self.camera, (str, int)) or isinstance(self.camera, bool)):
            raise ManifestError(f"{w}: camera must be a camera name / number or null, got {self.camera!r}")

    @property
    def metric_names(self) -> tuple[str, ...]:
        return self.metrics or {"video_depth": DEPTH_METRICS, "tracking3d": TRACK_METRICS}.get(self.task, POINT_METRICS)


def parse_benchmarks(data: Any) -> dict[str, Benchmark]:
    """Typed benchmarks from the manifest's parsed YAML (unknown keys rejected)."""
    if not isinstance(data, dict) or set(data) != {"benchmarks"}:
        raise ManifestError(
            f"manifest: expected exactly the top-level key 'benchmarks', got "
            f"{sorted(data) if isinstance(data, dict) else type(data).__name__}"
        )
    return {name: _benchmark(name, entry) for name, entry in (data["benchmarks"] or {}).items()}


def load_benchmarks(path: str | Path = MANIFEST) -> dict[str, Benchmark]:
    with open(path) as f:
        return parse_benchmarks(yaml.safe_load(f))
