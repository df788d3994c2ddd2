"""The network a run evaluates: a safetensors checkpoint of ours, or 'tiny-random' (tests)."""

from __future__ import annotations

import torch


def load_checkpoint(ckpt: str, device: str):
    """``model.checkpoint.load_model(ckpt)`` on ``device``; 'tiny-random' / 'tiny': the tiny config after
    ``torch.manual_seed(0)``."""
    if ckpt in ("tiny-random", "tiny"):
        from model.any4d import build_model

        torch.manual_seed(0)
        return build_model("tiny").to(device).eval()
    from model.checkpoint import load_model

    return load_model(ckpt, device)
