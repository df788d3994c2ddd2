"""The transformer's residual stream under bf16 autocast: float32, as the official code's (see
model/transformer.py for the UniCeption lines), while the matmuls inside the blocks run in bf16."""

from __future__ import annotations

import torch

from model.config import TransformerConfig
from model.transformer import MultiViewTransformer


def test_residual_stream_is_float32_under_bf16_autocast():
    torch.manual_seed(0)
    cfg = TransformerConfig(dim=32, depth=4, num_heads=2, intermediate_layers=(1, 2))
    net = MultiViewTransformer(24, cfg).eval()
    features = torch.randn(2, 3, 24, 2, 3)
    seen = []
    hooks = [b.register_forward_hook(lambda m, args, out: seen.append((args[0].dtype, out.dtype))) for b in net.blocks]
    inner = []
    hooks.append(net.blocks[0].attn.register_forward_hook(lambda m, args, out: inner.append(out.dtype)))
    with torch.autocast("cpu", dtype=torch.bfloat16):
        outs, scale = net(features)
    for h in hooks:
        h.remove()
    assert seen == [(torch.float32, torch.float32)] * cfg.depth, seen
    assert inner == [torch.bfloat16], "the blocks' matmuls do run in bf16 (the test exercises autocast)"
    assert all(o.dtype == torch.float32 for o in outs) and scale.dtype == torch.float32
    # the float32 stream stays close to the full-float32 forward (bf16 only inside the blocks)
    ref, _ = net(features)
    for o, r in zip(outs, ref):
        err = (o - r).abs().max() / r.abs().max()
        assert 0 < err < 0.05, err
