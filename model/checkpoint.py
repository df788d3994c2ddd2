"""Weights on disk: our own checkpoints in safetensors, and official DINOv2 weights for the encoder.

``save_weights`` / ``load_weights``: the full model state dict (parameters and persistent buffers)
in one ``.safetensors`` file, the config stored as JSON in the file's metadata.

``load_dinov2_weights``: an official DINOv2 checkpoint (``dinov2_vitl14_pretrain.pth``, a plain
state dict; or a ``.safetensors`` file with the same keys) into the image encoder, strictly: every
key must be present with the right shape and nothing extra, otherwise ValueError with the report.
The file's ``mask_token`` (unused for patch features; UniCeption deletes it too) is ignored.

``load_model``: an ``Any4D`` built from the config stored in our safetensors file, weights loaded.
The official Any4D / MapAnything checkpoints are read by ``model.official``.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import torch
from safetensors.torch import load_file, safe_open, save_file
from torch import nn

from model.any4d import Any4D
from model.config import Any4DConfig, config_from_dict
from model.load_report import LoadReport
from model.official import load_official as _load_official

__all__ = [
    "LoadReport",
    "load_state_dict_checked",
    "load_dinov2_weights",
    "save_weights",
    "load_weights",
    "load_model",
    "load_official",
    "read_saved_config",
]

logger = logging.getLogger(__name__)

#: Keys of the hub DINOv2 checkpoints with no counterpart in our encoder.
DINOV2_IGNORED_KEYS = frozenset({"mask_token"})


def _read_state_dict(path: Path) -> dict[str, torch.Tensor]:
    if path.suffix == ".safetensors":
        return load_file(str(path), device="cpu")
    state = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ValueError(f"{path} does not hold a plain state dict of tensors")
    return state


def load_state_dict_checked(module: nn.Module, state: dict[str, torch.Tensor], strict: bool = True) -> LoadReport:
    """Load ``state`` into ``module``; with ``strict`` raise ValueError (nothing loaded) unless the keys
    and shapes match exactly. Without ``strict`` load the matching keys and report the rest."""
    own = module.state_dict()
    bad = {k for k in own.keys() & state.keys() if state[k].shape != own[k].shape}
    report = LoadReport(
        missing=sorted(set(own) - set(state)),
        unexpected=sorted(set(state) - set(own)),
        shape_mismatch=sorted(f"{k} {tuple(state[k].shape)} vs {tuple(own[k].shape)}" for k in bad),
    )
    if strict and not report.ok:
        raise ValueError(f"state dict does not match {type(module).__name__}: {report.summary()}")
    usable = {k: t for k, t in state.items() if k in own and k not in bad}
    module.load_state_dict(usable, strict=False)
    report.loaded = sorted(usable)
    return report


def load_dinov2_weights(encoder: nn.Module, path: str | Path, strict: bool = True) -> LoadReport:
    """Load official DINOv2 weights from a local ``.pth`` (``torch.load(weights_only=True)``) or
    ``.safetensors`` file into ``encoder`` (a ``DinoVisionTransformer``, e.g. ``model.encoder``)."""
    path = Path(path)
    state = _read_state_dict(path)
    ignored = sorted(k for k in state if k in DINOV2_IGNORED_KEYS)
    report = load_state_dict_checked(encoder, {k: t for k, t in state.items() if k not in ignored}, strict=strict)
    report.ignored = ignored
    logger.info("DINOv2 weights from %s: %s", path, report.summary())
    return report


def save_weights(model: nn.Module, path: str | Path, metadata: dict[str, str] | None = None) -> None:
    """Write the model's state dict (and its config, if it has one, as metadata) to ``path``;
    ``metadata`` adds string entries (e.g. where converted weights came from)."""
    state = {k: t.detach().contiguous().cpu() for k, t in model.state_dict().items()}
    metadata = {**(metadata or {}), "format": "any4d-weights-v1"}
    cfg = getattr(model, "cfg", None)
    if cfg is not None and hasattr(cfg, "to_dict"):
        metadata["config"] = json.dumps(cfg.to_dict())
    save_file(state, str(path), metadata=metadata)


def read_saved_config(path: str | Path) -> Any4DConfig | None:
    """The config stored by ``save_weights`` in the file's metadata (None if absent)."""
    with safe_open(str(path), framework="pt") as f:
        text = (f.metadata() or {}).get("config")
    return config_from_dict(json.loads(text)) if text else None


def load_weights(model: nn.Module, path: str | Path, strict: bool = True) -> LoadReport:
    """Load weights written by ``save_weights`` into ``model`` (strict by default)."""
    report = load_state_dict_checked(model, load_file(str(path), device="cpu"), strict=strict)
    logger.info("weights from %s: %s", path, report.summary())
    return report


def load_model(path: str | Path, device: str | torch.device = "cpu") -> Any4D:
    """The ``Any4D`` network described by the config stored in ``path`` (written by
    ``save_weights`` or ``python -m model.convert_official``), with its weights, in eval mode."""
    cfg = read_saved_config(path)
    if cfg is None:
        raise ValueError(f"{path} stores no Any4D config in its metadata; build the model and use load_weights")
    model = Any4D(cfg)
    load_weights(model, path)
    return model.to(device).eval()


def load_official(path: str | Path, config: str | Any4DConfig = "paper", source: str = "auto", strict: bool = True):
    """``model.official.load_official``: an official Any4D or MapAnything checkpoint in our network,
    ``(model, report)`` (see that module)."""
    return _load_official(path, config, source, strict)
