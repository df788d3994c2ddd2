"""Our weights in safetensors: round trip, config metadata, strictness."""

from __future__ import annotations

import pytest
import torch
from model_testlib import make_batch

from model import build_model, load_weights, make_config, save_weights
from model.checkpoint import read_saved_config


def test_safetensors_round_trip_gives_identical_outputs(tmp_path):
    torch.manual_seed(0)
    model = build_model("tiny").eval()
    path = tmp_path / "any4d.safetensors"
    save_weights(model, path)
    torch.manual_seed(1)
    other = build_model("tiny").eval()
    batch = make_batch(1, 3, 28, 42)
    with torch.no_grad():
        before = other(batch)["pts3d"]
        report = load_weights(other, path)
        ref, out = model(batch), other(batch)
    assert report.ok and len(report.loaded) == len(model.state_dict())
    assert not torch.equal(before, ref["pts3d"])  # the fresh model really differed
    assert all(torch.equal(out[k], ref[k]) for k in ref)
    assert read_saved_config(path) == make_config("tiny")


def test_loading_into_a_different_architecture_is_refused(tmp_path):
    path = tmp_path / "any4d.safetensors"
    save_weights(build_model("tiny"), path)
    deeper = build_model("tiny", {"transformer": {"depth": 6, "intermediate_layers": [1, 3]}})
    with pytest.raises(ValueError, match=r"missing: transformer\.blocks\.4"):
        load_weights(deeper, path)
    wider = build_model("tiny", {"heads": {"pose_dim": 48}})
    with pytest.raises(ValueError, match="shape_mismatch: pose_head"):
        load_weights(wider, path)
