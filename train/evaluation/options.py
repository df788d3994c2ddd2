"""What one evaluation run is asked to do, as a typed, validated dataclass (the CLI builds it from its flags;
nothing below the CLI sees an argparse object)."""

from __future__ import annotations

from dataclasses import dataclass

from .manifest import INPUTS

GT_FLOW = ("loader", "clip")


@dataclass(frozen=True)
class EvalOptions:
    """One run's settings.

    data:            root of the converted datasets (each benchmark reads ``data/<dataset>``).
    views:           frames per window (the first is the reference), >= 1.
    inputs:          conditioning given to the model, an ``INPUTS`` name.
    sensors:         a ``loaders.sensors.SUITES`` name replacing the exact inputs, or None; sensors_fps: frame
                     rate for its pose drift where frames carry no time.
    oracle:          the ground truth is the prediction (the harness end to end, no model).
    perturb_offset:  testing: metres added along x to every predicted point (and to predicted depth).
    align_scale:     None: the manifest's ``metric`` flag; True / False: median scale alignment on / off.
    gt_flow:         'loader' (the batch grid's flow) or 'clip' (``Clip.scene_flow`` at the nearest pixel).
    max_sequences:   score only the first N selected sequences (None: all).
    device:          torch device of the forward.
    no_progress:     no progress bar.
    resolution_override: (W, H) given for every benchmark on the command line (recorded), or None.
    """

    data: str = "data"
    views: int = 4
    inputs: str = "images"
    sensors: str | None = None
    sensors_fps: float | None = None
    oracle: bool = False
    perturb_offset: float = 0.0
    align_scale: bool | None = None
    gt_flow: str = "loader"
    max_sequences: int | None = None
    device: str = "cpu"
    no_progress: bool = False
    resolution_override: tuple[int, int] | None = None

    def __post_init__(self):
        if not isinstance(self.views, int) or self.views < 1:
            raise ValueError(f"views must be >= 1, got {self.views!r}")
        if self.inputs not in INPUTS:
            raise ValueError(f"inputs {self.inputs!r} not in {tuple(INPUTS)}")
        if self.gt_flow not in GT_FLOW:
            raise ValueError(f"gt_flow {self.gt_flow!r} not in {GT_FLOW}")
        if self.max_sequences is not None and self.max_sequences < 1:
            raise ValueError(f"max_sequences must be >= 1, got {self.max_sequences!r}")
        if self.resolution_override is not None and any(x <= 0 or x % 14 for x in self.resolution_override):
            raise ValueError(f"resolution must be two positive multiples of 14, got {list(self.resolution_override)}")
