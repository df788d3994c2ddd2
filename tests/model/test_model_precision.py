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


def test_deterministic_bilinear_resize_equals_interpolate():
    """The DPT's matmul form of the bilinear resize (used on accelerators when deterministic algorithms are on)
    equals F.interpolate(align_corners=True), values and input gradients, up, down and to 1 pixel."""
    import torch.nn.functional as F

    from model.dpt import resize_bilinear_matmul

    g = torch.Generator().manual_seed(0)
    for (h, w), size in (((5, 7), (10, 14)), ((5, 7), (13, 11)), ((9, 4), (3, 5)), ((4, 4), (1, 6)), ((1, 3), (4, 6))):
        x = torch.randn(2, 3, h, w, generator=g, requires_grad=True)
        ref = F.interpolate(x, size=size, mode="bilinear", align_corners=True)
        got = resize_bilinear_matmul(x, size)
        torch.testing.assert_close(got, ref, rtol=1e-5, atol=1e-6)
        gy = torch.randn(ref.shape, generator=g)
        (g_ref,) = torch.autograd.grad(ref, x, gy)
        (g_got,) = torch.autograd.grad(got, x, gy)
        torch.testing.assert_close(g_got, g_ref, rtol=1e-5, atol=1e-5)


def test_dpt_upsample_dispatch(monkeypatch):
    """F.interpolate on the CPU whatever the switch; the matmul form on another device with deterministic
    algorithms on (the meta device stands for CUDA: shapes only)."""
    from model import dpt

    calls = []
    monkeypatch.setattr(dpt, "resize_bilinear_matmul", lambda x, size: calls.append(size) or x.new_zeros(2, 3, *size))
    saved = torch.are_deterministic_algorithms_enabled(), torch.is_deterministic_algorithms_warn_only_enabled()
    try:
        torch.use_deterministic_algorithms(True, warn_only=True)
        assert dpt.upsample(torch.zeros(2, 3, 4, 5), (8, 10)).shape == (2, 3, 8, 10) and calls == []
        assert dpt.upsample(torch.zeros(2, 3, 4, 5, device="meta"), (8, 10)).shape == (2, 3, 8, 10)
        assert calls == [(8, 10)]
        torch.use_deterministic_algorithms(False)
        dpt.upsample(torch.zeros(2, 3, 4, 5, device="meta"), (8, 10))
        assert calls == [(8, 10)]
    finally:
        torch.use_deterministic_algorithms(saved[0], warn_only=saved[1])
