"""Motion models, all smooth analytic functions of time ``tau`` in seconds (defined for any real tau):
rigid object poses, non-rigid deformations, and the default camera path.

World frame: metres, z up, the ground is the plane z = 0. Poses are ``world_from_object`` (4, 4);
camera poses are ``world_from_cam`` (4, 4) with OpenCV camera axes (x right, y down, z forward).
Parameters are drawn by the ``sample`` class methods from a caller-provided generator, so that a
scene is a deterministic function of its seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen.geometry import quat_to_rotmat

__all__ = [
    "axis_angle_to_rotmat",
    "look_at_world_from_cam",
    "RigidMotion",
    "TubeDeformation",
    "BlobDeformation",
    "CameraPath",
]


def axis_angle_to_rotmat(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation (3, 3) by ``angle`` radians about the unit ``axis`` (3,), via an xyzw quaternion."""
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    q = np.concatenate([axis * np.sin(angle / 2.0), [np.cos(angle / 2.0)]])
    return quat_to_rotmat(q, order="xyzw")


def look_at_world_from_cam(eye: np.ndarray, target: np.ndarray, up=(0.0, 0.0, 1.0), roll: float = 0.0) -> np.ndarray:
    """``world_from_cam`` (4, 4), OpenCV axes: camera at ``eye`` (3,) looking at ``target`` (3,), image
    x axis horizontal (perpendicular to ``up``) before a ``roll`` (radians) about the optical axis."""
    eye = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, dtype=np.float64))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)  # y down
    c, s = np.cos(roll), np.sin(roll)
    x, y = c * x + s * y, -s * x + c * y
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


@dataclass(frozen=True)
class RigidMotion:
    """Pose of a rigid object: the centre moves on a Lissajous curve around ``anchor`` (x, y) and bobs
    above ``base_z`` (never lower, so the object stays above the ground); the orientation spins about a
    fixed axis at a constant rate. Speeds are a few tenths of m/s and rad/s."""

    anchor: np.ndarray  # (3,) world; z = base height of the centre
    amp: np.ndarray  # (3,) metres
    omega: np.ndarray  # (3,) rad/s
    phase: np.ndarray  # (3,) rad
    R0: np.ndarray  # (3, 3) initial orientation
    spin_axis: np.ndarray  # (3,) unit
    spin_rate: float  # rad/s

    @classmethod
    def sample(cls, rng: np.random.Generator, anchor_xy, base_z: float, max_offset: float) -> "RigidMotion":
        amp = np.array(
            [rng.uniform(0.5, 1.0) * max_offset, rng.uniform(0.5, 1.0) * max_offset, rng.uniform(0.03, 0.15)]
        )
        omega = rng.uniform(0.8, 2.0, size=3)
        phase = rng.uniform(0.0, 2 * np.pi, size=3)
        R0 = axis_angle_to_rotmat(_unit(rng), rng.uniform(0.0, np.pi))
        spin_axis = _unit(rng)
        spin_rate = rng.uniform(0.4, 1.2) * rng.choice([-1.0, 1.0])
        anchor = np.array([anchor_xy[0], anchor_xy[1], base_z], dtype=np.float64)
        return cls(anchor, amp, omega, phase, R0, spin_axis, float(spin_rate))

    def pose(self, tau: float) -> np.ndarray:
        """world_from_object (4, 4) at time ``tau`` seconds."""
        s = np.sin(self.omega * tau + self.phase)
        offset = self.amp * np.array([s[0], s[1], 1.0 + s[2]])
        T = np.eye(4)
        T[:3, :3] = axis_angle_to_rotmat(self.spin_axis, self.spin_rate * tau) @ self.R0
        T[:3, 3] = self.anchor + offset
        return T


@dataclass(frozen=True)
class TubeDeformation:
    """A standing tube that bends (the centreline tilts quadratically in s, toward a turning azimuth),
    twists (rotation about the axis growing along s) and pulses (a radius wave travelling up the
    tube). Every term is smooth in time and none is affine in the rest coordinates.

    Rest coordinates per vertex: (s in [0, 1] along the axis, theta around it, rho in [0, 1] radial
    fraction, 1 on the side)."""

    base: np.ndarray  # (3,) world position of the bottom centre
    length: float
    radius: float
    bend_amp: float
    bend_omega: float
    bend_phase: float
    bend_azimuth: float
    bend_azimuth_rate: float
    twist_amp: float
    twist_omega: float
    twist_phase: float
    pulse_amp: float
    pulse_waves: float
    pulse_omega: float
    pulse_phase: float

    @classmethod
    def sample(cls, rng: np.random.Generator, base_xy) -> "TubeDeformation":
        return cls(
            base=np.array([base_xy[0], base_xy[1], 0.03]),
            length=rng.uniform(0.8, 1.2),
            radius=rng.uniform(0.11, 0.16),
            bend_amp=rng.uniform(0.15, 0.3),
            bend_omega=rng.uniform(1.5, 3.0),
            bend_phase=rng.uniform(0, 2 * np.pi),
            bend_azimuth=rng.uniform(0, 2 * np.pi),
            bend_azimuth_rate=rng.uniform(-1.0, 1.0),
            twist_amp=rng.uniform(0.6, 1.2),
            twist_omega=rng.uniform(1.5, 3.0),
            twist_phase=rng.uniform(0, 2 * np.pi),
            pulse_amp=rng.uniform(0.12, 0.25),
            pulse_waves=rng.uniform(1.0, 2.0),
            pulse_omega=rng.uniform(3.0, 6.0),
            pulse_phase=rng.uniform(0, 2 * np.pi),
        )

    def positions(self, params: np.ndarray, tau: float) -> np.ndarray:
        """World positions (V, 3) of vertices with rest coordinates params (V, 3) at time tau."""
        s, theta, rho = params[:, 0], params[:, 1], params[:, 2]
        bend = self.bend_amp * np.sin(self.bend_omega * tau + self.bend_phase)
        az = self.bend_azimuth + self.bend_azimuth_rate * tau
        lateral = bend * self.length * s**2
        r = self.radius * (
            1.0 + self.pulse_amp * np.sin(2 * np.pi * self.pulse_waves * s - self.pulse_omega * tau + self.pulse_phase)
        )
        th = theta + self.twist_amp * np.sin(self.twist_omega * tau + self.twist_phase) * s
        x = lateral * np.cos(az) + rho * r * np.cos(th)
        y = lateral * np.sin(az) + rho * r * np.sin(th)
        z = self.length * s
        return self.base + np.stack([x, y, z], axis=-1)


@dataclass(frozen=True)
class BlobDeformation:
    """A hovering blob: a sphere whose radius is modulated along its rest directions n by a sum of
    travelling plane waves, r(n, tau) = r0 (1 + sum_k a_k sin(w_k . n + omega_k tau + phi_k)), while its
    centre bobs up and down."""

    centre: np.ndarray  # (3,) rest centre, world
    radius: float
    amps: np.ndarray  # (K,)
    wavevecs: np.ndarray  # (K, 3)
    omegas: np.ndarray  # (K,)
    phases: np.ndarray  # (K,)
    bob_amp: float
    bob_omega: float

    @classmethod
    def sample(cls, rng: np.random.Generator, centre_xy) -> "BlobDeformation":
        radius = rng.uniform(0.22, 0.32)
        K = 3
        wave = np.stack([_unit(rng) * rng.uniform(2.0, 3.5) for _ in range(K)])
        return cls(
            centre=np.array([centre_xy[0], centre_xy[1], radius * 1.5 + 0.05]),
            radius=radius,
            amps=rng.uniform(0.05, 0.09, size=K),
            wavevecs=wave,
            omegas=rng.uniform(2.0, 5.0, size=K),
            phases=rng.uniform(0, 2 * np.pi, size=K),
            bob_amp=rng.uniform(0.03, 0.08),
            bob_omega=rng.uniform(1.0, 2.5),
        )

    def positions(self, directions: np.ndarray, tau: float) -> np.ndarray:
        """World positions (V, 3) of vertices with unit rest directions (V, 3) at time tau."""
        mod = np.sin(directions @ self.wavevecs.T + self.omegas * tau + self.phases) @ self.amps
        c = self.centre + np.array([0.0, 0.0, self.bob_amp * np.sin(self.bob_omega * tau)])
        return c + (self.radius * (1.0 + mod))[:, None] * directions


@dataclass(frozen=True)
class CameraPath:
    """The default camera: it swings on an arc around ``target`` (azimuth, radius and height oscillate
    smoothly) while looking at a slowly drifting point near the objects, with a small roll."""

    target: np.ndarray  # (3,)
    azimuth: float
    radius: float
    height: float
    amps: np.ndarray  # (6,): azimuth (rad), radius (m), height (m), target x, y (m), roll (rad)
    omegas: np.ndarray  # (6,) rad/s
    phases: np.ndarray  # (6,) rad

    @classmethod
    def sample(cls, rng: np.random.Generator, azimuth: float, extra_radius: float = 0.0) -> "CameraPath":
        """``extra_radius`` (m) moves the camera back (used when objects fill the outer slots)."""
        return cls(
            target=np.array([0.0, 0.0, 0.45]),
            azimuth=azimuth,
            radius=rng.uniform(4.0, 4.6) + extra_radius,
            height=rng.uniform(1.5, 1.9),
            amps=np.array([rng.uniform(0.25, 0.35), 0.4, 0.2, 0.2, 0.2, 0.05]),
            omegas=rng.uniform(0.5, 0.9, size=6),
            phases=rng.uniform(0, 2 * np.pi, size=6),
        )

    def world_from_cam(self, tau: float) -> np.ndarray:
        """(4, 4) camera-to-world, OpenCV axes, at time tau seconds."""
        w = self.amps * np.sin(self.omegas * tau + self.phases)
        az, rad = self.azimuth + w[0], self.radius + w[1]
        eye = self.target + np.array([rad * np.cos(az), rad * np.sin(az), self.height + w[2] - self.target[2]])
        target = self.target + np.array([w[3], w[4], 0.0])
        return look_at_world_from_cam(eye, target, roll=w[5])
