"""Pose drift of visual-inertial odometry and intrinsics (calibration) error, on the (B, V) tables.

Pose drift: per sample, the error of view v is W(t_v - t_ref), with W a Wiener process started at the
reference time and run independently forwards and backwards in time: W(t_k) = W(t_{k-1}) + sigma
sqrt(|t_k| - |t_{k-1}|) n_k over the views of one side sorted by |t| (so Var W(t) = sigma^2 |t| per
axis, and the error of a view depends only on the views between it and the reference). The rotation
error is the rotation vector W_rot (radians; rotation_walk_deg per axis after 1 s), composed on the
left (drift in the reference frame): q' = exp(W_rot) q. The translation is t' = s (t + W_trans), with the
monocular scale s = exp(scale_sigma n) per sample (1 without). The reference view (t = 0) stays the
identity. The draw for view v is indexed by (the sample's seed, v), so a view's increment does not depend
on the batch.

Intrinsics error: K' with fx' = fx (1 + focal_rel e_f), fy' = fy (1 + focal_rel e_f + aspect_rel e_a),
cx' = cx + principal_point_px e_x, cy' = cy + principal_point_px e_y (a skew term scales with fx), one draw per sample
(``per_view``: per view).
"""

from __future__ import annotations

import math

import torch

from ..noise import normal_at, substream
from .config import IntrinsicsErrorConfig, PoseDriftConfig

_ROT, _TRANS, _SCALE, _INTR = 301, 302, 303, 304


def drift_walk(sigma: float, times: torch.Tensor, seed: torch.Tensor, stream: int) -> torch.Tensor:
    """(n, V, 3) Wiener-process values at times (n, V) (seconds from the reference; float64), per-axis
    std sigma after 1 s, seed (n,) int64."""
    n, V = times.shape
    dev = times.device
    t = times.to(torch.float64)
    side = t < 0
    a = t.abs()
    order = torch.argsort(a + side.to(torch.float64) * (a.max() + 1.0) * 2.0, dim=1, stable=True)
    ts, ss = torch.gather(a, 1, order), torch.gather(side, 1, order)
    view = torch.arange(V, device=dev, dtype=torch.int64)
    z = normal_at(
        substream(seed.to(torch.int64), stream)[:, None, None], (view[:, None] * 3 + torch.arange(3, device=dev))[None]
    ).to(torch.float64)  # (n, V, 3)
    zs = torch.gather(z, 1, order[..., None].expand(n, V, 3))
    out = torch.zeros((n, V, 3), dtype=torch.float64, device=dev)
    prev_w = torch.zeros((n, 3), dtype=torch.float64, device=dev)
    prev_t = torch.zeros((n,), dtype=torch.float64, device=dev)
    prev_side = torch.zeros((n,), dtype=torch.bool, device=dev)
    for k in range(V):
        same = ss[:, k] == prev_side
        base_w = torch.where(same[:, None], prev_w, torch.zeros_like(prev_w))
        base_t = torch.where(same, prev_t, torch.zeros_like(prev_t))
        w = base_w + sigma * torch.sqrt((ts[:, k] - base_t).clamp_min(0.0))[:, None] * zs[:, k]
        out[:, k] = w
        prev_w, prev_t, prev_side = w, ts[:, k], ss[:, k]
    result = torch.empty_like(out)
    result.scatter_(1, order[..., None].expand(n, V, 3), out)
    return result


def _quat_from_rotvec(w: torch.Tensor) -> torch.Tensor:
    """(..., 3) rotation vectors (radians) -> (..., 4) quaternions x y z w."""
    th = torch.linalg.vector_norm(w, dim=-1, keepdim=True)
    half = 0.5 * th
    k = torch.where(th > 1e-12, torch.sin(half) / th.clamp_min(1e-300), 0.5 - th * th / 48.0)
    return torch.cat([w * k, torch.cos(half)], -1)


def quat_mul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product a b of (..., 4) quaternions x y z w (rotation b then a)."""
    ax, ay, az, aw = a.unbind(-1)
    bx, by, bz, bw = b.unbind(-1)
    return torch.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        -1,
    )


def simulate_pose(
    cfg: PoseDriftConfig, quats: torch.Tensor, trans: torch.Tensor, times: torch.Tensor, seed: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Drifted ref_from_view poses: quats (n, V, 4) x y z w and trans (n, V, 3) (the true poses), times
    (n, V) seconds from the reference, seed (n,) -> (quats', trans') float32, quats' with w >= 0."""
    w_rot = drift_walk(math.radians(cfg.rotation_walk_deg), times, seed, _ROT)
    w_tr = drift_walk(cfg.translation_walk_m, times, seed, _TRANS)
    q = quat_mul(_quat_from_rotvec(w_rot), quats.to(torch.float64))
    q = q / torch.linalg.vector_norm(q, dim=-1, keepdim=True)
    q = torch.where(q[..., 3:] < 0, -q, q)
    t = trans.to(torch.float64) + w_tr
    if cfg.scale_sigma > 0:
        s = torch.exp(
            cfg.scale_sigma
            * normal_at(substream(seed.to(torch.int64), _SCALE), torch.zeros_like(seed)).to(torch.float64)
        )
        t = t * s[:, None, None]
    return q.to(torch.float32), t.to(torch.float32)


def perturb_intrinsics(cfg: IntrinsicsErrorConfig, K: torch.Tensor, seed: torch.Tensor) -> torch.Tensor:
    """K' (n, V, 3, 3) float64 from the true K (n, V, 3, 3) and seeds (n, V) (view 0's when not per view)."""
    n, V = K.shape[:2]
    sd = seed.to(torch.int64) if cfg.per_view else seed[:, :1].to(torch.int64).expand(n, V)
    e = normal_at(substream(sd, _INTR)[..., None], torch.arange(4, device=K.device)).to(torch.float64)  # (n, V, 4)
    Kp = K.to(torch.float64).clone()
    Kp[..., 0, 0] = K[..., 0, 0] * (1.0 + cfg.focal_rel * e[..., 0])
    Kp[..., 0, 1] = K[..., 0, 1] * (1.0 + cfg.focal_rel * e[..., 0])
    Kp[..., 1, 1] = K[..., 1, 1] * (1.0 + cfg.focal_rel * e[..., 0] + cfg.aspect_rel * e[..., 1])
    Kp[..., 0, 2] = K[..., 0, 2] + cfg.principal_point_px * e[..., 2]
    Kp[..., 1, 2] = K[..., 1, 2] + cfg.principal_point_px * e[..., 3]
    return Kp
