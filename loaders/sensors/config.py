"""Typed configuration of the sensor simulators, their presets and the sensor suites.

A mixture entry's ``sensors`` section (``loaders.config.DatasetConfig.sensors``; off when absent) holds
one optional block per simulator. In YAML a block is a mapping of its fields, a preset name
(``lidar: lidar32``), or a preset with overrides (``lidar: {preset: lidar32, dropout: 0.1}``); the
whole section may also be a suite name (``sensors: automotive``). docs/sensors.md gives each parameter's
physical meaning and the sources of the preset values.

Units: metres, seconds, degrees (angles in configs), pixels of the batch grid unless a field says
otherwise; velocities in the dataset's Doppler units per second (the radar needs ``doppler_units`` m/s).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from cfg.validate import check as _check
from cfg.validate import number as _num
from cfg.validate import optional_number as _opt

DEPTH_CAMERA_KINDS = ("stereo", "tof")


class SensorInputError(ValueError):
    """A dataset cannot feed its configured simulated sensors (no timestamps for the pose drift, Doppler not
    in m/s for the radar, metre-valued noise on a non-metric dataset); names the shard and frames."""


@dataclass(frozen=True)
class LidarConfig:
    """A spinning multi-beam scanner. Its spin axis is the camera's vertical (-y, OpenCV axes), its
    centre the camera centre plus ``offset_m``. Each beam (ring k at elevation e_k, azimuth j *
    azimuth_resolution) returns the surface it hits, at the nearest pixel of the batch grid."""

    elevations_deg: tuple[float, ...] = ()
    """Elevation of each ring (degrees above the horizontal plane; up = -y). Empty: ``num_rings``
    rings evenly spaced over ``elevation_range_deg``."""
    num_rings: int = 32
    elevation_range_deg: tuple[float, float] = (-30.67, 10.67)
    """(lowest, highest) ring elevation when ``elevations_deg`` is empty."""
    azimuth_resolution_deg: float = 0.16
    """Angle between consecutive firings of a ring."""
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Scanner centre in the camera frame (x right, y down, z forward)."""
    range_noise_m: float = 0.02
    """a of sigma(r) = a + b r (Gaussian range noise, metres)."""
    range_noise_rel: float = 0.0
    """b of sigma(r) = a + b r (fraction of the range)."""
    dropout: float = 0.0
    """Probability that a return is lost (absorbing or specular surfaces, rain)."""
    min_range_m: float = 0.0
    max_range_m: float | None = None
    """Beams beyond this range return nothing (None: unlimited)."""
    mixed_pixel_probability: float = 0.0
    """At a depth edge (3 x 3 range spread > ``edge_threshold`` x the nearest range), probability that the
    return is a mixed pixel: a range uniformly between the foreground's and the background's."""
    edge_threshold: float = 0.1

    def __post_init__(self):
        w = "sensors.lidar"
        for e in self.elevations_deg:
            _num(e, f"{w}.elevations_deg", -90.0, 90.0)
        _check(len(set(self.elevations_deg)) == len(self.elevations_deg), f"{w}.elevations_deg", "repeated elevation")
        _check(
            isinstance(self.num_rings, int) and not isinstance(self.num_rings, bool) and self.num_rings >= 1,
            f"{w}.num_rings",
            f"must be an int >= 1, got {self.num_rings!r}",
        )
        lo, hi = self.elevation_range_deg
        _check(
            -90.0 <= lo <= hi <= 90.0 and (self.num_rings == 1 or lo < hi),
            f"{w}.elevation_range_deg",
            f"must be (lowest, highest) in [-90, 90], got {self.elevation_range_deg!r}",
        )
        _num(self.azimuth_resolution_deg, f"{w}.azimuth_resolution_deg", 0.0, 90.0, lo_open=True)
        _check(len(self.offset_m) == 3, f"{w}.offset_m", "must be (x, y, z)")
        for n in ("range_noise_m", "range_noise_rel", "min_range_m", "edge_threshold"):
            _num(getattr(self, n), f"{w}.{n}")
        for n in ("dropout", "mixed_pixel_probability"):
            _num(getattr(self, n), f"{w}.{n}", 0.0, 1.0)
        _opt(self.max_range_m, f"{w}.max_range_m")

    def elevations(self) -> tuple[float, ...]:
        """Ring elevations in degrees, ascending."""
        if self.elevations_deg:
            return tuple(sorted(float(e) for e in self.elevations_deg))
        lo, hi = self.elevation_range_deg
        n = self.num_rings
        return (float(lo),) if n == 1 else tuple(lo + (hi - lo) * k / (n - 1) for k in range(n))


@dataclass(frozen=True)
class DepthCameraConfig:
    """An active depth camera registered to the RGB camera: stereo (noise from disparity) or ToF."""

    kind: str = "stereo"
    """``stereo``: z = f b / d with the disparity d measured with Gaussian noise and quantised;
    ``tof``: z with Gaussian noise sigma = tof_noise_m + tof_noise_rel z, quantised to ``quantum_m``."""
    baseline_m: float = 0.05
    """Stereo baseline b."""
    focal_px: float | None = None
    """Focal length f (pixels) of the depth imager; None: the batch grid's fx (disparity noise and steps
    are then in batch pixels)."""
    disparity_noise_px: float = 0.08
    """Stereo: sigma of the disparity (sub-pixel matching error), pixels; sigma_z ~ z^2 sigma_d / (f b)."""
    disparity_step_px: float = 1.0 / 32.0
    """Stereo: quantum of the reported disparity (0: not quantised)."""
    tof_noise_m: float = 0.0
    tof_noise_rel: float = 0.01
    quantum_m: float = 0.001
    """ToF: depth quantum (0: not quantised)."""
    min_range_m: float = 0.2
    max_range_m: float = 10.0
    """Holes (no depth) nearer than min or farther than max (z)."""
    edge_threshold: float = 0.05
    """Holes where the 3 x 3 z spread exceeds this fraction of the nearest z (occlusion shadows of stereo,
    flying pixels of ToF); 0: no edge holes."""
    dropout: float = 0.0
    """Probability of a random hole per pixel (low texture, specularities)."""

    def __post_init__(self):
        w = "sensors.depth_camera"
        _check(self.kind in DEPTH_CAMERA_KINDS, f"{w}.kind", f"{self.kind!r} not in {DEPTH_CAMERA_KINDS}")
        _num(self.baseline_m, f"{w}.baseline_m", 0.0, lo_open=True)
        _opt(self.focal_px, f"{w}.focal_px")
        for n in (
            "disparity_noise_px",
            "disparity_step_px",
            "tof_noise_m",
            "tof_noise_rel",
            "quantum_m",
            "min_range_m",
            "edge_threshold",
        ):
            _num(getattr(self, n), f"{w}.{n}")
        _num(self.max_range_m, f"{w}.max_range_m", self.min_range_m, lo_open=True)
        _num(self.dropout, f"{w}.dropout", 0.0, 1.0)


@dataclass(frozen=True)
class PoseDriftConfig:
    """Poses from visual-inertial odometry: the conditioning ref_from_view of view v drifts from the
    truth by a random walk in the time between the reference frame and v (reference: the identity)."""

    rotation_walk_deg: float = 0.05
    """Per-axis std of the rotation error after 1 s (degrees / sqrt(s)); the variance grows linearly."""
    translation_walk_m: float = 0.02
    """Per-axis std of the translation error after 1 s (metres / sqrt(s))."""
    scale_sigma: float = 0.0
    """Monocular VIO: std of log s, one scale s per sample applied to every translation (0: none)."""
    fallback_fps: float | None = None
    """Frame rate used when a frame has neither a timestamp nor a converter-declared frame interval
    (``doppler_dt_s``): dt = frame_index difference / fps; None: such a frame is an error."""

    def __post_init__(self):
        w = "sensors.pose"
        for n in ("rotation_walk_deg", "translation_walk_m", "scale_sigma"):
            _num(getattr(self, n), f"{w}.{n}")
        _opt(self.fallback_fps, f"{w}.fallback_fps")


@dataclass(frozen=True)
class IntrinsicsErrorConfig:
    """Calibration error: the conditioning rays come from K' with fx' = fx (1 + e_f), fy' = fy (1 + e_f
    + e_a), cx' = cx + e_x, cy' = cy + e_y (Gaussian e; a skew term scales with fx); the targets keep the
    true K."""

    focal_rel: float = 0.005
    """Std of the relative focal error e_f."""
    aspect_rel: float = 0.0
    """Std of the extra relative error e_a of fy (aspect ratio)."""
    principal_point_px: float = 1.0
    """Std of e_x and e_y in batch-grid pixels."""
    per_view: bool = False
    """False: one error per sample (one camera over the clip); True: a new error per view."""

    def __post_init__(self):
        w = "sensors.intrinsics"
        _num(self.focal_rel, f"{w}.focal_rel", 0.0, 0.5)
        _num(self.aspect_rel, f"{w}.aspect_rel", 0.0, 0.5)
        _num(self.principal_point_px, f"{w}.principal_point_px")


@dataclass(frozen=True)
class RadarConfig:
    """A Doppler radar at the camera centre: sparse returns, one per resolution cell (range x azimuth x
    elevation, a random scatterer of the cell), at most ``max_returns`` true returns per frame, placed at
    the pixel of the cell centre's direction (returns whose cell centre falls outside the image are lost);
    noisy radial velocity; clutter and optional ground-bounce ghosts on top of the true returns."""

    max_returns: int = 300
    """Most true returns per frame (ghosts and clutter come on top)."""
    range_resolution_m: float = 0.4
    azimuth_resolution_deg: float = 1.6
    elevation_resolution_deg: float = 180.0
    """Elevation cells are centred on e = 0: a resolution wider than twice the largest |elevation| in view
    means no elevation measurement (a 2D radar), every return on the horizon."""
    max_range_m: float = 250.0
    detection_probability: float = 1.0
    """Probability that a cell's return is reported."""
    velocity_noise: float = 0.1
    """Std of the radial velocity noise (Doppler units / s, i.e. m/s)."""
    clutter_per_frame: float = 0.0
    """Expected false returns per frame (uniform over the image, at pixels without a true return)."""
    clutter_velocity: float = 5.0
    """False returns' velocity is uniform in [-clutter_velocity, clutter_velocity]."""
    ghost_probability: float = 0.0
    """Probability that a return also appears mirrored in the ground plane (multipath)."""
    mount_height_m: float = 0.5
    """Height of the radar above a flat ground plane (the ghost's mirror: y -> 2 h - y in camera axes)."""
    snap_to_cell: bool = True
    """Place a return at the direction of its cell centre (False: at its scatterer's pixel)."""

    def __post_init__(self):
        w = "sensors.radar"
        _check(
            isinstance(self.max_returns, int) and not isinstance(self.max_returns, bool) and self.max_returns >= 1,
            f"{w}.max_returns",
            f"must be an int >= 1, got {self.max_returns!r}",
        )
        _num(self.range_resolution_m, f"{w}.range_resolution_m", 0.0, lo_open=True)
        _num(self.azimuth_resolution_deg, f"{w}.azimuth_resolution_deg", 0.0, 360.0, lo_open=True)
        _num(self.elevation_resolution_deg, f"{w}.elevation_resolution_deg", 0.0, 360.0, lo_open=True)
        _num(self.max_range_m, f"{w}.max_range_m", 0.0, lo_open=True)
        for n in ("detection_probability", "ghost_probability"):
            _num(getattr(self, n), f"{w}.{n}", 0.0, 1.0)
        for n in ("velocity_noise", "clutter_per_frame", "clutter_velocity", "mount_height_m"):
            _num(getattr(self, n), f"{w}.{n}")


@dataclass(frozen=True)
class SensorsConfig:
    """The simulated sensors of one mixture entry. Only the ``cond_*`` inputs change; the targets and the
    ``has_*`` flags keep their meaning (a simulator acts on a modality only where it is given)."""

    probability: float = 1.0
    """Probability that a sample's inputs are simulated (else exact)."""
    lidar: LidarConfig | None = None
    depth_camera: DepthCameraConfig | None = None
    pose: PoseDriftConfig | None = None
    intrinsics: IntrinsicsErrorConfig | None = None
    radar: RadarConfig | None = None

    def __post_init__(self):
        _num(self.probability, "sensors.probability", 0.0, 1.0)
        _check(
            self.lidar is None or self.depth_camera is None,
            "sensors",
            "give at most one depth sensor: 'lidar' or 'depth_camera'",
        )

    def any(self) -> bool:
        return any(getattr(self, f.name) is not None for f in dataclasses.fields(self) if f.name != "probability")


#: Presets per block (docs/sensors.md gives each value's source).
PRESETS: dict[type, dict[str, object]] = {
    LidarConfig: {
        # Velodyne HDL-32E: 32 rings 1.33 deg apart, -30.67 .. +10.67 deg, ~1 - 100 m (manual); 0.16 deg, 2 cm unverified
        "lidar32": LidarConfig(
            num_rings=32,
            elevation_range_deg=(-30.67, 10.67),
            azimuth_resolution_deg=0.16,
            range_noise_m=0.02,
            dropout=0.02,
            min_range_m=1.0,
            max_range_m=100.0,
            mixed_pixel_probability=0.5,
        ),
        # Ouster OS1-128 datasheet: 128 rings over +-22.5 deg, 2048 per turn (0.176 deg), 0.8 - 120 m, 1.5 - 3 cm 1 sigma
        "lidar128": LidarConfig(
            num_rings=128,
            elevation_range_deg=(-22.5, 22.5),
            azimuth_resolution_deg=0.176,
            range_noise_m=0.03,
            dropout=0.02,
            min_range_m=0.8,
            max_range_m=120.0,
            mixed_pixel_probability=0.5,
        ),
    },
    DepthCameraConfig: {
        # Intel RealSense D435 at 848 x 480: 50 mm baseline, f = 424 px (HFOV 90), 1/32 px steps, Min-Z ~ f b / 128 px
        "stereo_d435": DepthCameraConfig(
            kind="stereo",
            baseline_m=0.050,
            focal_px=424.0,
            disparity_noise_px=0.08,
            disparity_step_px=1.0 / 32.0,
            min_range_m=0.17,
            max_range_m=10.0,
            edge_threshold=0.05,
            dropout=0.01,
        ),
        # Azure Kinect NFOV unbinned: 0.5 - 3.86 m (spec); sigma 1.7 mm + 0.1 % z, within the spec's <= 17 mm; 1 mm
        "tof_kinect": DepthCameraConfig(
            kind="tof",
            tof_noise_m=0.0017,
            tof_noise_rel=0.001,
            quantum_m=0.001,
            min_range_m=0.5,
            max_range_m=3.86,
            edge_threshold=0.05,
            dropout=0.005,
        ),
    },
    PoseDriftConfig: {
        # assumed: a few times the EuRoC ADIS16448 gyro noise (0.0097 deg/sqrt(s)); translation walks assumed
        "vio_stereo": PoseDriftConfig(rotation_walk_deg=0.03, translation_walk_m=0.01, scale_sigma=0.0),
        "vio_mono": PoseDriftConfig(rotation_walk_deg=0.05, translation_walk_m=0.02, scale_sigma=0.05),
    },
    IntrinsicsErrorConfig: {
        # assumed magnitudes (no stored calibration or EXIF study found); see docs/sensors.md
        "calibrated": IntrinsicsErrorConfig(focal_rel=0.002, principal_point_px=0.5),
        "uncalibrated": IntrinsicsErrorConfig(focal_rel=0.05, aspect_rel=0.005, principal_point_px=8.0),
    },
    RadarConfig: {
        # Continental ARS 408-21 class 2D radar (nuScenes); resolutions as commonly quoted, datasheet not verified
        "radar_2d": RadarConfig(
            max_returns=250,
            range_resolution_m=0.39,
            azimuth_resolution_deg=1.6,
            elevation_resolution_deg=180.0,
            max_range_m=250.0,
            velocity_noise=0.1,
            detection_probability=0.9,
            clutter_per_frame=10.0,
            clutter_velocity=5.0,
        ),
        # 4D imaging radar, Continental ARS540 class: 1.2 deg azimuth, 2.3 deg elevation, 300 m; the rest assumed
        "radar_4d": RadarConfig(
            max_returns=800,
            range_resolution_m=0.22,
            azimuth_resolution_deg=1.2,
            elevation_resolution_deg=2.3,
            max_range_m=300.0,
            velocity_noise=0.1,
            detection_probability=0.9,
            clutter_per_frame=20.0,
            clutter_velocity=5.0,
            ghost_probability=0.05,
        ),
    },
}

#: Whole-section presets (``sensors: NAME``, ``python -m train.evaluate --sensors NAME``).
SUITES: dict[str, SensorsConfig] = {
    "automotive": SensorsConfig(
        lidar=PRESETS[LidarConfig]["lidar32"],
        pose=PRESETS[PoseDriftConfig]["vio_stereo"],
        intrinsics=PRESETS[IntrinsicsErrorConfig]["calibrated"],
        radar=PRESETS[RadarConfig]["radar_2d"],
    ),
    "automotive_hd": SensorsConfig(
        lidar=PRESETS[LidarConfig]["lidar128"],
        pose=PRESETS[PoseDriftConfig]["vio_stereo"],
        intrinsics=PRESETS[IntrinsicsErrorConfig]["calibrated"],
        radar=PRESETS[RadarConfig]["radar_4d"],
    ),
    "handheld_stereo": SensorsConfig(
        depth_camera=PRESETS[DepthCameraConfig]["stereo_d435"],
        pose=PRESETS[PoseDriftConfig]["vio_stereo"],
        intrinsics=PRESETS[IntrinsicsErrorConfig]["calibrated"],
    ),
    "handheld_tof": SensorsConfig(
        depth_camera=PRESETS[DepthCameraConfig]["tof_kinect"],
        pose=PRESETS[PoseDriftConfig]["vio_mono"],
        intrinsics=PRESETS[IntrinsicsErrorConfig]["calibrated"],
    ),
    "phone_mono": SensorsConfig(
        pose=PRESETS[PoseDriftConfig]["vio_mono"], intrinsics=PRESETS[IntrinsicsErrorConfig]["uncalibrated"]
    ),
}


#: The preset tables ``cfg.from_dict`` resolves names in: each block's PRESETS, and SUITES for the section.
BLOCK_PRESETS: dict[type, dict[str, object]] = {**PRESETS, SensorsConfig: SUITES}


def preset(cls: type, name: str, where: str):
    """The preset ``name`` of block ``cls`` (or of the suites when ``cls`` is SensorsConfig)."""
    table = BLOCK_PRESETS.get(cls, {})
    if name not in table:
        raise ValueError(f"{where}: unknown preset {name!r}; known: {sorted(table)}")
    return table[name]


def has_presets(cls: type) -> bool:
    return cls in BLOCK_PRESETS


__all__ = [
    "SensorInputError",
    "LidarConfig",
    "DepthCameraConfig",
    "PoseDriftConfig",
    "IntrinsicsErrorConfig",
    "RadarConfig",
    "SensorsConfig",
    "PRESETS",
    "SUITES",
    "BLOCK_PRESETS",
    "preset",
    "has_presets",
]
