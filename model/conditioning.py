"""Encoders of the optional per-view inputs and their fusion with the image patch features.

Every modality is optional per view, flagged by a ``has_<name>`` (B, V) bool. A view's embedding of a
modality enters the sum only where its flag is True (a masked sum: the encoder output is selected
away, so a missing input adds nothing, not ``encoder(0)``). Inputs of flagged-off views are replaced
by neutral values before encoding, so NaNs or garbage there cannot reach the gradients.

Normalisations (the model sees scale-free inputs; the scales themselves enter, in log, only for
metric inputs):

* depth along the ray: divided per view by its mean valid (> 0) depth, then ``log1p`` (as the paper
  code's ``apply_log_to_norm``); the factor's log goes to the depth-scale MLP for metric views.
* Doppler vector: divided by the reference view's mean point distance (= its mean valid depth along
  the ray) when view 0 has depth; otherwise left in its units (factor 1). One factor per sample,
  shared by all views.
* camera translation (ref_from_view, OpenCV axes): divided by the mean translation norm over the
  views that have one (factor 1 when that mean is ~0); its log goes to the pose-scale MLP for metric
  samples.
* rotation quaternion (x, y, z, w, ref_from_view): normalised and made canonical (w >= 0).
"""

from __future__ import annotations

from typing import Mapping

import torch
from torch import nn

from model.config import ConditioningConfig
from model.rotation import canonical_quat

#: Dense (per-pixel) modalities: name -> channels.
DENSE_MODALITIES = {"ray_dirs": 3, "depth_along_ray": 1, "doppler": 3}
#: Global (per-view) modalities: name -> channels.
GLOBAL_MODALITIES = {"cam_quats": 4, "cam_trans": 3}
MODALITIES = (*DENSE_MODALITIES, *GLOBAL_MODALITIES)

_EPS = 1e-6


class ResidualBlock(nn.Module):
    """Two 3x3 convs with GELU and a (1x1 if the width changes) shortcut."""

    def __init__(self, in_ch: int, out_ch: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_ch, out_ch, 3, padding=1)
        self.conv2 = nn.Conv2d(out_ch, out_ch, 3, padding=1)
        self.shortcut = nn.Conv2d(in_ch, out_ch, 1) if in_ch != out_ch else nn.Identity()
        self.act = nn.GELU()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.conv2(self.act(self.conv1(x))) + self.shortcut(x))


class DensePatchEncoder(nn.Module):
    """Shallow CNN patch encoder: (N, C, H, W) -> (N, D, H/p, W/p), layer-normalised over D.

    Pixel-unshuffle one patch into channels, a 3x3 conv, residual blocks, a 1x1 conv to D.
    """

    def __init__(self, in_ch: int, out_dim: int, patch_size: int, dims: tuple[int, ...]) -> None:
        super().__init__()
        self.unshuffle = nn.PixelUnshuffle(patch_size)
        self.conv_in = nn.Conv2d(in_ch * patch_size**2, dims[0], 3, padding=1)
        self.blocks = nn.Sequential(*(ResidualBlock(a, b) for a, b in zip(dims[:-1], dims[1:])))
        self.conv_out = nn.Conv2d(dims[-1], out_dim, 1)
        self.norm = nn.LayerNorm(out_dim, eps=1e-6)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.conv_out(self.blocks(self.conv_in(self.unshuffle(x))))
        return self.norm(x.permute(0, 2, 3, 1)).permute(0, 3, 1, 2)


class GlobalMLP(nn.Module):
    """MLP for a per-view vector: (..., C) -> (..., D), GELU between layers, layer-normalised output."""

    def __init__(self, in_ch: int, out_dim: int, dims: tuple[int, ...]) -> None:
        super().__init__()
        widths = (in_ch, *dims)
        layers: list[nn.Module] = []
        for a, b in zip(widths[:-1], widths[1:]):
            layers += [nn.Linear(a, b), nn.GELU()]
        layers.append(nn.Linear(widths[-1], out_dim))
        self.mlp = nn.Sequential(*layers)
        self.norm = nn.LayerNorm(out_dim, eps=1e-6)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(self.mlp(x))


def read_conditioning(
    batch: Mapping[str, torch.Tensor], batch_size: int, num_views: int, height: int, width: int
) -> dict[str, tuple[torch.Tensor, torch.Tensor] | None]:
    """Validated ``(cond_<name>, has_<name>)`` pairs from a batch; None for an absent modality.

    A modality is absent when neither key is present. Raises ValueError when only one of the pair is
    given or a shape or dtype is wrong.
    """
    out: dict[str, tuple[torch.Tensor, torch.Tensor] | None] = {}
    for name in MODALITIES:
        value, flag = batch.get(f"cond_{name}"), batch.get(f"has_{name}")
        if value is None and flag is None:
            out[name] = None
            continue
        if value is None or flag is None:
            raise ValueError(f"cond_{name} and has_{name} must be given together")
        if name in DENSE_MODALITIES:
            expected = (batch_size, num_views, DENSE_MODALITIES[name], height, width)
        else:
            expected = (batch_size, num_views, GLOBAL_MODALITIES[name])
        if tuple(value.shape) != expected:
            raise ValueError(f"cond_{name} must have shape {expected}, got {tuple(value.shape)}")
        if tuple(flag.shape) != (batch_size, num_views) or flag.dtype != torch.bool:
            raise ValueError(
                f"has_{name} must be a bool tensor of shape {(batch_size, num_views)}, "
                f"got {flag.dtype} {tuple(flag.shape)}"
            )
        out[name] = (value, flag)
    return out


def read_metric_flags(batch: Mapping[str, torch.Tensor], batch_size: int, num_views: int, device) -> torch.Tensor:
    """Per-view metric flags (B, V) bool from ``is_metric`` given as (B,) or (B, V); all False if absent."""
    flag = batch.get("is_metric")
    if flag is None:
        return torch.zeros(batch_size, num_views, dtype=torch.bool, device=device)
    flag = torch.as_tensor(flag, device=device)
    if flag.dtype != torch.bool:
        raise ValueError(f"is_metric must be a bool tensor, got {flag.dtype}")
    if tuple(flag.shape) == (batch_size,):
        return flag[:, None].expand(batch_size, num_views)
    if tuple(flag.shape) == (batch_size, num_views):
        return flag
    raise ValueError(f"is_metric must have shape ({batch_size},) or ({batch_size}, {num_views}), got {tuple(flag.shape)}")


def _masked(value: torch.Tensor, flag: torch.Tensor, fill: torch.Tensor | float = 0.0) -> torch.Tensor:
    """``value`` where ``flag`` (B, V) is True, ``fill`` elsewhere (broadcast over trailing dims)."""
    shaped = flag.view(*flag.shape, *([1] * (value.ndim - flag.ndim)))
    return torch.where(shaped, value, torch.as_tensor(fill, dtype=value.dtype, device=value.device))


class ConditioningFusion(nn.Module):
    """Encodes the optional inputs and fuses them with the image patch features (in fp32)."""

    def __init__(self, embed_dim: int, patch_size: int, cfg: ConditioningConfig) -> None:
        super().__init__()
        dense = lambda ch: DensePatchEncoder(ch, embed_dim, patch_size, cfg.dense_dims)  # noqa: E731
        mlp = lambda ch: GlobalMLP(ch, embed_dim, cfg.mlp_dims)  # noqa: E731
        self.ray_dirs_encoder = dense(3)
        self.depth_encoder = dense(1)
        self.doppler_encoder = dense(3)
        self.cam_rot_encoder = mlp(4)
        self.cam_trans_encoder = mlp(3)
        self.depth_scale_encoder = mlp(1)
        self.pose_scale_encoder = mlp(1)
        self.ref_pose_embed = nn.Parameter(torch.zeros(embed_dim))
        nn.init.trunc_normal_(self.ref_pose_embed, std=0.02)
        self.fusion_norm = nn.LayerNorm(embed_dim, eps=1e-6)

    def _dense(self, encoder: nn.Module, x: torch.Tensor) -> torch.Tensor:
        b, v = x.shape[:2]
        out = encoder(x.flatten(0, 1))
        return out.view(b, v, *out.shape[1:])

    def forward(
        self,
        features: torch.Tensor,
        cond: Mapping[str, tuple[torch.Tensor, torch.Tensor] | None],
        is_metric: torch.Tensor,
    ) -> torch.Tensor:
        """features (B, V, D, h, w) image patch features; ``cond`` from ``read_conditioning``;
        is_metric (B, V) bool -> fused, layer-normalised features (B, V, D, h, w), float32."""
        x = features.float()
        b, v = x.shape[:2]
        embeds: list[torch.Tensor] = []  # each broadcastable to (B, V, D, h, w)

        if cond["ray_dirs"] is not None:
            rays, has = cond["ray_dirs"]
            emb = self._dense(self.ray_dirs_encoder, _masked(rays.float(), has))
            embeds.append(_masked(emb, has))

        ref_depth_factor = torch.ones(b, device=x.device)
        if cond["depth_along_ray"] is not None:
            depth, has = cond["depth_along_ray"]
            depth = _masked(depth.float(), has)
            valid = depth > 0
            count = valid.sum(dim=(2, 3, 4))
            depth = torch.where(valid, depth, 0.0)
            mean = depth.sum(dim=(2, 3, 4)) / count.clamp_min(1)
            ok = has & (count > 0)
            factor = torch.where(ok, mean, 1.0)  # (B, V)
            normed = torch.log1p(depth / factor[..., None, None, None])
            embeds.append(_masked(self._dense(self.depth_encoder, normed), has))
            scale_emb = self.depth_scale_encoder(torch.log(factor)[..., None])  # (B, V, D)
            embeds.append(_masked(scale_emb, ok & is_metric)[..., None, None])
            ref_depth_factor = factor[:, 0]

        if cond["doppler"] is not None:
            doppler, has = cond["doppler"]
            doppler = _masked(doppler.float(), has) / ref_depth_factor[:, None, None, None, None]
            embeds.append(_masked(self._dense(self.doppler_encoder, doppler), has))

        has_pose = torch.zeros(b, v, dtype=torch.bool, device=x.device)
        if cond["cam_quats"] is not None:
            quats, has = cond["cam_quats"]
            identity = torch.tensor([0.0, 0.0, 0.0, 1.0], device=x.device)
            quats = canonical_quat(_masked(quats.float(), has, identity))
            embeds.append(_masked(self.cam_rot_encoder(quats), has)[..., None, None])
            has_pose = has_pose | has

        if cond["cam_trans"] is not None:
            trans, has = cond["cam_trans"]
            trans = _masked(trans.float(), has)
            count = has.sum(dim=1)
            mean_norm = trans.norm(dim=-1).sum(dim=1) / count.clamp_min(1)  # (B,)
            ok = mean_norm > _EPS
            factor = torch.where(ok, mean_norm, 1.0)
            embeds.append(_masked(self.cam_trans_encoder(trans / factor[:, None, None]), has)[..., None, None])
            scale_emb = self.pose_scale_encoder(torch.log(factor)[:, None])[:, None].expand(b, v, -1)
            embeds.append(_masked(scale_emb, has & ok[:, None] & is_metric)[..., None, None])
            has_pose = has_pose | has

        ref_flag = torch.zeros(b, v, dtype=torch.bool, device=x.device)
        ref_flag[:, 0] = has_pose[:, 0]
        embeds.append(_masked(self.ref_pose_embed.expand(b, v, -1), ref_flag)[..., None, None])

        for emb in embeds:
            x = x + emb
        return self.fusion_norm(x.permute(0, 1, 3, 4, 2)).permute(0, 1, 4, 2, 3)
