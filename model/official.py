"""The released Any4D and MapAnything checkpoints in our network.

``load_official(path, config="paper")`` reads an official checkpoint, maps its keys onto ours,
checks every shape and returns ``(model, report)``:

* an **Any4D** checkpoint (``any4d_4v_combined.pth``: a ``torch.save`` file holding the state dict under
  ``"model"`` (the official demo's loading), the key layout
  of ``Any-4D/Any4D`` at aa9f1b0, ``any4d/models/any4d/model.py``, built from castacks/UniCeption);
* a **MapAnything** checkpoint (facebookresearch/map-anything, the ``mapanything_v1`` recipe:
  DINOv2 ViT-L, 24-layer alternating attention; a ``.pth`` with ``["model"]`` or the Hugging Face
  ``model.safetensors`` with bare keys), from which the paper initialises. It has no Doppler encoder
  and no scene-flow head: those stay at their initialisation and the report lists them as
  ``initialised``. (MapAnything v1.1, ViT-g with SwiGLU and register tokens, is another
  architecture; its keys and shapes are refused.)

Files are read without executing anything from them (``model.torch_file``); ``.safetensors`` files
hold no pickle at all.

Aliases. The official module registers every DPT module twice (``dense_head = Sequential(
dpt_feature_head, dpt_regressor_head)``, the same for the scene-flow head) and, inside UniCeption's
``DPTFeature``, each reassemble conv three times (``scratch.layer{k}_rn``, ``scratch.layer_rn.{k-1}``,
``input_process.{k-1}.1``), so a saved state dict holds the same tensor under several names; a
Hugging Face export keeps only one of them. Every alias group is reduced to one tensor (all copies
must be equal, else the file is refused) and the other names are listed as ``aliases_dropped``.

The mapping (official -> ours, after alias reduction) is ``official_key_rules(cfg)``; docs/model.md
prints it as a table.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping

import torch
from safetensors.torch import load_file

from model.any4d import Any4D
from model.config import Any4DConfig, make_config
from model.load_report import LoadReport
from model.torch_file import load_torch_file

SOURCES = ("auto", "any4d", "mapanything")

#: Alias prefixes of the official modules -> the name kept (the nn.Sequential wrappers).
_MODULE_ALIASES = (
    ("scene_flow_dense_head.0.", "scene_flow_dpt_feature_head."),
    ("scene_flow_dense_head.1.", "scene_flow_dpt_regressor_head."),
    ("dense_head.0.", "dpt_feature_head."),
    ("dense_head.1.", "dpt_regressor_head."),
)
_FEATURE_HEADS = ("dpt_feature_head.", "scene_flow_dpt_feature_head.")


@dataclass
class OfficialLoadReport(LoadReport):
    """``LoadReport`` of an official checkpoint plus what only such a file has."""

    source: str = ""
    """``any4d`` or ``mapanything``."""
    initialised: list[str] = field(default_factory=list)
    """Our keys deliberately left at their initialisation (not in this kind of checkpoint)."""
    aliases_dropped: list[str] = field(default_factory=list)
    """File keys that duplicate another key's tensor (checked equal), not loaded twice."""

    def summary(self) -> str:
        parts = [f"{self.source} checkpoint", super().summary()]
        if self.initialised:
            parts.append(f"{len(self.initialised)} initialised here ({_groups(self.initialised)})")
        if self.aliases_dropped:
            parts.append(f"{len(self.aliases_dropped)} aliased duplicates dropped")
        return "; ".join(parts)


def _groups(keys: list[str]) -> str:
    return ", ".join(sorted({".".join(k.split(".")[:2]) for k in keys}))


Rule = tuple[str, Callable[[re.Match], str]]


def _global_mlp_rules(official: str, ours: str, n_hidden: int) -> list[Rule]:
    """UniCeption's GlobalRepresentationEncoder nests its Sequentials: with hidden widths
    (d_1..d_n) the k-th Linear is at ``encoder`` + ``.0`` * (n - k) + ``.1`` (k >= 1), the first at
    ``encoder`` + ``.0`` * (n + 1). Ours is one flat Sequential (Linear, GELU, ...): ``mlp.{2k}``."""
    rules: list[Rule] = []
    for k in range(n_hidden + 1):
        path = "encoder" + ".0" * (n_hidden + 1) if k == 0 else "encoder" + ".0" * (n_hidden - k) + ".1"
        rules.append((rf"{official}{re.escape(path)}\.(weight|bias)", lambda m, o=ours, i=2 * k: f"{o}mlp.{i}.{m[1]}"))
    rules.append((rf"{official}norm_layer\.(weight|bias)", lambda m, o=ours: f"{o}norm.{m[1]}"))
    return rules


def _dense_encoder_rules(official: str, ours: str, n_blocks: int) -> list[Rule]:
    """UniCeption's DenseRepresentationEncoder: ``conv_in``, ``encoder.{i}`` residual blocks then the
    final 1x1 conv at ``encoder.{n_blocks}``, ``norm_layer``."""

    def block(m: re.Match) -> str:
        i = int(m[1])
        return f"{ours}blocks.{i}.{m[2]}" if i < n_blocks else f"{ours}conv_out.{m[2]}"

    return [
        (rf"{official}conv_in\.(weight|bias)", lambda m: f"{ours}conv_in.{m[1]}"),
        (rf"{official}encoder\.(\d+)\.(.+)", block),
        (rf"{official}norm_layer\.(weight|bias)", lambda m: f"{ours}norm.{m[1]}"),
    ]


def _dpt_rules(feature: str, regressor: str, ours: str) -> list[Rule]:
    """UniCeption DPTFeature + DPTRegressionProcessor -> our DPTHead. ``input_process.{k}.0.{j}`` is
    the reassemble stage (1x1 conv, then the up/down sampling), ``input_process.{k}.1`` the 3x3
    projection (``scratch.layer{k+1}_rn``); ``scratch.refinenet{k+1}`` fusion block k with
    ``resConfUnit1`` on the skip input and ``resConfUnit2`` after the sum."""

    def rn(m: re.Match) -> str:
        k = int(m[1])
        return f"{ours}reassemble.{k}.{1 if k == 2 else 2}.weight"

    return [
        (rf"{feature}input_process\.(\d)\.0\.(\d)\.(weight|bias)", lambda m: f"{ours}reassemble.{m[1]}.{m[2]}.{m[3]}"),
        (rf"{feature}input_process\.(\d)\.1\.weight", rn),
        (
            rf"{feature}scratch\.refinenet(\d)\.out_conv\.(weight|bias)",
            lambda m: f"{ours}fusion.{int(m[1]) - 1}.out_conv.{m[2]}",
        ),
        (
            rf"{feature}scratch\.refinenet(\d)\.resConfUnit1\.(conv\d\.(?:weight|bias))",
            lambda m: f"{ours}fusion.{int(m[1]) - 1}.res_skip.{m[2]}",
        ),
        (
            rf"{feature}scratch\.refinenet(\d)\.resConfUnit2\.(conv\d\.(?:weight|bias))",
            lambda m: f"{ours}fusion.{int(m[1]) - 1}.res_out.{m[2]}",
        ),
        (rf"{regressor}(conv1|conv2\.0|conv2\.2)\.(weight|bias)", lambda m: f"{ours}{m[1]}.{m[2]}"),
    ]


def official_key_rules(cfg: Any4DConfig) -> list[Rule]:
    """(regex over an official key after alias reduction, our key) rules, first full match wins."""
    n_dense = len(cfg.conditioning.dense_dims) - 1
    n_mlp = len(cfg.conditioning.mlp_dims)
    ref_view = (
        "transformer.ref_view_embed" if cfg.transformer.ref_view_embedding == "learned" else "transformer.ref_view_pe"
    )
    rules: list[Rule] = [
        (r"encoder\.model\.(.+)", lambda m: f"encoder.{m[1]}"),
        *_dense_encoder_rules(r"ray_dirs_encoder\.", "conditioning.ray_dirs_encoder.", n_dense),
        *_dense_encoder_rules(r"depth_encoder\.", "conditioning.depth_encoder.", n_dense),
        *_dense_encoder_rules(r"scene_flow_encoder\.", "conditioning.doppler_encoder.", n_dense),
        *_global_mlp_rules(r"cam_rot_encoder\.", "conditioning.cam_rot_encoder.", n_mlp),
        *_global_mlp_rules(r"cam_trans_encoder\.", "conditioning.cam_trans_encoder.", n_mlp),
        *_global_mlp_rules(r"depth_scale_encoder\.", "conditioning.depth_scale_encoder.", n_mlp),
        *_global_mlp_rules(r"cam_trans_scale_encoder\.", "conditioning.pose_scale_encoder.", n_mlp),
        (r"fusion_norm_layer\.(weight|bias)", lambda m: f"conditioning.fusion_norm.{m[1]}"),
        (r"scale_token", lambda m: "transformer.scale_token"),
        (r"info_sharing\.proj_embed\.(weight|bias)", lambda m: f"transformer.proj_embed.{m[1]}"),
        (r"info_sharing\.self_attention_blocks\.(\d+)\.(.+)", lambda m: f"transformer.blocks.{m[1]}.{m[2]}"),
        (r"info_sharing\.norm\.(weight|bias)", lambda m: f"transformer.norm.{m[1]}"),
        (r"info_sharing\.view_pos_table", lambda m: ref_view),
        *_dpt_rules(r"dpt_feature_head\.", r"dpt_regressor_head\.", "geometry_head."),
        *_dpt_rules(r"scene_flow_dpt_feature_head\.", r"scene_flow_dpt_regressor_head\.", "flow_head."),
        (r"pose_head\.proj\.(weight|bias)", lambda m: f"pose_head.proj.{m[1]}"),
        (
            r"pose_head\.res_conv\.(\d+)\.res_conv(\d)\.(weight|bias)",
            lambda m: f"pose_head.blocks.{m[1]}.convs.{int(m[2]) - 1}.{m[3]}",
        ),
        (r"pose_head\.more_mlps\.(\d+)\.(weight|bias)", lambda m: f"pose_head.mlp.{m[1]}.{m[2]}"),
        (r"pose_head\.fc_t\.(weight|bias)", lambda m: f"pose_head.fc_trans.{m[1]}"),
        (r"pose_head\.fc_rot\.(weight|bias)", lambda m: f"pose_head.fc_rot.{m[1]}"),
        (r"scale_head\.(proj|output_proj|mlp\.\d+\.0)\.(weight|bias)", lambda m: f"scale_head.{m[1]}.{m[2]}"),
    ]
    return rules


def map_key(key: str, rules: list[Rule]) -> str | None:
    """Our key for an official one (after alias reduction), None if no rule matches."""
    for pattern, target in rules:
        m = re.fullmatch(pattern, key)
        if m:
            return target(m)
    return None


def canonical_alias(key: str) -> str:
    """The one name kept for an official key among its aliases (see the module docstring)."""
    for alias, kept in _MODULE_ALIASES:
        if key.startswith(alias):
            key = kept + key[len(alias) :]
            break
    for head in _FEATURE_HEADS:
        if key.startswith(head):
            rest = key[len(head) :]
            numbered = re.fullmatch(r"scratch\.layer(\d)_rn\.(.+)", rest)  # layer1_rn .. layer4_rn
            listed = re.fullmatch(r"scratch\.layer_rn\.(\d)\.(.+)", rest)  # layer_rn.0 .. layer_rn.3
            if numbered:
                key = f"{head}input_process.{int(numbered[1]) - 1}.1.{numbered[2]}"
            elif listed:
                key = f"{head}input_process.{listed[1]}.1.{listed[2]}"
    return key


def detect_source(keys: list[str]) -> str:
    """``any4d`` when the file has Any4D's scene-flow modules, else ``mapanything``."""
    return (
        "any4d"
        if any(k.startswith(("scene_flow_encoder.", "scene_flow_dpt_", "scene_flow_dense_head.")) for k in keys)
        else "mapanything"
    )


def read_official_state_dict(path: str | Path) -> dict[str, torch.Tensor]:
    """The state dict of an official checkpoint: a ``.safetensors`` file (bare keys), or a
    ``torch.save`` file holding the state dict under ``"model"`` (or ``"state_dict"``) or at the top
    level. Read safely (``model.torch_file``); ValueError naming the file if it holds no state dict."""
    path = Path(path)
    if path.suffix == ".safetensors":
        return load_file(str(path), device="cpu")
    obj = load_torch_file(path)
    if isinstance(obj, Mapping):
        for key in ("model", "state_dict"):
            if isinstance(obj.get(key), Mapping):
                obj = obj[key]
                break
    if not isinstance(obj, Mapping) or not obj:
        raise ValueError(f"{path}: no state dict found (expected a dict of tensors, or one under 'model')")
    bad = sorted(k for k, t in obj.items() if not isinstance(t, torch.Tensor))
    if bad:
        raise ValueError(f"{path}: the state dict holds non-tensor entries: {bad[:5]}")
    state = dict(obj)
    if all(k.startswith("module.") for k in state):  # saved from a DistributedDataParallel wrapper
        state = {k[len("module.") :]: t for k, t in state.items()}
    return state


def _precision_loss(src: torch.dtype, dst: torch.dtype) -> bool:
    if src == dst or not (src.is_floating_point and dst.is_floating_point):
        return False
    return torch.finfo(src).bits > torch.finfo(dst).bits or torch.finfo(src).eps < torch.finfo(dst).eps


def map_official_state_dict(
    state: Mapping[str, torch.Tensor], model: Any4D, source: str = "auto"
) -> tuple[dict[str, torch.Tensor], OfficialLoadReport]:
    """Our state dict (only the keys the file provides) and the report, nothing loaded yet."""
    if source not in SOURCES:
        raise ValueError(f"source must be one of {SOURCES}, got {source!r}")
    source = detect_source(list(state)) if source == "auto" else source
    report = OfficialLoadReport(source=source)
    groups: dict[str, list[str]] = {}
    for key in sorted(state):
        groups.setdefault(canonical_alias(key), []).append(key)
    rules = official_key_rules(model.cfg)
    own = model.state_dict()
    mapped: dict[str, torch.Tensor] = {}
    origin: dict[str, str] = {}
    for canon, keys in groups.items():
        first = state[keys[0]]
        for other in keys[1:]:
            if state[other] is first:
                continue
            if state[other].shape != first.shape or not torch.equal(state[other], first):
                raise ValueError(f"aliased checkpoint keys {keys[0]} and {other} hold different tensors")
        kept = canon if canon in keys else keys[0]
        report.aliases_dropped += [k for k in keys if k != kept]
        ours = map_key(canon, rules)
        if ours is None or ours not in own:
            report.unexpected.append(kept)
            continue
        if ours in mapped:
            raise ValueError(f"checkpoint keys {origin[ours]} and {kept} both map to {ours}")
        tensor = first
        if ours == "transformer.ref_view_embed":  # a learned embedding starts from the official sinusoid
            tensor = tensor.reshape(-1)
        if tuple(tensor.shape) != tuple(own[ours].shape):
            report.shape_mismatch.append(f"{kept} -> {ours} {tuple(tensor.shape)} vs {tuple(own[ours].shape)}")
            continue
        if _precision_loss(tensor.dtype, own[ours].dtype):
            raise ValueError(f"{kept}: {tensor.dtype} -> {own[ours].dtype} would lose precision")
        mapped[ours], origin[ours] = tensor.to(own[ours].dtype), kept
    not_in_source = ("conditioning.doppler_encoder.", "flow_head.") if source == "mapanything" else ()
    ours_only = ("conditioning.ref_pose_embed",)
    for key in sorted(set(own) - set(mapped)):
        if key.startswith(not_in_source) or key.startswith(ours_only):
            report.initialised.append(key)
        else:
            report.missing.append(key)
    report.loaded = sorted(mapped)
    report.aliases_dropped.sort()
    return mapped, report


def load_official(
    path: str | Path,
    config: str | Any4DConfig = "paper",
    source: str = "auto",
    strict: bool = True,
) -> tuple[Any4D, OfficialLoadReport]:
    """An ``Any4D`` network (``config``: a registered name or an ``Any4DConfig``) with the weights of
    an official Any4D or MapAnything checkpoint, in eval mode, and the report.

    With ``strict`` (default) any missing, unexpected or mismatched key raises ValueError with the
    report and nothing is returned; keys a MapAnything file cannot have (Doppler encoder, scene-flow
    head) and our optional extras are ``initialised`` here, which is not an error.
    """
    cfg = make_config(config) if isinstance(config, str) else config
    model = Any4D(cfg)
    mapped, report = map_official_state_dict(read_official_state_dict(path), model, source)
    if strict and not report.ok:
        raise ValueError(
            f"{path} does not match the {config if isinstance(config, str) else 'given'} config: {report.summary()}"
        )
    model.load_state_dict(mapped, strict=False)
    return model.eval(), report
