"""Config registry, overrides and validation."""

from __future__ import annotations

import pytest

from model.config import CONFIGS, Any4DConfig, EncoderConfig, HeadsConfig, TransformerConfig, make_config


def test_registry_and_paper_values():
    assert {"paper", "tiny"} <= set(CONFIGS)
    paper = make_config("paper")
    assert (paper.encoder.embed_dim, paper.encoder.patch_size, paper.encoder.depth) == (1024, 14, 24)
    assert (paper.transformer.dim, paper.transformer.depth, paper.transformer.num_heads) == (768, 24, 12)
    assert paper.transformer.intermediate_layers == (11, 17)
    assert paper.heads.dpt_feature_dim == 256
    assert paper == Any4DConfig()


def test_overrides_apply_nested():
    cfg = make_config("tiny", {"transformer": {"depth": 6}, "gradient_checkpointing": True})
    assert cfg.transformer.depth == 6 and cfg.gradient_checkpointing
    assert cfg.encoder == CONFIGS["tiny"].encoder
    assert CONFIGS["tiny"].transformer.depth == 4  # registry untouched
    cfg = make_config("tiny", {"conditioning": {"dense_dims": [16, 16, 16]}})
    assert cfg.conditioning.dense_dims == (16, 16, 16)


@pytest.mark.parametrize(
    "overrides,match",
    [
        ({"transfomer": {"depth": 2}}, r"unknown config key\(s\) \['transfomer'\]"),
        ({"transformer": {"layers": 2}}, r"unknown config key\(s\) \['layers'\] in transformer"),
        ({"transformer": 3}, "must be overridden with a dict"),
        ({"gradient_checkpointing": {"x": 1}}, "must be a bool"),
        ({"encoder": {"embed_dim": "big"}}, "embed_dim must be a positive number"),
    ],
)
def test_unknown_or_malformed_overrides_rejected(overrides, match):
    with pytest.raises(ValueError, match=match):
        make_config("tiny", overrides)


def test_unknown_name_rejected():
    with pytest.raises(ValueError, match="unknown Any4D config 'huge'"):
        make_config("huge")


@pytest.mark.parametrize(
    "build,match",
    [
        (lambda: EncoderConfig(embed_dim=30, num_heads=4), "divisible by num_heads"),
        (lambda: EncoderConfig(patch_size=0), "patch_size must be a positive"),
        (lambda: TransformerConfig(depth=5), "must be even"),
        (lambda: TransformerConfig(depth=8, intermediate_layers=(3, 7)), "intermediate_layers"),
        (lambda: TransformerConfig(intermediate_layers=(17, 11)), "increasing"),
        (lambda: HeadsConfig(dpt_layer_dims=(1, 2, 3)), "dpt_layer_dims"),
        (lambda: HeadsConfig(flow_outputs=(("scene_flow", 3, "softplus"),)), "unknown activation 'softplus'"),
        (lambda: HeadsConfig(geometry_outputs=(("ray_dirs", 3, "unit"),)), "depth_along_ray"),
        (lambda: Any4DConfig(gradient_checkpointing=1), "must be a bool"),
    ],
)
def test_bad_values_raise(build, match):
    with pytest.raises(ValueError, match=match):
        build()


def test_bad_override_value_raises():
    with pytest.raises(ValueError, match="must be even"):
        make_config("tiny", {"transformer": {"depth": 3}})
