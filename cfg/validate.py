"""Value checks shared by the configs' ``__post_init__``: each raises ValueError("WHERE: must be ..., got V").

``where`` is the field's dotted path as the user wrote it (``views.max_views``, ``sensors.lidar.dropout``).
The ``is_*`` predicates are the same tests without the error, for configs that word their own messages.
"""

from __future__ import annotations

import math
from collections.abc import Iterable


def check(cond: bool, where: str, msg: str) -> None:
    """ValueError ``"{where}: {msg}"`` unless ``cond``."""
    if not cond:
        raise ValueError(f"{where}: {msg}")


def is_int(v) -> bool:
    """An int that is not a bool."""
    return isinstance(v, int) and not isinstance(v, bool)


def is_number(v) -> bool:
    """A finite int or float that is not a bool."""
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def probability(v, where: str) -> None:
    """``v`` in [0, 1]."""
    check(
        isinstance(v, (int, float)) and not isinstance(v, bool) and 0.0 <= v <= 1.0,
        where,
        f"must be a probability in [0, 1], got {v!r}",
    )


def integer(v, where: str, lo: int) -> None:
    """``v`` an int >= ``lo``."""
    check(is_int(v) and v >= lo, where, f"must be an int >= {lo}, got {v!r}")


def number(v, where: str, lo: float = 0.0, hi: float = math.inf, lo_open: bool = False) -> None:
    """``v`` a finite number >= ``lo`` (> with ``lo_open``) and <= ``hi``."""
    ok = is_number(v) and v <= hi and (v > lo if lo_open else v >= lo)
    bound = f"{'>' if lo_open else '>='} {lo}{'' if hi == math.inf else f' and <= {hi}'}"
    check(ok, where, f"must be a number {bound}, got {v!r}")


def optional_number(v, where: str, lo: float = 0.0, lo_open: bool = True) -> None:
    """None, or a number as :func:`number` (> ``lo`` by default)."""
    if v is not None:
        number(v, where, lo, lo_open=lo_open)


def interval(v, where: str, lo: float, hi: float) -> None:
    """``v`` a pair (min, max) with lo <= min <= max <= hi."""
    check(
        len(v) == 2 and lo <= v[0] <= v[1] <= hi,
        where,
        f"must be (min, max) with {lo} <= min <= max <= {hi}, got {v!r}",
    )


def choice(v, where: str, choices: Iterable) -> None:
    """``v`` one of ``choices``."""
    choices = tuple(choices)
    check(v in choices, where, f"{v!r} not in {choices}")


def boolean(v, where: str) -> None:
    """``v`` a bool."""
    check(isinstance(v, bool), where, f"must be a bool, got {v!r}")
