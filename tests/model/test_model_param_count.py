"""Parameter count of the ``paper`` config against a count derived from the architecture.

The model is built on the meta device (no 2.4 GB allocation). Every term below is written from the
architecture description, not read off the modules.
"""

from __future__ import annotations

import torch

from model import build_model


def linear(a, b):
    return a * b + b


def conv(a, b, k, bias=True):
    return a * b * k * k + (b if bias else 0)


def layer_norm(d):
    return 2 * d


def vit_block(d, hidden, layerscale):
    return (
        2 * layer_norm(d)
        + linear(d, 3 * d)
        + linear(d, d)
        + linear(d, hidden)
        + linear(hidden, d)
        + (2 * d if layerscale else 0)
    )


def expected_paper_count():
    enc, patch, grid = 1024, 14, 37
    encoder = conv(3, enc, patch) + (1 + grid * grid) * enc + enc + 24 * vit_block(enc, 4 * enc, True) + layer_norm(enc)
    # (no mask_token: UniCeption deletes the hub model's)

    def dense(in_ch, dims=(588, 768, 1024)):
        n = conv(in_ch * patch * patch, dims[0], 3)
        for a, b in zip(dims[:-1], dims[1:]):
            n += conv(a, b, 3) + conv(b, b, 3) + (conv(a, b, 1) if a != b else 0)
        return n + conv(dims[-1], enc, 1) + layer_norm(enc)

    def mlp(in_ch, dims=(128, 256, 512)):
        widths = (in_ch, *dims, enc)
        return sum(linear(a, b) for a, b in zip(widths[:-1], widths[1:])) + layer_norm(enc)

    conditioning = dense(3) + dense(1) + dense(3) + mlp(4) + mlp(3) + 2 * mlp(1) + layer_norm(enc)

    d = 768
    # scale token, projection, blocks, final norm (the reference-view sinusoid is a buffer)
    transformer = enc + linear(enc, d) + 24 * vit_block(d, 4 * d, False) + layer_norm(d)

    def dpt(out_ch, f=256, layers=(96, 192, 384, 768), hidden=128, inputs=(enc, d, d, d)):
        n = 0
        for i, (c, l) in enumerate(zip(inputs, layers)):
            n += conv(c, l, 1) + conv(l, f, 3, bias=False)
            n += {0: conv(l, l, 4), 1: conv(l, l, 2), 2: 0, 3: conv(l, l, 3)}[i]
        res_unit = 2 * conv(f, f, 3)
        n += 3 * (2 * res_unit + conv(f, f, 1)) + (res_unit + conv(f, f, 1))
        return n + conv(f, hidden, 3) + conv(hidden, hidden, 3) + conv(hidden, out_ch, 1)

    p = 4 * patch * patch
    pose = conv(d, p, 1) + 2 * 3 * conv(p, p, 1) + 2 * linear(p, p) + linear(p, 3) + linear(p, 4)
    scale = linear(d, 196) + 2 * linear(196, 196) + linear(196, 1)  # UniCeption MLPHead defaults
    # geometry DPT: rays 3, depth 1, conf 1, non-ambiguous-mask logit 1
    return encoder + conditioning + transformer + dpt(6) + dpt(3) + pose + scale


def test_paper_parameter_count():
    with torch.device("meta"):
        model = build_model("paper")
    count = sum(p.numel() for p in model.parameters())
    print(f"\nAny4D paper config: {count:,} parameters ({count / 1e6:.2f} M)")
    assert count == expected_paper_count()
    # the official Any4D model (Any-4D/Any4D at aa9f1b0 with castacks/UniCeption), counted in issue 11's
    # parity experiment
    assert count == 613_651_829
    assert sum(p.numel() for p in model.encoder.parameters()) == 304_368_640 - 1024
