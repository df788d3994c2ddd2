"""Multi-view alternating-attention transformer.

Blocks alternate between global attention (even indices: all views' patch tokens plus the scale
token in one sequence) and frame attention (odd indices: each view's patch tokens alone; the scale
token skips these blocks). No positional encoding beyond what the image encoder put in the patch
tokens (no RoPE), and no per-view index: an embedding is added to the reference view's (view 0's)
tokens only, after the input projection, so the network is equivariant to the order of the other
views. ``ref_view_embedding="sinusoid"`` (official) adds the fixed sinusoid at position 0,
``[sin 0, cos 0, ...] = [0, 1, 0, 1, ...]``, kept as the persistent buffer ``ref_view_pe`` (1, dim)
as UniCeption's ``view_pos_table`` (``info_sharing/alternating_attention_transformer.py``,
``_get_sinusoid_encoding_table``: even channels sin, odd channels cos, base 10000);
``"learned"`` adds the trained vector ``ref_view_embed`` (dim,).
"""

from __future__ import annotations

import torch
from torch import nn

from model.config import TransformerConfig
from model.vit import Block, maybe_checkpoint


def sinusoid_table(positions: int, dim: int, base: float = 10000.0) -> torch.Tensor:
    """(positions, dim) float32: ``angle[p, j] = p / base ** (2 * (j // 2) / dim)``, sin on even
    channels and cos on odd ones, computed in float64."""
    pos = torch.arange(positions, dtype=torch.float64)[:, None]
    j = torch.arange(dim, dtype=torch.float64)[None]
    angle = pos / base ** (2 * torch.div(j, 2, rounding_mode="floor") / dim)
    table = torch.where(j.long() % 2 == 0, torch.sin(angle), torch.cos(angle))
    return table.float()


class MultiViewTransformer(nn.Module):
    """(B, V, D_enc, h, w) fused features -> features for the heads and the scale token output."""

    def __init__(self, input_dim: int, cfg: TransformerConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.scale_token = nn.Parameter(torch.zeros(input_dim))
        self.proj_embed = nn.Linear(input_dim, cfg.dim)
        if cfg.ref_view_embedding == "learned":
            self.ref_view_embed = nn.Parameter(torch.zeros(cfg.dim))
        else:
            self.register_buffer("ref_view_pe", sinusoid_table(1, cfg.dim), persistent=True)
        self.blocks = nn.ModuleList(
            Block(cfg.dim, cfg.num_heads, cfg.mlp_ratio, layerscale_init=None) for _ in range(cfg.depth)
        )
        self.norm = nn.LayerNorm(cfg.dim, eps=1e-6)
        self.gradient_checkpointing = False
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)
        nn.init.trunc_normal_(self.scale_token, std=0.02)
        if cfg.ref_view_embedding == "learned":
            nn.init.trunc_normal_(self.ref_view_embed, std=0.02)

    def ref_embedding(self) -> torch.Tensor:
        """(dim,) vector added to the reference view's tokens."""
        return self.ref_view_embed if self.cfg.ref_view_embedding == "learned" else self.ref_view_pe[0]

    def _block(self, idx: int, x: torch.Tensor) -> torch.Tensor:
        return maybe_checkpoint(self.blocks[idx], x, enabled=self.gradient_checkpointing and self.training)

    def forward(self, features: torch.Tensor) -> tuple[list[torch.Tensor], torch.Tensor]:
        """features (B, V, D_enc, h, w) ->
        ([block ``intermediate_layers[0]``, block ``intermediate_layers[1]``, last block] outputs,
        each final-norm'ed, (B, V, dim, h, w)), scale token output (B, dim)."""
        b, v, _, h, w = features.shape
        n = h * w
        # The residual stream is float32 whatever the autocast, as in the official transformer
        # (castacks/UniCeption 802ebc1, uniception/models/info_sharing/alternating_attention_transformer.py,
        # MultiViewAlternatingAttentionTransformerIFR.forward): under bf16 autocast ``proj_embed`` returns bf16
        # (:745), the float32 ``view_pos_table`` buffer (:163-171, :200) added to the reference view's tokens
        # promotes them to float32 (:779), and ``torch.cat`` with the other views' and the additional (scale)
        # tokens promotes those too (:806); each block's ``x + ls(attn(norm1(x)))`` then stays float32
        # (uniception/models/utils/transformer_blocks.py:512-513, no LayerScale). Outside autocast: no-ops.
        tokens = self.proj_embed(features.flatten(3).transpose(2, 3)).float()  # (B, V, N, dim)
        ref_flag = torch.zeros(v, 1, 1, device=tokens.device, dtype=torch.float32)
        ref_flag[0] = 1.0
        tokens = tokens + ref_flag * self.ref_embedding().float()
        scale = self.proj_embed(self.scale_token).float().expand(b, 1, -1)  # (B, 1, dim)

        taken: list[torch.Tensor] = []
        dim = tokens.shape[-1]
        for idx in range(self.cfg.depth):
            if idx % 2 == 0:
                seq = self._block(idx, torch.cat((tokens.reshape(b, v * n, dim), scale), dim=1))
                tokens, scale = seq[:, : v * n].reshape(b, v, n, dim), seq[:, v * n :]
            else:
                tokens = self._block(idx, tokens.reshape(b * v, n, dim)).reshape(b, v, n, dim)
            if idx in self.cfg.intermediate_layers or idx == self.cfg.depth - 1:
                taken.append(self.norm(tokens))
        outs = [t.transpose(2, 3).reshape(b, v, dim, h, w) for t in taken]
        return outs, self.norm(scale[:, 0])
