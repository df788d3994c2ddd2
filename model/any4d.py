"""The Any4D network: wiring of encoder, conditioning, multi-view transformer and heads.

Conventions: camera poses are ref_from_view (camera-to-world with the reference view's camera as
the world), OpenCV axes; quaternions (x, y, z, w), unit norm (w >= 0 unless
``heads.canonical_quats`` is off). The world frame is the reference view's (view 0's) camera frame.
"""

from __future__ import annotations

from typing import Any, Mapping

import torch
from torch import nn

from model.compose import compose_points
from model.conditioning import ConditioningFusion, read_conditioning, read_metric_flags, read_ref_point_scale
from model.config import Any4DConfig, make_config
from model.dpt import DPTHead
from model.heads import PoseHead, ScaleHead
from model.transformer import MultiViewTransformer
from model.vit import DinoVisionTransformer


class Any4D(nn.Module):
    """Feed-forward metric 4D reconstruction from V views with optional geometric inputs."""

    def __init__(self, cfg: Any4DConfig) -> None:
        super().__init__()
        self.cfg = cfg
        enc, trf, hd = cfg.encoder, cfg.transformer, cfg.heads
        self.encoder = DinoVisionTransformer(enc)
        self.conditioning = ConditioningFusion(enc.embed_dim, enc.patch_size, cfg.conditioning)
        self.transformer = MultiViewTransformer(enc.embed_dim, trf)
        dpt_inputs = (enc.embed_dim, trf.dim, trf.dim, trf.dim)
        dpt_args = dict(feature_dim=hd.dpt_feature_dim, layer_dims=hd.dpt_layer_dims, hidden_dim=hd.dpt_hidden_dim)
        self.geometry_head = DPTHead(dpt_inputs, hd.geometry_outputs, **dpt_args)
        self.flow_head = DPTHead(dpt_inputs, hd.flow_outputs, **dpt_args)
        self.pose_head = PoseHead(trf.dim, hd.pose_dim, hd.pose_num_res_blocks, canonical=hd.canonical_quats)
        self.scale_head = ScaleHead(trf.dim, hd.scale_hidden_dim, hd.scale_num_layers, hd.scale_min)
        self.set_gradient_checkpointing(cfg.gradient_checkpointing)

    def set_gradient_checkpointing(self, enabled: bool) -> None:
        """Recompute encoder/transformer blocks and DPT stages in backward (training mode only)."""
        for part in (self.encoder, self.transformer, self.geometry_head, self.flow_head):
            part.gradient_checkpointing = enabled

    def _check_images(self, images: Any) -> None:
        patch = self.cfg.encoder.patch_size
        if not isinstance(images, torch.Tensor) or images.ndim != 5 or images.shape[2] != 3:
            shape = tuple(images.shape) if isinstance(images, torch.Tensor) else type(images).__name__
            raise ValueError(f"images must be a (B, V, 3, H, W) tensor, got {shape}")
        if not images.is_floating_point():
            raise ValueError(f"images must be float in [0, 1], got {images.dtype}")
        if images.shape[-2] % patch or images.shape[-1] % patch:
            raise ValueError(f"image size {tuple(images.shape[-2:])} must be a multiple of the patch size {patch}")

    def forward(self, batch: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Predict per-view geometry, pose, scene flow and the metric scale.

        Args:
            batch: ``images`` (B, V, 3, H, W) RGB in [0, 1] (normalised here with ImageNet
                statistics), H and W multiples of 14; optional conditioning pairs ``cond_<name>`` /
                ``has_<name>`` (B, V) bool for ray_dirs (B, V, 3, H, W) unit directions in each
                camera frame, depth_along_ray (B, V, 1, H, W) metres or units (0 = invalid),
                cam_quats (B, V, 4) and cam_trans (B, V, 3) ref_from_view, doppler (B, V, 3, H, W);
                optional ``is_metric`` (B,) or (B, V) bool marking metric inputs; optional
                ``ref_point_scale`` (B,), the mean distance of view 0's valid points from its
                camera, which the Doppler input is divided by (``model.conditioning``).

        Returns:
            dict of tensors, float32 unless said: ray_dirs (B, V, 3, H, W) unit; depth_along_ray (B, V, 1, H, W)
            > 0 and cam_trans (B, V, 3) in normalised scene units; conf (B, V, 1, H, W) > 1;
            non_ambiguous_mask_logits (B, V, 1, H, W) and non_ambiguous_mask (its sigmoid > 0.5,
            bool) when the config has that output; cam_quats (B, V, 4) ref_from_view, unit (w >= 0
            with ``heads.canonical_quats``); metric_scale (B, 1) > 0; scene_flow
            (B, V, 3, H, W) normalised units on view 0's grid from view 0's time to view v's;
            pts3d and pts3d_after_motion (B, V, 3, H, W) metric, reference camera frame (see
            ``compose_points``).
        """
        images = batch.get("images")
        self._check_images(images)
        b, v, _, height, width = images.shape
        cond = read_conditioning(batch, b, v, height, width)
        is_metric = read_metric_flags(batch, b, v, images.device)
        ref_point_scale = read_ref_point_scale(batch, b)

        feats = self.encoder(images.flatten(0, 1))
        feats = feats.view(b, v, *feats.shape[1:])
        # Fusion and heads run in fp32 as in the paper code: layer norms of the summed embeddings and
        # the exp activations are unstable in bf16.
        with torch.autocast(images.device.type, enabled=False):
            fused = self.conditioning(feats, cond, is_metric, ref_point_scale)
        layers, scale_token = self.transformer(fused)
        with torch.autocast(images.device.type, enabled=False):
            dense_in = [fused.flatten(0, 1)] + [x.flatten(0, 1).float() for x in layers]
            out = {**self.geometry_head(dense_in, (height, width)), **self.flow_head(dense_in, (height, width))}
            out = {k: x.view(b, v, *x.shape[1:]) for k, x in out.items()}
            if "non_ambiguous_mask_logits" in out:  # as the official model: sigmoid > 0.5
                out["non_ambiguous_mask"] = torch.sigmoid(out["non_ambiguous_mask_logits"]) > 0.5
            cam_trans, cam_quats = self.pose_head(dense_in[-1])
            out["cam_trans"], out["cam_quats"] = cam_trans.view(b, v, 3), cam_quats.view(b, v, 4)
            out["metric_scale"] = self.scale_head(scale_token.float())
            out["pts3d"], out["pts3d_after_motion"] = compose_points(
                out["ray_dirs"],
                out["depth_along_ray"],
                out["cam_quats"],
                out["cam_trans"],
                out["metric_scale"],
                out["scene_flow"],
            )
        return out


def build_model(name: str, overrides: Mapping[str, Any] | None = None) -> Any4D:
    """An Any4D network from a registered config name (``paper``, ``tiny``) and overrides."""
    return Any4D(make_config(name, overrides))
