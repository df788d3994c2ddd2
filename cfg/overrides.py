"""Overrides: ``a.b.c=value`` items from a command line, and nested merging of override dicts."""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``["heads.canonical_quats=false", "transformer.depth=6"]`` -> ``{"heads": {...}, "transformer": {...}}``.

    Values are read as JSON (``true``, ``3``, ``1e-5``, ``[1, 2]``, ``null``), else kept as plain strings;
    nothing is evaluated. ValueError for an item without ``=`` or with an empty key part, and for one that
    sets a field inside a key an earlier item gave a plain value; a later item replaces an earlier one."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key or any(not part for part in key.split(".")):
            raise ValueError(f"override must be KEY=VALUE with a dotted KEY, got {item!r}")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        node = out
        *parents, leaf = key.split(".")
        for part in parents:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ValueError(f"override {item!r} conflicts with an earlier value of {part!r}")
            node = child
        node[leaf] = value
    return out


def merge_nested(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict:
    """``base`` with ``over`` merged in: nested mappings merge key by key, other values (lists too) replace.
    Neither input is modified."""
    out = dict(base)
    for k, v in over.items():
        out[k] = merge_nested(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), dict) else v
    return out
