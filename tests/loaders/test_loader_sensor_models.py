"""The sensor-model registry: one model per ``SensorsConfig`` block, run by name in a loop."""

from __future__ import annotations

import dataclasses

from loaders.sensors import SENSOR_MODELS, SensorsConfig
from loaders.sensors.config import PRESETS


def test_every_sensor_block_has_a_model_and_nothing_else():
    blocks = {f.name for f in dataclasses.fields(SensorsConfig)} - {"probability"}
    assert set(SENSOR_MODELS) == blocks
    # every block type with presets is one of the registered blocks' types
    types = {f.type for f in dataclasses.fields(SensorsConfig) if f.name in blocks}
    assert {f"{cls.__name__} | None" for cls in PRESETS} <= types


def test_intrinsics_error_runs_before_the_sensors_that_read_the_true_rays():
    order = list(SENSOR_MODELS)
    assert order.index("intrinsics") < min(order.index(n) for n in ("lidar", "depth_camera", "radar"))
