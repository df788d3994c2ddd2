"""From per-frame check values to flags: robust thresholds per scene, with floors.

A check's threshold in a scene is ``max(floor, median + k * 1.4826 * MAD)`` of that check's values over
the scene's frames (1.4826 MAD estimates the standard deviation of normal noise), so a dataset's own
noise (quantised depth, float16 poses, COLMAP depth) raises it and a clean synthetic scene, whose values
are all near 0, is held to the floor. Fixed checks (principal point, focal length) use their bounds
alone. ``pose_jump_*`` flag only a frame whose value is the largest of its clip neighbourhood (t - 1, t,
t + 1): a camera moved off a smooth path raises the second difference at t by the offset and at t +- 1
by half of it. The floors and their justification from the clean fixtures are in docs/audit.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .checks import CHECKS, ClipResiduals

MAD_TO_SIGMA = 1.4826


@dataclass(frozen=True)
class Rule:
    """How one check's values become flags."""

    floor: float
    """Robust rules: the threshold is never below this. Fixed rules: the upper bound."""
    k: float = 6.0
    """Robust rules: MADs (scaled to sigma) above the scene median."""
    robust: bool = True
    """False: a fixed bound (``floor``, and ``low`` below which a value is flagged too)."""
    low: float | None = None
    """Fixed rules: the lower bound, if any."""
    peak: bool = False
    """Flag only a frame whose value is the largest among its clip neighbours."""


#: Units: reprojection, depth_scale, track_depth, flow_depth: |log ratio| of depths (0.01 ~ 1 %);
#: track_projection: pixels; flow_tracks: metres per metre of depth; flow_silhouette, dynamic_mask, dynamic_still: fractions;
#: principal_point: half-image sizes off the centre; focal: degrees of horizontal field of view;
#: pixel_aspect: |log(fy / fx)|; pose_jump_t: scene median camera steps; pose_jump_r: degrees.
RULES: dict[str, Rule] = {
    "reprojection": Rule(floor=0.01),
    "depth_scale": Rule(floor=0.02),
    "track_depth": Rule(floor=0.01),
    "track_projection": Rule(floor=0.25),
    "flow_depth": Rule(floor=0.004),
    "flow_silhouette": Rule(floor=0.35),
    "flow_tracks": Rule(floor=0.01),
    "dynamic_mask": Rule(floor=0.25),
    "dynamic_still": Rule(floor=0.25),
    "principal_point": Rule(floor=1.0, robust=False),
    "focal": Rule(floor=170.0, low=5.0, robust=False),
    "pixel_aspect": Rule(floor=float(np.log(2.0)), robust=False),
    "pose_jump_t": Rule(floor=0.5, peak=True),
    "pose_jump_r": Rule(floor=0.25, peak=True),
}
assert set(RULES) == set(CHECKS)


def robust_threshold(values: np.ndarray, rule: Rule) -> float:
    """The threshold of one check in one scene (NaN values ignored; the floor when none is finite)."""
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    if not rule.robust or len(v) == 0:
        return rule.floor
    med = float(np.median(v))
    mad = float(np.median(np.abs(v - med)))
    return max(rule.floor, med + rule.k * MAD_TO_SIGMA * mad)


def normalise_pose_jumps(clips: list[ClipResiduals]) -> None:
    """Express ``pose_jump_t`` in units of the scene's own median camera step (floored by 1e-3 of its
    median depth, so a camera at rest does not divide by zero), in place: a threshold in metres would not
    fit both a car at 10 m per frame and a handheld phone, or a reconstruction of unknown scale."""
    steps = np.concatenate([c.steps for c in clips]) if clips else np.zeros(0)
    dm = [c.depth_median for c in clips if np.isfinite(c.depth_median)]
    scale = max(float(np.median(steps)) if len(steps) else 0.0, 1e-3 * float(np.median(dm)) if dm else 0.0, 1e-12)
    for c in clips:
        c.values["pose_jump_t"] = c.values["pose_jump_t"] / scale


def _peaks(v: np.ndarray) -> np.ndarray:
    """(L,) bool: v[i] >= both clip neighbours (missing or NaN neighbours do not count)."""
    w = np.where(np.isfinite(v), v, -np.inf)
    left = np.concatenate([[-np.inf], w[:-1]])
    right = np.concatenate([w[1:], [-np.inf]])
    return (w >= left) & (w >= right)


def scene_flags(dataset: str, scene: str, clips: list[ClipResiduals]) -> tuple[list[dict], dict[str, float]]:
    """Flags (the audit.json entries) and the thresholds {check: value} of one scene's clips. Normalises
    ``pose_jump_t`` in place first (:func:`normalise_pose_jumps`)."""
    normalise_pose_jumps(clips)
    thresholds = {}
    flags = []
    for check in CHECKS:
        rule = RULES[check]
        allv = np.concatenate([c.values[check] for c in clips]) if clips else np.zeros(0)
        thr = robust_threshold(allv, rule)
        thresholds[check] = thr
        for c in clips:
            v = c.values[check]
            bad = np.isfinite(v) & (v > thr)
            if rule.low is not None:
                low = np.isfinite(v) & (v < rule.low)
                bad |= low
            bad |= np.isinf(v)
            if rule.peak:
                bad &= _peaks(v)
            for i in np.nonzero(bad)[0]:
                x = float(v[i])
                flags.append(
                    {
                        "scene": scene,
                        "key": c.keys[i],
                        "frame_index": int(c.frame_index[i]),
                        "check": check,
                        "value": x if np.isfinite(x) else str(x),
                        "threshold": rule.low if (rule.low is not None and x < rule.low) else thr,
                    }
                )
    return flags, thresholds


def check_statistics(values: dict[str, list[np.ndarray]], flags: list[dict]) -> dict[str, dict]:
    """audit.json ``per_check``: per check, frames with a value, frames flagged, the median, 95th
    percentile and maximum of the values, and the rule (floor, k, fixed)."""
    out = {}
    for check in CHECKS:
        v = np.concatenate(values.get(check) or [np.zeros(0)])
        v = v[np.isfinite(v)]
        r = RULES[check]
        out[check] = {
            "frames": int(len(v)),
            "flagged": sum(1 for f in flags if f["check"] == check),
            "median": float(np.median(v)) if len(v) else None,
            "p95": float(np.percentile(v, 95)) if len(v) else None,
            "max": float(v.max()) if len(v) else None,
            "floor": r.floor,
            "low": r.low,
            "k": r.k if r.robust else None,
            "robust": r.robust,
        }
    return out
