"""Hand-built synthetic geometry for the sensor-simulator tests (tests/loaders/test_loader_sensors.py).

Everything here is independent ground truth: pinhole intrinsics, the rays through the integer pixel
centres, and analytic scenes (fronto-parallel planes, a sphere of constant range around the camera
centre, vertical step edges, tilted planes). Nothing is computed by the code under test."""

from __future__ import annotations

import math

import numpy as np
import torch

H, W = 240, 320
FX = FY = 200.0
CX, CY = 160.0, 120.0  # integer: row CY has y = 0 exactly, column CX has x = 0 exactly


def pinhole(fx: float = FX, fy: float = FY, cx: float = CX, cy: float = CY) -> np.ndarray:
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def rays(K: np.ndarray, h: int = H, w: int = W) -> tuple[np.ndarray, np.ndarray]:
    """x = (u - cx) / fx, y = (v - cy) / fy at the integer pixel centres (u, v), (h, w) float64."""
    u = np.arange(w, dtype=np.float64)[None, :]
    v = np.arange(h, dtype=np.float64)[:, None]
    x = np.broadcast_to((u - K[0, 2]) / K[0, 0], (h, w))
    y = np.broadcast_to((v - K[1, 2]) / K[1, 1], (h, w))
    return np.array(x), np.array(y)


def ray_norm(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """|(x, y, 1)|: depth along the ray = z * ray_norm."""
    return np.sqrt(x * x + y * y + 1.0)


class Views:
    """N views of one (h, w) grid with their K, rays, z depth and validity, ready for the simulators."""

    def __init__(self, depth_z: np.ndarray, valid: np.ndarray | None = None, K: np.ndarray | None = None):
        depth_z = np.asarray(depth_z, dtype=np.float64)
        if depth_z.ndim == 2:
            depth_z = depth_z[None]
        self.N, self.h, self.w = depth_z.shape
        Ks = pinhole() if K is None else np.asarray(K, dtype=np.float64)
        if Ks.ndim == 2:
            Ks = np.broadcast_to(Ks, (self.N, 3, 3))
        self.K = np.array(Ks)
        xs, ys = zip(*(rays(k, self.h, self.w) for k in self.K))
        self.x, self.y = np.stack(xs), np.stack(ys)
        self.valid = (depth_z > 0) if valid is None else np.broadcast_to(np.asarray(valid, bool), depth_z.shape).copy()
        self.z = np.where(self.valid, depth_z, 0.0)
        self.norm = ray_norm(self.x, self.y)
        self.range = self.z * self.norm  # true depth along the camera ray

    # torch views of the inputs, in the dtypes the loader gives
    def t(self):
        f32 = torch.float32
        return {
            "depth_z": torch.tensor(self.z, dtype=f32),
            "valid": torch.tensor(self.valid),
            "x": torch.tensor(self.x, dtype=f32),
            "y": torch.tensor(self.y, dtype=f32),
            "K": torch.tensor(self.K, dtype=torch.float64),
        }

    def repeat(self, n: int) -> Views:
        rep = lambda a: np.concatenate([a] * n)
        return Views(rep(self.z), rep(self.valid), rep(self.K))


def seeds(n: int, base: int = 12345) -> torch.Tensor:
    """n distinct 32-bit seeds (a fixed arithmetic pattern, nothing random)."""
    return (torch.arange(n, dtype=torch.int64) * 2654435761 + base) % (1 << 32)


def plane(z: float, n: int = 1, K: np.ndarray | None = None, h: int = H, w: int = W) -> Views:
    """Fronto-parallel plane at depth z."""
    return Views(np.full((n, h, w), float(z)), K=K)


def sphere(R: float, n: int = 1, K: np.ndarray | None = None, h: int = H, w: int = W) -> Views:
    """A sphere of radius R centred on the camera: the range along every ray is exactly R (z = R / |ray|)."""
    Kk = pinhole() if K is None else K
    x, y = rays(Kk, h, w)
    return Views(np.broadcast_to(R / ray_norm(x, y), (n, h, w)).copy(), K=K)


def step_edge(z_left: float, z_right: float, col: int, n: int = 1, h: int = H, w: int = W) -> Views:
    """Plane z_left for columns u < col, z_right for u >= col."""
    z = np.where(np.arange(w)[None, :] < col, z_left, z_right) * np.ones((h, 1))
    return Views(np.broadcast_to(z, (n, h, w)).copy())


def ramp(z0: float, z1: float, n: int = 1, h: int = H, w: int = W) -> Views:
    """z varying linearly with the column from z0 (u = 0) to z1 (u = w - 1): a smooth tilted surface."""
    z = z0 + (z1 - z0) * np.arange(w)[None, :] / (w - 1) * np.ones((h, 1))
    return Views(np.broadcast_to(z, (n, h, w)).copy())


def binomial_tol(n: int, p: float, k: float = 4.0) -> float:
    """k standard errors of a binomial fraction."""
    return k * math.sqrt(max(p * (1 - p), 1e-12) / n)


def std_rel_tol_ok(n: int, rel: float, k: float = 3.5) -> bool:
    """Whether a relative tolerance ``rel`` on a sample std of n Gaussian draws is >= k standard errors
    (relative SE of the std ~ 1 / sqrt(2 n)): guards against tests that silently became too tight."""
    return rel >= k / math.sqrt(2 * n)


def rotvec_from_quat(q: np.ndarray) -> np.ndarray:
    """(..., 4) x y z w unit quaternions -> (..., 3) rotation vectors (radians), independently of the code
    under test: theta = 2 atan2(|v|, w), axis = v / |v|."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.where(q[..., 3:] < 0, -q, q)  # q and -q are the same rotation: take the angle in [0, pi]
    v, w = q[..., :3], q[..., 3:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    th = 2.0 * np.arctan2(s, w)
    fac = np.where(s > 1e-15, th / np.maximum(s, 1e-300), 2.0)
    return v * fac


def quat_conj(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([-q[..., :3], q[..., 3:]], -1)


def quat_mul_np(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a b (x y z w), written from the definition."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by + ay * bw + az * bx - ax * bz,
            aw * bz + az * bw + ax * by - ay * bx,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        -1,
    )


def random_unit_quats(shape, rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=(*shape, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:] < 0, -q, q)


def beam_pixels(
    elevations_deg,
    az_res_deg: float,
    K: np.ndarray = None,
    h: int = H,
    w: int = W,
    offset=(0.0, 0.0, 0.0),
    plane_z: float | None = None,
) -> list[dict]:
    """The analytic beams of a spinning LiDAR that land in the image: ring k at elevation e_k, azimuth
    a = j * da, direction d = (cos e sin a, -sin e, cos e cos a) from the scanner centre ``offset``.

    Without an offset the pixel is the projection of d; with one (``plane_z`` required) the beam hits the
    plane z = plane_z at o + s d, s = (plane_z - o_z) / d_z, and the pixel is that point's projection.
    Each beam: ring, j, pixel (v, u), its sub-pixel distance to a rounding boundary (``margin``, pixels)
    and the range s from the scanner (None without a plane)."""
    K = pinhole() if K is None else K
    o = np.asarray(offset, dtype=np.float64)
    da = math.radians(az_res_deg)
    out = []
    jmax = math.ceil(math.pi / 2 / da)
    for k, e in enumerate(elevations_deg):
        er = math.radians(e)
        for j in range(-jmax, jmax + 1):
            a = j * da
            d = np.array([math.cos(er) * math.sin(a), -math.sin(er), math.cos(er) * math.cos(a)])
            if plane_z is None:
                if d[2] <= 1e-9:
                    continue
                X, s = d, None
            else:
                if d[2] <= 1e-9:
                    continue
                s = (plane_z - o[2]) / d[2]
                X = o + s * d
                if X[2] <= 1e-9:
                    continue
            fu = K[0, 0] * X[0] / X[2] + K[0, 1] * X[1] / X[2] + K[0, 2]
            fv = K[1, 1] * X[1] / X[2] + K[1, 2]
            u, v = math.floor(fu + 0.5), math.floor(fv + 0.5)
            if 0 <= u < w and 0 <= v < h:
                margin = min(abs(fu + 0.5 - round(fu + 0.5)), abs(fv + 0.5 - round(fv + 0.5)))
                out.append({"ring": k, "j": j, "pix": (v, u), "margin": margin, "s": s})
    return out


def azimuth_steps_in_fov(az_res_deg: float, K: np.ndarray = None, w: int = W) -> int:
    """Number of azimuths j * da whose horizon pixel round(cx + fx tan a) lies in [0, w): the azimuths
    a in [atan((-0.5 - cx) / fx), atan((w - 0.5 - cx) / fx))."""
    K = pinhole() if K is None else K
    da = math.radians(az_res_deg)
    lo = math.atan((-0.5 - K[0, 2]) / K[0, 0]) / da
    hi = math.atan((w - 0.5 - K[0, 2]) / K[0, 0]) / da
    return (math.ceil(hi) - 1) - math.ceil(lo) + 1
