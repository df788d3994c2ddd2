"""One evaluation window as a contract batch: the training loader's own code on given frames of one clip.

``window_batch(WindowSpec(clip, frames, ...))`` runs ``loaders.sample.fill_sample`` and
``loaders.expand.expand_batch`` on one sample with a deterministic centred crop (crop scale 1, no random
position), no colour jitter and a fixed set of conditioning modalities (keep probability 1 for the named
ones, 0 for the others), so rays, depth along the ray, points, poses, Doppler and ``ref_point_scale`` are
exactly the training loader's. It is what ``train.evaluation`` scores, and what any other consumer that
needs "these frames as a batch" should call instead of assembling the loader's configs by hand.
"""

from __future__ import annotations

import dataclasses
import zlib
from dataclasses import dataclass

from .batch import BatchBuffers
from .config import AugmentConfig, ConditioningConfig, DatasetConfig, LoaderConfig, ResolutionConfig
from .crop import CropBox
from .expand import expand_batch
from .sample import fill_sample
from .sensors import SUITES
from .views import TupleSource, ViewTuple

#: the conditioning modalities of the batch contract, in ``loaders.sample`` order.
MODALITIES = ("ray_dirs", "depth_along_ray", "cam_quats", "cam_trans", "doppler")


def window_seed(clip, first_frame: int) -> int:
    """The window's seed: crc32 of (dataset, scene, clip id, first frame), so a window draws the same
    simulated-sensor noise in every run and for every checkpoint."""
    return zlib.crc32(f"{clip.dataset}/{clip.scene}/{clip.clip_id}/{first_frame}".encode())


@dataclass(frozen=True)
class WindowSpec:
    """What one window needs.

    clip:        a ``datagen.format`` Clip; frames: its frame indices, the reference first.
    resolution:  (W, H) model input size (pixels); the frames are centre-cropped to its aspect, then resized.
    modalities:  conditioning given to the model, a subset of :data:`MODALITIES` (empty: images only).
    dataset:     the dataset folder name (a ``DatasetConfig`` name; '.' replaced).
    sensors:     a ``loaders.sensors.SUITES`` name whose simulated sensors replace the exact inputs, or None.
    sensors_fps: frame rate for the sensors' pose drift where frames carry no time (None: none).
    seed:        the window's seed (None: :func:`window_seed`); only the sensors draw from it (crop,
                 jitter and conditioning are deterministic here).
    """

    clip: object
    frames: tuple[int, ...]
    resolution: tuple[int, int]
    modalities: tuple[str, ...] = ()
    dataset: str = "eval"
    sensors: str | None = None
    sensors_fps: float | None = None
    seed: int | None = None

    def __post_init__(self):
        if not self.frames:
            raise ValueError("WindowSpec: frames must name at least one frame")
        bad = [m for m in self.modalities if m not in MODALITIES]
        if bad:
            raise ValueError(f"WindowSpec: modalities {bad} not in {MODALITIES}")
        if self.sensors is not None and self.sensors not in SUITES:
            raise ValueError(f"WindowSpec: sensors {self.sensors!r} not in {sorted(SUITES)}")
        if len(self.resolution) != 2 or any(int(x) <= 0 for x in self.resolution):
            raise ValueError(f"WindowSpec: resolution must be (W, H) > 0, got {self.resolution}")


@dataclass
class WindowBatch:
    """batch: the contract batch of one sample (``loaders.expand.expand_batch``, CPU tensors);
    packed: the packed batch it came from (``K_pix`` (1, V, 3, 3), ``ref_from_view`` (1, V, 4, 4),
    ``track_pix`` ...); boxes: each view's crop box in its native frame."""

    batch: dict
    packed: dict
    boxes: list[CropBox]


def loader_config(spec: WindowSpec) -> tuple[DatasetConfig, LoaderConfig]:
    """The one-dataset loader config of a window (deterministic crop, no jitter, fixed conditioning)."""
    W, H = spec.resolution
    suite = None if spec.sensors is None else SUITES[spec.sensors]
    if suite is not None and suite.pose is not None and spec.sensors_fps is not None:
        suite = dataclasses.replace(suite, pose=dataclasses.replace(suite.pose, fallback_fps=spec.sensors_fps))
    ds = DatasetConfig(name=spec.dataset.replace(".", "_"), path=spec.dataset, weight=1.0, sensors=suite)
    keep = {f"keep_{m}": float(m in spec.modalities) for m in MODALITIES}
    cfg = LoaderConfig(
        datasets=(ds,),
        batches_per_epoch=1,
        resolution=ResolutionConfig(
            sizes=((W, H),), crop_scale=(1.0, 1.0), random_position=False, rgb_interpolation="auto"
        ),
        augment=AugmentConfig(probability=0.0),
        conditioning=ConditioningConfig(any_probability=1.0, **keep),
    )
    return ds, cfg


def window_batch(spec: WindowSpec) -> WindowBatch:
    """The contract batch (B = 1, V = len(frames)) of ``spec``'s window, made by the training loader's code."""
    ds, cfg = loader_config(spec)
    W, H = spec.resolution
    frames = [int(i) for i in spec.frames]
    seed = window_seed(spec.clip, frames[0]) if spec.seed is None else int(spec.seed)
    buf = BatchBuffers(1, len(frames), H, W)
    # fill_sample's seed parts are (seed, epoch, rank, worker, batch, slot, attempt); the window's seed takes
    # the batch slot, the others are 0: one window is one batch of one sample, drawn once.
    parts = (0, 0, 0, 0, seed, 0, 0)
    boxes = fill_sample(
        buf, 0, ViewTuple(spec.clip, frames, 0, 0), TupleSource.of_clip(spec.clip, cfg.views), ds, cfg, parts
    )
    packed = buf.to_torch()
    return WindowBatch(expand_batch(packed), packed, [b for b, _ in boxes])


__all__ = ["MODALITIES", "WindowBatch", "WindowSpec", "loader_config", "window_batch", "window_seed"]
