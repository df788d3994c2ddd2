"""Ground-truth point tracks of mesh vertices: projection and depth-tested visibility."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen.geometry import invert_rigid, nearest_pixels, project, transform_points

__all__ = ["Tracks", "VISIBILITY_REL_TOL", "OCCLUSION_REL_MARGIN", "depth_visibility", "project_tracks"]

#: Constant part of the depth-agreement tolerance (relative). It absorbs the 24-bit depth buffer
#: (< 3e-5 relative up to 20 m with znear 0.05), float32 vertices and the second-order (curvature)
#: residual of the slope term below, and is far below the gap between a surface and whatever hides
#: it in these scenes (objects are >= 0.1 m apart at 2-15 m, i.e. >= 7e-3 relative).
VISIBILITY_REL_TOL = 3e-3


#: A mesh hit nearer than (1 - margin) z along the exact ray to a point occludes it. The point itself
#: lies on its own faces (hit at z up to float64 rounding); real occluders are centimetres nearer.
OCCLUSION_REL_MARGIN = 1e-6


@dataclass
class Tracks:
    """Tracks of N surface points over T frames.

    xyz (T, N, 3) float64 world metres; uv (T, N, 2) float64 OpenCV pixels (NaN where the point is
    behind the camera); valid (T, N) bool: the point exists and is in front of the camera (z > 0);
    visible (T, N) bool: valid, inside the image and not occluded; instance (N,) int instance id of
    each point (0 = static world). Row n is the same physical point (a mesh vertex) in every frame.
    """

    xyz: np.ndarray
    uv: np.ndarray
    visible: np.ndarray
    valid: np.ndarray
    instance: np.ndarray


def project_tracks(xyz: np.ndarray, world_from_cam: np.ndarray, K_pix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project world points xyz (N, 3) into one camera: (uv (N, 2), z (N,) planar depth)."""
    return project(transform_points(invert_rigid(world_from_cam), xyz), K_pix)


def depth_visibility(
    uv: np.ndarray,
    z: np.ndarray,
    depth_z: np.ndarray,
    rel_tol: float = VISIBILITY_REL_TOL,
    inst: np.ndarray | None = None,
    point_inst: np.ndarray | None = None,
) -> np.ndarray:
    """Depth agreement (N,) bool of points at pixel positions uv (N, 2) with planar depth z (N,) in a
    rendering with depth_z (H, W) (and, optionally, instance ids inst (H, W) and the points' own
    instance ids point_inst (N,), which must then match at the pixel).

    A point agrees when z > 0, its nearest pixel (round half to even) lies inside the image, that
    pixel has depth d > 0, and |z - d| <= rel_tol d + |g_u| |du| + |g_v| |dv|. The slope terms
    account for the nearest pixel centre lying up to half a pixel from uv per axis (du, dv): on a
    surface seen at a grazing angle the depth changes by more than a few 1e-3 per half pixel (a ground
    plane 5 m away seen from 1.8 m high changes by ~2% per pixel at 160 px width). g_u, g_v are the
    surface's own depth slopes per pixel at that pixel: the one-sided difference (to a valid
    neighbour) of smaller magnitude, so that a depth edge next to the pixel does not widen the band.
    """
    uv = np.asarray(uv, dtype=np.float64)
    z = np.asarray(z, dtype=np.float64)
    D = np.asarray(depth_z, dtype=np.float64)
    H, W = D.shape
    ok, row, col = nearest_pixels(uv, z, H, W)
    c, r = col[ok], row[ok]
    d = D[r, c]

    def slope(dr: int, dc: int) -> np.ndarray:
        best = np.full(len(d), np.inf)
        for sgn in (-1, 1):
            rr, cc = r + sgn * dr, c + sgn * dc
            inside = (rr >= 0) & (rr < H) & (cc >= 0) & (cc < W)
            nb = np.zeros(len(d))
            nb[inside] = D[rr[inside], cc[inside]]
            g = np.where(inside & (nb > 0), np.abs(nb - d), np.inf)
            best = np.minimum(best, g)
        return np.where(np.isfinite(best), best, 0.0)

    du = np.abs(uv[ok, 0] - c)
    dv = np.abs(uv[ok, 1] - r)
    tol = rel_tol * d + slope(0, 1) * du + slope(1, 0) * dv
    agree = (d > 0) & (np.abs(z[ok] - d) <= tol)
    if inst is not None:
        agree &= np.asarray(inst)[r, c] == np.asarray(point_inst)[ok]
    vis = np.zeros(len(uv), dtype=bool)
    vis[np.nonzero(ok)[0]] = agree
    return vis
