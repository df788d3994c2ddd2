"""What loading a state dict did: :class:`LoadReport` (its own module so that ``model.checkpoint`` and
``model.official``, which both return one, do not import each other)."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class LoadReport:
    """Outcome of loading a state dict: key names loaded, missing from the file, unexpected in it,
    and keys present in both with different shapes."""

    loaded: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    unexpected: list[str] = field(default_factory=list)
    shape_mismatch: list[str] = field(default_factory=list)
    ignored: list[str] = field(default_factory=list)
    """Keys of the file deliberately not loaded (known to have no counterpart here)."""

    @property
    def ok(self) -> bool:
        return not (self.missing or self.unexpected or self.shape_mismatch)

    def summary(self) -> str:
        parts = [f"{len(self.loaded)} loaded"]
        for name in ("missing", "unexpected", "shape_mismatch", "ignored"):
            keys = getattr(self, name)
            if keys:
                shown = ", ".join(keys[:8]) + (", ..." if len(keys) > 8 else "")
                parts.append(f"{len(keys)} {name}: {shown}")
        return "; ".join(parts)
