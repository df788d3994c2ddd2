"""Mixture presets: YAML files under ``manifests/mixtures/`` holding a whole :class:`LoaderConfig`.

A preset is named (registry :data:`PRESETS`) or given as a path. Dataset paths in it are relative to a
data root given when loading; overrides are merged as nested dicts before validation, so an unknown
key in either raises.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import yaml

from .config import LoaderConfig

MIXTURES_DIR = Path(__file__).resolve().parent.parent / "manifests" / "mixtures"

#: Preset name -> YAML file.
PRESETS: dict[str, Path] = {
    "paper": MIXTURES_DIR / "paper.yaml",
    "synthetic": MIXTURES_DIR / "synthetic.yaml",
    "paper_sensors": MIXTURES_DIR / "paper_sensors.yaml",
    "paper_full": MIXTURES_DIR / "paper_full.yaml",
}


def merge_nested(base: dict, over: Mapping[str, Any]) -> dict:
    """``base`` with ``over`` merged in: nested mappings merge key by key, other values replace."""
    out = dict(base)
    for k, v in over.items():
        out[k] = merge_nested(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), dict) else v
    return out


def preset_dict(preset: str | Path, _chain: tuple[str, ...] | None = None) -> dict:
    """The raw dict of a preset name or YAML path; a preset with ``extends: NAME`` is the named preset
    with its own keys merged over it (``merge_nested``: mappings merge, lists such as ``datasets`` replace)."""
    if isinstance(preset, str) and preset in PRESETS:
        path = PRESETS[preset]
    else:
        path = Path(preset)
        if path.suffix not in (".yaml", ".yml") or not path.exists():
            raise ValueError(f"unknown mixture preset {preset!r}: not one of {sorted(PRESETS)} nor an existing YAML file")
    with open(path) as f:
        d = yaml.safe_load(f)
    if not isinstance(d, dict):
        raise ValueError(f"{path}: a mixture preset must be a mapping")
    if "extends" in d:  # another preset (name or path) with this file's keys merged over it (lists replace)
        base = d.pop("extends")
        if _chain is not None and str(base) in _chain:
            raise ValueError(f"{path}: 'extends' cycle through {base!r}")
        d = merge_nested(preset_dict(base, (_chain or ()) + (str(preset),)), d)
    return d


def load_mixture(preset: str | Path, data_root: str | Path = "", overrides: Mapping[str, Any] | None = None) -> LoaderConfig:
    """LoaderConfig of a preset with dataset paths under ``data_root`` and nested ``overrides``."""
    d = merge_nested(preset_dict(preset), overrides or {})
    d["data_root"] = str(data_root)
    return LoaderConfig.from_dict(d)
