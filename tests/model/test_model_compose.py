"""compose_points against an independent per-pixel computation in numpy."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from model_testlib import close, make_batch, tiny_model  # noqa: F401  (fixture)

from model.compose import compose_points
from model.rotation import canonical_quat, quat_to_rotmat


def rotmat_from_quat_numpy(q):
    """Rotation from (x, y, z, w) via the Hamilton product q v q*, written out independently."""
    x, y, z, w = q

    def hamilton(a, b):
        ax, ay, az, aw = a
        bx, by, bz, bw = b
        return np.array(
            [
                aw * bx + ax * bw + ay * bz - az * by,
                aw * by - ax * bz + ay * bw + az * bx,
                aw * bz + ax * by - ay * bx + az * bw,
                aw * bw - ax * bx - ay * by - az * bz,
            ]
        )

    conj = np.array([-x, -y, -z, w])
    cols = [hamilton(hamilton(q, np.append(e, 0.0)), conj)[:3] for e in np.eye(3)]
    return np.stack(cols, axis=1)


def points_by_hand(ray_dirs, depth, quats, trans, scale, flow):
    b, v, _, h, w = ray_dirs.shape
    pts = np.zeros((b, v, 3, h, w))
    after = np.zeros((b, v, 3, h, w))
    for bi in range(b):
        for vi in range(v):
            rot = rotmat_from_quat_numpy(quats[bi, vi])
            for r in range(h):
                for c in range(w):
                    p_cam = depth[bi, vi, 0, r, c] * ray_dirs[bi, vi, :, r, c]
                    pts[bi, vi, :, r, c] = scale[bi, 0] * (rot @ p_cam + trans[bi, vi])
        for vi in range(v):
            for r in range(h):
                for c in range(w):
                    after[bi, vi, :, r, c] = pts[bi, 0, :, r, c] + scale[bi, 0] * flow[bi, vi, :, r, c]
    return pts, after


def test_compose_matches_hand_computation():
    g = torch.Generator().manual_seed(1)
    b, v, h, w = 2, 3, 4, 5
    rays = torch.randn(b, v, 3, h, w, generator=g, dtype=torch.float64)
    rays = rays / rays.norm(dim=2, keepdim=True)
    depth = torch.rand(b, v, 1, h, w, generator=g, dtype=torch.float64) * 3 + 0.1
    quats = canonical_quat(torch.randn(b, v, 4, generator=g, dtype=torch.float64))
    trans = torch.randn(b, v, 3, generator=g, dtype=torch.float64)
    scale = torch.rand(b, 1, generator=g, dtype=torch.float64) + 0.5
    flow = torch.randn(b, v, 3, h, w, generator=g, dtype=torch.float64)
    pts, after = compose_points(rays, depth, quats, trans, scale, flow)
    exp_pts, exp_after = points_by_hand(*(t.numpy() for t in (rays, depth, quats, trans, scale, flow)))
    np.testing.assert_allclose(pts.numpy(), exp_pts, atol=1e-10)
    np.testing.assert_allclose(after.numpy(), exp_after, atol=1e-10)


def test_quat_to_rotmat_known_answer():
    # 90 degrees about z: x axis -> y axis.
    q = torch.tensor([0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)], dtype=torch.float32)
    expected = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    assert close(quat_to_rotmat(q), expected, atol=1e-6)
    assert close(quat_to_rotmat(torch.tensor([0.0, 0.0, 0.0, 1.0])), torch.eye(3), atol=0)


def test_canonical_quat():
    q = canonical_quat(torch.tensor([[0.0, 0.0, 2.0, -2.0], [1.0, 0.0, 0.0, 0.0]]))
    assert close(q, torch.tensor([[0.0, 0.0, -(0.5**0.5), 0.5**0.5], [1.0, 0.0, 0.0, 0.0]]), atol=1e-6)


def test_model_points_are_the_composed_factors(tiny_model):
    out = tiny_model(make_batch(1, 2, 28, 28))
    factors = [
        out[k].detach().double().numpy()
        for k in ("ray_dirs", "depth_along_ray", "cam_quats", "cam_trans", "metric_scale", "scene_flow")
    ]
    sub = [f[..., ::7, ::7] if f.ndim == 5 else f for f in factors]
    exp_pts, exp_after = points_by_hand(*sub)
    np.testing.assert_allclose(out["pts3d"].detach()[..., ::7, ::7].numpy(), exp_pts, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(
        out["pts3d_after_motion"].detach()[..., ::7, ::7].numpy(), exp_after, rtol=1e-4, atol=1e-5
    )


def test_compose_rejects_bad_shapes():
    rays = torch.zeros(1, 2, 3, 4, 4)
    ok = dict(
        depth_along_ray=torch.zeros(1, 2, 1, 4, 4),
        cam_quats=torch.zeros(1, 2, 4),
        cam_trans=torch.zeros(1, 2, 3),
        metric_scale=torch.ones(1, 1),
        scene_flow=torch.zeros(1, 2, 3, 4, 4),
    )
    with pytest.raises(ValueError, match="cam_trans must have shape"):
        compose_points(rays, **{**ok, "cam_trans": torch.zeros(1, 3)})
    with pytest.raises(ValueError, match="metric_scale must have shape"):
        compose_points(rays, **{**ok, "metric_scale": torch.ones(1)})
    with pytest.raises(ValueError, match="ray_dirs must be"):
        compose_points(torch.zeros(1, 2, 4, 4, 4), **ok)
