"""Vectorised Moller-Trumbore ray casting against triangle meshes (NumPy, float64, chunked).

Used for the analytic scene flow of deforming meshes (which face and barycentric point a pixel sees)
and, in the tests, as an independent visibility oracle for the rasteriser. Back faces are culled by
default to match the renderer (pyrender culls them in its segmentation pass); meshes are wound
counter-clockwise seen from outside.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen.geometry import invert_rigid, project, transform_points

__all__ = ["RayHits", "intersect_pairs", "raycast_mesh", "raycast_camera_pixels"]

#: Barycentric slack: rays through an edge or a vertex hit (at least one of) the adjacent faces.
BARY_EPS = 1e-9


@dataclass
class RayHits:
    """Nearest hits of N rays: hit (N,) bool; t (N,) float64 ray parameter (inf on a miss; the distance
    when the directions are unit, the planar depth for :func:`raycast_camera_pixels`); face (N,) int64
    (-1 on a miss); bary (N, 3) float64 weights of the face's three vertices (zeros on a miss)."""

    hit: np.ndarray
    t: np.ndarray
    face: np.ndarray
    bary: np.ndarray

    def points(self, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
        """(N, 3) barycentric combination of the hit faces' vertices (any vertex positions with the same
        topology, e.g. the deformed mesh at another time); NaN on misses."""
        out = np.full((len(self.hit), 3), np.nan)
        h = self.hit
        tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)[self.face[h]]]  # (n, 3, 3)
        out[h] = np.einsum("nk,nkc->nc", self.bary[h], tri)
        return out


def intersect_pairs(
    orig: np.ndarray,
    dirs: np.ndarray,
    v0: np.ndarray,
    v1: np.ndarray,
    v2: np.ndarray,
    cull_back_faces: bool = True,
    t_min: float = 1e-9,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Moller-Trumbore for P (ray, triangle) pairs, all arrays (P, 3). Returns (ok (P,) bool,
    t (P,), u (P,), v (P,)) with the hit at v0 + u (v1 - v0) + v (v2 - v0) = orig + t dirs."""
    e1, e2 = v1 - v0, v2 - v0
    pvec = np.cross(dirs, e2)
    det = np.einsum("pc,pc->p", e1, pvec)
    scale = np.linalg.norm(e1, axis=-1) * np.linalg.norm(e2, axis=-1) * np.linalg.norm(dirs, axis=-1)
    ok = det > 1e-12 * scale if cull_back_faces else np.abs(det) > 1e-12 * scale
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        tvec = orig - v0
        u = np.einsum("pc,pc->p", tvec, pvec) * inv
        qvec = np.cross(tvec, e1)
        v = np.einsum("pc,pc->p", dirs, qvec) * inv
        t = np.einsum("pc,pc->p", e2, qvec) * inv
    ok &= (u >= -BARY_EPS) & (v >= -BARY_EPS) & (u + v <= 1.0 + BARY_EPS) & (t > t_min)
    return ok, t, u, v


def _nearest(
    n_rays: int, ray_idx: np.ndarray, face_idx: np.ndarray, t: np.ndarray, u: np.ndarray, v: np.ndarray, out: RayHits
) -> None:
    """Keep, per ray, the hit with the smallest t (ties: lowest face index); update ``out`` in place."""
    if len(ray_idx) == 0:
        return
    order = np.lexsort((face_idx, t, ray_idx))
    r = ray_idx[order]
    first = np.ones(len(r), dtype=bool)
    first[1:] = r[1:] != r[:-1]
    sel = order[first]
    r = ray_idx[sel]
    better = t[sel] < out.t[r]
    r, sel = r[better], sel[better]
    out.hit[r] = True
    out.t[r] = t[sel]
    out.face[r] = face_idx[sel]
    out.bary[r] = np.stack([1.0 - u[sel] - v[sel], u[sel], v[sel]], axis=-1)


def _empty_hits(n: int) -> RayHits:
    return RayHits(np.zeros(n, bool), np.full(n, np.inf), np.full(n, -1, np.int64), np.zeros((n, 3)))


def raycast_mesh(
    origins: np.ndarray,
    dirs: np.ndarray,
    vertices: np.ndarray,
    faces: np.ndarray,
    cull_back_faces: bool = True,
    max_pairs: int = 1_000_000,
) -> RayHits:
    """Nearest hits of rays origins (N, 3) + t dirs (N, 3) on a mesh (vertices (V, 3), faces (F, 3)),
    by brute force over all (ray, face) pairs in chunks of at most ``max_pairs``."""
    O = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
    D = np.asarray(dirs, dtype=np.float64).reshape(-1, 3)
    Vt = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    N = len(O)
    out = _empty_hits(N)
    if N == 0 or len(F) == 0:
        return out
    v0, v1, v2 = Vt[F[:, 0]], Vt[F[:, 1]], Vt[F[:, 2]]
    chunk = max(1, max_pairs // len(F))
    for a in range(0, N, chunk):
        b = min(N, a + chunk)
        ri = np.repeat(np.arange(a, b), len(F))
        fi = np.tile(np.arange(len(F)), b - a)
        ok, t, u, v = intersect_pairs(O[ri], D[ri], v0[fi], v1[fi], v2[fi], cull_back_faces)
        _nearest(N, ri[ok], fi[ok], t[ok], u[ok], v[ok], out)
    return out


def raycast_camera_pixels(
    uv: np.ndarray,
    K_pix: np.ndarray,
    world_from_cam: np.ndarray,
    vertices_world: np.ndarray,
    faces: np.ndarray,
    cull_back_faces: bool = True,
    max_pairs: int = 4_000_000,
) -> RayHits:
    """Nearest hits of the rays through pixel positions uv (N, 2) (OpenCV pixels) of a pinhole camera
    (K_pix (3, 3), world_from_cam (4, 4) OpenCV axes) on a mesh in world coordinates. The rays are cast
    in the camera frame with directions K^-1 (u, v, 1), so ``t`` is the planar depth z of the hit.

    Only (pixel, face) pairs whose pixel lies in the face's projected bounding box are tested (faces
    reaching behind the camera are always tested), which makes dense queries cheap."""
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    F = np.asarray(faces, dtype=np.int64)
    N = len(uv)
    out = _empty_hits(N)
    if N == 0 or len(F) == 0:
        return out
    Vc = transform_points(invert_rigid(world_from_cam), vertices_world)
    puv, z = project(Vc, K_pix)
    tri_uv = puv[F]  # (F, 3, 2), NaN for vertices behind the camera
    behind = np.any(z[F] <= 1e-9, axis=1)
    margin = 1e-3
    lo = np.where(behind[:, None], -np.inf, np.nanmin(np.where(behind[:, None, None], 0.0, tri_uv), axis=1) - margin)
    hi = np.where(behind[:, None], np.inf, np.nanmax(np.where(behind[:, None, None], 0.0, tri_uv), axis=1) + margin)
    Kinv = np.linalg.inv(np.asarray(K_pix, dtype=np.float64))
    D = np.concatenate([uv, np.ones((N, 1))], axis=1) @ Kinv.T
    D = D / D[:, 2:3]
    v0, v1, v2 = Vc[F[:, 0]], Vc[F[:, 1]], Vc[F[:, 2]]
    chunk = max(1, max_pairs // len(F))
    for a in range(0, N, chunk):
        b = min(N, a + chunk)
        q = uv[a:b]
        cand = (
            (q[:, None, 0] >= lo[None, :, 0])
            & (q[:, None, 0] <= hi[None, :, 0])
            & (q[:, None, 1] >= lo[None, :, 1])
            & (q[:, None, 1] <= hi[None, :, 1])
        )
        ri, fi = np.nonzero(cand)
        ri = ri + a
        ok, t, u, v = intersect_pairs(np.zeros((len(ri), 3)), D[ri], v0[fi], v1[fi], v2[fi], cull_back_faces)
        _nearest(N, ri[ok], fi[ok], t[ok], u[ok], v[ok], out)
    return out
