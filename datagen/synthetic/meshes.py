"""Procedural meshes and textures (pure NumPy, no rendering state).

Every surface is built as a parametric grid ``P[i, j]`` whose triangles are wound counter-clockwise
seen from outside (normal ``dP/di x dP/dj`` points out). The winding matters: pyrender culls back
faces in its segmentation pass whatever the material says, so a mesh seen from inside would be
invisible there. Coordinates are metres in the mesh's own frame; texture coordinates may exceed
[0, 1] (textures repeat).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "TexturedMesh",
    "procedural_texture",
    "grid_surface",
    "concat_meshes",
    "box_mesh",
    "sphere_mesh",
    "cylinder_mesh",
    "tube_rest_mesh",
    "vertex_normals",
    "weld_index",
    "sample_texture",
]


@dataclass
class TexturedMesh:
    """A triangle mesh with one texture.

    vertices (V, 3) float64 metres; faces (F, 3) int64, counter-clockwise seen from outside;
    uv (V, 2) float64 texture coordinates (u right, v up, repeating); texture (S, S, 3) uint8 RGB;
    weld (V,) int64: index of the representative of each vertex's position (seams and poles share
    one), used to smooth normals across seams; smooth: whether normals are averaged per position
    (False keeps the flat faces of boxes sharp).
    """

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    texture: np.ndarray
    weld: np.ndarray
    smooth: bool = True

    def normals(self, vertices: np.ndarray | None = None) -> np.ndarray:
        """Unit vertex normals (V, 3) of this mesh, or of the same topology with other ``vertices``."""
        V = self.vertices if vertices is None else vertices
        return vertex_normals(V, self.faces, self.weld if self.smooth else None)


# ----------------------------------------------------------------------------------------------------
# Textures
# ----------------------------------------------------------------------------------------------------


def _value_noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """(size, size) float64 in [0, 1]: bilinear interpolation of a random (cells+1)^2 lattice."""
    grid = rng.random((cells + 1, cells + 1))
    x = np.linspace(0.0, cells, size, endpoint=False) + 0.5 * cells / size
    i0 = np.floor(x).astype(np.int64)
    f = x - i0
    f = f * f * (3 - 2 * f)  # smoothstep: no visible lattice creases
    rows = grid[i0] * (1 - f)[:, None] + grid[i0 + 1] * f[:, None]
    return rows[:, i0] * (1 - f)[None, :] + rows[:, i0 + 1] * f[None, :]


def procedural_texture(
    rng: np.random.Generator, size: int = 256, checks: int = 8, base_rgb: np.ndarray | None = None
) -> np.ndarray:
    """A non-uniform texture (size, size, 3) uint8: a two-colour checkerboard of ``checks`` x ``checks``
    cells, modulated by multi-octave value noise (per channel), plus fine per-texel grain. Rich enough
    for feature matching and for JPEG round trips to be a real test."""
    if base_rgb is None:
        base_rgb = rng.uniform(0.25, 0.95, size=3)
    base = np.asarray(base_rgb, dtype=np.float64)
    other = np.clip(base * rng.uniform(0.35, 0.65) + rng.uniform(-0.1, 0.1, size=3), 0.0, 1.0)
    ii, jj = np.mgrid[0:size, 0:size]
    cell = max(size // checks, 1)
    checker = ((ii // cell + jj // cell) % 2).astype(np.float64)
    img = base * checker[..., None] + other * (1.0 - checker[..., None])
    noise = np.zeros((size, size, 3))
    amp = 0.5
    for octave_cells in (4, 8, 16, 32):
        for c in range(3):
            noise[..., c] += amp * (_value_noise(rng, size, octave_cells) - 0.5)
        amp *= 0.6
    grain = rng.uniform(-0.04, 0.04, size=(size, size, 1))
    img = img * (1.0 + 0.6 * noise) + grain
    return np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)


def sample_texture(texture: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Nearest-texel colours (N, 3) uint8 at uv (N, 2) (repeating). v = 0 is the image's bottom row:
    pyrender flips the source rows on upload, so OpenGL's v = 0 is the last row of the array."""
    S_h, S_w = texture.shape[:2]
    u = np.mod(uv[:, 0], 1.0)
    v = np.mod(uv[:, 1], 1.0)
    col = np.minimum((u * S_w).astype(np.int64), S_w - 1)
    row = np.minimum(((1.0 - v) * S_h).astype(np.int64), S_h - 1)
    return texture[row, col]


# ----------------------------------------------------------------------------------------------------
# Topology helpers
# ----------------------------------------------------------------------------------------------------


def weld_index(vertices: np.ndarray, decimals: int = 9) -> np.ndarray:
    """(V,) int64: for each vertex, the index of the first vertex at the same position (rounded)."""
    key = np.round(np.asarray(vertices, dtype=np.float64), decimals) + 0.0  # +0.0: -0.0 -> 0.0
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return first[inverse.reshape(-1)].astype(np.int64)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray, weld: np.ndarray | None = None) -> np.ndarray:
    """Area-weighted unit vertex normals (V, 3); with ``weld`` (V,), vertices sharing a representative
    get the same normal. Isolated vertices get (0, 0, 1)."""
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces)
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])  # length = 2 * area
    acc = np.zeros_like(V)
    for k in range(3):
        np.add.at(acc, F[:, k] if weld is None else weld[F[:, k]], fn)
    if weld is not None:
        acc = acc[weld]
    n = np.linalg.norm(acc, axis=-1, keepdims=True)
    out = np.where(n > 1e-300, acc / np.maximum(n, 1e-300), np.array([0.0, 0.0, 1.0]))
    return out


def grid_surface(P: np.ndarray, uv: np.ndarray, min_area: float = 1e-14) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Triangulate a parametric grid P (nu, nv, 3) with texture coordinates uv (nu, nv, 2).

    Returns (vertices (nu*nv, 3), faces (F, 3) int64, uv (nu*nv, 2)); each grid cell gives two
    triangles with normal along dP/di x dP/dj; degenerate triangles (poles) are dropped.
    """
    nu, nv = P.shape[:2]
    idx = np.arange(nu * nv).reshape(nu, nv)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]).astype(np.int64)
    V = P.reshape(-1, 3).astype(np.float64)
    area2 = np.linalg.norm(np.cross(V[faces[:, 1]] - V[faces[:, 0]], V[faces[:, 2]] - V[faces[:, 0]]), axis=-1)
    return V, faces[area2 > min_area], uv.reshape(-1, 2).astype(np.float64)


def _assemble(
    surfaces: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Concatenate grid surfaces; weld positions only within each surface (keeps sharp edges apart)."""
    Vs, Fs, UVs, Ws = [], [], [], []
    off = 0
    for V, F, UV in surfaces:
        Vs.append(V)
        Fs.append(F + off)
        UVs.append(UV)
        Ws.append(weld_index(V) + off)
        off += len(V)
    return np.concatenate(Vs), np.concatenate(Fs), np.concatenate(UVs), np.concatenate(Ws)


def concat_meshes(meshes: list[TexturedMesh]) -> tuple[np.ndarray, np.ndarray]:
    """Geometry of several meshes as one: (vertices (sum V, 3), faces (sum F, 3) with offsets)."""
    Vs, Fs, off = [], [], 0
    for m in meshes:
        Vs.append(m.vertices)
        Fs.append(m.faces + off)
        off += len(m.vertices)
    if not Vs:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    return np.concatenate(Vs), np.concatenate(Fs)


# ----------------------------------------------------------------------------------------------------
# Shapes
# ----------------------------------------------------------------------------------------------------

#: For each box face: (outward normal axis, sign, u axis, v axis) with u x v = outward normal.
_BOX_FACES = [
    (0, +1, 1, 2),
    (0, -1, 2, 1),
    (1, +1, 2, 0),
    (1, -1, 0, 2),
    (2, +1, 0, 1),
    (2, -1, 1, 0),
]


def box_mesh(extents, texture: np.ndarray, n: int = 8, texel_metres: float | None = None) -> TexturedMesh:
    """Axis-aligned box centred at the origin, extents (3,) metres, each face an n x n grid (so that
    faces carry interior vertices to track). Texture coordinates span [0, 1] per face, or
    extent / ``texel_metres`` when given (a constant texture density on large walls)."""
    ext = np.asarray(extents, dtype=np.float64)
    half = ext / 2.0
    s = np.linspace(-1.0, 1.0, n + 1)
    A, B = np.meshgrid(s, s, indexing="ij")
    surfaces = []
    for ax, sign, ua, va in _BOX_FACES:
        P = np.zeros((n + 1, n + 1, 3))
        P[..., ax] = sign * half[ax]
        P[..., ua] = A * half[ua]
        P[..., va] = B * half[va]
        su = 1.0 if texel_metres is None else ext[ua] / texel_metres
        sv = 1.0 if texel_metres is None else ext[va] / texel_metres
        uv = np.stack([(A + 1) / 2 * su, (B + 1) / 2 * sv], axis=-1)
        surfaces.append(grid_surface(P, uv))
    V, F, UV, W = _assemble(surfaces)
    return TexturedMesh(V, F, UV, texture, W, smooth=False)


def sphere_mesh(radius: float, texture: np.ndarray, n_lat: int = 16, n_lon: int = 24) -> TexturedMesh:
    """Latitude-longitude sphere centred at the origin (poles on z)."""
    phi = np.linspace(0.0, np.pi, n_lat + 1)
    theta = np.linspace(0.0, 2 * np.pi, n_lon + 1)
    PH, TH = np.meshgrid(phi, theta, indexing="ij")
    P = radius * np.stack([np.sin(PH) * np.cos(TH), np.sin(PH) * np.sin(TH), np.cos(PH)], axis=-1)
    uv = np.stack([TH / (2 * np.pi) * 2.0, 1.0 - PH / np.pi], axis=-1)
    V, F, UV, W = _assemble([grid_surface(P, uv)])
    return TexturedMesh(V, F, UV, texture, W, smooth=True)


def _disk(radius: float, z: float, up: bool, n_rad: int, n_around: int) -> tuple:
    rho = np.linspace(0.0, 1.0, n_rad + 1)
    theta = np.linspace(0.0, 2 * np.pi, n_around + 1)
    R, TH = np.meshgrid(rho, theta, indexing="ij")
    P = np.stack([radius * R * np.cos(TH), radius * R * np.sin(TH), np.full_like(R, z)], axis=-1)
    uv = np.stack([0.5 + 0.5 * R * np.cos(TH), 0.5 + 0.5 * R * np.sin(TH)], axis=-1)
    if not up:  # d/drho x d/dtheta = +z; swap the parameters for a downward normal
        P, uv = P.transpose(1, 0, 2), uv.transpose(1, 0, 2)
    return grid_surface(P, uv)


def cylinder_mesh(
    radius: float, height: float, texture: np.ndarray, n_around: int = 24, n_height: int = 8, n_cap: int = 3
) -> TexturedMesh:
    """Closed cylinder along z centred at the origin (side, top and bottom caps as separate surfaces)."""
    theta = np.linspace(0.0, 2 * np.pi, n_around + 1)
    z = np.linspace(-height / 2, height / 2, n_height + 1)
    TH, Z = np.meshgrid(theta, z, indexing="ij")  # d/dtheta x d/dz = outward radial
    P = np.stack([radius * np.cos(TH), radius * np.sin(TH), Z], axis=-1)
    uv = np.stack([TH / (2 * np.pi) * 3.0, (Z + height / 2) / max(height, 1e-9)], axis=-1)
    side = grid_surface(P, uv)
    V, F, UV, W = _assemble(
        [side, _disk(radius, height / 2, True, n_cap, n_around), _disk(radius, -height / 2, False, n_cap, n_around)]
    )
    return TexturedMesh(V, F, UV, texture, W, smooth=True)  # welds stay within a surface: sharp rims


def tube_rest_mesh(
    texture: np.ndarray, n_along: int = 32, n_around: int = 24, n_cap: int = 3
) -> tuple[TexturedMesh, np.ndarray]:
    """Topology of a closed tube for deformation: returns (mesh, params (V, 3)) with params
    (s, theta, rho) per vertex: s in [0, 1] along the axis, theta around it, rho in [0, 1] the radial
    fraction (1 on the side, < 1 on the end caps). The mesh's vertices are the rest shape of a unit
    tube (radius 1, length 1 along z) and are replaced by the deformation at each time."""
    theta = np.linspace(0.0, 2 * np.pi, n_around + 1)
    s = np.linspace(0.0, 1.0, n_along + 1)
    TH, S = np.meshgrid(theta, s, indexing="ij")  # d/dtheta x d/ds = outward
    side = np.stack([TH, S, np.ones_like(S)], axis=-1)  # (theta, s, rho)
    side_uv = np.stack([TH / (2 * np.pi) * 2.0, S * 3.0], axis=-1)

    rho = np.linspace(0.0, 1.0, n_cap + 1)
    R, THc = np.meshgrid(rho, theta, indexing="ij")  # d/drho x d/dtheta = +z for the top cap
    cap_uv = np.stack([0.5 + 0.5 * R * np.cos(THc), 0.5 + 0.5 * R * np.sin(THc)], axis=-1)
    top = np.stack([THc, np.ones_like(R), R], axis=-1)
    bottom = np.stack([THc, np.zeros_like(R), R], axis=-1).transpose(1, 0, 2)

    def rest(p):  # (theta, s, rho) -> unit tube position
        return np.stack([p[..., 2] * np.cos(p[..., 0]), p[..., 2] * np.sin(p[..., 0]), p[..., 1]], axis=-1)

    surfaces, params = [], []
    for p, uv in ((side, side_uv), (top, cap_uv), (bottom, cap_uv.transpose(1, 0, 2))):
        surfaces.append(grid_surface(rest(p), uv))
        params.append(p.reshape(-1, 3))
    V, F, UV, W = _assemble(surfaces)
    prm = np.concatenate(params)
    params_stq = np.stack([prm[:, 1], prm[:, 0], prm[:, 2]], axis=-1)  # (s, theta, rho)
    return TexturedMesh(V, F, UV, texture, W, smooth=True), params_stq
