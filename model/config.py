"""Typed configuration of the Any4D network.

One dataclass per component, each validated in ``__post_init__``; ``Any4DConfig`` groups them.
``CONFIGS`` maps a name to a ready configuration (``paper``: the published architecture; ``tiny``:
a few narrow layers for CPU tests). ``make_config(name, overrides)`` applies a nested dict of
overrides and rejects keys that do not exist (``cfg.replace``); ``parse_overrides`` (``cfg``) reads
``a.b=value`` items into such a dict.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Mapping

from cfg import ConfigTypeError, UnknownKeyError, parse_overrides
from cfg import replace as replace_fields
from cfg.validate import is_int

__all__ = [
    "ACTIVATION_NAMES",
    "DOPPLER_SCALES",
    "REF_VIEW_EMBEDDINGS",
    "EncoderConfig",
    "ConditioningConfig",
    "TransformerConfig",
    "HeadsConfig",
    "Any4DConfig",
    "CONFIGS",
    "config_from_dict",
    "make_config",
    "parse_overrides",
]

#: Activations a DPT output group may use (implemented in ``model.dpt.ACTIVATIONS``).
ACTIVATION_NAMES = ("linear", "exp", "one_plus_exp", "unit")
#: How the Doppler input is made scale-free (see ``model.conditioning``).
DOPPLER_SCALES = ("ref_points", "ref_depth")
#: The embedding that marks the reference view's tokens (see ``model.transformer``).
REF_VIEW_EMBEDDINGS = ("sinusoid", "learned")


def _check_choice(obj: object, name: str, choices: tuple[str, ...]) -> None:
    value = getattr(obj, name)
    if value not in choices:
        raise ValueError(f"{type(obj).__name__}.{name} must be one of {choices}, got {value!r}")


def _check_bool(obj: object, *names: str) -> None:
    for name in names:
        if not isinstance(getattr(obj, name), bool):
            raise ValueError(f"{type(obj).__name__}.{name} must be a bool, got {getattr(obj, name)!r}")


def _check_positive(obj: object, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not isinstance(value, (int, float)) or isinstance(value, bool) or value <= 0:
            raise ValueError(f"{type(obj).__name__}.{name} must be a positive number, got {value!r}")


def _check_dims(obj: object, name: str, min_len: int = 1) -> None:
    dims = getattr(obj, name)
    if not isinstance(dims, tuple) or len(dims) < min_len or not all(is_int(d) and d > 0 for d in dims):
        raise ValueError(f"{type(obj).__name__}.{name} must be a tuple of >= {min_len} positive ints, got {dims!r}")


def _check_heads(obj: object, dim_name: str, heads_name: str) -> None:
    dim, heads = getattr(obj, dim_name), getattr(obj, heads_name)
    if dim % heads != 0:
        raise ValueError(f"{type(obj).__name__}.{dim_name}={dim} must be divisible by {heads_name}={heads}")


@dataclass(frozen=True)
class EncoderConfig:
    """DINOv2 ViT image encoder (defaults: ViT-L/14 as in ``dinov2_vitl14``)."""

    embed_dim: int = 1024
    """Width of the patch tokens (1024 for ViT-L)."""
    depth: int = 24
    """Number of transformer blocks."""
    num_heads: int = 16
    """Attention heads per block."""
    mlp_ratio: float = 4.0
    """Hidden width of the block MLP relative to ``embed_dim``."""
    patch_size: int = 14
    """Side of a square patch in pixels; H and W of the input must be multiples of it."""
    pretrain_img_size: int = 518
    """Image side the stored ``pos_embed`` grid was trained at (518 px -> 37 x 37 patches)."""
    layerscale_init: float = 1.0
    """Initial LayerScale gamma (official hub models use 1.0)."""
    interpolate_offset: float = 0.1
    """DINOv2's offset added to the target grid before bicubic interpolation of ``pos_embed``."""
    interpolate_antialias: bool = False
    """Antialiasing in the ``pos_embed`` interpolation (False for the non-register models)."""

    def __post_init__(self) -> None:
        _check_positive(self, "embed_dim", "depth", "num_heads", "mlp_ratio", "patch_size")
        _check_heads(self, "embed_dim", "num_heads")
        if self.pretrain_img_size < self.patch_size:
            raise ValueError(
                f"EncoderConfig.pretrain_img_size={self.pretrain_img_size} is smaller than patch_size={self.patch_size}"
            )
        if self.layerscale_init <= 0:
            raise ValueError("EncoderConfig.layerscale_init must be > 0 (the checkpoints have ls1/ls2)")
        if self.interpolate_offset < 0:
            raise ValueError("EncoderConfig.interpolate_offset must be >= 0")


@dataclass(frozen=True)
class ConditioningConfig:
    """Encoders of the optional per-view inputs (all embed to the image encoder's width)."""

    dense_dims: tuple[int, ...] = (588, 768, 1024)
    """Channels of the shallow CNN patch encoders (depth, ray directions, Doppler): a 3x3 conv to
    ``dense_dims[0]`` after pixel-unshuffling one patch, then one residual block per later entry."""
    mlp_dims: tuple[int, ...] = (128, 256, 512)
    """Hidden widths of the global MLPs (rotation, translation, log scales); with the output layer
    the paper's dims give a 4-layer MLP."""
    doppler_scale: str = "ref_points"
    """What the Doppler input is divided by. ``ref_points`` (the official model): the mean distance
    of the reference view's valid points, from the batch's ``ref_point_scale`` or else from view 0's
    depth input (an error when neither is there). ``ref_depth``: view 0's mean valid depth input,
    or 1 when view 0 has no depth input."""
    ref_pose_embedding: bool = False
    """Add a learned embedding to view 0 when it has a pose input (not in the official model)."""

    def __post_init__(self) -> None:
        _check_dims(self, "dense_dims")
        _check_dims(self, "mlp_dims")
        _check_choice(self, "doppler_scale", DOPPLER_SCALES)
        _check_bool(self, "ref_pose_embedding")


@dataclass(frozen=True)
class TransformerConfig:
    """Multi-view alternating-attention transformer."""

    dim: int = 768
    """Token width inside the transformer (the encoder features are projected to it)."""
    depth: int = 24
    """Total number of blocks; even indices attend globally, odd indices within a frame."""
    num_heads: int = 12
    """Attention heads per block."""
    mlp_ratio: float = 4.0
    """Hidden width of the block MLP relative to ``dim``."""
    intermediate_layers: tuple[int, ...] = (11, 17)
    """0-based block indices whose (final-norm) outputs feed the DPT heads, besides the last block."""
    ref_view_embedding: str = "sinusoid"
    """What is added to the reference view's tokens: ``sinusoid``, the official fixed sinusoid at
    position 0 (a buffer); ``learned``, a trained vector."""

    def __post_init__(self) -> None:
        _check_positive(self, "dim", "depth", "num_heads", "mlp_ratio")
        _check_heads(self, "dim", "num_heads")
        _check_choice(self, "ref_view_embedding", REF_VIEW_EMBEDDINGS)
        if self.depth % 2 != 0:
            raise ValueError(f"TransformerConfig.depth={self.depth} must be even (frame and global blocks alternate)")
        layers = self.intermediate_layers
        if len(layers) != 2 or not all(isinstance(i, int) for i in layers):
            raise ValueError(f"TransformerConfig.intermediate_layers must be two block indices, got {layers!r}")
        if not (0 <= layers[0] < layers[1] < self.depth - 1):
            raise ValueError(
                f"TransformerConfig.intermediate_layers={layers} must be increasing and lie in "
                f"[0, depth - 1) = [0, {self.depth - 1})"
            )


@dataclass(frozen=True)
class HeadsConfig:
    """Prediction heads: two DPT heads, the pose head and the scale MLP."""

    dpt_feature_dim: int = 256
    """Width of the DPT fusion (refinenet) features."""
    dpt_layer_dims: tuple[int, int, int, int] = (96, 192, 384, 768)
    """Channels of the four DPT reassemble stages (4x up, 2x up, 1x, 2x down)."""
    dpt_hidden_dim: int = 128
    """Width of the DPT output convolutions at full resolution."""
    pose_dim: int = 784
    """Width of the pose head's 1x1-conv blocks (4 * patch_size**2 in the paper code)."""
    pose_num_res_blocks: int = 2
    """Residual 1x1-conv blocks before the average pooling."""
    scale_hidden_dim: int = 196
    """Hidden width of the scale-token MLP (UniCeption ``MLPHead``'s default, 196)."""
    scale_num_layers: int = 2
    """Hidden Linear + ReLU layers of the scale MLP after its input projection."""
    scale_min: float = 1e-8
    """Lower clip of the predicted metric scale (the official ``ScaleAdaptor``'s ``vmin``)."""
    canonical_quats: bool = True
    """Output quaternions with w >= 0 (this project's convention); False returns them as the
    official pose adaptor does, normalised only."""
    geometry_outputs: tuple[tuple[str, int, str], ...] = (
        ("ray_dirs", 3, "unit"),
        ("depth_along_ray", 1, "exp"),
        ("conf", 1, "one_plus_exp"),
        ("non_ambiguous_mask_logits", 1, "linear"),
    )
    """(name, channels, activation) groups of the geometry DPT head, in channel order."""
    flow_outputs: tuple[tuple[str, int, str], ...] = (("scene_flow", 3, "linear"),)
    """(name, channels, activation) groups of the scene flow DPT head."""

    def __post_init__(self) -> None:
        _check_positive(
            self,
            "dpt_feature_dim",
            "dpt_hidden_dim",
            "pose_dim",
            "pose_num_res_blocks",
            "scale_hidden_dim",
            "scale_num_layers",
            "scale_min",
        )
        _check_bool(self, "canonical_quats")
        _check_dims(self, "dpt_layer_dims", min_len=4)
        if len(self.dpt_layer_dims) != 4:
            raise ValueError(f"HeadsConfig.dpt_layer_dims needs exactly 4 entries, got {self.dpt_layer_dims!r}")
        for name in ("geometry_outputs", "flow_outputs"):
            groups = getattr(self, name)
            if not groups:
                raise ValueError(f"HeadsConfig.{name} must list at least one output")
            for group in groups:
                if len(group) != 3 or not isinstance(group[1], int) or group[1] <= 0:
                    raise ValueError(f"HeadsConfig.{name}: bad output group {group!r}")
                if group[2] not in ACTIVATION_NAMES:
                    raise ValueError(
                        f"HeadsConfig.{name}: unknown activation {group[2]!r} for {group[0]!r}; "
                        f"known: {ACTIVATION_NAMES}"
                    )
        required = {"ray_dirs": 3, "depth_along_ray": 1, "conf": 1}
        got = {g[0]: g[1] for g in self.geometry_outputs}
        for key, ch in required.items():
            if got.get(key) != ch:
                raise ValueError(f"HeadsConfig.geometry_outputs must contain {key!r} with {ch} channels")
        if got.get("non_ambiguous_mask_logits", 1) != 1:
            raise ValueError("HeadsConfig.geometry_outputs: 'non_ambiguous_mask_logits' has 1 channel")
        if {g[0]: g[1] for g in self.flow_outputs}.get("scene_flow") != 3:
            raise ValueError("HeadsConfig.flow_outputs must contain 'scene_flow' with 3 channels")


@dataclass(frozen=True)
class Any4DConfig:
    """The whole network."""

    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    """DINOv2 image encoder."""
    conditioning: ConditioningConfig = field(default_factory=ConditioningConfig)
    """Optional-input encoders and fusion."""
    transformer: TransformerConfig = field(default_factory=TransformerConfig)
    """Multi-view transformer."""
    heads: HeadsConfig = field(default_factory=HeadsConfig)
    """Prediction heads."""
    gradient_checkpointing: bool = False
    """Recompute encoder and transformer blocks in the backward pass (training only)."""

    def __post_init__(self) -> None:
        for name, cls in (
            ("encoder", EncoderConfig),
            ("conditioning", ConditioningConfig),
            ("transformer", TransformerConfig),
            ("heads", HeadsConfig),
        ):
            if not isinstance(getattr(self, name), cls):
                raise TypeError(f"Any4DConfig.{name} must be a {cls.__name__}")
        if not isinstance(self.gradient_checkpointing, bool):
            raise ValueError("Any4DConfig.gradient_checkpointing must be a bool")

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (JSON-serialisable) of all fields."""
        return dataclasses.asdict(self)


#: Registered configurations. ``paper`` is the official Any4D architecture (Any-4D/Any4D at aa9f1b0,
#: ``configs/model/any4d.yaml`` with UniCeption's defaults): 613,651,829 parameters.
CONFIGS: dict[str, Any4DConfig] = {
    "paper": Any4DConfig(),
    "tiny": Any4DConfig(
        encoder=EncoderConfig(embed_dim=32, depth=2, num_heads=2, pretrain_img_size=56),
        conditioning=ConditioningConfig(dense_dims=(24, 32), mlp_dims=(16, 16, 16)),
        transformer=TransformerConfig(dim=24, depth=4, num_heads=2, intermediate_layers=(1, 2)),
        heads=HeadsConfig(
            dpt_feature_dim=16,
            dpt_layer_dims=(8, 8, 16, 16),
            dpt_hidden_dim=8,
            pose_dim=32,
            pose_num_res_blocks=1,
            scale_hidden_dim=16,
        ),
    ),
}


def _apply(obj: Any, overrides: Mapping[str, Any], path: str) -> Any:
    """``obj`` with nested ``overrides`` replaced (:func:`cfg.replace`; lists become the fields' tuples, the
    values are checked by the dataclasses' ``__post_init__``), errors worded for the network's config."""
    try:
        return replace_fields(obj, overrides, path, strict=False)
    except UnknownKeyError as e:
        raise ValueError(
            f"unknown config key(s) {e.unknown} in {e.path or 'Any4DConfig'}; valid keys: {e.known}"
        ) from None
    except ConfigTypeError as e:
        if e.expected != "a mapping":
            raise
        raise ValueError(f"config section {e.path!r} must be overridden with a dict, got {e.value!r}") from None


def config_from_dict(data: Mapping[str, Any]) -> Any4DConfig:
    """Rebuild a config from ``Any4DConfig.to_dict()`` output (e.g. read back from JSON)."""
    return _apply(Any4DConfig(), data, "")


def make_config(name: str, overrides: Mapping[str, Any] | None = None) -> Any4DConfig:
    """The registered config ``name`` with nested ``overrides`` applied, e.g.
    ``make_config("tiny", {"transformer": {"depth": 6}, "gradient_checkpointing": True})``.

    Raises ValueError on an unknown name or key and on invalid values.
    """
    if name not in CONFIGS:
        raise ValueError(f"unknown Any4D config {name!r}; known: {sorted(CONFIGS)}")
    return _apply(CONFIGS[name], overrides or {}, "")
