"""YAML presets by name or path, with ``extends``.

A preset file is a mapping. ``extends: OTHER`` (a name or a path) makes it OTHER's mapping with this file's keys
merged over it (:func:`cfg.overrides.merge_nested`: mappings merge, lists replace); chains are followed and a
cycle is an error naming the file.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import yaml

from .overrides import merge_nested


def load_preset(
    preset: str | Path, registry: Mapping[str, Path], what: str = "preset", _chain: tuple[str, ...] = ()
) -> dict:
    """The raw mapping of preset ``preset``: a name of ``registry`` (name -> YAML file) or a YAML path, with its
    ``extends`` resolved. ``what`` names the kind in errors (``"mixture preset"``). ValueError for an unknown
    name, a file that is not a mapping, or an ``extends`` cycle."""
    if isinstance(preset, str) and preset in registry:
        path = Path(registry[preset])
    else:
        path = Path(preset)
        if path.suffix not in (".yaml", ".yml") or not path.exists():
            raise ValueError(f"unknown {what} {preset!r}: not one of {sorted(registry)} nor an existing YAML file")
    with open(path) as f:
        d = yaml.safe_load(f)
    if not isinstance(d, dict):
        raise ValueError(f"{path}: a {what} must be a mapping")
    if "extends" in d:
        base = d.pop("extends")
        if str(base) in _chain:
            raise ValueError(f"{path}: 'extends' cycle through {base!r}")
        d = merge_nested(load_preset(base, registry, what, _chain + (str(preset),)), d)
    return d
