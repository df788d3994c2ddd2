"""The house's one configuration system, at the bottom: it imports nothing of the project's.

- :mod:`cfg.build`: typed (frozen) dataclasses from plain data (dicts from YAML or JSON), recursively through
  nested dataclasses, ``Optional`` / unions, tuples, lists, dicts and ``Literal``; unknown keys are rejected
  with their full dotted path (``config.datasets[0].sensors.lidar``); named presets per dataclass type.
- :mod:`cfg.validate`: the value checks every ``__post_init__`` shares (probabilities, bounded ints and
  numbers, (min, max) ranges, choices, bools), each naming the field in its error.
- :mod:`cfg.overrides`: ``a.b.c=value`` command-line overrides (values read as JSON, else kept as strings)
  and the nested merge of override dicts.
- :mod:`cfg.presets`: YAML preset files found by name in a registry or by path, with ``extends``.
"""

from __future__ import annotations

from .build import ConfigError, ConfigTypeError, UnknownKeyError, from_dict, replace
from .overrides import merge_nested, parse_overrides
from .presets import load_preset

__all__ = [
    "ConfigError",
    "ConfigTypeError",
    "UnknownKeyError",
    "from_dict",
    "replace",
    "merge_nested",
    "parse_overrides",
    "load_preset",
]
