"""Sensor-realistic conditioning: simulated LiDAR, depth camera, VIO poses, intrinsics error and radar
Doppler replace the exact ``cond_*`` inputs of the samples whose mixture entry has a ``sensors`` section.

The worker draws, per sample, whether the sensors apply (``SensorsConfig.probability``) and one 32-bit
seed per view (``sensor_seed``, seeding stream ``SENSORS``), and gives each view's time from the
reference (``view_time``); everything else runs here, in ``loaders.expand`` on the batch's device, after
the exact inputs are made. Only ``cond_*`` tensors change, and only where the ``has_*`` flag gives the
modality; the targets and flags are untouched. The loader's sparse-depth pattern (``conditioning.
sparse_depth_*``) still thins a simulated depth input, as it thins the exact one. The simulators (one module each) take the true geometry
of the grid and counter-based draws (``loaders.noise``), so a sample's simulated inputs depend only on
its own seed and data, not on the batch or the device. docs/sensors.md gives the models and presets.
"""

from __future__ import annotations

import torch

from .camera import perturb_intrinsics, simulate_pose
from .config import (
    PRESETS,
    SUITES,
    DepthCameraConfig,
    IntrinsicsErrorConfig,
    LidarConfig,
    PoseDriftConfig,
    RadarConfig,
    SensorInputError,
    SensorsConfig,
)
from .depth_camera import simulate_depth_camera
from .lidar import simulate_lidar
from .models import MODALITIES, SENSOR_MODELS, SensorGroup, SensorInputs
from .radar import simulate_radar

__all__ = [
    "SensorInputError",
    "SensorsConfig",
    "LidarConfig",
    "DepthCameraConfig",
    "PoseDriftConfig",
    "IntrinsicsErrorConfig",
    "RadarConfig",
    "PRESETS",
    "SUITES",
    "apply_sensors",
    "simulate_lidar",
    "simulate_depth_camera",
    "simulate_pose",
    "perturb_intrinsics",
    "simulate_radar",
    "sensor_groups",
    "SENSOR_MODELS",
    "SensorGroup",
    "SensorInputs",
]


def sensor_groups(p: dict) -> dict[SensorsConfig, list[int]]:
    """Samples of a packed batch with simulated sensors, grouped by their (equal) configs."""
    configs = p.get("sensors") or []
    on = p["sensor_on"].tolist() if "sensor_on" in p else []
    groups: dict[SensorsConfig, list[int]] = {}
    for b, c in enumerate(configs):
        if c is not None and on[b] and c.any():
            groups.setdefault(c, []).append(b)
    return groups


def apply_sensors(p: dict, out: dict, groups: dict[SensorsConfig, list[int]], inputs: SensorInputs) -> None:
    """Overwrite ``out``'s cond_* planes and tables in place for the samples with simulated sensors
    (``groups``: :func:`sensor_groups` of the packed batch; ``inputs``: the batch's true geometry). Each
    group runs the models (``SENSOR_MODELS``) of the blocks its config gives, in the registry's order."""
    if not groups:
        return
    B, V, H, W = p["shape"]
    dev = inputs.dz.device
    for k in ("cond_cam_quats", "cond_cam_trans"):  # passthrough tables: never write into the packed batch
        out[k] = out[k].clone()
    for cfg, rows in groups.items():
        idx = torch.tensor(rows, device=dev, dtype=torch.int64)
        group = SensorGroup(
            idx=idx,
            seeds=p["sensor_seed"][idx].to(torch.int64),
            K=p["K_pix"][idx].to(torch.float64),
            view_time=p["view_time"][idx],
            H=H,
            W=W,
            has={m: out[f"has_{m}"][idx].to(torch.bool) for m in MODALITIES},
        )
        for name, model in SENSOR_MODELS.items():
            block = getattr(cfg, name)
            if block is not None:
                model(block, group, inputs, out)
