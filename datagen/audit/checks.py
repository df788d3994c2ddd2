"""Per-frame residuals of one clip's ground truth against itself (the checks of ``python -m datagen.audit``).

Every projection, unprojection and scene flow goes through :mod:`datagen.geometry`; the shards are read
with :mod:`datagen.format`'s reader. Nothing here knows which converter wrote the data. Each check gives
one value per frame (NaN where it cannot be computed), larger = worse; :mod:`datagen.audit.thresholds`
turns the values of a scene into flags.

Pair residuals are attributed to frames so that a wrong frame is told apart from its neighbours: each
frame is compared with its two partners (the previous and the next frame of a video clip, the next two /
previous two at a clip's ends, the two most covisible frames of a multi-view clip) and its value is the
smaller of its two pair residuals. A frame whose pose or depth is wrong disagrees with both partners;
its neighbours disagree with it but agree with their other partner, so only the wrong frame is large.

Checks (docs/audit.md gives the thresholds and their justification):

* ``reprojection``: static valid pixels of frame a (a grid subsample) unprojected with a's depth, K and
  pose, projected into partner b; residual = median |log(z_a->b / z_b)| where z_b is b's depth,
  bilinearly interpolated in inverse depth (exact on planes) at the sub-pixel landing point, used only
  where b's four neighbouring pixels are static, valid and within 5 % of each other (no depth edge).
* ``depth_scale``: the signed median of the same log ratio, oriented as "frame t's depth relative to its
  partner"; the frame value is the smaller magnitude of the two when both have the same sign (0 else).
* ``track_depth``: visible tracks' camera z (xyz through the pose) against the depth at their pixel
  (same interpolation, any valid pixel): median |log(z_track / z_depth)|.
* ``track_projection``: visible tracks' xyz projected through K and the pose against their stored uv:
  median distance, pixels.
* ``flow_depth``: pixels of rigid instances (inst.png id > 0 with a pose at t and t + 1) moved by the
  dense rigid scene flow and projected into frame t + 1, against its depth on the same instance: median
  |log ratio|, a pixel landing on another instance counting as a miss (1.0, the cap); per pair
  (t, t + 1), attributed to frames by the min-of-two-pairs rule.
* ``flow_silhouette``: the fraction of those moved pixels that land inside frame t + 1 but on another
  instance (or none): a wrong instance pose carries its pixels off the object's mask, while the depth
  on the part still hit changes little; attributed like ``flow_depth``.
* ``flow_tracks``: tracks visible at t and valid at t + 1 on a pixel whose instance (0 = static world)
  has a pose at both times: their displacement against the rigid scene flow at their own point, relative
  to their camera z; median; attributed like ``flow_depth``.
* ``dynamic_mask``: fraction of the pixels (and visible tracks) that move between t and its next frame
  (the previous at a clip's end) by more than 2 % of their depth but lack the dynamic mask bit.
* ``dynamic_still``: the reverse of ``dynamic_mask``: the fraction of frame t's points with the dynamic
  bit whose motion over the clip is known that never move: the largest displacement from t to any other
  frame of the clip is at most STILL_REL of their depth. Known motion: grid pixels on the static world
  (inst.png id 0, which never moves by the format's definition), grid pixels on a rigid instance with a
  pose at t and at another frame, and visible tracks valid at another frame. A frame whose dynamic mask
  covers still surfaces (a mask from another frame, a box mask, the static world marked) stands out.
* ``principal_point``: max(|cx - (W - 1)/2| / (W/2), |cy - (H - 1)/2| / (H/2)): above 1 = outside the image.
* ``focal``: horizontal field of view, degrees; ``pixel_aspect``: |log(fy / fx)|.
* ``pose_jump_t`` / ``pose_jump_r``: the camera centre's second difference (relative to the scene's median
  step, floored by 1e-3 of its median depth) and the rotation's (angle of R_{t+1} R_t^T (R_t R_{t-1}^T)^T,
  degrees) at the interior frames of video clips: a smooth trajectory has small ones, a frame moved off it
  has the largest of its neighbourhood.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import geometry
from ..format import MASK_DYNAMIC, MASK_VALID, Clip

#: Checks, in report order.
CHECKS = (
    "reprojection",
    "depth_scale",
    "track_depth",
    "track_projection",
    "flow_depth",
    "flow_silhouette",
    "flow_tracks",
    "dynamic_mask",
    "dynamic_still",
    "principal_point",
    "focal",
    "pixel_aspect",
    "pose_jump_t",
    "pose_jump_r",
)

#: Pixels sampled per frame for the dense checks (a regular grid): the median of n samples has a standard
#: error of about 1.25 sigma / sqrt(n), 3 % of the spread at 2048, while the cost grows with n.
SAMPLES_PER_FRAME = 2048
#: Sparse depth supports reprojection where it covers at least this fraction of the pixels: KITTI's
#: annotated depth covers about 15 %, depth at track points well under 5 % (the TAPVid-3D fixture: 3.9 %
#: at 64x48, less at higher resolutions), where a reprojected point lands on another point's pixel.
MIN_SPARSE_DENSITY = 0.05
#: Fewest points a pair or frame residual is computed from (NaN below).
MIN_POINTS = 30
#: Largest max/min ratio of the four depths an interpolated depth is taken from (no depth edge).
EDGE_RATIO = 1.05
#: ``flow_depth`` of a pair where most of the moved pixels land off their own instance (capped: JSON
#: holds no infinity, and any value this large is a gross error).
FLOW_MISS = 1.0
#: ``dynamic_mask``: a point clearly moves when its displacement to the next frame exceeds this fraction of
#: its depth (about 1 degree of visual angle sideways). Converters mark "dynamic" with their own motion
#: thresholds (DriveTrack: 5 cm of median track motion per frame), so a stricter test would flag slow
#: objects that are legitimately left unmarked.
MOVING_REL = 0.02
#: ``dynamic_still``: a point never moves when its largest displacement from frame t to any other frame of
#: the clip is at most this fraction of its depth (0.06 degrees of visual angle over the whole clip); a slow
#: object still moves more over a clip, and a still one stays far below it (float32 poses: ~1e-7; float16
#: tracks of a still point repeat the same rounded value).
STILL_REL = 1e-3


@dataclass
class _Frame:
    """What the checks need of one decoded frame."""

    key: str
    frame_index: int
    K: np.ndarray
    world_from_cam: np.ndarray
    H: int
    W: int
    instance_poses: dict
    sparse_depth: bool = False
    depth: np.ndarray | None = None
    mask: np.ndarray | None = None
    inst: np.ndarray | None = None
    tracks: dict | None = None
    # derived (``_prepare``, once per frame: a frame is a partner of up to four pairs)
    cam_from_world: np.ndarray | None = None  # the inverse of world_from_cam
    inv_static: "_LazyInverse | None" = None  # inverse depth on static valid pixels, 0 elsewhere
    inv_valid: "_LazyInverse | None" = None  # inverse depth on every valid pixel, 0 elsewhere
    grid_rc: tuple | None = None  # (rows, cols) of the sampled valid pixels (a regular grid)
    grid_X: np.ndarray | None = None  # (N, 3) their world points
    grid_static: np.ndarray | None = None  # (N,) bool: the sampled pixel is static
    grid_n: int = 0  # pixels of the grid (valid or not)
    sample_rc: tuple | None = None  # (rows, cols) of the sampled static pixels
    sample_X: np.ndarray | None = None  # (N, 3) their world points
    grid_z: np.ndarray | None = None  # (N,) float64 depth of the sampled valid pixels
    grid_k: np.ndarray | None = None  # (N,) int64 their instance id (0 without inst.png)
    grid_dyn: np.ndarray | None = None  # (N,) bool: their dynamic mask bit is set
    trk_cam: np.ndarray | None = None  # (T, 3) float64 every track's xyz in the camera frame
    trk_px: tuple | None = None  # (ok (T,), row (T,), col (T,)) the nearest pixel of every track's stored uv


@dataclass
class ClipResiduals:
    """Per-frame values of one clip: keys (L,), frame_index (L,), values {check: (L,) float64}, plus the
    camera steps and sampled depths the scene-level normalisation of ``pose_jump_t`` needs."""

    scene: str
    keys: list[str]
    frame_index: list[int]
    values: dict[str, np.ndarray]
    steps: np.ndarray = field(default_factory=lambda: np.zeros(0))
    depth_median: float = float("nan")


#: The process's cache of sampling grids (a few (K, H, W) entries): scenes of one dataset share their K.
_RAYS: dict = {}


def _grid(cache: dict, K: np.ndarray, H: int, W: int) -> tuple[np.ndarray, np.ndarray]:
    """The regular grid of about SAMPLES_PER_FRAME pixels the dense checks sample (every s-th row and
    column from s // 2): (flat pixel indices (G,) int64, their geometry.ray_directions with z = 1 (G, 3)),
    cached: K is usually constant over a scene."""
    k = (K.tobytes(), H, W)
    if k not in cache:
        if len(cache) >= 8:  # a dataset whose K varies per frame: keep the cache small
            cache.clear()
        s = max(1, int(np.sqrt(H * W / SAMPLES_PER_FRAME)))
        o = s // 2
        rows, cols = np.mgrid[o:H:s, o:W:s]
        lin = (rows * W + cols).ravel().astype(np.int64)
        cache[k] = (lin, geometry.ray_directions(K, H, W, normalize=False).reshape(-1, 3)[lin])
    return cache[k]


def _median(x: np.ndarray) -> float:
    """np.median of a non-empty 1-D array (the same value: the middle element, or the mean of the two
    middle ones; NaN if any is NaN), without np.median's generic machinery (a few microseconds per call,
    and the checks take a few per frame)."""
    n = len(x)
    h = n // 2
    p = np.partition(x, [h - 1, h, n - 1] if n > 1 else [0])
    if np.isnan(p[-1]):
        return float("nan")
    return float(p[h]) if n % 2 else float((p[h - 1] + p[h]) / 2.0)


def sample_inverse_depth(inv, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear interpolation of an inverse-depth image inv (H, W) (0 = unusable; an array, or anything
    with ``shape`` and ``inv.take(flat indices)``) at sub-pixel uv (N, 2) (OpenCV pixel centres). Returns
    (depth (N,) float64, NaN where not ok; ok (N,) bool): ok where uv is finite and inside, all four
    neighbours are usable and within EDGE_RATIO of each other. Inverse depth is linear in the pixel
    coordinates on a plane, so the interpolation is exact there."""
    H, W = inv.shape
    uv = np.asarray(uv, np.float64)
    u, v = uv[:, 0], uv[:, 1]
    ok = (u >= 0) & (v >= 0) & (u <= W - 1) & (v <= H - 1)  # False for NaN and +-inf too
    u, v = np.where(ok, u, 0.0), np.where(ok, v, 0.0)
    x0 = np.minimum(np.floor(u).astype(np.int64), max(W - 2, 0))
    y0 = np.minimum(np.floor(v).astype(np.int64), max(H - 2, 0))
    dx, dy = (1 if W > 1 else 0), (W if H > 1 else 0)  # x1 = min(x0 + 1, W - 1), y1 likewise
    lin = y0 * W + x0
    c = inv.take(np.concatenate([lin, lin + dx, lin + dy, lin + (dy + dx)])).reshape(4, -1)
    lo = c.min(axis=0)
    ok &= lo > 0
    ok &= c.max(axis=0) <= EDGE_RATIO * lo
    fx, fy = u - x0, v - y0
    val = (c[0] * (1 - fx) + c[1] * fx) * (1 - fy) + (c[2] * (1 - fx) + c[3] * fx) * fy
    depth = np.full(len(ok), np.nan)
    depth[ok] = 1.0 / val[ok]
    return depth, ok


def sample_depth(inv, uv: np.ndarray, sparse: bool) -> tuple[np.ndarray, np.ndarray]:
    """Depth of an inverse-depth image at uv (N, 2): interpolated (:func:`sample_inverse_depth`) for dense
    depth; for sparse depth (LiDAR, track points: interpolation would need four valid neighbours) the
    nearest pixel's (``geometry.nearest_pixels``), where it is usable."""
    if not sparse:
        return sample_inverse_depth(inv, uv)
    H, W = inv.shape
    ok, row, col = geometry.nearest_pixels(uv, None, H, W)
    val = np.where(ok, inv.take(np.maximum(row, 0) * W + np.maximum(col, 0)), 0.0)
    ok &= val > 0
    return np.where(ok, 1.0 / np.where(ok, val, 1.0), np.nan), ok


class _LazyInverse:
    """Inverse depth of a frame's usable pixels (valid; with ``static_only`` also not dynamic and instance
    0), 0 elsewhere, computed only at the pixels taken (``inv.take(flat indices)``): the checks read a few
    thousand pixels of each image, and full-image masks would cost more than decoding it."""

    def __init__(self, depth: np.ndarray, mask: np.ndarray, inst: np.ndarray | None, static_only: bool):
        self.depth, self.mask, self.inst, self.static_only = depth.ravel(), mask.ravel(), inst, static_only
        if inst is not None:
            self.inst = inst.ravel()
        self.shape = depth.shape

    def take(self, lin: np.ndarray) -> np.ndarray:
        d = self.depth.take(lin).astype(np.float64)
        m = self.mask.take(lin)
        if self.static_only:  # valid bit set, dynamic bit clear
            ok = (m & (MASK_VALID | MASK_DYNAMIC)) == MASK_VALID
            if self.inst is not None:
                ok &= self.inst.take(lin) == 0
        else:
            ok = (m & MASK_VALID) > 0
        ok &= d > 0
        return np.divide(1.0, d, out=np.zeros_like(d), where=ok)


def _prepare(f: _Frame, rays_cache: dict) -> None:
    """What every check and pair reads of frame f, computed once: its camera's inverse pose, its tracks in
    the camera and their nearest pixels, and the grid of sampled valid pixels (rows, cols, world points,
    depth, instance ids, dynamic bits)."""
    f.cam_from_world = geometry.invert_rigid(f.world_from_cam)
    if f.tracks is not None:
        t = f.tracks
        f.trk_cam = geometry.transform_points(f.cam_from_world, t["xyz"])
        f.trk_px = geometry.nearest_pixels(t["uv"].astype(np.float64), None, f.H, f.W)
    if f.depth is None:
        return
    f.inv_valid = _LazyInverse(f.depth, f.mask, f.inst, static_only=False)
    f.inv_static = _LazyInverse(f.depth, f.mask, f.inst, static_only=True)
    lin, rays = _grid(rays_cache, f.K, f.H, f.W)
    f.grid_n = len(lin)
    d, m = f.depth.ravel().take(lin), f.mask.ravel().take(lin)
    sel = np.nonzero((d > 0) & ((m & MASK_VALID) > 0))[0]
    lin = lin[sel]
    f.grid_dyn = (m[sel] & MASK_DYNAMIC) > 0
    f.grid_k = f.inst.ravel().take(lin).astype(np.int64) if f.inst is not None else np.zeros(len(lin), np.int64)
    static = ~f.grid_dyn & (f.grid_k == 0)
    rr, cc = np.divmod(lin, f.W)
    f.grid_z = d[sel].astype(np.float64)
    X = geometry.transform_points(f.world_from_cam, rays[sel] * f.grid_z[:, None])
    f.grid_rc, f.grid_X, f.grid_static = (rr, cc), X, static
    f.sample_rc = (rr[static], cc[static])
    f.sample_X = X[static]


def _log_ratio_into(X_world: np.ndarray, b: _Frame, inv, inst_id: np.ndarray | None = None) -> np.ndarray:
    """log(z / z_b) of world points X (N, 3) in frame b, at the points where b's interpolated depth is
    usable (``inv``: b's inverse depth on the pixels allowed to match). With ``inst_id`` (N,), points
    whose nearest pixel of b shows another instance count as misses: their value is +inf (a gross
    error carries its object off itself; a median over hits only would not see it)."""
    uv, z = geometry.project(geometry.transform_points(b.cam_from_world, X_world), b.K)
    zb, ok = sample_depth(inv, uv, b.sparse_depth)
    ok &= z > 0
    if inst_id is None:
        return np.log(z[ok] / zb[ok])
    on, row, col = geometry.nearest_pixels(uv, z, b.H, b.W)
    same = np.zeros_like(on)
    same[on] = b.inst[row[on], col[on]] == inst_id[on]
    hit = ok & on & same
    return np.concatenate([np.log(z[hit] / zb[hit]), np.full(int((on & ~same).sum()), np.inf)])


def _pair_stats(a: _Frame, b: _Frame) -> tuple[float, float]:
    """(median |log ratio|, signed median log ratio) of a's static samples in b; NaN if too few land."""
    if a.sample_X is None or b.inv_static is None or len(a.sample_X) < MIN_POINTS:
        return float("nan"), float("nan")
    e = _log_ratio_into(a.sample_X, b, b.inv_static)
    if len(e) < MIN_POINTS:
        return float("nan"), float("nan")
    return _median(np.abs(e)), _median(e)


def _dense_enough(frames: list[_Frame]) -> bool:
    """Whether the clip's depth supports reprojection: dense depth, or sparse depth covering at least
    MIN_SPARSE_DENSITY of the pixels (projected LiDAR). Depth at track points only (TAPVid-3D,
    DriveTrack) is too sparse: a point reprojected lands on another point's pixel, or on none."""
    if not frames[0].sparse_depth:
        return True
    density = np.mean([len(f.grid_rc[0]) / max(1, f.grid_n) for f in frames if f.grid_rc is not None])
    return bool(density >= MIN_SPARSE_DENSITY)


def partners(clip: Clip, i: int) -> list[int]:
    """The two frames frame i is compared with (fewer in a shorter clip): the two most covisible of a
    multi-view clip with scores, else the nearest in clip order (previous and next; the next two / the
    previous two at the ends)."""
    L = len(clip)
    m = clip.meta(i)
    if m.get("clip_kind") == "multiview" and m.get("covisibility"):
        scored = sorted(((s, j) for j, s in m["covisibility"].items() if j != i and s > 0), key=lambda p: (-p[0], p[1]))
        if scored:
            return sorted(j for _, j in scored[:2])
    others = sorted((j for j in range(L) if j != i), key=lambda j: (abs(j - i), j))
    return sorted(others[:2])


def _min_of_pairs(pair_values: dict, L: int, partner_of) -> np.ndarray:
    out = np.full(L, np.nan)
    for i in range(L):
        vals = [pair_values.get((min(i, j), max(i, j)), np.nan) for j in partner_of(i)]
        vals = [v for v in vals if v == v]
        if vals:
            out[i] = min(vals)
    return out


def _track_checks(f: _Frame) -> tuple[float, float]:
    """(track_depth, track_projection) of one frame."""
    t = f.tracks
    sel = t["visible"] & t["valid"]
    if sel.sum() < MIN_POINTS // 3:
        return float("nan"), float("nan")
    uv = t["uv"][sel].astype(np.float64)
    uvp, z = geometry.project(f.trk_cam[sel], f.K)
    d = np.linalg.norm(uvp - uv, axis=1)
    d = d[np.isfinite(d)]
    proj = _median(d) if len(d) >= MIN_POINTS // 3 else float("nan")
    dep = float("nan")
    if f.inv_valid is not None:
        zd, ok = sample_depth(f.inv_valid, uv, f.sparse_depth)
        ok &= z > 0
        if ok.sum() >= MIN_POINTS // 3:
            dep = _median(np.abs(np.log(z[ok] / zd[ok])))
    return dep, proj


def _flow_pair(a: _Frame, b: _Frame, want_mask: bool, want_flow: bool = True) -> tuple[float, float, float, float]:
    """(flow_depth, flow_silhouette, flow_tracks, moving-but-not-dynamic fraction) from frame a to b; with
    ``want_flow`` False only the last (the flow checks' values are NaN).

    The points that can move are the grid's pixels on an instance (id > 0) and the usable tracks on one:
    they are moved by one ``geometry.rigid_scene_flow`` call. Static points (id 0) move by exactly 0 and
    are valid (that function's definition), so they enter the counts without being moved."""
    flow_depth = flow_miss = flow_tracks = dyn = float("nan")
    # dense depth only: a sparse sample at the landing pixel is another point (LiDAR, track points), and
    # an empty pixel says nothing about the instance there; the tracks checks cover sparse datasets
    has_inst = a.inst is not None and a.depth is not None and not a.sparse_depth
    move_X, move_k = [], []
    if has_inst:
        gsel = np.nonzero(a.grid_k > 0)[0]
        move_X.append(a.grid_X[gsel])
        move_k.append(a.grid_k[gsel])
    has_tracks = a.tracks is not None and b.tracks is not None
    if has_tracks:
        ta, tb = a.tracks, b.tracks
        ok, row, col = a.trk_px
        idx = np.nonzero(ta["visible"] & ta["valid"] & tb["valid"] & ok)[0]
        row, col = row[idx], col[idx]
        xa = ta["xyz"][idx].astype(np.float64)
        za = a.trk_cam[idx, 2]
        disp = tb["xyz"][idx].astype(np.float64) - xa
        track_flow = want_flow and a.inst is not None and len(idx) > 0
        if track_flow:
            tk = a.inst[row, col].astype(np.int64)
            tsel = np.nonzero(tk > 0)[0]
            move_X.append(xa[tsel])
            move_k.append(tk[tsel])
    ng = len(move_k[0]) if has_inst else 0
    moved, mvalid = np.zeros((0, 3)), np.zeros(0, bool)
    if move_k and sum(len(k) for k in move_k):
        km = np.concatenate(move_k)
        moved, mvalid = geometry.rigid_scene_flow(
            np.concatenate(move_X), km, np.ones(len(km), bool), a.instance_poses, b.instance_poses
        )
    n_moving = n_points = 0
    if has_inst:
        fg, vg = moved[:ng], mvalid[:ng]
        if want_flow and vg.sum() >= MIN_POINTS and b.inst is not None:
            e = _log_ratio_into(a.grid_X[gsel[vg]] + fg[vg], b, b.inv_valid, a.grid_k[gsel[vg]])
            if len(e) >= MIN_POINTS:
                flow_depth = min(_median(np.abs(e)), FLOW_MISS)
                flow_miss = float(np.mean(np.isinf(e)))
        if want_mask:  # static grid points have flow 0: never moving
            moving = vg & (np.linalg.norm(fg, axis=1) > MOVING_REL * a.grid_z[gsel])
            n_moving += int((moving & ~a.grid_dyn[gsel]).sum())
            n_points += len(a.grid_k)
    if has_tracks:
        if track_flow:
            flow, fvalid = np.zeros((len(idx), 3)), tk == 0
            flow[tsel], fvalid[tsel] = moved[ng:], mvalid[ng:]
            fvalid &= za > 0
            if fvalid.sum() >= MIN_POINTS // 3:
                r = np.linalg.norm(disp[fvalid] - flow[fvalid], axis=1) / za[fvalid]
                flow_tracks = _median(r)
        if want_mask and len(idx):
            moving = (za > 0) & (np.linalg.norm(disp, axis=1) > MOVING_REL * np.abs(za))
            n_moving += int((moving & ((a.mask[row, col] & MASK_DYNAMIC) == 0)).sum())
            n_points += len(idx)
    if want_mask and n_points:
        dyn = n_moving / n_points if n_points >= MIN_POINTS else float("nan")
    return flow_depth, flow_miss, flow_tracks, dyn


def _still(d2: np.ndarray, other: np.ndarray, lim: np.ndarray) -> np.ndarray:
    """(n,) bool: a point's squared displacement to every other frame where its position is known
    (``other`` (n, L)) is at most ``lim`` (n,), and there is at least one such frame (``d2`` (n, L))."""
    return other.any(axis=1) & ((d2 <= lim[:, None]) | ~other).all(axis=1)


def still_dynamic(frames: list[_Frame]) -> np.ndarray:
    """``dynamic_still`` of every frame of a video clip (see the module doc): (L,) float64, NaN where fewer
    than MIN_POINTS points carry the dynamic bit and have a known motion. Vectorised over the clip: the
    points of all frames are moved together (one group per instance), not frame by frame."""
    L = len(frames)
    n_still, n = np.zeros(L), np.zeros(L)
    not_self = ~np.eye(L, dtype=bool)
    a0 = frames[0]
    if a0.inst is not None and a0.grid_dyn is not None and not a0.sparse_depth:
        dyn = [np.nonzero(f.grid_dyn)[0] for f in frames]
        fi = np.concatenate([np.full(len(d), i) for i, d in enumerate(dyn)]).astype(np.int64)
        k = np.concatenate([f.grid_k[d] for f, d in zip(frames, dyn)])
        X = np.concatenate([f.grid_X[d] for f, d in zip(frames, dyn)]).reshape(-1, 3)
        z = np.concatenate([f.grid_z[d] for f, d in zip(frames, dyn)])
        world = np.bincount(fi[k == 0], minlength=L)  # the static world marked dynamic: never moves
        n_still += world
        n += world
        for kid in np.unique(k[k > 0]).tolist():
            has = np.array([kid in f.instance_poses for f in frames])
            m = np.nonzero((k == kid) & has[fi])[0]  # points on instance kid at a frame where it has a pose
            if not len(m) or has.sum() < 2:
                continue  # no rigid motion known (an instance without a pose: non-rigid or unknown)
            P = np.stack([f.instance_poses[kid] if h else np.eye(4) for f, h in zip(frames, has)])
            Pinv = geometry.invert_rigid(P)  # (L, 4, 4) object_from_world
            Y = np.einsum("mij,mj->mi", Pinv[fi[m], :3, :3], X[m]) + Pinv[fi[m], :3, 3]  # object coordinates
            at = Y[None] @ np.swapaxes(P[:, :3, :3], 1, 2) + P[:, None, :3, 3]  # (L, m, 3): the point at each frame
            d = at - X[m][None]
            d2 = np.einsum("lmk,lmk->ml", d, d)
            still = _still(d2, has[None] & not_self[fi[m]], (STILL_REL * z[m]) ** 2)
            n_still += np.bincount(fi[m][still], minlength=L)
            n += np.bincount(fi[m][(has[None] & not_self[fi[m]]).any(axis=1)], minlength=L)
    if a0.tracks is not None and a0.mask is not None:
        # rows aligned across the clip (docs/format.md); sel (N, L): visible, valid, in front and marked dynamic
        valid = np.stack([f.tracks["valid"] for f in frames], axis=1)
        sel = np.zeros_like(valid)
        zc = np.zeros(valid.shape)
        for i, a in enumerate(frames):
            ok, row, col = a.trk_px
            zc[:, i] = a.trk_cam[:, 2]
            s_i = a.tracks["visible"] & a.tracks["valid"] & ok & (zc[:, i] > 0)
            idx = np.nonzero(s_i)[0]
            sel[idx[(a.mask[row[idx], col[idx]] & MASK_DYNAMIC) > 0], i] = True
        rows = np.nonzero(sel.any(axis=1))[0]
        if len(rows):
            v, sl, zr = valid[rows], sel[rows], zc[rows]
            xyz = np.stack([f.tracks["xyz"][rows] for f in frames], axis=1).astype(np.float64)  # (R, L, 3)
            xyz = np.where(v[..., None], xyz, 0.0)  # xyz is unspecified where not valid (docs/format.md)
            step = max(1, 1_000_000 // (L * L))  # (rows, L, L) chunks of at most ~1e6 elements
            for c in range(0, len(rows), step):
                x = xyz[c : c + step]
                d = x[:, :, None] - x[:, None]  # (r, L_i, L_j, 3)
                d2 = np.einsum("rijk,rijk->rij", d, d)
                ri, ii = np.nonzero(sl[c : c + step])  # (track, frame) pairs to decide
                other = v[c : c + step][ri] & not_self[ii]
                still = _still(d2[ri, ii], other, (STILL_REL * zr[c : c + step][ri, ii]) ** 2)
                n_still += np.bincount(ii[still], minlength=L)
                n += np.bincount(ii[other.any(axis=1)], minlength=L)
    return np.where(n >= MIN_POINTS, n_still / np.maximum(n, 1), np.nan)


def _rotation_angle_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


def _intrinsics(f: _Frame) -> tuple[float, float, float]:
    K = f.K
    pp = max(abs(K[0, 2] - (f.W - 1) / 2) / (f.W / 2), abs(K[1, 2] - (f.H - 1) / 2) / (f.H / 2))
    fx, fy = K[0, 0], K[1, 1]
    hfov = float(np.degrees(2 * np.arctan2(f.W / 2, fx))) if fx > 0 else float("nan")
    aspect = float(abs(np.log(fy / fx))) if fx > 0 and fy > 0 else float("inf")
    return float(pp), hfov, aspect


def clip_residuals(clip: Clip, rays_cache: dict | None = None) -> ClipResiduals:
    """Every check's per-frame values for one clip (see the module doc)."""
    rays_cache = _RAYS if rays_cache is None else rays_cache
    L = len(clip)
    names = [n for n in ("depth", "mask", "inst", "tracks") if clip.has(n)]
    cov = clip.meta(0)["coverage"]
    sparse = cov.get("depth").kind == "sparse"
    frames: list[_Frame] = []
    for i in range(L):
        d = clip.frame(i, names)
        m = d["meta"]
        f = _Frame(
            key=clip.keys[i],
            frame_index=int(m["frame_index"]),
            K=m["K"],
            world_from_cam=m["cam2world"],
            H=int(m["height"]),
            W=int(m["width"]),
            instance_poses=m.get("instance_poses") or {},
            sparse_depth=sparse,
            depth=d.get("depth"),
            mask=d.get("mask"),
            inst=d.get("inst"),
            tracks=d.get("tracks"),
        )
        _prepare(f, rays_cache)
        frames.append(f)
    video = clip.meta(0).get("clip_kind", "video") == "video"
    values = {c: np.full(L, np.nan) for c in CHECKS}

    # 1. multi-view consistency and depth scale
    if frames[0].depth is not None and L >= 2 and _dense_enough(frames):
        part = {i: partners(clip, i) for i in range(L)}
        pairs = sorted({(min(i, j), max(i, j)) for i in range(L) for j in part[i]})
        res, sgn = {}, {}
        for a, b in pairs:
            res[(a, b)], sgn[(a, b)] = _pair_stats(frames[a], frames[b])
        values["reprojection"] = _min_of_pairs(res, L, part.get)
        for i in range(L):
            s = [sgn[(i, j)] if i < j else -sgn[(j, i)] for j in part[i]]
            s = [x for x in s if x == x]
            if len(s) == 1:
                values["depth_scale"][i] = abs(s[0])
            elif s:
                same = all(x > 0 for x in s) or all(x < 0 for x in s)
                values["depth_scale"][i] = min(abs(x) for x in s) if same else 0.0

    # 2. tracks against depth and the camera
    if frames[0].tracks is not None:
        for i, f in enumerate(frames):
            values["track_depth"][i], values["track_projection"][i] = _track_checks(f)

    # 3. scene flow against tracks and depth; dynamic masks against flow (consecutive frames of a video)
    want_mask = cov.get("dynamic_mask").kind != "absent"
    if video and L >= 2 and (frames[0].inst is not None or frames[0].tracks is not None):
        fd, fm, ft, dm = {}, {}, {}, {}
        for i in range(L - 1):
            fd[(i, i + 1)], fm[(i, i + 1)], ft[(i, i + 1)], dm[i] = _flow_pair(frames[i], frames[i + 1], want_mask)
        dm[L - 1] = _flow_pair(frames[L - 1], frames[L - 2], True, want_flow=False)[3] if want_mask else np.nan

        def nb(i):
            return [j for j in (i - 1, i + 1) if 0 <= j < L]

        values["flow_depth"] = _min_of_pairs(fd, L, nb)
        values["flow_silhouette"] = _min_of_pairs(fm, L, nb)
        values["flow_tracks"] = _min_of_pairs(ft, L, nb)
        values["dynamic_mask"] = np.array([dm[i] for i in range(L)])
    if video and L >= 2 and want_mask:
        values["dynamic_still"] = still_dynamic(frames)

    # 4. intrinsics and pose jumps
    for i, f in enumerate(frames):
        values["principal_point"][i], values["focal"][i], values["pixel_aspect"][i] = _intrinsics(f)
    T = np.stack([f.world_from_cam for f in frames])
    c, R = T[:, :3, 3], T[:, :3, :3]
    steps = np.linalg.norm(np.diff(c, axis=0), axis=1) if video else np.zeros(0)
    if video and L >= 3:
        for i in range(1, L - 1):
            values["pose_jump_t"][i] = float(np.linalg.norm(c[i + 1] - 2 * c[i] + c[i - 1]))
            Q1, Q2 = R[i] @ R[i - 1].T, R[i + 1] @ R[i].T
            values["pose_jump_r"][i] = _rotation_angle_deg(Q2 @ Q1.T)
    depths = [f.depth[f.sample_rc] for f in frames if f.sample_rc is not None and len(f.sample_rc[0])]
    dmed = float(np.median(np.concatenate(depths))) if depths else float("nan")
    return ClipResiduals(
        clip.scene, [f.key for f in frames], [f.frame_index for f in frames], values, steps=steps, depth_median=dmed
    )
