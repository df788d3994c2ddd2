"""Training loader: shards of many datasets -> multi-view batches for the Any4D model.

``build_loader(load_mixture('synthetic', data_root), rank, world_size, epoch, device)`` gives a
:class:`Loader` yielding dicts of tensors on ``device`` (the batch contract in :mod:`loaders.batch`,
docs/loader.md): workers make packed batches, :func:`expand_batch` makes the contract on the device.
"""

from .batch import COVERAGE_CODES, DENSE_KEYS, DERIVED_SAMPLE_KEYS, SAMPLE_KEYS, STRING_KEYS, VIEW_KEYS
from .config import (
    AugmentConfig,
    ConditioningConfig,
    DatasetConfig,
    ErrorConfig,
    LoaderConfig,
    ResolutionConfig,
    StreamConfig,
    ViewConfig,
)
from .errors import LoaderError, SkipRateExceeded
from .expand import expand_batch
from .mixture import PRESETS, load_mixture
from .pipeline import Loader, MixtureDataset, build_loader

__all__ = [
    "COVERAGE_CODES",
    "DENSE_KEYS",
    "DERIVED_SAMPLE_KEYS",
    "SAMPLE_KEYS",
    "STRING_KEYS",
    "VIEW_KEYS",
    "AugmentConfig",
    "ConditioningConfig",
    "DatasetConfig",
    "ErrorConfig",
    "LoaderConfig",
    "ResolutionConfig",
    "StreamConfig",
    "ViewConfig",
    "LoaderError",
    "SkipRateExceeded",
    "PRESETS",
    "load_mixture",
    "Loader",
    "MixtureDataset",
    "build_loader",
    "expand_batch",
]
