"""DINOv2 encoder: official checkpoint layout, strict loading, forward against a reference."""

from __future__ import annotations

import pytest
import torch
from official_reference import dinov2_forward, dinov2_layout
from safetensors.torch import save_file

from model.checkpoint import load_dinov2_weights
from model.config import EncoderConfig
from model.vit import DinoVisionTransformer

SMALL = EncoderConfig(embed_dim=32, depth=2, num_heads=2, pretrain_img_size=56)


def official_layout(dim: int, depth: int, hidden: int, patch: int, grid: int, seed: int = 0) -> dict[str, torch.Tensor]:
    """A state dict with the key names and shapes of facebookresearch/dinov2's
    DinoVisionTransformer (block_chunks=0, LayerScale, MLP FFN), random values."""
    g = torch.Generator().manual_seed(seed)
    return {k: 0.1 * torch.randn(s, generator=g) for k, s in dinov2_layout(dim, depth, hidden, patch, grid).items()}


@pytest.fixture
def official_small():
    return official_layout(32, 2, 128, 14, 4)


def test_official_layout_loads_strictly(tmp_path, official_small):
    path = tmp_path / "dinov2_small_pretrain.pth"
    torch.save(official_small, path)
    encoder = DinoVisionTransformer(SMALL)
    report = load_dinov2_weights(encoder, path)
    assert report.ok and sorted(report.loaded) == sorted(k for k in official_small if k != "mask_token")
    assert report.ignored == ["mask_token"]  # the hub file's MIM token has no counterpart (UniCeption deletes it)
    for key, value in encoder.state_dict().items():
        assert torch.equal(value, official_small[key]), key


def test_loaded_encoder_matches_reference_forward(tmp_path, official_small):
    path = tmp_path / "w.safetensors"
    save_file(official_small, str(path))
    encoder = DinoVisionTransformer(SMALL).eval()
    load_dinov2_weights(encoder, path)
    images = torch.rand(2, 3, 42, 70)  # 3 x 5 patch grid from a 4 x 4 stored grid
    with torch.no_grad():
        ours = encoder(images)
    assert ours.shape == (2, 32, 3, 5)
    assert torch.allclose(ours, dinov2_forward(official_small, images, 14, 2), atol=1e-5)


def test_wrong_key_is_reported_and_refused(tmp_path, official_small):
    bad = dict(official_small)
    bad["blocks.0.attn.qkv_weight"] = bad.pop("blocks.0.attn.qkv.weight")
    path = tmp_path / "bad.pth"
    torch.save(bad, path)
    encoder = DinoVisionTransformer(SMALL)
    before = encoder.state_dict()["blocks.1.mlp.fc1.weight"].clone()
    with pytest.raises(
        ValueError, match=r"missing: blocks\.0\.attn\.qkv\.weight.*unexpected: blocks\.0\.attn\.qkv_weight"
    ):
        load_dinov2_weights(encoder, path)
    assert torch.equal(encoder.state_dict()["blocks.1.mlp.fc1.weight"], before)  # nothing loaded
    report = load_dinov2_weights(encoder, path, strict=False)
    assert report.missing == ["blocks.0.attn.qkv.weight"] and report.unexpected == ["blocks.0.attn.qkv_weight"]
    assert len(report.loaded) == len(official_small) - 2  # the renamed key and the ignored mask_token


def test_wrong_shape_is_refused(tmp_path, official_small):
    path = tmp_path / "bad.pth"
    torch.save({**official_small, "pos_embed": torch.zeros(1, 1 + 37 * 37, 32)}, path)
    with pytest.raises(ValueError, match="shape_mismatch: pos_embed"):
        load_dinov2_weights(DinoVisionTransformer(SMALL), path)


def test_pos_embed_interpolation():
    encoder = DinoVisionTransformer(SMALL)
    stored = encoder.pos_embed.detach()
    same = encoder.interpolate_pos_encoding(1 + 16, 56, 56, torch.float32)
    assert torch.equal(same, stored)
    with torch.no_grad():
        encoder.pos_embed.copy_(torch.full_like(stored, 0.7))
    for height, width in [(28, 42), (98, 56), (518, 294)]:
        pos = encoder.interpolate_pos_encoding(0, height, width, torch.float32)
        assert pos.shape == (1, 1 + (height // 14) * (width // 14), 32)
        assert torch.allclose(pos, torch.full_like(pos, 0.7), atol=1e-5)  # bicubic keeps constants


def test_vitl14_parameter_count():
    """ViT-L/14 at 518 px from the architecture formula (and the published 304.37M)."""
    d, depth, hidden, patch, grid = 1024, 24, 4096, 14, 37
    block = 2 * (2 * d) + (3 * d * d + 3 * d) + (d * d + d) + 2 * d + (d * hidden + hidden) + (hidden * d + d)
    formula = (3 * patch * patch * d + d) + (1 + grid * grid) * d + d + d + depth * block + 2 * d
    assert formula == 304_368_640
    with torch.device("meta"):
        encoder = DinoVisionTransformer(EncoderConfig())
    in_state_dict = sum(t.numel() for t in encoder.state_dict().values())
    trainable = sum(p.numel() for p in encoder.parameters())
    assert in_state_dict == trainable == formula - d  # all but the hub file's mask_token (1, d)
    assert sorted(encoder.state_dict()) == sorted(k for k in official_layout(8, 24, 8, 14, 2) if k != "mask_token")


def test_encoder_rejects_bad_image_size():
    with pytest.raises(ValueError, match="multiple of the patch size"):
        DinoVisionTransformer(SMALL)(torch.rand(1, 3, 28, 30))
