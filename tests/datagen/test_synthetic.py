"""datagen.synthetic against independent truth: analytic planes, an independent ray caster, the exact
vertex positions, reprojection into other frames, and byte-level determinism."""

from __future__ import annotations

import copy
import hashlib
import os
import subprocess
import sys
import textwrap
from dataclasses import replace

import numpy as np
import pytest

from datagen.synthetic import SceneConfig, SceneModel, generate_scene
from datagen.synthetic.meshes import TexturedMesh, grid_surface, procedural_texture, weld_index
from datagen.synthetic.motion import look_at_world_from_cam
from datagen.synthetic.raycast import raycast_camera_pixels, raycast_mesh
from datagen.synthetic.render import GLScene, decode_seg, encode_seg_color
from datagen.synthetic.tracks import depth_visibility

SMALL = SceneConfig(seed=3, width=80, height=60, num_frames=4, tracks_per_object=80, static_tracks=80)


@pytest.fixture(scope="module")
def scene():
    return generate_scene(SMALL)


def _texture():
    return procedural_texture(np.random.default_rng(0), 64)


def _quad(centre, a, b, half: float) -> TexturedMesh:
    """Square of side 2 half centred at ``centre`` spanned by unit axes a, b; front face along a x b."""
    s = np.array([-half, half])
    A, B = np.meshgrid(s, s, indexing="ij")
    P = centre + A[..., None] * a + B[..., None] * b
    V, F, UV = grid_surface(P, np.stack([A, B], -1))
    return TexturedMesh(V, F, UV, _texture(), weld_index(V), smooth=False)


def _analytic_plane_z(K, world_from_cam, W, H, p0, n):
    """Planar depth of the plane n . (X - p0) = 0 through each OpenCV pixel centre, from K directly."""
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    d_cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)  # z = 1
    d_w = d_cam @ world_from_cam[:3, :3].T
    C = world_from_cam[:3, 3]
    return (n @ (p0 - C)) / (d_w @ n)  # ray parameter = z because d_cam has z = 1


def _fitted_shift(pairs):
    """Least-squares sub-pixel shift (du, dv) with rendered(u, v) ~ analytic(u + du, v + dv), fitted
    jointly over (rendered, analytic) depth maps of planes tilted in different directions (one plane
    only constrains the shift along its depth gradient)."""
    inner = (slice(2, -2), slice(2, -2))
    rows, res = [], []
    for rendered, analytic in pairs:
        gv, gu = np.gradient(analytic)
        rows.append(np.stack([gu[inner].ravel(), gv[inner].ravel()], 1))
        res.append((rendered.astype(np.float64) - analytic)[inner].ravel())
    return np.linalg.lstsq(np.concatenate(rows), np.concatenate(res), rcond=None)[0]


CAM = look_at_world_from_cam(np.array([0.7, -2.0, 1.3]), np.array([0.2, 0.5, 0.4]), roll=0.2)
K_ODD = np.array([[80.0, 0.0, 45.3], [0.0, 70.0, 33.7], [0.0, 0.0, 1.0]])  # off-centre, fx != fy
W_ODD, H_ODD = 96, 64


TILTS = ((0.45, -0.35), (-0.5, -0.4))  # plane normals' tilt (camera x, y), 30-35 degrees apart


def _render_tilted_plane(K_render, tilt):
    fwd = CAM[:3, 2]
    p0 = CAM[:3, 3] + 3.0 * fwd
    n = CAM[:3, :3] @ np.array([tilt[0], tilt[1], -1.0])
    n /= np.linalg.norm(n)  # faces the camera (n . forward < 0), ~30 degrees off the optical axis
    a = np.cross(n, [0.0, 0.0, 1.0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)  # a x b = n
    gl = GLScene()
    gl.set_mesh("plane", 1, [_quad(p0, a, b, 40.0)])
    view = gl.render(CAM, K_render, W_ODD, H_ODD)
    return view, _analytic_plane_z(K_ODD, CAM, W_ODD, H_ODD, p0, n)


# -- renderer: intrinsics mapping, depth, ids ----------------------------------------------------


def test_tilted_plane_depth_matches_ray_plane_intersection():
    pairs = []
    for tilt in TILTS:
        view, z = _render_tilted_plane(K_ODD, tilt)
        assert np.all(view.depth_z > 0) and np.all(view.inst == 1)
        rel = np.abs(view.depth_z - z) / z
        assert np.median(rel) < 1e-4
        assert rel.max() < 1e-3
        pairs.append((view.depth_z, z))
    du, dv = _fitted_shift(pairs)
    assert abs(du) < 0.01 and abs(dv) < 0.01, (du, dv)  # no half-pixel-shift signature


def test_tilted_plane_detects_a_half_pixel_error():
    """Control: rendering with c shifted by -0.5 px (the raster/OpenCV mix-up) is caught by the fit."""
    K_wrong = K_ODD.copy()
    K_wrong[:2, 2] -= 0.5
    pairs = [_render_tilted_plane(K_wrong, tilt) for tilt in TILTS]
    du, dv = _fitted_shift([(v.depth_z, z) for v, z in pairs])
    assert abs(du - 0.5) < 0.03 and abs(dv - 0.5) < 0.03, (du, dv)
    assert max(np.median(np.abs(v.depth_z - z) / z) for v, z in pairs) > 2e-3


def test_fronto_parallel_plane_and_square_footprint():
    """Depth of a fronto-parallel plane is its distance; a square target covers exactly the pixels
    whose centres project inside it (edges placed 0.25 px from pixel centres)."""
    K = K_ODD
    gl = GLScene()
    R, C = CAM[:3, :3], CAM[:3, 3]
    x, y, f = R[:, 0], R[:, 1], R[:, 2]
    gl.set_mesh("wall", 1, [_quad(C + 2.5 * f, -x, y, 30.0)])  # (-x) x y = -f: faces the camera
    # square at depth 1.5 with edges at u in [20.25, 40.75], v in [10.25, 30.75]
    Z = 1.5
    u0, u1, v0, v1 = 20.25, 40.75, 10.25, 30.75
    cu, cv = (u0 + u1) / 2, (v0 + v1) / 2
    centre_cam = np.array([(cu - K[0, 2]) / K[0, 0] * Z, (cv - K[1, 2]) / K[1, 1] * Z, Z])
    half_x, half_y = (u1 - u0) / 2 / K[0, 0] * Z, (v1 - v0) / 2 / K[1, 1] * Z
    V = np.array([[-half_x, -half_y], [half_x, -half_y], [half_x, half_y], [-half_x, half_y]])
    P = C + R @ centre_cam + V[:, :1] * x + V[:, 1:] * y
    quad = TexturedMesh(P, np.array([[0, 2, 1], [0, 3, 2]]), np.zeros((4, 2)), _texture(), np.arange(4), False)
    gl.set_mesh("square", 2, [quad])
    view = gl.render(CAM, K, W_ODD, H_ODD)
    u, v = np.meshgrid(np.arange(W_ODD), np.arange(H_ODD))
    inside = (u > u0) & (u < u1) & (v > v0) & (v < v1)
    np.testing.assert_array_equal(view.inst == 2, inside)
    np.testing.assert_allclose(view.depth_z[inside], Z, rtol=1e-5)
    np.testing.assert_allclose(view.depth_z[~inside], 2.5, rtol=1e-5)
    assert view.rgb.shape == (H_ODD, W_ODD, 3) and view.rgb.dtype == np.uint8


def test_instance_ids_are_encoded_exactly():
    ids = [1, 2, 255, 256, 257, 4097, 65535]
    gl = GLScene()
    K = np.array([[50.0, 0, 34.5], [0, 50.0, 4.5], [0, 0, 1]])
    R, C = CAM[:3, :3], CAM[:3, 3]
    for i, k in enumerate(ids):
        u = 5 + 10 * i  # one 0.16 m square per id, centred on pixel (u, 5)
        centre = C + R @ np.array([(u - K[0, 2]) / K[0, 0] * 2.0, (5 - K[1, 2]) / K[1, 1] * 2.0, 2.0])
        gl.set_mesh(k, k, [_quad(centre, -R[:, 0], R[:, 1], 0.08)])
    view = gl.render(CAM, K, 70, 10)
    for i, k in enumerate(ids):
        assert view.inst[5, 5 + 10 * i] == k
    assert set(np.unique(view.inst)) == {0, *ids}
    assert np.all(view.depth_z[view.inst == 0] == 0)  # nothing else in view: sky
    seg = np.array([[encode_seg_color(k) for k in ids]], dtype=np.uint8)
    np.testing.assert_array_equal(decode_seg(seg)[0], ids)
    with pytest.raises(ValueError, match="instance id"):
        encode_seg_color(65536)


def test_numpy2_infty_patch_path():
    """pyrender 0.1.45's Mesh.bounds uses np.infty (removed in numpy 2); render.py restores it."""
    import pyrender

    import datagen.synthetic.render  # noqa: F401

    gl = GLScene()
    gl.set_mesh("q", 1, [_quad(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), 0.5)])
    bounds = gl._scene.bounds  # Scene.bounds -> Mesh.bounds
    np.testing.assert_allclose(bounds, [[-0.5, -0.5, 0.0], [0.5, 0.5, 0.0]], atol=1e-6)
    assert isinstance(pyrender.Mesh, type)


def test_render_rejects_bad_camera_and_K():
    model = SceneModel(replace(SMALL, num_rigid=0, num_nonrigid=0))
    K = model.default_K(16, 12)
    with pytest.raises(ValueError, match="world_from_cam"):
        model.render(0, np.diag([1.0, 1.0, -1.0, 1.0]), K, 16, 12)  # a reflection
    with pytest.raises(ValueError, match="skew"):
        model.render(0, np.eye(4), K + np.array([[0, 0.1, 0], [0, 0, 0], [0, 0, 0]]), 16, 12)
    with pytest.raises(ValueError, match="width"):
        model.render(0, np.eye(4), K, 0, 12)


# -- independent ray caster -----------------------------------------------------------------------


def test_raycast_single_triangle_barycentrics_and_culling():
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    F = np.array([[0, 1, 2]])  # normal +z
    o = np.array([[0.2, 0.3, 5.0], [0.2, 0.3, -5.0], [0.9, 0.9, 5.0]])
    d = np.array([[0.0, 0, -1], [0, 0, 1], [0, 0, -1]])
    h = raycast_mesh(o, d, V, F)
    assert h.hit.tolist() == [True, False, False]  # from below: back face, culled; third: outside
    assert h.t[0] == pytest.approx(5.0)
    np.testing.assert_allclose(h.bary[0], [0.5, 0.2, 0.3], atol=1e-12)
    h2 = raycast_mesh(o, d, V, F, cull_back_faces=False)
    assert h2.hit.tolist() == [True, True, False]


def _raycast_all(model, t, world_from_cam, K, uv):
    """Nearest hit over every instance mesh: (instance (N,), planar depth (N,)); -1 / inf on a miss."""
    best_z = np.full(len(uv), np.inf)
    best_k = np.full(len(uv), -1)
    for k in [0, *model.rigid_ids, *model.nonrigid_ids]:
        h = raycast_camera_pixels(uv, K, world_from_cam, model.vertices(k, t), model.faces(k))
        better = h.hit & (h.t < best_z)
        best_z[better], best_k[better] = h.t[better], k
    return best_k, best_z


# -- scenes ----------------------------------------------------------------------------------------


def test_scene_arrays_shapes_and_content(scene):
    T, H, W = SMALL.num_frames, SMALL.height, SMALL.width
    assert scene.name == "synth0003"
    assert scene.rgb.shape == (T, H, W, 3) and scene.rgb.dtype == np.uint8
    assert scene.depth_z.shape == (T, H, W) and scene.depth_z.dtype == np.float32
    assert scene.inst.dtype == np.uint16 and scene.K_pix.shape == (T, 3, 3)
    np.testing.assert_allclose(scene.timestamps, np.arange(T) / SMALL.fps)
    np.testing.assert_array_equal(scene.sky, scene.depth_z == 0)
    assert 0.01 < scene.sky.mean() < 0.6  # open sky above the walls
    assert set(scene.instance_poses) == set(scene.model.rigid_ids) == {1, 2, 3}
    assert scene.model.nonrigid_ids == [4]
    assert not np.any(scene.dynamic & (scene.inst == 0))
    np.testing.assert_array_equal(scene.dynamic, scene.inst > 0)  # every object moves at every frame
    # camera moves: translation and rotation
    assert np.linalg.norm(scene.world_from_cam[-1, :3, 3] - scene.world_from_cam[0, :3, 3]) > 0.02
    assert np.abs(scene.world_from_cam[-1, :3, :3] - scene.world_from_cam[0, :3, :3]).max() > 1e-3
    # textures are not uniform: strong local contrast on the static surfaces
    ground = scene.rgb[0][(scene.inst[0] == 0) & ~scene.sky[0]].astype(np.float64)
    assert ground.std(axis=0).min() > 15
    mesh = scene.model.static_mesh()
    np.testing.assert_allclose(mesh.vertices, scene.model.vertices(0, 0))
    assert mesh.visual.vertex_colors.shape == (len(mesh.vertices), 4)


def test_rendered_ids_and_depth_match_independent_raycast(scene):
    model = scene.model
    H, W = SMALL.height, SMALL.width
    v, u = np.mgrid[0:H, 0:W]
    uv = np.stack([u.ravel(), v.ravel()], 1).astype(np.float64)
    for t in (0, 3):
        k, z = _raycast_all(model, t, scene.world_from_cam[t], scene.K_pix[t], uv)
        inst = scene.inst[t].ravel().astype(np.int64)
        depth = scene.depth_z[t].ravel()
        rendered_k = np.where(depth > 0, inst, -1)
        agree = rendered_k == k
        assert agree.mean() > 0.995, agree.mean()  # disagreements only at silhouette pixels
        both = agree & (k >= 0)
        rel = np.abs(depth[both] - z[both]) / z[both]
        assert np.median(rel) < 1e-5 and rel.max() < 1e-3


def test_projected_centres_of_visible_rigid_objects_carry_their_ids(scene):
    model = scene.model
    checked = 0
    for t in range(SMALL.num_frames):
        wfc, K = scene.world_from_cam[t], scene.K_pix[t]
        for k in model.rigid_ids:
            c = scene.instance_poses[k][t][:3, 3]
            Xc = np.linalg.inv(wfc) @ np.append(c, 1.0)
            uv = K[:2, :2] @ (Xc[:2] / Xc[2]) + K[:2, 2]
            col, row = np.rint(uv).astype(int)
            if not (0 <= col < SMALL.width and 0 <= row < SMALL.height):
                continue
            first, _ = _raycast_all(model, t, wfc, K, np.array([[col, row]], dtype=np.float64))
            if first[0] != k:  # something else is in front of the object's centre
                continue
            assert scene.inst[t, row, col] == k
            checked += 1
    assert checked >= 6


def _depth_at(depth, inst, uv, k):
    """Depth of instance k at sub-pixel positions uv (N, 2): bilinear interpolation of inverse depth
    (exact on a plane) over the 4 surrounding pixel centres when all show instance k; NaN elsewhere."""
    H, W = depth.shape
    c0, r0 = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
    fc, fr = uv[:, 0] - c0, uv[:, 1] - r0
    ok = (c0 >= 0) & (c0 + 1 < W) & (r0 >= 0) & (r0 + 1 < H)
    c0, r0 = np.where(ok, c0, 0), np.where(ok, r0, 0)
    inv = np.zeros(len(uv))
    for dr, dc, w in ((0, 0, (1 - fr) * (1 - fc)), (0, 1, (1 - fr) * fc), (1, 0, fr * (1 - fc)), (1, 1, fr * fc)):
        d = depth[r0 + dr, c0 + dc].astype(np.float64)
        ok &= (inst[r0 + dr, c0 + dc] == k) & (d > 0)
        inv += w / np.where(d > 0, d, 1.0)
    return np.where(ok, 1.0 / inv, np.nan)


def test_rigid_flow_lands_on_the_object_in_the_target_depth(scene):
    from datagen.geometry import invert_rigid, project, transform_points, unproject_depth_z

    model = scene.model
    src, tgt = 0, 2
    flow, valid = scene.scene_flow(src, tgt)
    inst, depth = scene.inst[src], scene.depth_z[src]
    np.testing.assert_array_equal(valid, depth > 0)
    static = valid & (inst == 0)
    assert static.any() and np.all(flow[static] == 0.0)

    X = unproject_depth_z(depth, scene.K_pix[src], scene.world_from_cam[src])
    checked = 0
    for k in model.rigid_ids:
        sel = valid & (inst == k)
        if sel.sum() < 10:
            continue
        assert np.linalg.norm(flow[sel], axis=-1).min() > 1e-3

        def rel_error(moved):
            uv, z = project(transform_points(invert_rigid(scene.world_from_cam[tgt]), moved), scene.K_pix[tgt])
            d = _depth_at(scene.depth_z[tgt], scene.inst[tgt], uv, k)
            return np.abs(z - d) / d  # NaN where the target pixels do not all show object k

        rel = rel_error(X[sel] + flow[sel])
        landed = np.isfinite(rel)
        assert landed.mean() > 0.3  # the rest: occluded in the target, out of the image, or at an edge
        # planar box faces agree to ~1e-5; curved surfaces keep an O(pixel^2) interpolation residual
        assert np.median(rel[landed]) < 2e-3
        assert np.mean(rel[landed] < 1e-2) > 0.85
        # control: without the flow the points are far from the object's target surface
        rel0 = rel_error(X[sel])
        assert np.mean(rel0 < 2e-3) < np.mean(rel < 2e-3) - 0.3
        checked += 1
    assert checked >= 2


def test_nonrigid_flow_equals_vertex_motion_at_vertex_pixels(scene):
    """For a camera whose K puts a visible vertex exactly on a pixel centre, the dense flow at that
    pixel equals the vertex's motion (vertices are exact ground truth)."""
    model = scene.model
    k = model.nonrigid_ids[0]
    src, tgt = 1, 3
    tr = scene.tracks
    cand = np.nonzero(tr.visible[src] & (tr.instance == k))[0]
    assert len(cand) >= 4
    checked = 0
    for n in cand[:8]:
        u, v = tr.uv[src, n]
        col, row = int(np.rint(u)), int(np.rint(v))
        K = scene.K_pix[src].copy()
        K[0, 2] += col - u
        K[1, 2] += row - v
        view = model.render(src, scene.world_from_cam[src], K, SMALL.width, SMALL.height)
        if view.inst[row, col] != k:  # at a silhouette the shifted camera may see past the object
            continue
        flow, valid = model.scene_flow(src, tgt, view.depth_z, view.inst, scene.world_from_cam[src], K)
        assert valid[row, col]
        np.testing.assert_allclose(flow[row, col], tr.xyz[tgt, n] - tr.xyz[src, n], atol=1e-4)
        checked += 1
    assert checked >= 3
    # and on the scene's own pixels the dense flow is close to the motion of the nearest vertex
    flow, valid = scene.scene_flow(src, tgt)
    nb = cand
    col, row = np.rint(tr.uv[src, nb, 0]).astype(int), np.rint(tr.uv[src, nb, 1]).astype(int)
    ok = valid[row, col] & (scene.inst[src][row, col] == k)
    err = np.linalg.norm(flow[row[ok], col[ok]] - (tr.xyz[tgt, nb[ok]] - tr.xyz[src, nb[ok]]), axis=-1)
    assert np.median(err) < 0.01


def _first_hits_brute_force(model, t, world_from_cam, X):
    """Independent oracle: brute-force world-space ray casting from the camera centre toward points
    X (N, 3) (t = 1 at the point): (first hit parameter (N,), its instance (N,))."""
    C = world_from_cam[:3, 3]
    best_t, best_k = np.full(len(X), np.inf), np.full(len(X), -1)
    for k in [0, *model.rigid_ids, *model.nonrigid_ids]:
        h = raycast_mesh(np.broadcast_to(C, X.shape), X - C, model.vertices(k, t), model.faces(k))
        better = h.hit & (h.t < best_t)
        best_t[better], best_k[better] = h.t[better], k
    return best_t, best_k


def test_track_visibility_against_raycast_occlusion(scene):
    model, tr = scene.model, scene.tracks
    T, N = tr.visible.shape
    assert tr.xyz.shape == (T, N, 3) and tr.uv.shape == (T, N, 2) and tr.instance.shape == (N,)
    assert set(np.unique(tr.instance)) == {0, 1, 2, 3, 4}
    assert np.sum(tr.instance == 0) == SMALL.static_tracks
    assert not np.any(tr.visible & ~tr.valid)
    # rigid tracks move with their object's pose; static tracks do not move
    for k in model.rigid_ids:
        sel = tr.instance == k
        M = scene.instance_poses[k][2] @ np.linalg.inv(scene.instance_poses[k][0])
        np.testing.assert_allclose(tr.xyz[0, sel] @ M[:3, :3].T + M[:3, 3], tr.xyz[2, sel], atol=1e-12)
    np.testing.assert_array_equal(tr.xyz[0, tr.instance == 0], tr.xyz[-1, tr.instance == 0])
    n_vis = n_hidden = n_silhouette = n_behind = 0
    for t in (0, T - 1):
        wfc, K = scene.world_from_cam[t], scene.K_pix[t]
        Xc = (tr.xyz[t] - wfc[:3, 3]) @ wfc[:3, :3]
        uv = Xc[:, :2] / Xc[:, 2:] @ np.diag([K[0, 0], K[1, 1]]) + K[:2, 2]
        vis = tr.visible[t]
        np.testing.assert_allclose(tr.uv[t, vis], uv[vis], atol=1e-9)
        np.testing.assert_array_equal(tr.valid[t], Xc[:, 2] > 0)
        inside = (
            tr.valid[t]
            & (uv[:, 0] > -0.5)
            & (uv[:, 0] < SMALL.width - 0.5)
            & (uv[:, 1] > -0.5)
            & (uv[:, 1] < SMALL.height - 0.5)
        )
        assert not np.any(vis & ~inside)
        idx = np.nonzero(inside)[0]
        t_first, k_first = _first_hits_brute_force(model, t, wfc, tr.xyz[t, idx])
        occluded = t_first < 1 - 1e-5
        r, c = np.rint(uv[idx, 1]).astype(int), np.rint(uv[idx, 0]).astype(int)
        d, k_px = scene.depth_z[t][r, c].astype(np.float64), scene.inst[t][r, c]
        z, v_i = Xc[idx, 2], vis[idx]
        # visible: nothing in front, and the pixel shows the point's own surface at its depth
        assert not np.any(v_i & occluded)
        assert np.all(k_px[v_i] == tr.instance[idx[v_i]])
        assert np.all(np.abs(z[v_i] - d[v_i]) < 0.05 * d[v_i])  # nearest pixel: up to 0.7 px away
        for k in np.unique(tr.instance[idx[v_i]]):  # at the exact sub-pixel position: much closer
            sel = v_i & (tr.instance[idx] == k)
            d_sub = _depth_at(scene.depth_z[t], scene.inst[t], uv[idx[sel]], k)
            rel = np.abs(z[sel] - d_sub) / d_sub
            assert np.isnan(rel).all() or np.nanmedian(rel) < 3e-3
        # hidden and occluded, where the pixel shows the occluder: the point is behind the depth
        shows_occluder = ~v_i & occluded & (k_px == k_first) & (d > 0)
        assert np.all(z[shows_occluder] > d[shows_occluder] * (1 + 1e-3))
        # hidden but unoccluded: a silhouette point whose pixel centre sees another surface or depth
        sil = ~v_i & ~occluded
        assert np.all((k_px[sil] != tr.instance[idx[sil]]) | (np.abs(z[sil] - d[sil]) > 3e-3 * d[sil]) | (d[sil] == 0))
        n_vis += v_i.sum()
        n_hidden += np.sum(~v_i)
        n_silhouette += sil.sum()
        n_behind += shows_occluder.sum()
    assert n_vis > 50 and n_behind > 30
    assert n_silhouette < 0.4 * n_hidden  # objects are ~6 px wide at 80 x 60: many edge vertices


def test_depth_visibility_unit():
    H, W = 10, 12
    u = np.arange(W, dtype=np.float64)
    depth = np.tile(2.0 + 0.1 * u, (H, 1)).astype(np.float32)  # slope 0.1 m per pixel
    depth[:, 9:] = 0.0  # sky
    uv = np.array([[3.4, 4.0], [3.4, 4.0], [5.0, 5.0], [10.0, 5.0], [-3.0, 2.0], [2.0, 2.0]])
    z = np.array([2.0 + 0.34, 2.0 + 0.34 + 0.3, 2.5, 3.0, 2.0, -1.0])
    vis = depth_visibility(uv, z, depth)
    assert vis.tolist() == [True, False, True, False, False, False]


# -- determinism, config, static scenes -----------------------------------------------------------


def _hash(s) -> str:
    h = hashlib.sha256()
    for a in (s.rgb, s.depth_z, s.inst):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def test_determinism_in_process_and_across_processes(scene):
    again = generate_scene(SMALL)
    for name in ("rgb", "depth_z", "inst", "world_from_cam", "K_pix"):
        assert np.array_equal(getattr(scene, name), getattr(again, name)), name
    assert np.array_equal(scene.tracks.xyz, again.tracks.xyz)
    assert np.array_equal(scene.tracks.visible, again.tracks.visible)
    other = generate_scene(replace(SMALL, seed=4))
    assert not np.array_equal(scene.rgb, other.rgb)
    assert not np.array_equal(scene.depth_z, other.depth_z)
    code = textwrap.dedent(f"""
        import hashlib, numpy as np
        from datagen.synthetic import SceneConfig, generate_scene
        s = generate_scene(SceneConfig(**{SMALL.__dict__!r}))
        h = hashlib.sha256()
        for a in (s.rgb, s.depth_z, s.inst):
            h.update(np.ascontiguousarray(a).tobytes())
        print(h.hexdigest())
    """)
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env = dict(os.environ, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=root, timeout=120, check=True
    )
    assert out.stdout.strip().splitlines()[-1] == _hash(scene)


def test_render_cache_is_consistent_across_sizes_models_and_pickling(scene):
    model = scene.model
    t, wfc, K = 1, scene.world_from_cam[1], scene.K_pix[1]
    first = model.render(t, wfc, K, SMALL.width, SMALL.height)
    np.testing.assert_array_equal(first.depth_z, scene.depth_z[1])
    other = SceneModel(replace(SMALL, seed=9))
    other.render(0, wfc, K, SMALL.width, SMALL.height)  # same size, another model in between
    model.render(2, wfc, model.default_K(40, 30), 40, 30)  # another size
    again = model.render(t, wfc, K, SMALL.width, SMALL.height)
    # deepcopy goes through the same __getstate__ as the pickling that spawned workers need
    cloned = copy.deepcopy(model).render(t, wfc, K, SMALL.width, SMALL.height)
    for v in (again, cloned):
        assert np.array_equal(v.rgb, first.rgb) and np.array_equal(v.depth_z, first.depth_z)
        assert np.array_equal(v.inst, first.inst)


@pytest.mark.parametrize(
    "field, value",
    [
        ("seed", -1),
        ("seed", 1.5),
        ("width", 0),
        ("height", True),
        ("num_frames", 0),
        ("fps", 0.0),
        ("fps", float("nan")),
        ("num_rigid", -1),
        ("num_nonrigid", 17),
        ("fov_deg", 180.0),
        ("tracks_per_object", -5),
        ("static_tracks", 2.0),
        ("static_camera", "yes"),
    ],
)
def test_config_validation_names_the_field(field, value):
    with pytest.raises(ValueError, match=rf"SceneConfig\.{field}"):
        SceneConfig(**{field: value})


def test_config_limits_total_objects():
    with pytest.raises(ValueError, match="num_rigid"):
        SceneConfig(num_rigid=10, num_nonrigid=7)


def test_static_scene_has_zero_flow_everywhere():
    cfg = replace(SMALL, num_rigid=0, num_nonrigid=0, seed=5)
    s = generate_scene(cfg)
    assert not s.dynamic.any() and s.instance_poses == {}
    assert np.all(s.inst == 0) and set(np.unique(s.tracks.instance)) == {0}
    assert np.linalg.norm(s.world_from_cam[-1, :3, 3] - s.world_from_cam[0, :3, 3]) > 0.02
    for src, tgt in ((0, 3), (2, 1)):
        flow, valid = s.scene_flow(src, tgt)
        assert np.all(flow == 0.0)
        np.testing.assert_array_equal(valid, s.depth_z[src] > 0)
    cam = generate_scene(replace(cfg, static_camera=True), name="fixed")
    assert cam.name == "fixed"
    assert np.all(cam.world_from_cam == cam.world_from_cam[0]) and np.array_equal(cam.rgb[0], cam.rgb[-1])


def test_rendering_in_a_child_forked_after_gl_use_raises_instead_of_hanging(scene):
    from datagen.synthetic.render import get_offscreen_renderer

    get_offscreen_renderer(8, 8)  # the parent has GL contexts
    pid = os.fork()
    if pid == 0:  # child: must refuse before touching GL
        code = 1
        try:
            get_offscreen_renderer(8, 8)
        except RuntimeError as e:
            code = 0 if "spawn" in str(e) else 2
        os._exit(code)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0
