"""The Any4D paper's published numbers (``manifests/paper_reference.yaml``) as typed, read-only records.

One :class:`PaperReference` per (paper table, benchmark): the rows of that table for that benchmark, by
row name ("Any4D" = the paper's model, the others baselines in main tables, Any4D variants in ablations),
each ``{metric: value}`` in the paper's units (EPE in metres, APD / inliers / delta in percent, runtime in
seconds). :class:`Metric` says which paper column a metric is, whether higher or lower is better, and which
of our ``results.json`` metrics it corresponds to (``ours``; ``ours * scale`` is in the paper's units).

    ref = load_reference("drivetrack")            # main table of that benchmark (tab:3d_tracking)
    ref.any4d["points_epe"]                       # 3.89
    best_baseline(ref, "points_epe")              # ("SpatialTrackerV2", 5.45)
    compare(ref, results["drivetrack"])           # ours (x scale) beside Any4D and the best baseline, per metric
    load_reference("lsfodyssey", table="multi_modal").rows["Images + Geometry"]

The manifest is tested against the tables parsed from the paper's .tex (tests/train/test_paper_reference.py).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from importlib import resources
from types import MappingProxyType
from typing import Mapping

import yaml

MANIFEST = "paper_reference.yaml"
DIRECTIONS = ("higher", "lower")
KINDS = ("main", "ablation")


class ReferenceError(ValueError):
    """The reference manifest is malformed, or a benchmark / table / metric is not in it."""


@dataclass(frozen=True)
class Metric:
    """One column kind of the paper's tables."""

    name: str
    column: str
    """The paper's header ("Dynamic Points / EPE": group / column)."""
    direction: str
    """'higher' or 'lower' is better (the header's arrow)."""
    unit: str
    ours: str | None
    """Our results.json metric of the same quantity (None: not computed by train.evaluate)."""
    scale: float = 1.0
    """ours * scale is in the paper's unit (fraction -> percent: 100)."""
    note: str = ""

    def __post_init__(self):
        if self.direction not in DIRECTIONS:
            raise ReferenceError(
                f"{MANIFEST}: metric {self.name!r}: direction must be one of {DIRECTIONS}, got {self.direction!r}"
            )
        if not (isinstance(self.scale, (int, float)) and self.scale > 0):
            raise ReferenceError(f"{MANIFEST}: metric {self.name!r}: scale must be > 0, got {self.scale!r}")

    def better(self, a: float, b: float) -> bool:
        """Whether value ``a`` is strictly better than ``b`` (paper units)."""
        return a > b if self.direction == "higher" else a < b


@dataclass(frozen=True)
class PaperReference:
    """The rows of one paper table for one benchmark."""

    benchmark: str
    """Our benchmark name (manifests/benchmarks.yaml), or a derived key (``video_depth_average``)."""
    paper_name: str
    table: str
    """Key of the table in the manifest (``3d_tracking``)."""
    label: str
    """The table's LaTeX label (``tab:3d_tracking``)."""
    kind: str
    """'main' (Any4D against baselines) or 'ablation' (Any4D variants)."""
    rows: Mapping[str, Mapping[str, float]]
    """Row name -> {metric: value}, in the paper's row order."""
    metrics: Mapping[str, Metric]
    """The metrics of these rows, in the paper's column order."""
    any4d_row: str = "Any4D"
    groups: Mapping[str, str] = field(default_factory=lambda: MappingProxyType({}))
    """Row name -> the paper's row group (video depth: 'a) Video Depth', ...); empty when ungrouped."""
    derived: str = ""
    """Non-empty when the benchmark is the paper's aggregate, not one of ours."""

    @property
    def methods(self) -> tuple[str, ...]:
        return tuple(self.rows)

    @property
    def any4d(self) -> Mapping[str, float] | None:
        """The paper's Any4D row (None in an ablation table, whose rows are all Any4D variants)."""
        return self.rows.get(self.any4d_row) if self.kind == "main" else None

    @property
    def baselines(self) -> tuple[str, ...]:
        """Rows other than Any4D in a main table (none in an ablation)."""
        return tuple(r for r in self.rows if r != self.any4d_row) if self.kind == "main" else ()

    def value(self, row: str, metric: str) -> float:
        if row not in self.rows:
            raise ReferenceError(f"{self.label} / {self.benchmark}: no row {row!r} (has {list(self.rows)})")
        if metric not in self.rows[row]:
            raise ReferenceError(
                f"{self.label} / {self.benchmark}: row {row!r} has no metric {metric!r} (has {list(self.rows[row])})"
            )
        return self.rows[row][metric]


def best_baseline(ref: PaperReference, metric: str) -> tuple[str, float] | None:
    """(row, value) of the best baseline of ``ref`` on ``metric`` by the metric's direction; the first in
    the paper's row order on a tie; None when no baseline reports it (ablation tables have none)."""
    if metric not in ref.metrics:
        raise ReferenceError(f"{ref.label} / {ref.benchmark}: no metric {metric!r} (has {list(ref.metrics)})")
    m, best = ref.metrics[metric], None
    for row in ref.baselines:
        v = ref.rows[row].get(metric)
        if v is not None and not math.isnan(v) and (best is None or m.better(v, best[1])):
            best = (row, v)
    return best


@dataclass(frozen=True)
class Comparison:
    """Our result on one metric beside the paper's, all in the paper's units (None: not available)."""

    metric: str
    ours: float | None
    """Our results.json value times the metric's scale (None when we do not compute it, or it is NaN)."""
    any4d: float | None
    """The paper's Any4D value (None in an ablation table)."""
    best: tuple[str, float] | None
    """(row, value) of the paper's best baseline, see :func:`best_baseline`."""

    @property
    def minus_any4d(self) -> float | None:
        """ours - Any4D (sign as the metric's own; better is the metric's direction)."""
        return None if self.ours is None or self.any4d is None else self.ours - self.any4d

    @property
    def minus_best(self) -> float | None:
        """ours - the best baseline."""
        return None if self.ours is None or self.best is None else self.ours - self.best[1]


def compare(ref: PaperReference, results: Mapping[str, float]) -> list[Comparison]:
    """One :class:`Comparison` per metric of ``ref`` (paper order): ``results`` is one benchmark's entry of our
    results.json ({our metric name: value}); a metric whose ``ours`` is None, absent or NaN has ours None."""
    out = []
    for name, m in ref.metrics.items():
        v = results.get(m.ours) if m.ours is not None else None
        ours = None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v) * m.scale
        a4 = ref.any4d.get(name) if ref.any4d is not None else None
        out.append(Comparison(name, ours, a4, best_baseline(ref, name)))
    return out


# ----------------------------------------------------------------------------------------------
# manifest


def _mapping(d, where: str) -> dict:
    if not isinstance(d, dict):
        raise ReferenceError(f"{MANIFEST}: {where}: expected a mapping, got {type(d).__name__}")
    return d


def _keys(d: dict, where: str, required: tuple[str, ...], optional: tuple[str, ...] = ()) -> None:
    missing = [k for k in required if k not in d]
    unknown = sorted(set(d) - set(required) - set(optional))
    if missing or unknown:
        raise ReferenceError(f"{MANIFEST}: {where}: missing keys {missing}, unknown keys {unknown}")


def _number(v, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ReferenceError(f"{MANIFEST}: {where}: expected a finite number, got {v!r}")
    return float(v)


def parse_reference(data) -> dict[tuple[str, str], PaperReference]:
    """{(table, benchmark): PaperReference} of a parsed manifest; malformed content raises ReferenceError."""
    d = _mapping(data, "top level")
    _keys(d, "top level", ("source", "metrics", "tables"))
    src = _mapping(d["source"], "source")
    any4d = src.get("any4d_row", "Any4D")
    metrics = {}
    for name, m in _mapping(d["metrics"], "metrics").items():
        m = _mapping(m, f"metrics.{name}")
        _keys(m, f"metrics.{name}", ("column", "direction", "unit", "ours"), ("scale", "note"))
        metrics[name] = Metric(name=name, **m)
    out = {}
    for tkey, t in _mapping(d["tables"], "tables").items():
        t = _mapping(t, f"tables.{tkey}")
        _keys(t, f"tables.{tkey}", ("label", "kind", "benchmarks"), ("rows_are", "note", "groups"))
        if t["kind"] not in KINDS:
            raise ReferenceError(f"{MANIFEST}: tables.{tkey}.kind must be one of {KINDS}, got {t['kind']!r}")
        groups = MappingProxyType(dict(_mapping(t.get("groups") or {}, f"tables.{tkey}.groups")))
        for bkey, b in _mapping(t["benchmarks"], f"tables.{tkey}.benchmarks").items():
            where = f"tables.{tkey}.benchmarks.{bkey}"
            b = _mapping(b, where)
            _keys(b, where, ("paper_name", "rows"), ("derived",))
            rows, used = {}, []
            for row, vals in _mapping(b["rows"], f"{where}.rows").items():
                vals = _mapping(vals, f"{where}.rows.{row}")
                for k in vals:
                    if k not in metrics:
                        raise ReferenceError(
                            f"{MANIFEST}: {where}.rows.{row}: unknown metric {k!r} (metrics: {list(metrics)})"
                        )
                    if k not in used:
                        used.append(k)
                rows[str(row)] = MappingProxyType({k: _number(v, f"{where}.rows.{row}.{k}") for k, v in vals.items()})
            if t["kind"] == "main" and any4d not in rows:
                raise ReferenceError(f"{MANIFEST}: {where}: a main table needs the row {any4d!r}")
            out[(tkey, bkey)] = PaperReference(
                benchmark=bkey,
                paper_name=str(b["paper_name"]),
                table=tkey,
                label=str(t["label"]),
                kind=t["kind"],
                rows=MappingProxyType(rows),
                metrics=MappingProxyType({k: metrics[k] for k in used}),
                any4d_row=any4d,
                groups=groups,
                derived=str(b.get("derived") or ""),
            )
    return out


@functools.lru_cache(maxsize=1)
def _package_references() -> dict[tuple[str, str], PaperReference]:
    return parse_reference(yaml.safe_load(resources.files("manifests").joinpath(MANIFEST).read_text()))


def load_all(path=None) -> dict[tuple[str, str], PaperReference]:
    """Every (table, benchmark) of the manifest (package data ``manifests/paper_reference.yaml``, parsed once
    per process, or the file ``path``, read each call). The records are immutable; the dict is a fresh copy."""
    if path is None:
        return dict(_package_references())
    with open(path) as f:
        return parse_reference(yaml.safe_load(f.read()))


def reference_benchmarks(path=None, refs: dict | None = None) -> tuple[str, ...]:
    """Benchmarks with a main-table reference, in the manifest's order (of ``refs`` when given)."""
    refs = load_all(path) if refs is None else refs
    return tuple(dict.fromkeys(b for (t, b), r in refs.items() if r.kind == "main"))


def load_reference(benchmark: str, table: str | None = None, path=None, refs: dict | None = None) -> PaperReference:
    """The paper's rows for ``benchmark``: from ``table`` (a manifest table key such as ``multi_modal``),
    else from the one main table that holds it. ``refs``: an already loaded :func:`load_all` (else the
    manifest, or ``path``, is read). ReferenceError names what exists when it is not there."""
    refs = load_all(path) if refs is None else refs
    if table is not None:
        if (table, benchmark) not in refs:
            have = sorted(t for t, b in refs if b == benchmark)
            raise ReferenceError(
                f"{MANIFEST}: table {table!r} has no benchmark {benchmark!r} (tables holding it: {have})"
            )
        return refs[(table, benchmark)]
    main = [r for (t, b), r in refs.items() if b == benchmark and r.kind == "main"]
    if not main:
        raise ReferenceError(
            f"{MANIFEST}: no main-table reference for benchmark {benchmark!r} "
            f"(have {list(reference_benchmarks(refs=refs))})"
        )
    if len(main) > 1:
        raise ReferenceError(
            f"{MANIFEST}: benchmark {benchmark!r} is in several main tables {[r.table for r in main]}: pass table="
        )
    return main[0]
