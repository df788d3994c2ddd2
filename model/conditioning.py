"""Encoders of the optional per-view inputs and their fusion with the image patch features.

Every modality is optional per view, flagged by a ``has_<name>`` (B, V) bool. A view's embedding of a
modality enters the sum only where its flag is True (a masked sum: the encoder output is selected
away, so a missing input adds nothing, not ``encoder(0)``). Inputs of flagged-off views are replaced
by neutral values before encoding, so NaNs or garbage there cannot reach the gradients.

Normalisations (the model sees scale-free inputs; the scales themselves enter, in log, only for
metric inputs). They follow the official code, Any-4D/Any4D at aa9f1b0: ``any4d/utils/geometry.py``
(``normalize_depth_using_non_zero_pixels``, ``normalize_pose_translations``,
``normalize_multiple_pointclouds``, ``apply_log_to_norm``) as called by
``any4d/models/any4d/model.py`` (``_encode_and_fuse_depths``, ``_encode_and_fuse_cam_quats_and_trans``,
``_encode_and_fuse_scene_flow``):

* depth along the ray: divided per view by ``f = sum(d) / (n + 1e-8)`` over its n pixels with d > 0,
  clipped at 1e-8 (so a view with no valid pixel gets f = 1e-8 and stays 0), then ``log1p``.
  ``log(f + 1e-8)`` goes to the depth-scale MLP for metric views. Non-positive and NaN depths are
  invalid and enter as 0 (the official code would pass a negative depth on as -log1p|d|).
* camera translation (ref_from_view, OpenCV axes): divided by ``f = sum_v |t_v| / (n + 1e-8)``, where
  n counts the views whose translation is non-zero (the reference view, at the origin, is not
  counted), clipped at 1e-8; ``log(f + 1e-8)`` goes to the pose-scale MLP for metric views.
* rotation quaternion (x, y, z, w, ref_from_view): normalised, sign kept (the official model was
  trained on quaternions of either sign); identity where flagged off.
* Doppler vector, ``doppler_scale="ref_points"`` (official): divided by ``s + 1e-8``, s the mean
  distance of the reference view's valid points from its camera (the official code computes it
  from view 0's ground-truth ``pts3d_cam`` and ``valid_mask``). Here s is the batch's
  ``ref_point_scale`` (B,) when given, else the same mean from view 0's depth input (|p| is the
  depth along the ray, so this equals the official value when view 0's depth input is its true
  depth); with neither, a sample with a Doppler input raises. ``doppler_scale="ref_depth"``: divided
  by view 0's mean valid depth input, or left in its units when view 0 has none.
"""

from __future__ import annotations

from typing import Mapping

import torch
from torch import nn

from model.config import ConditioningConfig

#: Dense (per-pixel) modalities: name -> channels.
DENSE_MODALITIES = {"ray_dirs": 3, "depth_along_ray": 1, "doppler": 3}
#: Global (per-view) modalities: name -> channels.
GLOBAL_MODALITIES = {"cam_quats": 4, "cam_trans": 3}
MODALITIES = (*DENSE_MODALITIES, *GLOBAL_MODALITIES)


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
    raise ValueError(
        f"is_metric must have shape ({batch_size},) or ({batch_size}, {num_views}), got {tuple(flag.shape)}"
    )


def _masked(value: torch.Tensor, flag: torch.Tensor, fill: torch.Tensor | float = 0.0) -> torch.Tensor:
    """``value`` where ``flag`` (B, V) is True, ``fill`` elsewhere (broadcast over trailing dims)."""
    shaped = flag.view(*flag.shape, *([1] * (value.ndim - flag.ndim)))
    return torch.where(shaped, value, torch.as_tensor(fill, dtype=value.dtype, device=value.device))


def mean_valid_depth(depth: torch.Tensor, valid: torch.Tensor | None = None) -> torch.Tensor:
    """Mean depth over the valid pixels of each map, as the official normalisers compute it:
    ``sum(d * valid) / (count + 1e-8)``, clipped at 1e-8.

    depth (..., 1, H, W); valid (..., 1, H, W) bool, default ``depth > 0`` -> (...,).
    Applied to depth along the ray this is the mean distance of the points from the camera, the
    ``ref_point_scale`` the official model divides the Doppler input by (view 0, its valid pixels).
    """
    valid = depth > 0 if valid is None else valid
    total = torch.where(valid, depth, 0.0).sum(dim=(-3, -2, -1))
    return (total / (valid.sum(dim=(-3, -2, -1)) + 1e-8)).clamp_min(1e-8)


def read_ref_point_scale(batch: Mapping[str, torch.Tensor], batch_size: int) -> torch.Tensor | None:
    """The optional ``ref_point_scale`` (B,) float of a batch (None if absent); ValueError if malformed."""
    value = batch.get("ref_point_scale")
    if value is None:
        return None
    if not isinstance(value, torch.Tensor) or tuple(value.shape) != (batch_size,) or not value.is_floating_point():
        shape = tuple(value.shape) if isinstance(value, torch.Tensor) else type(value).__name__
        raise ValueError(f"ref_point_scale must be a float tensor of shape ({batch_size},), got {shape}")
    return value


class ConditioningFusion(nn.Module):
    """Encodes the optional inputs and fuses them with the image patch features (in fp32)."""

    def __init__(self, embed_dim: int, patch_size: int, cfg: ConditioningConfig) -> None:
        super().__init__()
        self.cfg = cfg
        dense = lambda ch: DensePatchEncoder(ch, embed_dim, patch_size, cfg.dense_dims)  # noqa: E731
        mlp = lambda ch: GlobalMLP(ch, embed_dim, cfg.mlp_dims)  # noqa: E731
        self.ray_dirs_encoder = dense(3)
        self.depth_encoder = dense(1)
        self.doppler_encoder = dense(3)
        self.cam_rot_encoder = mlp(4)
        self.cam_trans_encoder = mlp(3)
        self.depth_scale_encoder = mlp(1)
        self.pose_scale_encoder = mlp(1)
        if cfg.ref_pose_embedding:
            self.ref_pose_embed = nn.Parameter(torch.zeros(embed_dim))
            nn.init.trunc_normal_(self.ref_pose_embed, std=0.02)
        self.fusion_norm = nn.LayerNorm(embed_dim, eps=1e-6)

    def _dense(self, encoder: nn.Module, x: torch.Tensor) -> torch.Tensor:
        b, v = x.shape[:2]
        out = encoder(x.flatten(0, 1))
        return out.view(b, v, *out.shape[1:])

    def _doppler_scale(
        self,
        has_doppler: torch.Tensor,
        ref_point_scale: torch.Tensor | None,
        ref_depth: tuple[torch.Tensor, torch.Tensor] | None,
    ) -> torch.Tensor:
        """(B,) divisor of the Doppler input (see the module docstring)."""
        b = has_doppler.shape[0]
        used = has_doppler.any(dim=1)
        if self.cfg.doppler_scale == "ref_depth":
            if ref_depth is None:
                return torch.ones(b, device=has_doppler.device)
            factor, ok = ref_depth
            return torch.where(ok, factor, 1.0)
        if ref_point_scale is not None:
            scale = ref_point_scale.float()
            bad = used & ~(torch.isfinite(scale) & (scale > 0))
            # checked on the device, no host sync: RuntimeError at once on the CPU; on CUDA a device-side
            # assert that stops the process at the next synchronisation (loud, the message in the log)
            torch._assert_async(~bad.any(), "ref_point_scale must be finite and > 0 where a sample has Doppler input")
        else:
            scale = torch.ones(b, device=has_doppler.device)
            have = torch.zeros(b, dtype=torch.bool, device=has_doppler.device)
            if ref_depth is not None:
                scale = torch.where(ref_depth[1], ref_depth[0], scale)
                have = ref_depth[1]
            if (used & ~have).any():  # a host read, only without ref_point_scale (the loader always sends it)
                raise ValueError(
                    "the Doppler input is normalised by the reference view's point scale "
                    "(ConditioningConfig.doppler_scale='ref_points', as the official model): pass "
                    "batch['ref_point_scale'] (B,), the mean distance of view 0's valid points from its "
                    "camera (model.conditioning.mean_valid_depth of its depth along the ray), or a depth "
                    "input for view 0"
                )
        return torch.where(used, scale + 1e-8, 1.0)

    def forward(
        self,
        features: torch.Tensor,
        cond: Mapping[str, tuple[torch.Tensor, torch.Tensor] | None],
        is_metric: torch.Tensor,
        ref_point_scale: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """features (B, V, D, h, w) image patch features; ``cond`` from ``read_conditioning``;
        is_metric (B, V) bool; ref_point_scale (B,) or None (see the module docstring)
        -> fused, layer-normalised features (B, V, D, h, w), float32."""
        x = features.float()
        b, v = x.shape[:2]
        embeds: list[torch.Tensor] = []  # each broadcastable to (B, V, D, h, w), summed in the official order

        if cond["ray_dirs"] is not None:
            rays, has = cond["ray_dirs"]
            emb = self._dense(self.ray_dirs_encoder, _masked(rays.float(), has))
            embeds.append(_masked(emb, has))

        ref_depth = None  # (factor of view 0, view 0 has depth) per sample
        if cond["depth_along_ray"] is not None:
            depth, has = cond["depth_along_ray"]
            depth = _masked(depth.float(), has)
            valid = depth > 0
            depth = torch.where(valid, depth, 0.0)
            factor = mean_valid_depth(depth, valid)  # (B, V)
            normed = torch.log1p(depth / factor[..., None, None, None])
            embeds.append(_masked(self._dense(self.depth_encoder, normed), has))
            scale_emb = self.depth_scale_encoder(torch.log(factor + 1e-8)[..., None])  # (B, V, D)
            embeds.append(_masked(scale_emb, has & is_metric)[..., None, None])
            ref_depth = (factor[:, 0], has[:, 0] & valid[:, 0].any(dim=(1, 2, 3)))

        has_pose = torch.zeros(b, v, dtype=torch.bool, device=x.device)
        if cond["cam_quats"] is not None:
            quats, has = cond["cam_quats"]
            identity = torch.tensor([0.0, 0.0, 0.0, 1.0], device=x.device)
            quats = torch.nn.functional.normalize(_masked(quats.float(), has, identity), dim=-1, eps=1e-8)
            embeds.append(_masked(self.cam_rot_encoder(quats), has)[..., None, None])
            has_pose = has_pose | has

        if cond["cam_trans"] is not None:
            trans, has = cond["cam_trans"]
            trans = _masked(trans.float(), has)
            norms = trans.norm(dim=-1)  # (B, V)
            factor = (norms.sum(dim=1) / ((norms > 0).sum(dim=1) + 1e-8)).clamp_min(1e-8)  # (B,)
            embeds.append(_masked(self.cam_trans_encoder(trans / factor[:, None, None]), has)[..., None, None])
            scale_emb = self.pose_scale_encoder(torch.log(factor + 1e-8)[:, None])[:, None].expand(b, v, -1)
            embeds.append(_masked(scale_emb, has & is_metric)[..., None, None])
            has_pose = has_pose | has

        if cond["doppler"] is not None:
            doppler, has = cond["doppler"]
            divisor = self._doppler_scale(has, ref_point_scale, ref_depth)
            doppler = _masked(doppler.float(), has) / divisor[:, None, None, None, None]
            embeds.append(_masked(self._dense(self.doppler_encoder, doppler), has))

        if self.cfg.ref_pose_embedding:
            ref_flag = torch.zeros(b, v, dtype=torch.bool, device=x.device)
            ref_flag[:, 0] = has_pose[:, 0]
            embeds.append(_masked(self.ref_pose_embed.expand(b, v, -1), ref_flag)[..., None, None])

        for emb in embeds:
            x = x + emb
        return self.fusion_norm(x.permute(0, 1, 3, 4, 2)).permute(0, 1, 4, 2, 3)
