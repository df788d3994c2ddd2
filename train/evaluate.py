"""Benchmark evaluation of an Any4D checkpoint: ``python -m train.evaluate --ckpt CKPT --benchmark NAME``.

The benchmarks (which converted dataset, which held-out sequences, frames, counted points, task and
metrics) live in ``manifests/benchmarks.yaml``, parsed here into typed dataclasses (unknown keys rejected).

For each selected sequence (a scene of the converted shards, read with ``datagen.format``; the video clips
of one camera), its first ``frames`` frames are cut into windows of ``--views`` consecutive frames of one clip; the reference view is
the window's first frame. The model batch is made by the loader's own code (``loaders.sample.fill_sample``
then ``loaders.expand.expand_batch``) with a deterministic centre crop, no colour jitter and the
conditioning chosen by ``--inputs`` (images: none; geometry: rays, depth along the ray, ref_from_view
poses; doppler; all), so rays, depth along the ray, points and ``ref_point_scale`` are the loader's.

Tasks:

* ``tracking3d`` / ``scene_flow``: the reference view's points moved to each view's time, predicted
  (``pts3d_after_motion``) vs GT (reference-frame points + ``Clip.scene_flow(ref, t)`` rotated into the
  reference camera), over the counted points (GT flow valid; ``dynamic``: mask bit 2 of the reference;
  ``tracks``: the reference-grid pixels of the dataset's tracks known at that view's time, the queries of
  a sparse-tracking benchmark; ``dynamic_tracks``: both);
  EPE, APD, inlier ratio (``train.metrics``), with median scale alignment per window when the benchmark
  (or ``--align-scale``) says the prediction is not metric; ``tracking3d`` also tapnet's depth-adaptive
  APD (``apd_tapvid3d``, each view's camera frame); 3D-AJ and OA are not reported (no predicted visibility).
* ``video_depth``: each view's planar depth, predicted (depth along the ray x ray z x metric scale) vs
  GT, aligned once per sequence (``train.metrics.video_depth_metrics``), AbsRel and delta < 1.25.

``--oracle`` uses the ground truth as the prediction (perfect scores: the harness end to end);
``--perturb-offset D`` (testing) adds (D, 0, 0) m to every predicted point (and D m to predicted depth).
Outputs: ``OUT/results.json`` and ``OUT/results.md`` (one table per benchmark, one row per checkpoint;
rows of other checkpoints already in results.md are kept).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
import sys
import time
import warnings
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from datagen.format.reader import iter_clips
from datagen.view_predictions import PredictionRecorder
from loaders.sensors import SUITES as SENSOR_SUITES
from loaders.sensors import SensorInputError
from train import metrics as M

MANIFEST = Path(__file__).resolve().parent.parent / "manifests" / "benchmarks.yaml"
TASKS = ("tracking3d", "scene_flow", "video_depth")
RULES = ("all", "list", "uniform", "motion")
POINTS = ("all", "dynamic", "tracks", "dynamic_tracks")
INPUTS = {"images": (), "geometry": ("ray_dirs", "depth_along_ray", "cam_quats", "cam_trans"),
          "doppler": ("doppler",), "all": ("ray_dirs", "depth_along_ray", "cam_quats", "cam_trans", "doppler")}
POINT_METRICS = ("epe", "apd", "inliers")
TRACK_METRICS = (*POINT_METRICS, "apd_tapvid3d")
#: TAPVid-3D metrics this harness does not report, and why (written to results.json for tracking3d).
NOT_REPORTED = {"aj_tapvid3d": "3D-AJ needs a predicted visibility (occlusion) per point; the Any4D model predicts none",
                "oa_tapvid3d": "OA (occlusion accuracy) needs a predicted visibility (occlusion) per point; the Any4D "
                               "model predicts none"}
DEPTH_METRICS = ("abs_rel", "delta_1.25")
DEPTH_ALIGN = ("scale&shift", "scale", "scale_lstsq", "median", "metric")


class ManifestError(ValueError):
    """An invalid benchmark manifest."""


class MissingDataError(FileNotFoundError):
    """A benchmark's converted dataset folder is missing (exit code 2)."""


class NoWindowError(ValueError):
    """A sequence has no window of --views frames within one clip (exit code 2)."""


class NoSequenceError(ValueError):
    """A benchmark's rule selects no sequence of its dataset (exit code 2)."""


# ----------------------------------------------------------------------------------------------
# manifest


def _fields(cls, d: Any, where: str) -> dict:
    if not isinstance(d, dict):
        raise ManifestError(f"{where}: expected a mapping, got {type(d).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise ManifestError(f"{where}: unknown key(s) {unknown}; allowed: {sorted(names)}")
    return dict(d)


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
        allowed = {"video_depth": DEPTH_METRICS, "tracking3d": TRACK_METRICS}.get(self.task, POINT_METRICS)
        bad = [m for m in self.metrics if m not in allowed]
        if bad:
            raise ManifestError(f"{w}: metrics {bad} not available for task {self.task!r} (allowed {allowed})")
        if len(self.resolution) != 2 or any(not isinstance(x, int) or x <= 0 or x % 14 for x in self.resolution):
            raise ManifestError(f"{w}: resolution must be [W, H], positive multiples of 14, got {list(self.resolution)}")
        for k in ("metric", "verified"):
            if not isinstance(getattr(self, k), bool):
                raise ManifestError(f"{w}: {k} must be true or false")
        if self.camera is not None and (not isinstance(self.camera, (str, int)) or isinstance(self.camera, bool)):
            raise ManifestError(f"{w}: camera must be a camera name / number or null, got {self.camera!r}")

    @property
    def metric_names(self) -> tuple[str, ...]:
        return self.metrics or {"video_depth": DEPTH_METRICS, "tracking3d": TRACK_METRICS}.get(self.task, POINT_METRICS)


def parse_benchmarks(data: Any) -> dict[str, Benchmark]:
    """Typed benchmarks from the manifest's parsed YAML (unknown keys rejected)."""
    if not isinstance(data, dict) or set(data) != {"benchmarks"}:
        raise ManifestError(f"manifest: expected exactly the top-level key 'benchmarks', got "
                            f"{sorted(data) if isinstance(data, dict) else type(data).__name__}")
    out = {}
    for name, entry in (data["benchmarks"] or {}).items():
        d = _fields(Benchmark, entry, f"benchmark {name!r}")
        if "name" in d:
            raise ManifestError(f"benchmark {name!r}: unknown key(s) ['name']")
        seq = _fields(SequenceRule, d.pop("sequences", {}) or {}, f"benchmark {name!r}: sequences")
        if "names" in seq:
            seq["names"] = tuple(seq["names"])
        for k in ("metrics", "resolution"):
            if k in d:
                d[k] = tuple(d[k])
        try:
            out[name] = Benchmark(name=name, sequences=SequenceRule(**seq), **d)
        except TypeError as e:
            raise ManifestError(f"benchmark {name!r}: {e}") from e
    return out


def load_benchmarks(path: str | Path = MANIFEST) -> dict[str, Benchmark]:
    with open(path) as f:
        return parse_benchmarks(yaml.safe_load(f))


# ----------------------------------------------------------------------------------------------
# sequences


def conversion_hint(bench: Benchmark, data: Path) -> str:
    conv = bench.convert or f"--dataset {bench.dataset}"
    return f"python -m datagen.convert {conv} --root ... --out {data / bench.dataset}"


def dataset_scenes(folder: Path) -> dict[str, list[Path]]:
    """scene -> its shard paths, in index.json order."""
    index = json.loads((folder / "index.json").read_text())
    scenes: dict[str, list[Path]] = {}
    for s in index["shards"]:
        scenes.setdefault(s["scene"], []).append(folder / s["path"])
    return scenes


def scene_clips(shards: list[Path]) -> list:
    """Every clip of a sequence's shards, in order."""
    return [c for p in shards for c in iter_clips(p)]


def sequence_clips(clips: list, camera: str | int | None = None) -> list:
    """The clips of one sequence that the benchmark scores: ``clip_kind`` 'video' only (a 'multiview' clip,
    e.g. GCD Kubric-4D's cameras at one time, is not a video), of one camera: ``camera``, or (None) the
    camera of the first video clip, so a stereo / multi-camera sequence (Dynamic Replica left/right,
    VKITTI2 Camera_0/1, GCD's 16 views) is scored on one video, not on its cameras one after the other."""
    video = [c for c in clips if c.meta(0).get("clip_kind", "video") == "video"]
    if not video:
        return []
    cam = video[0].meta(0).get("camera") if camera is None else camera
    return [c for c in video if str(c.meta(0).get("camera")) == str(cam)]


def scene_motion(shards: list[Path]) -> float:
    """Largest |allocentric scene flow| (the first video clip, the one whose camera is scored, first to last
    frame) at valid pixels; the shards are read only up to that clip."""
    c = next((c for p in shards for c in iter_clips(p) if c.meta(0).get("clip_kind", "video") == "video"), None)
    if c is None or len(c) < 2:
        return 0.0
    flow, valid = c.scene_flow(0, len(c) - 1)
    return float(np.linalg.norm(flow[valid], axis=-1).max()) if valid.any() else 0.0


def scene_index(name: str) -> int | None:
    """The last run of digits in a scene name as an int ('data-scn02900' -> 2900), None without digits."""
    m = re.findall(r"\d+", name)
    return int(m[-1]) if m else None


def selection(bench: Benchmark, scenes: dict[str, list[Path]]) -> tuple[list[str], dict]:
    """(held-out sequences of ``bench`` among ``scenes`` by the manifest's rule (reproducible), a record of
    the selection for results.json). A ``uniform`` / ``motion`` rule asking for more sequences than the
    dataset has (after ``prefix`` / ``min_index`` / ``min_motion``) takes all of them, warns and records
    the shortfall (``shortfall: true``); no sequence at all raises :class:`NoSequenceError`."""
    r = bench.sequences
    names = sorted(n for n in scenes if n.startswith(r.prefix))
    if r.min_index is not None:
        names = [n for n in names if (scene_index(n) is not None and scene_index(n) >= r.min_index)]
    info: dict[str, Any] = {"rule": r.rule, "scenes_in_dataset": len(scenes)}
    if r.rule == "list":
        missing = [n for n in r.names if n not in scenes]
        if missing:
            raise ManifestError(f"benchmark {bench.name!r}: sequences not in the dataset: {missing}")
        names = list(r.names)
    if r.rule == "motion":
        names = [n for n in names if scene_motion(scenes[n]) > r.min_motion]
    info["candidates"] = len(names)
    if r.rule in ("uniform", "motion") and r.count is not None:
        info["requested"] = r.count
        if r.count < len(names):
            pick = np.random.default_rng(r.seed).choice(len(names), size=r.count, replace=False)
            names = [names[i] for i in sorted(pick)]
        elif r.count > len(names):
            info["shortfall"] = True
            msg = (f"benchmark {bench.name!r}: rule {r.rule!r} asks for {r.count} sequences, the dataset has "
                   f"{len(names)} eligible; all {len(names)} are used (not the benchmark's selection)")
            info["warning"] = msg
            warnings.warn(msg, RuntimeWarning, stacklevel=2)
    info["selected"] = len(names)
    if not names:
        raise NoSequenceError(f"benchmark {bench.name!r}: the rule {dataclasses.asdict(r)} selects no sequence among "
                              f"the {len(scenes)} scenes of the dataset (e.g. {sorted(scenes)[:3]})")
    return names, info


def windows(clips: list, frames: int | None, views: int) -> list[tuple[Any, list[int]]]:
    """(clip, frame indices) windows of ``views`` consecutive frames of one clip over the first ``frames``
    frames of the sequence (clips in order)."""
    out, seen = [], 0
    for c in clips:
        n = len(c) if frames is None else min(len(c), frames - seen)
        if n <= 0:
            break
        for s in range(0, n - views + 1, views):
            out.append((c, list(range(s, s + views))))
        seen += n
    return out


# ----------------------------------------------------------------------------------------------
# batch (the loader's code)


def track_mask(track_pix: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """(V, H, W) bool: the reference-grid pixels holding a track known at view v's time, from the packed
    ``track_pix`` (V, T) flat indices (-1 padding): the query points of a sparse-tracking benchmark."""
    V, H, W = shape
    m = np.zeros((V, H * W), bool)
    for v in range(V):
        p = track_pix[v]
        m[v, p[p >= 0]] = True
    return m.reshape(V, H, W)


def make_batch(clip, frames: list[int], bench: Benchmark, inputs: str, sensors: str | None = None,
               sensors_fps: float | None = None):
    """(contract batch of one sample, crop boxes) for the window ``frames`` of ``clip``; ``sensors``: a
    ``loaders.sensors.SUITES`` name whose simulated sensors replace the exact inputs (seeded by the clip
    and the window's first frame, so every run draws the same noise)."""
    from loaders.batch import BatchBuffers
    from loaders.config import AugmentConfig, ConditioningConfig, DatasetConfig, LoaderConfig, ResolutionConfig
    from loaders.expand import expand_batch
    from loaders.sample import fill_sample
    from loaders.views import TupleSource, ViewTuple

    from loaders.sensors import SUITES

    W, H = bench.resolution
    keep = {f"keep_{m}": float(m in INPUTS[inputs]) for m in INPUTS["all"]}
    suite = None if sensors is None else SUITES[sensors]
    if suite is not None and suite.pose is not None and sensors_fps is not None:
        suite = dataclasses.replace(suite, pose=dataclasses.replace(suite.pose, fallback_fps=sensors_fps))
    ds = DatasetConfig(name=bench.dataset.replace(".", "_"), path=bench.dataset, weight=1.0, sensors=suite)
    window_seed = zlib.crc32(f"{clip.dataset}/{clip.scene}/{clip.clip_id}/{frames[0]}".encode())
    cfg = LoaderConfig(datasets=(ds,), batches_per_epoch=1,
                       resolution=ResolutionConfig(sizes=((W, H),), crop_scale=(1.0, 1.0), random_position=False,
                                                   rgb_interpolation="auto"),
                       augment=AugmentConfig(probability=0.0),
                       conditioning=ConditioningConfig(any_probability=1.0, **keep))
    buf = BatchBuffers(1, len(frames), H, W)
    boxes = fill_sample(buf, 0, ViewTuple(clip, frames, 0, 0), TupleSource.of_clip(clip, cfg.views), ds, cfg,
                        (0, 0, 0, 0, window_seed, 0, 0))
    packed = buf.to_torch()
    batch = expand_batch(packed)
    # the grid's intrinsics and GT ref_from_view poses (float64), for the TAPVid-3D camera-frame metric
    batch["eval_K_pix"] = packed["K_pix"].double().clone()
    batch["eval_ref_from_view"] = packed["ref_from_view"].double().clone()
    # the reference-grid pixels of the tracks known at each view's time (V, T; -1 padding), for points: tracks
    batch["eval_track_pix"] = packed["track_pix"][0].clone()
    return batch, [b for b, _ in boxes]


def gt_after_motion(clip, frames: list[int], batch: dict, box) -> tuple[np.ndarray, np.ndarray]:
    """GT reference points moved to each view's time (V, H, W, 3) in the reference camera, and where the
    GT flow is known (V, H, W): ``gt_pts3d`` of view 0 + R_ref_from_world ``Clip.scene_flow(ref, t)``."""
    from loaders.crop import nearest_indices

    rows, cols = nearest_indices(box)
    ref = frames[0]
    R = np.linalg.inv(clip.meta(ref)["cam2world"])[:3, :3]
    pts = batch["gt_pts3d"][0, 0].permute(1, 2, 0).double().numpy()
    geo = batch["gt_valid"][0, 0].numpy()
    out, ok = [], []
    for t in frames:
        flow, valid = clip.scene_flow(ref, t)
        flow, valid = flow[rows[:, None], cols[None, :]], valid[rows[:, None], cols[None, :]]
        out.append(pts + flow @ R.T)
        ok.append(valid & geo)
    return np.stack(out), np.stack(ok)


def loader_after_motion(batch: dict) -> tuple[np.ndarray, np.ndarray]:
    """The same target from the loader's own flow (``loaders.expand``: (M - I) X for the batch grid's points
    X = ``gt_pts3d``, track splats), ``gt_pts3d`` of view 0 + ``gt_scene_flow``, valid where
    ``gt_flow_valid`` and ``gt_valid``. Equal to :func:`gt_after_motion` when the batch grid is the native
    one (tested); on a resized grid it keeps each point and its motion consistent (``Clip.scene_flow`` is
    the flow of the nearest native pixel's point, not of the grid point)."""
    pts = batch["gt_pts3d"][0, 0].permute(1, 2, 0).double().numpy()
    flow = batch["gt_scene_flow"][0].permute(0, 2, 3, 1).double().numpy()
    ok = batch["gt_flow_valid"][0].numpy() & batch["gt_valid"][0, 0].numpy()[None]
    return pts[None] + flow, ok


# ----------------------------------------------------------------------------------------------
# model


def load_checkpoint(ckpt: str, device: str):
    if ckpt in ("tiny-random", "tiny"):
        from model.any4d import build_model

        torch.manual_seed(0)
        return build_model("tiny").to(device).eval()
    from model.checkpoint import load_model

    return load_model(ckpt, device)


def _to(batch: dict, device: str) -> dict:
    return {k: v.to(device) if torch.is_tensor(v) else v for k, v in batch.items()}


# ----------------------------------------------------------------------------------------------
# evaluation


def _mean(values: list[float]) -> float:
    v = [x for x in values if x is not None and not math.isnan(x)]
    return float(np.mean(v)) if v else float("nan")


def point_scores(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray, metric: bool) -> dict:
    if not metric and mask.any():
        pred = pred * M.median_scale(pred, gt, mask)
    return {"epe": M.epe(pred, gt, mask), "apd": M.apd(pred, gt, mask),
            "inliers": M.inlier_ratio(pred, gt, mask), "points": int(mask.sum())}


def tapvid3d_apd(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray, ref_from_view: np.ndarray, K: np.ndarray,
                 image_hw: tuple[int, int], metric: bool) -> float:
    """tapnet's depth-adaptive APD (``train.metrics.tapvid3d_metrics``) of one window.

    ``pred``, ``gt`` (V, H, W, 3) reference-camera points at each view's time, ``mask`` (V, H, W) the counted
    points (view 0 already excluded), ``ref_from_view`` (V, 4, 4) GT poses, ``K`` (3, 3) the grid's
    intrinsics, ``image_hw`` the grid size. Both point sets are moved into each view's own camera (GT pose;
    TAPVid-3D tracks are camera-frame XYZ, and the threshold k z / sqrt(fx fy) uses the GT z there), the
    counted grid points are the tracks (T = V, N = H W, visible = ``mask``) and the intrinsics are rescaled
    to 256 px short side (``image_hw``). When the benchmark is not metric the prediction is scaled by
    tapnet's ``median`` rule (median |gt| / median |pred| over the counted points, ``median_scale``) in the
    reference camera, where it lives, before the metric GT poses move it (scaling it in each view's camera
    would scale the GT camera translation too); the metric is then called with ``scaling='none'``.
    NaN when nothing is counted."""
    if not mask.any():
        return float("nan")
    if not metric:
        pred = pred * M.median_scale(pred, gt, mask)
    V = pred.shape[0]
    view_from_ref = np.linalg.inv(ref_from_view)
    R, t = view_from_ref[:, :3, :3], view_from_ref[:, None, :3, 3]
    g, p = (np.einsum("vij,vnj->vni", R, x.reshape(V, -1, 3)) + t for x in (gt, pred))
    vis = mask.reshape(V, -1)
    keep = vis.any(axis=0)  # grid points counted in some view
    intr = np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2]])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        r = M.tapvid3d_metrics(p[:, keep], g[:, keep], vis[:, keep], vis[:, keep], intr,
                               scaling="none", image_hw=image_hw)
    return float(r["average_pts_within_thresh"])


def evaluate_sequence(model, bench: Benchmark, clips: list, args, timer: dict) -> dict:
    clips = sequence_clips(clips, bench.camera)
    wins = windows(clips, bench.frames, args.views)
    if not wins:
        raise NoWindowError(f"benchmark {bench.name!r}: no window of {args.views} views in the sequence "
                         f"(video clips of camera {bench.camera if bench.camera is not None else 'of the first clip'}: "
                         f"{[len(c) for c in clips]} frames); lower --views or convert with a longer --clip-length")
    per_window, depth_p, depth_g, depth_m = [], [], [], []
    metric = bench.metric if args.align_scale is None else not args.align_scale
    off = args.perturb_offset
    for clip, frames in wins:
        batch, boxes = make_batch(clip, frames, bench, args.inputs, args.sensors, args.sensors_fps)
        out = None
        if not args.oracle:
            t0 = time.perf_counter()
            with torch.no_grad():
                out = model(_to(batch, args.device))
            if args.device.startswith("cuda"):
                torch.cuda.synchronize()
            timer["seconds"] += time.perf_counter() - t0
            timer["frames"] += len(frames)
        if bench.task == "video_depth":
            g = (batch["gt_depth_along_ray"][0, :, 0] * batch["gt_ray_dirs"][0, :, 2]).double().numpy()
            if out is None:
                p = g.copy()
            else:
                p = (out["depth_along_ray"][0, :, 0] * out["ray_dirs"][0, :, 2]).double().cpu().numpy()
                p = p * float(out["metric_scale"][0, 0])
            depth_p.append(p + off)
            depth_g.append(g)
            depth_m.append(batch["gt_valid"][0].numpy())
            continue
        if args.gt_flow == "clip":
            gt, ok = gt_after_motion(clip, frames, batch, boxes[0])
        else:
            gt, ok = loader_after_motion(batch)
        pred = gt.copy() if out is None else out["pts3d_after_motion"][0].permute(0, 2, 3, 1).double().cpu().numpy()
        pred = pred + np.array([off, 0.0, 0.0])
        mask = ok.copy()
        if bench.points in ("dynamic", "dynamic_tracks"):
            mask &= batch["gt_dynamic"][0, 0].numpy()[None]
        if bench.points in ("tracks", "dynamic_tracks"):
            mask &= track_mask(batch["eval_track_pix"].numpy(), mask.shape)
        mask[0] = False if len(frames) > 1 else mask[0]  # the reference time itself has no motion to score
        scores = point_scores(pred, gt, mask, metric)
        if bench.task == "tracking3d":
            scores["apd_tapvid3d"] = tapvid3d_apd(pred, gt, mask, batch["eval_ref_from_view"][0].numpy(),
                                                  batch["eval_K_pix"][0, 0].numpy(), tuple(gt.shape[1:3]), metric)
        per_window.append(scores)
        if getattr(args, "viz_recorder", None) is not None:
            args.viz_recorder.log(bench.name, batch, out, gt, pred, mask)
    if bench.task == "video_depth":
        r = M.video_depth_metrics(np.concatenate(depth_p), np.concatenate(depth_g), np.concatenate(depth_m),
                                  align="metric" if (args.oracle and off == 0) else bench.depth_align,
                                  max_depth=bench.max_depth, post_clip_max=bench.post_clip_max)
        return {"abs_rel": r["abs_rel"], "delta_1.25": r["delta_1.25"], "scale": r["scale"], "shift": r["shift"],
                "valid_pixels": r["valid_pixels"], "windows": len(wins)}
    pts = [w["points"] for w in per_window]
    res = {k: (float(np.average([w[k] for w in per_window if w["points"]],
                                weights=[p for p in pts if p])) if sum(pts) else float("nan"))
           for k in (TRACK_METRICS if bench.task == "tracking3d" else POINT_METRICS)}
    return {**res, "points": int(sum(pts)), "windows": len(wins)}


def evaluate(bench: Benchmark, args, model) -> dict:
    from tqdm import tqdm

    data = Path(args.data)
    folder = data / bench.dataset
    if not (folder / "index.json").is_file():
        raise MissingDataError(f"benchmark {bench.name!r}: converted dataset folder {folder} (index.json) is missing; "
                               f"convert it first: {conversion_hint(bench, data)}")
    scenes = dataset_scenes(folder)
    names, picked = selection(bench, scenes)
    if picked.get("warning"):
        print(f"warning: {picked['warning']}", file=sys.stderr)
    if args.max_sequences is not None:
        names = names[: args.max_sequences]
        picked["max_sequences"] = args.max_sequences
    timer = {"seconds": 0.0, "frames": 0}
    per_seq = {}
    for name in tqdm(names, desc=bench.name, unit="seq", disable=args.no_progress):
        per_seq[name] = evaluate_sequence(model, bench, scene_clips(scenes[name]), args, timer)
    keys = bench.metric_names
    if bench.task == "video_depth":  # CUT3R: sequences weighted by their valid pixels
        w = [per_seq[n]["valid_pixels"] for n in names]
        mean = {k: (float(np.average([per_seq[n][k] for n in names], weights=w)) if sum(w) else float("nan"))
                for k in keys}
    else:
        mean = {k: _mean([per_seq[n][k] for n in names]) for k in keys}
    sec50 = timer["seconds"] / timer["frames"] * 50 if timer["frames"] else None
    extra = {"not_reported": dict(NOT_REPORTED)} if bench.task == "tracking3d" else {}
    return {"benchmark": bench.name, "task": bench.task, "dataset": bench.dataset, "verified": bench.verified,
            "sequences": names, "selection": picked, "per_sequence": per_seq, "mean": mean,
            "seconds_per_50_frames": sec50, **extra,
            "config": {**dataclasses.asdict(bench), "views": args.views, "inputs": args.inputs, "sensors": args.sensors,
                       "oracle": args.oracle, "perturb_offset": args.perturb_offset, "sensors_fps": args.sensors_fps,
                       "align_scale": args.align_scale, "gt_flow": args.gt_flow, "max_sequences": args.max_sequences,
                       "resolution_override": args.resolution}}


# ----------------------------------------------------------------------------------------------
# outputs


def _fmt(k: str, v) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if k in ("apd", "inliers", "delta_1.25", "apd_tapvid3d"):
        return f"{100 * v:.1f}"
    return f"{v:.4f}"


LABELS = {"epe": "EPE (m) ↓", "apd": "APD (%) ↑", "inliers": "Inliers (%) ↑",
          "apd_tapvid3d": "APD TAPVid-3D (%) ↑", "abs_rel": "AbsRel ↓",
          "delta_1.25": "δ<1.25 (%) ↑"}


def _read_md(path: Path) -> dict[str, tuple[str, dict[str, str]]]:
    """benchmark -> (header lines, {checkpoint: row}) of an existing results.md."""
    tables: dict[str, tuple[str, dict[str, str]]] = {}
    if not path.is_file():
        return tables
    cur = None
    for line in path.read_text().splitlines():
        if line.startswith("## "):
            cur = line[3:].strip()
            tables[cur] = ("", {})
        elif cur and line.startswith("|"):
            head, rows = tables[cur]
            if not head:
                tables[cur] = (line, rows)
            elif not set(line) <= set("|-: "):
                rows[line.split("|")[1].strip()] = line
    return tables


def run_label(args) -> str:
    """The name of a run in results.json and results.md: the checkpoint's file name (``oracle``), then
    ``+offsetD`` (``--perturb-offset``), ``@INPUTS`` unless the inputs are ``images`` and ``+sensors:SUITE``
    (``--sensors``), so the runs of an ablation sit side by side instead of replacing each other."""
    name = "oracle" if args.oracle else Path(args.ckpt).name
    if args.perturb_offset:
        name += f"+offset{args.perturb_offset:g}"
    if args.inputs != "images":
        name += f"@{args.inputs}"
    if args.sensors:
        name += f"+sensors:{args.sensors}"
    return name


def write_results(out: Path, ckpt_name: str, results: dict) -> None:
    out.mkdir(parents=True, exist_ok=True)
    jpath = out / "results.json"
    allres = json.loads(jpath.read_text()) if jpath.is_file() else {}
    allres.setdefault(ckpt_name, {}).update(results)
    jpath.write_text(json.dumps({c: {"checkpoint": c, **({k: v for k, v in r.items() if k != "checkpoint"})}
                                 for c, r in allres.items()}, indent=1, default=float))
    mpath = out / "results.md"
    tables = _read_md(mpath)
    for name, r in results.items():
        keys = list(r["mean"])
        head = "| checkpoint | inputs | sensors | " + " | ".join(LABELS.get(k, k) for k in keys) + " | s / 50 frames |"
        row = (f"| {ckpt_name} | {r['config']['inputs']}{' (oracle)' if r['config']['oracle'] else ''} | "
               f"{r['config'].get('sensors') or 'exact'} | "
               + " | ".join(_fmt(k, r["mean"][k]) for k in keys) + " | "
               + (f"{r['seconds_per_50_frames']:.3f}" if r["seconds_per_50_frames"] is not None else "-") + " |")
        old_head, rows = tables.get(name, (head, {}))
        if old_head != head:
            rows = {}
        rows[ckpt_name] = row
        tables[name] = (head, rows)
    lines = ["# Any4D evaluation", ""]
    for name, (head, rows) in tables.items():
        ncol = head.count("|") - 1
        lines += [f"## {name}", "", head, "|" + "---|" * ncol, *rows.values(), ""]
    mpath.write_text("\n".join(lines))


# ----------------------------------------------------------------------------------------------
# command line


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m train.evaluate", description=__doc__.split("\n\n")[0])
    p.add_argument("--ckpt", required=True, help="safetensors checkpoint (model.checkpoint.load_model) or 'tiny-random'")
    p.add_argument("--benchmark", required=True, action="append",
                   help="benchmark name of the manifest (repeatable; 'paper' = the paper's, 'synthetic' = synthetic_*)")
    p.add_argument("--data", default="data", help="root of the converted datasets")
    p.add_argument("--inputs", default="images", choices=tuple(INPUTS))
    p.add_argument("--views", type=int, default=4, help="frames per window (the first is the reference)")
    p.add_argument("--resolution", type=int, nargs=2, metavar=("W", "H"), default=None,
                   help="model input size for every benchmark (multiples of 14), instead of the manifest's")
    p.add_argument("--out", default="out/eval")
    p.add_argument("--oracle", action="store_true", help="use the ground truth as the prediction")
    p.add_argument("--sensors", default=None, choices=sorted(SENSOR_SUITES),
                   help="simulated sensors (loaders.sensors.SUITES) replace the exact inputs given by --inputs")
    p.add_argument("--sensors-fps", type=float, default=None,
                   help="frame rate for the pose drift of --sensors where frames have no timestamp")
    p.add_argument("--max-sequences", type=int, default=None)
    p.add_argument("--manifest", default=str(MANIFEST))
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    p.add_argument("--align-scale", dest="align_scale", action="store_true", default=None,
                   help="median-scale-align predicted points (override the manifest's metric flag)")
    p.add_argument("--no-align-scale", dest="align_scale", action="store_false")
    p.add_argument("--perturb-offset", type=float, default=0.0,
                   help="testing: add (D, 0, 0) m to every predicted point and D m to predicted depth")
    p.add_argument("--gt-flow", default="loader", choices=("loader", "clip"),
                   help="GT motion: the loader's flow on the batch grid (default) or Clip.scene_flow at the "
                        "nearest native pixel (identical at native resolution)")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--viz", type=int, default=0, metavar="N",
                   help="write predictions next to ground truth for the first N windows to OUT/predictions.rrd "
                        "(rerun; the optional extra viz)")
    return p


def run(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.views < 1:
        print("error: --views must be >= 1", file=sys.stderr)
        return 2
    try:
        benches = load_benchmarks(args.manifest)
    except ManifestError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    names: list[str] = []
    for b in args.benchmark:
        if b == "synthetic":
            names += [n for n in benches if n.startswith("synthetic_")]
        elif b == "paper":
            names += [n for n in benches if not n.startswith("synthetic_")]
        elif b in benches:
            names.append(b)
        else:
            print(f"error: unknown benchmark {b!r}; known: {sorted(benches)}", file=sys.stderr)
            return 2
    if args.resolution is not None:
        if any(x <= 0 or x % 14 for x in args.resolution):
            print(f"error: --resolution must be two positive multiples of 14, got {args.resolution}", file=sys.stderr)
            return 2
        benches = {n: dataclasses.replace(b, resolution=tuple(args.resolution)) for n, b in benches.items()}
    for n in names:  # every folder first: a missing one fails before any model time is spent
        folder = Path(args.data) / benches[n].dataset
        if not (folder / "index.json").is_file():
            print(f"error: benchmark {n!r}: converted dataset folder {folder} (index.json) is missing; convert it "
                  f"first: {conversion_hint(benches[n], Path(args.data))}", file=sys.stderr)
            return 2
    model = None if args.oracle else load_checkpoint(args.ckpt, args.device)
    try:
        args.viz_recorder = PredictionRecorder(Path(args.out) / "predictions.rrd", args.viz) if args.viz > 0 else None
    except ImportError as e:
        print(f"error: --viz: {e}", file=sys.stderr)
        return 2
    ckpt_name = run_label(args)
    results = {}
    try:
        for n in names:
            results[n] = {**evaluate(benches[n], args, model), "checkpoint": ckpt_name}
    except (MissingDataError, NoWindowError, NoSequenceError, ManifestError, SensorInputError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    write_results(Path(args.out), ckpt_name, results)
    for n, r in results.items():
        print(f"{n}: " + ", ".join(f"{k}={_fmt(k, v)}" for k, v in r["mean"].items()))
    return 0


def main() -> None:
    sys.exit(run())


if __name__ == "__main__":
    main()
