"""Parameterised DPT head (after DPT / DUSt3R / the paper code's UniCeption ``DPTFeature``).

One class serves several dense outputs: it predicts ``sum(channels)`` maps at the full input
resolution and splits them into named groups, each passed through an activation chosen by name
from ``ACTIVATIONS`` (unknown names raise).

Shapes for four input feature maps at the patch grid (h, w) = (H/p, W/p):
reassemble to (4h, 4w), (2h, 2w), (h, w), (ceil(h/2), ceil(w/2)) -> fused coarse to fine with
2x upsampling per stage -> (8h, 8w) x feature_dim -> 3x3 conv -> bilinear resize to (H, W) ->
3x3 conv, ReLU, 1x1 conv -> (N, sum(channels), H, W).
"""

from __future__ import annotations

from typing import Callable, Sequence

import torch
import torch.nn.functional as F
from torch import nn

from model.vit import maybe_checkpoint


def _interp_matrix(n_in: int, n_out: int, device, dtype) -> torch.Tensor:
    """(n_out, n_in) weights of 1-D linear interpolation with aligned corners (output i samples input
    i (n_in - 1) / (n_out - 1)), the rows of ``F.interpolate(..., mode="bilinear", align_corners=True)``."""
    src = torch.arange(n_out, device=device, dtype=torch.float64) * ((n_in - 1) / max(n_out - 1, 1))
    i0 = src.floor().clamp(max=n_in - 1)
    frac = src - i0
    i0 = i0.to(torch.int64)
    i1 = (i0 + 1).clamp(max=n_in - 1)
    A = torch.zeros((n_out, n_in), device=device, dtype=torch.float64)
    rows = torch.arange(n_out, device=device)
    A[rows, i0] += 1.0 - frac
    A[rows, i1] += frac
    return A.to(dtype)


def resize_bilinear_matmul(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Bilinear resize with aligned corners of x (N, C, H, W) to ``size`` (H', W') as two matmuls with the
    interpolation matrices: A_h x A_w^T, in float32 with TF32 and autocast off. The same map as
    ``F.interpolate`` (to float32 rounding); its backward is matmuls too, deterministic on CUDA, where the
    backward of ``upsample_bilinear2d`` accumulates with atomics in a varying order."""
    (H, W), (Ho, Wo) = x.shape[-2:], size
    saved = torch.backends.cuda.matmul.fp32_precision  # per-backend API only (loaders.expand.FP32_KNOBS)
    torch.backends.cuda.matmul.fp32_precision = "ieee"
    try:
        with torch.autocast(x.device.type, enabled=False):
            Ah = _interp_matrix(H, Ho, x.device, torch.float32)
            Aw = _interp_matrix(W, Wo, x.device, torch.float32)
            y = Ah @ (x.float() @ Aw.T)
    finally:
        torch.backends.cuda.matmul.fp32_precision = saved
    return y.to(x.dtype)


def upsample(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Bilinear resize with aligned corners (N, C, H, W) -> (N, C, *size): ``F.interpolate``, or on an
    accelerator with deterministic algorithms on (``TrainConfig.deterministic``) :func:`resize_bilinear_matmul`."""
    if x.device.type != "cpu" and torch.are_deterministic_algorithms_enabled():
        return resize_bilinear_matmul(x, size)
    return F.interpolate(x, size=size, mode="bilinear", align_corners=True)


# exp is clamped so an untrained or diverging head gives large finite values, not inf.
_MAX_LOG = 30.0

ACTIVATIONS: dict[str, Callable[[torch.Tensor], torch.Tensor]] = {
    "linear": lambda x: x,
    "exp": lambda x: torch.exp(x.clamp(max=_MAX_LOG)),
    "one_plus_exp": lambda x: 1.0 + torch.exp(x.clamp(max=_MAX_LOG)),
    "unit": lambda x: F.normalize(x, dim=1, eps=1e-8),
}


def get_activation(name: str) -> Callable[[torch.Tensor], torch.Tensor]:
    """The activation called ``name``; ValueError for an unknown name."""
    if name not in ACTIVATIONS:
        raise ValueError(f"unknown DPT output activation {name!r}; known: {sorted(ACTIVATIONS)}")
    return ACTIVATIONS[name]


class ResidualConvUnit(nn.Module):
    """ReLU, 3x3 conv, ReLU, 3x3 conv, plus the input."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(dim, dim, 3, padding=1)
        self.conv2 = nn.Conv2d(dim, dim, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.conv2(F.relu(self.conv1(F.relu(x))))


class FusionBlock(nn.Module):
    """Adds the refined skip input (if any) to the coarser path, refines, upsamples 2x, 1x1 conv."""

    def __init__(self, dim: int, has_skip: bool) -> None:
        super().__init__()
        self.res_skip = ResidualConvUnit(dim) if has_skip else None
        self.res_out = ResidualConvUnit(dim)
        self.out_conv = nn.Conv2d(dim, dim, 1)

    def forward(self, x: torch.Tensor, skip: torch.Tensor | None = None) -> torch.Tensor:
        if skip is not None:
            x = x + self.res_skip(skip)
        x = self.res_out(x)
        x = upsample(x, (2 * x.shape[-2], 2 * x.shape[-1]))  # = scale_factor 2
        return self.out_conv(x)


def _reassemble(in_dim: int, out_dim: int, feature_dim: int, stage: int) -> nn.Sequential:
    layers: list[nn.Module] = [nn.Conv2d(in_dim, out_dim, 1)]
    if stage == 0:
        layers.append(nn.ConvTranspose2d(out_dim, out_dim, kernel_size=4, stride=4))
    elif stage == 1:
        layers.append(nn.ConvTranspose2d(out_dim, out_dim, kernel_size=2, stride=2))
    elif stage == 3:
        layers.append(nn.Conv2d(out_dim, out_dim, 3, stride=2, padding=1))
    layers.append(nn.Conv2d(out_dim, feature_dim, 3, padding=1, bias=False))
    return nn.Sequential(*layers)


class DPTHead(nn.Module):
    """Dense head: four feature maps (N, C_i, h, w) -> dict of named maps (N, c, H, W)."""

    def __init__(
        self,
        input_dims: Sequence[int],
        outputs: Sequence[tuple[str, int, str]],
        feature_dim: int = 256,
        layer_dims: Sequence[int] = (96, 192, 384, 768),
        hidden_dim: int = 128,
    ) -> None:
        super().__init__()
        if len(input_dims) != 4 or len(layer_dims) != 4:
            raise ValueError("DPTHead needs 4 input dims and 4 layer dims")
        self.output_names = [name for name, _, _ in outputs]
        self.output_channels = [ch for _, ch, _ in outputs]
        self.activations = [get_activation(act) for _, _, act in outputs]
        self.reassemble = nn.ModuleList(
            _reassemble(c, d, feature_dim, i) for i, (c, d) in enumerate(zip(input_dims, layer_dims))
        )
        self.fusion = nn.ModuleList(FusionBlock(feature_dim, has_skip=i < 3) for i in range(4))
        self.conv1 = nn.Conv2d(feature_dim, hidden_dim, 3, padding=1)
        self.conv2 = nn.Sequential(
            nn.Conv2d(hidden_dim, hidden_dim, 3, padding=1),
            nn.ReLU(),
            nn.Conv2d(hidden_dim, sum(self.output_channels), 1),
        )
        self.gradient_checkpointing = False

    def _features(self, *feats: torch.Tensor) -> torch.Tensor:
        layers = [proc(f) for proc, f in zip(self.reassemble, feats)]
        path = self.fusion[3](layers[3])[..., : layers[2].shape[2], : layers[2].shape[3]]
        path = self.fusion[2](path, layers[2])
        path = self.fusion[1](path, layers[1])
        return self.conv1(self.fusion[0](path, layers[0]))

    def forward(self, feats: Sequence[torch.Tensor], out_hw: tuple[int, int]) -> dict[str, torch.Tensor]:
        """feats: 4 maps (N, C_i, h, w) at the patch grid; out_hw (H, W) the image size."""
        ckpt = self.gradient_checkpointing and self.training
        x = maybe_checkpoint(self._features, *feats, enabled=ckpt)
        x = upsample(x, tuple(out_hw))
        x = maybe_checkpoint(self.conv2, x, enabled=ckpt)
        groups = torch.split(x, self.output_channels, dim=1)
        return {name: act(g) for name, act, g in zip(self.output_names, self.activations, groups)}
