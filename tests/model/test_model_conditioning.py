"""Conditioning encoders: masked sum, normalisations, metric-scale inputs."""

from __future__ import annotations

import pytest
import torch
from model_testlib import make_batch

from model.conditioning import ConditioningFusion, read_conditioning, read_metric_flags
from model.config import ConditioningConfig

B, V, H, W, D = 2, 3, 28, 42, 16


@pytest.fixture(scope="module")
def fusion():
    torch.manual_seed(0)
    return ConditioningFusion(D, 14, ConditioningConfig(dense_dims=(8, 8), mlp_dims=(8, 8, 8)))


def fuse(fusion, batch, features=None):
    features = (
        torch.randn(B, V, D, H // 14, W // 14, generator=torch.Generator().manual_seed(3))
        if features is None
        else features
    )
    cond = read_conditioning(batch, B, V, H, W)
    return fusion(features, cond, read_metric_flags(batch, B, V, features.device), batch.get("ref_point_scale"))


def test_no_conditioning_is_layer_norm_of_features(fusion):
    features = torch.randn(B, V, D, 2, 3)
    out = fuse(fusion, make_batch(B, V, H, W, modalities=()), features)
    expected = torch.nn.functional.layer_norm(features.permute(0, 1, 3, 4, 2), (D,), eps=1e-6).permute(0, 1, 4, 2, 3)
    assert torch.allclose(out, expected, atol=1e-5)


def test_masked_view_adds_nothing(fusion):
    """Only the flagged view's output changes when one view's flag is switched off."""
    for name in ("ray_dirs", "depth_along_ray", "doppler", "cam_quats", "cam_trans"):
        batch = make_batch(B, V, H, W, modalities=(name,))
        batch["cond_doppler"][:, 0] = 0.0  # keep doppler normalisation out of this check
        on = fuse(fusion, batch)
        batch[f"has_{name}"][:, 1] = False
        off = fuse(fusion, batch)
        none = fuse(fusion, make_batch(B, V, H, W, modalities=()))
        assert torch.allclose(off[:, 1], none[:, 1], atol=1e-6), name
        assert (on[:, 1] - off[:, 1]).abs().max() > 1e-3, name


def test_nan_in_flagged_off_inputs_does_not_leak(fusion):
    batch = make_batch(B, V, H, W)
    for name in ("ray_dirs", "depth_along_ray", "doppler", "cam_quats", "cam_trans"):
        batch[f"cond_{name}"][:, 2] = float("nan")
        batch[f"has_{name}"][:, 2] = False
    fusion.zero_grad()
    out = fuse(fusion, batch)
    out.square().mean().backward()
    assert torch.isfinite(out).all()
    assert all(torch.isfinite(p.grad).all() for p in fusion.parameters() if p.grad is not None)


def test_depth_is_normalised_per_view(fusion):
    batch = make_batch(B, V, H, W, modalities=("depth_along_ray",), metric=False)
    ref = fuse(fusion, batch)
    batch["cond_depth_along_ray"] = batch["cond_depth_along_ray"] * torch.tensor([3.0, 0.2, 7.0]).view(1, V, 1, 1, 1)
    assert torch.allclose(fuse(fusion, batch), ref, atol=1e-5)


def test_translation_is_normalised_across_views(fusion):
    batch = make_batch(B, V, H, W, modalities=("cam_trans",), metric=False)
    ref = fuse(fusion, batch)
    batch["cond_cam_trans"] = batch["cond_cam_trans"] * 5.0
    assert torch.allclose(fuse(fusion, batch), ref, atol=1e-5)
    batch["cond_cam_trans"][:, 1] *= 2.0  # a relative change is seen
    assert (fuse(fusion, batch) - ref).abs().max() > 1e-3


def test_doppler_is_normalised_by_the_reference_point_scale(fusion):
    """Official rule: Doppler / ref_point_scale; without that key, view 0's depth input gives it."""
    batch = make_batch(B, V, H, W, modalities=("doppler",), metric=False)
    ref = fuse(fusion, batch)
    scaled = {**batch, "cond_doppler": batch["cond_doppler"] * 4.0, "ref_point_scale": batch["ref_point_scale"] * 4.0}
    assert torch.allclose(fuse(fusion, scaled), ref, atol=1e-5)
    assert (fuse(fusion, {**batch, "cond_doppler": batch["cond_doppler"] * 4.0}) - ref).abs().max() > 1e-3
    # the fallback: view 0's mean valid depth is the mean point distance, hand-computed here
    batch = make_batch(B, V, H, W, modalities=("doppler", "depth_along_ray"), metric=False)
    depth0 = batch["cond_depth_along_ray"][:, 0]
    mean0 = torch.stack([d[d > 0].mean() for d in depth0])
    with_key = fuse(fusion, {**batch, "ref_point_scale": mean0})
    without = {k: t for k, t in batch.items() if k != "ref_point_scale"}
    assert torch.allclose(fuse(fusion, without), with_key, atol=1e-5)
    without["has_depth_along_ray"] = without["has_depth_along_ray"].clone()
    without["has_depth_along_ray"][:, 0] = False
    with pytest.raises(ValueError, match="ref_point_scale"):
        fuse(fusion, without)
    with pytest.raises(RuntimeError, match="finite and > 0"):  # torch._assert_async: no host sync
        fuse(fusion, {**batch, "ref_point_scale": torch.tensor([1.0, float("nan")])})


def test_doppler_ref_depth_option():
    """``doppler_scale="ref_depth"``: divided by view 0's depth input, unit factor without one."""
    torch.manual_seed(0)
    fusion = ConditioningFusion(
        D, 14, ConditioningConfig(dense_dims=(8, 8), mlp_dims=(8, 8, 8), doppler_scale="ref_depth")
    )
    batch = make_batch(B, V, H, W, modalities=("doppler", "depth_along_ray"), metric=False)
    batch.pop("ref_point_scale")
    ref = fuse(fusion, batch)
    batch["cond_doppler"] = batch["cond_doppler"] * 4.0
    batch["cond_depth_along_ray"] = batch["cond_depth_along_ray"] * 4.0
    assert torch.allclose(fuse(fusion, batch), ref, atol=1e-5)
    doppler_only = make_batch(B, V, H, W, modalities=("doppler",), metric=False)
    doppler_only.pop("ref_point_scale")
    assert torch.isfinite(fuse(fusion, doppler_only)).all()


def test_pose_normaliser_counts_views_with_a_translation(fusion):
    """Official rule (any4d/utils/geometry.py, normalize_pose_translations): f = sum |t_v| / #(t_v != 0).
    The reference view sits at the origin and is not counted: with 3 views f = (|t_1| + |t_2|) / 2."""
    batch = make_batch(B, V, H, W, modalities=("cam_trans",), metric=False)
    t = batch["cond_cam_trans"]
    assert (t[:, 0] == 0).all()
    f = (t[:, 1].norm(dim=-1) + t[:, 2].norm(dim=-1)) / 2
    feats = torch.randn(B, V, D, H // 14, W // 14, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        out = fuse(fusion, batch, feats)
        emb = fusion.cam_trans_encoder(t / f[:, None, None])  # (B, V, D)
    expected = torch.nn.functional.layer_norm((feats + emb[..., None, None]).permute(0, 1, 3, 4, 2), (D,), eps=1e-6)
    assert torch.allclose(out, expected.permute(0, 1, 4, 2, 3), atol=1e-5)


def test_metric_scale_enters_only_for_metric_inputs(fusion):
    for name in ("depth_along_ray", "cam_trans"):
        batch = make_batch(B, V, H, W, modalities=(name,), metric=True)
        ref = fuse(fusion, batch)
        batch[f"cond_{name}"] = batch[f"cond_{name}"] * 3.0
        assert (fuse(fusion, batch) - ref).abs().max() > 1e-3, name  # metric: the scale is seen
        batch["is_metric"] = torch.tensor([True, False])
        per_sample = fuse(fusion, batch)
        batch["cond_" + name] = batch["cond_" + name] / 3.0
        assert torch.allclose(fuse(fusion, batch)[1], per_sample[1], atol=1e-5), name


def test_read_conditioning_errors():
    batch = make_batch(B, V, H, W)
    with pytest.raises(ValueError, match=r"cond_ray_dirs must have shape \(2, 3, 3, 28, 42\)"):
        read_conditioning({**batch, "cond_ray_dirs": torch.zeros(B, V, 2, H, W)}, B, V, H, W)
    with pytest.raises(ValueError, match="has_cam_trans must be a bool tensor of shape"):
        read_conditioning({**batch, "has_cam_trans": torch.ones(B, V + 1, dtype=torch.bool)}, B, V, H, W)
    with pytest.raises(ValueError, match="cond_doppler and has_doppler must be given together"):
        read_conditioning({k: t for k, t in batch.items() if k != "cond_doppler"}, B, V, H, W)
    with pytest.raises(ValueError, match="is_metric must be a bool"):
        read_metric_flags({"is_metric": torch.ones(B)}, B, V, "cpu")
    assert read_metric_flags({"is_metric": torch.ones(B, V, dtype=torch.bool)}, B, V, "cpu").all()
