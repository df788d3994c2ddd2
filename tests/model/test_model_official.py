"""Official Any4D / MapAnything checkpoints: key mapping, strictness, safe reading, and parity of our
network with an independent functional forward of the official one (``official_reference``)."""

from __future__ import annotations

import argparse
import itertools
import os
import subprocess
import sys

import pytest
import torch
from official_reference import aliases, official_forward, official_layout, random_official_state
from safetensors.torch import save_file

from model import build_model, make_config
from model.checkpoint import load_model
from model.official import load_official, map_key, official_key_rules
from model.torch_file import UnsafeCheckpointError, load_torch_file

# tiny widths; quaternions as the official adaptor returns them (normalised, sign kept)
CFG = make_config("tiny", {"heads": {"canonical_quats": False}})
B, V, H, W = 2, 3, 28, 42
GROUPS = ("ray_dirs", "depth_along_ray", "pose", "doppler")


def save_pth(state, path, **extra):
    """An official training checkpoint: the state dict under "model" next to run metadata."""
    torch.save({"model": state, "args": argparse.Namespace(lr=1e-4, model="any4d"), "epoch": 7, **extra}, path)


@pytest.fixture(scope="module")
def official_state():
    return random_official_state(CFG, "any4d", seed=0)


@pytest.fixture(scope="module")
def loaded(official_state, tmp_path_factory):
    path = tmp_path_factory.mktemp("ckpt") / "any4d_tiny.pth"
    save_pth(official_state, path)
    return load_official(path, CFG)


def make_inputs(groups, seed=0, partial=False):
    """Our batch and the official inputs for the same scene: unit rays, positive depths along the
    ray with a few holes, poses relative to view 0 (view 0 the identity), Doppler, view 0's points."""
    g = torch.Generator().manual_seed(seed)
    rays = torch.randn(B, V, 3, H, W, generator=g)
    rays = rays / rays.norm(dim=2, keepdim=True)
    depth = 0.5 + 4.0 * torch.rand(B, V, 1, H, W, generator=g)
    depth[..., :2, :3] = 0.0
    q = torch.randn(B, V, 4, generator=g)
    q = q / q.norm(dim=-1, keepdim=True)
    q[:, 0] = torch.tensor([0.0, 0.0, 0.0, 1.0])
    t = torch.randn(B, V, 3, generator=g)
    t[:, 0] = 0.0
    doppler = 0.3 * torch.randn(B, V, 3, H, W, generator=g)
    images = torch.rand(B, V, 3, H, W, generator=g)
    metric = torch.tensor([True, False])[:, None].expand(B, V)

    def flags(name):
        on = torch.full((B, V), name in groups)
        if partial and name in groups:  # a view without this input
            on = on.clone()
            on[0, (GROUPS.index(name) % (V - 1)) + 1] = False
        return on

    pose = flags("pose")
    ours = {
        "images": images,
        "is_metric": metric[:, 0].clone(),
        "cond_ray_dirs": rays,
        "has_ray_dirs": flags("ray_dirs"),
        "cond_depth_along_ray": depth,
        "has_depth_along_ray": flags("depth_along_ray"),
        "cond_cam_quats": q,
        "has_cam_quats": pose,
        "cond_cam_trans": t,
        "has_cam_trans": pose,
        "cond_doppler": doppler,
        "has_doppler": flags("doppler"),
    }
    valid0 = depth[:, 0, 0] > 0
    ours["ref_point_scale"] = torch.stack([depth[i, 0, 0][valid0[i]].mean() for i in range(B)])
    official = {
        "images": images,
        "is_metric": metric,
        "ray_dirs": rays,
        "mask_ray_dirs": ours["has_ray_dirs"],
        "depth_along_ray": depth,
        "mask_depth_along_ray": ours["has_depth_along_ray"],
        "cam_quats": q,
        "cam_trans": t,
        "mask_cam": pose,
        "radial_scene_flow": doppler,
        "mask_radial_scene_flow": ours["has_doppler"],
        "pts3d_cam_0": rays[:, 0] * depth[:, 0],
        "valid_mask_0": valid0,
    }
    return ours, official


def compare(ours, ref, keys=None):
    """Largest relative error (max |a - b| / max |b|) per output, ours renamed to the official names."""
    s = ours["metric_scale"].view(B, 1, 1, 1, 1)
    renamed = {
        "ray_directions": ours["ray_dirs"],
        "depth_along_ray": ours["depth_along_ray"] * s,
        "conf": ours["conf"],
        "non_ambiguous_mask_logits": ours["non_ambiguous_mask_logits"],
        "scene_flow": ours["scene_flow"] * s,
        "pts3d": ours["pts3d"],
        "cam_trans": ours["cam_trans"] * s.view(B, 1, 1),
        "cam_quats": ours["cam_quats"],
        "metric_scaling_factor": ours["metric_scale"],
    }
    keys = keys or ref.keys()
    return {k: float((renamed[k] - ref[k]).abs().max() / ref[k].abs().max()) for k in keys}


# ---------------------------------------------------------------------------------------------------


def test_paper_layout_maps_onto_every_tensor():
    """The official paper-size layout (names and shapes from the official code, with the aliases a
    state_dict() holds) covers our paper network exactly: nothing missing, unexpected or mismatched."""
    from model.official import map_official_state_dict

    cfg = make_config("paper")
    with torch.device("meta"):
        model = build_model("paper")
        state = {k: torch.empty(s) for k, s in official_layout(cfg).items()}
    for key in list(state):
        for alias in aliases(key):
            state[alias] = state[key]
    mapped, report = map_official_state_dict(state, model)
    assert report.ok and report.source == "any4d" and not report.initialised, report.summary()
    assert sorted(mapped) == sorted(model.state_dict())
    # every parameter of the official model has a place: 613,651,829 values
    params = sum(t.numel() for k, t in mapped.items() if k != "transformer.ref_view_pe")
    assert params == 613_651_829
    # per DPT head: its dense_head.{0,1} name for each tensor, and for each of the 4 rn convs the two
    # scratch names under both module names
    per_head = sum(1 for k in official_layout(cfg) if k.startswith(("dpt_feature_head.", "dpt_regressor_head.")))
    assert len(report.aliases_dropped) == 2 * (per_head + 4 * 2 * 2)


@pytest.mark.parametrize(
    "official,ours",
    [
        ("encoder.model.blocks.1.ls2.gamma", "encoder.blocks.1.ls2.gamma"),
        ("ray_dirs_encoder.encoder.0.shortcut.weight", "conditioning.ray_dirs_encoder.blocks.0.shortcut.weight"),
        ("depth_encoder.encoder.1.weight", "conditioning.depth_encoder.conv_out.weight"),  # tiny: one residual block
        ("scene_flow_encoder.norm_layer.bias", "conditioning.doppler_encoder.norm.bias"),
        ("cam_rot_encoder.encoder.0.0.0.0.weight", "conditioning.cam_rot_encoder.mlp.0.weight"),
        ("cam_trans_encoder.encoder.0.0.1.bias", "conditioning.cam_trans_encoder.mlp.2.bias"),
        ("cam_trans_scale_encoder.encoder.0.1.weight", "conditioning.pose_scale_encoder.mlp.4.weight"),
        ("depth_scale_encoder.encoder.1.weight", "conditioning.depth_scale_encoder.mlp.6.weight"),
        ("fusion_norm_layer.weight", "conditioning.fusion_norm.weight"),
        ("scale_token", "transformer.scale_token"),
        ("info_sharing.self_attention_blocks.3.mlp.fc2.weight", "transformer.blocks.3.mlp.fc2.weight"),
        ("info_sharing.view_pos_table", "transformer.ref_view_pe"),
        ("dpt_feature_head.input_process.0.0.1.weight", "geometry_head.reassemble.0.1.weight"),
        ("dpt_feature_head.input_process.2.1.weight", "geometry_head.reassemble.2.1.weight"),
        ("dpt_feature_head.input_process.3.1.weight", "geometry_head.reassemble.3.2.weight"),
        (
            "scene_flow_dpt_feature_head.scratch.refinenet4.resConfUnit2.conv1.bias",
            "flow_head.fusion.3.res_out.conv1.bias",
        ),
        (
            "dpt_feature_head.scratch.refinenet1.resConfUnit1.conv2.weight",
            "geometry_head.fusion.0.res_skip.conv2.weight",
        ),
        ("dpt_regressor_head.conv2.2.bias", "geometry_head.conv2.2.bias"),
        ("pose_head.res_conv.0.res_conv3.bias", "pose_head.blocks.0.convs.2.bias"),
        ("pose_head.more_mlps.2.weight", "pose_head.mlp.2.weight"),
        ("pose_head.fc_t.weight", "pose_head.fc_trans.weight"),
        ("scale_head.mlp.1.0.weight", "scale_head.mlp.1.0.weight"),
    ],
)
def test_key_table(official, ours):
    """Hand-written entries of the official -> ours table (docs/model.md)."""
    assert map_key(official, official_key_rules(CFG)) == ours


def test_every_tensor_lands_where_the_table_says(official_state, loaded):
    model, report = loaded
    assert report.ok and report.source == "any4d" and not report.initialised, report.summary()
    own = model.state_dict()
    rules = official_key_rules(CFG)
    names = official_layout(CFG)
    for key in names:
        assert torch.equal(own[map_key(key, rules)], official_state[key]), key
    assert len(report.loaded) == len(own) == len(names)
    assert set(report.aliases_dropped) == set(official_state) - set(names)


@pytest.mark.parametrize("groups", [c for n in range(len(GROUPS) + 1) for c in itertools.combinations(GROUPS, n)])
def test_parity_with_the_official_forward(loaded, official_state, groups):
    """Every combination of inputs (and, for one sample, a view without the input): all outputs agree
    with the official forward pass to 1e-4 relative (float32 CPU; observed ~1e-6)."""
    model, _ = loaded
    for partial in (False, True):
        ours, official = make_inputs(groups, seed=len(groups), partial=partial)
        with torch.no_grad():
            out = model(ours)
            ref = official_forward(official_state, CFG, official)
        errors = compare(out, ref)
        assert max(errors.values()) < 1e-4, (groups, partial, errors)
        assert torch.equal(out["non_ambiguous_mask"], torch.sigmoid(ref["non_ambiguous_mask_logits"]) > 0.5)


def test_parity_needs_the_official_normalisers(official_state, tmp_path):
    """The parity test can fail: the pose normaliser's count, the Doppler scale and the reference
    sinusoid each move the outputs well past the tolerance when wrong."""
    path = tmp_path / "a.pth"
    save_pth(official_state, path)
    model, _ = load_official(path, CFG)
    ours, official = make_inputs(("pose", "doppler"), seed=3)
    with torch.no_grad():
        ref = official_forward(official_state, CFG, official)
        assert max(compare(model(ours), ref).values()) < 1e-4
        wrong_scale = {**ours, "ref_point_scale": ours["ref_point_scale"] * 2}
        assert max(compare(model(wrong_scale), ref).values()) > 1e-3
        model.transformer.ref_view_pe.zero_()
        assert max(compare(model(ours), ref).values()) > 1e-3


def test_doppler_scale_falls_back_to_the_reference_depth_input(loaded, official_state):
    """Without ref_point_scale, view 0's depth input gives the official factor (|p| = depth along the ray)."""
    model, _ = loaded
    ours, official = make_inputs(("depth_along_ray", "doppler"), seed=5)
    ours.pop("ref_point_scale")
    with torch.no_grad():
        errors = compare(model(ours), official_forward(official_state, CFG, official))
    assert max(errors.values()) < 1e-4, errors
    ours["has_depth_along_ray"] = ours["has_depth_along_ray"].clone()
    ours["has_depth_along_ray"][:, 0] = False
    with pytest.raises(ValueError, match="ref_point_scale"):
        model(ours)


def test_scale_head_analytic(official_state, tmp_path):
    """A scale head whose output layer is zero with bias log 2.5 predicts exactly 2.5, whatever the
    token: only the right mapping of output_proj (and exp) gives it."""
    state = dict(official_state)
    state["scale_head.output_proj.weight"] = torch.zeros_like(state["scale_head.output_proj.weight"])
    state["scale_head.output_proj.bias"] = torch.tensor([torch.log(torch.tensor(2.5)).item()])
    path = tmp_path / "s.pth"
    save_pth(state, path)
    from model.checkpoint import load_official as load_official_via_checkpoint  # the same function, re-exported

    model, _ = load_official_via_checkpoint(path, CFG)
    ours, _ = make_inputs(("depth_along_ray",))
    with torch.no_grad():
        scale = model(ours)["metric_scale"]
    assert torch.allclose(scale, torch.full((B, 1), 2.5), rtol=1e-6)


def test_mapanything_checkpoint_initialises_doppler_and_flow(tmp_path):
    """A MapAnything v1 file (Hugging Face safetensors: bare keys, DPT only under dense_head.{0,1})
    loads the shared parts; the Doppler encoder and the scene-flow head stay at init and are listed."""
    state = random_official_state(CFG, "mapanything", seed=1, with_aliases=False)
    hf = {}
    for key, t in state.items():
        for head, seq in (("dpt_feature_head.", "dense_head.0."), ("dpt_regressor_head.", "dense_head.1.")):
            if key.startswith(head):
                key = seq + key[len(head) :]
        hf[key] = t.contiguous()
    path = tmp_path / "model.safetensors"
    save_file(hf, str(path))
    torch.manual_seed(0)
    model, report = load_official(path, CFG)
    assert report.source == "mapanything" and report.ok, report.summary()
    assert report.initialised and all(
        k.startswith(("conditioning.doppler_encoder.", "flow_head.")) for k in report.initialised
    )
    assert {k.split(".")[0] + "." + k.split(".")[1] for k in report.initialised} == {
        "conditioning.doppler_encoder",
        "flow_head.reassemble",
        "flow_head.fusion",
        "flow_head.conv1",
        "flow_head.conv2",
    }
    ours, official = make_inputs(("ray_dirs", "depth_along_ray", "pose"), seed=2)
    with torch.no_grad():
        errors = compare(model(ours), official_forward(state, CFG, official))
    assert max(errors.values()) < 1e-4, errors  # (no scene_flow in the reference: MapAnything has none)


@pytest.mark.parametrize(
    "edit,match",
    [
        (lambda s: s.pop("pose_head.fc_rot.bias"), r"missing: pose_head\.fc_rot\.bias"),
        (lambda s: s.update({"info_sharing.extra_table": torch.zeros(3)}), r"unexpected: info_sharing\.extra_table"),
        (
            lambda s: s.update({"scale_head.proj.weight": torch.zeros(5, 24)}),
            r"shape_mismatch: scale_head\.proj\.weight",
        ),
    ],
)
def test_strict_report(official_state, tmp_path, edit, match):
    state = dict(official_state)
    edit(state)
    path = tmp_path / "bad.pth"
    save_pth(state, path)
    with pytest.raises(ValueError, match=match):
        load_official(path, CFG)
    model, report = load_official(path, CFG, strict=False)
    assert not report.ok and report.loaded


def test_aliases_that_disagree_are_refused(official_state, tmp_path):
    state = dict(official_state)
    state["dense_head.1.conv1.bias"] = state["dense_head.1.conv1.bias"] + 1.0
    path = tmp_path / "alias.pth"
    save_pth(state, path)
    with pytest.raises(ValueError, match="hold different tensors"):
        load_official(path, CFG)


def test_learned_reference_embedding_starts_from_the_official_sinusoid(loaded, official_state, tmp_path):
    path = tmp_path / "a.pth"
    save_pth(official_state, path)
    cfg = make_config("tiny", {"heads": {"canonical_quats": False}, "transformer": {"ref_view_embedding": "learned"}})
    model, report = load_official(path, cfg)
    assert report.ok
    assert torch.equal(model.transformer.ref_view_embed.detach(), official_state["info_sharing.view_pos_table"][0])
    ours, _ = make_inputs(GROUPS, seed=9)
    with torch.no_grad():
        a, b = model(ours), loaded[0](ours)
    assert all(torch.allclose(a[k], b[k], atol=1e-6) for k in a if a[k].is_floating_point())


class Payload:
    def __reduce__(self):
        return (os.system, ("touch pwned",))


def test_malicious_checkpoint_is_refused(official_state, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "evil.pth"
    save_pth(official_state, path, hook=Payload())
    with pytest.raises(UnsafeCheckpointError, match=r"evil\.pth: refused to load global (posix|os)\.system"):
        load_official(path, CFG)
    assert not (tmp_path / "pwned").exists()


def test_restricted_reader_extracts_tensors_only(tmp_path):
    """A checkpoint with run metadata torch's weights_only loader refuses still gives its tensors,
    bit for bit, shared storage and views included; the metadata comes back inert."""
    base = torch.arange(12.0).view(3, 4)
    state = {"a": base, "view": base[:, 1], "half": torch.randn(5).to(torch.bfloat16), "ints": torch.arange(4)}
    path = tmp_path / "ckpt.pth"
    save_pth(state, path)
    with pytest.raises(Exception):
        torch.load(path, weights_only=True)
    obj = load_torch_file(path)
    assert (
        obj["epoch"] == 7
        and type(obj["args"]).__name__ == "Namespace"
        and obj["args"].state == {"lr": 1e-4, "model": "any4d"}
    )
    for key, value in state.items():
        assert obj["model"][key].dtype == value.dtype and torch.equal(obj["model"][key], value), key


def test_convert_official_cli(official_state, loaded, tmp_path):
    src, dst = tmp_path / "any4d_tiny.pth", tmp_path / "any4d_tiny.safetensors"
    save_pth(official_state, src)
    cmd = [
        sys.executable,
        "-m",
        "model.convert_official",
        str(src),
        str(dst),
        "--config",
        "tiny",
        "--set",
        "heads.canonical_quats=false",
    ]
    run = subprocess.run(
        cmd, capture_output=True, text=True, cwd=os.path.dirname(os.path.dirname(os.path.dirname(__file__)))
    )
    assert run.returncode == 0, run.stdout + run.stderr
    assert "any4d checkpoint" in run.stdout and "wrote" in run.stdout
    model = load_model(dst)
    ours, _ = make_inputs(GROUPS, seed=4)
    with torch.no_grad():
        a, b = model(ours), loaded[0](ours)
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_convert_official_cli_bad_input_is_one_line_exit_2(tmp_path, capsys):
    """A missing file and unreadable bytes (torch and safetensors suffixes): one stderr line, status 2; the
    first as a subprocess, the others through main()."""
    from model.convert_official import main

    repo = os.path.dirname(os.path.dirname(os.path.dirname(__file__)))
    (tmp_path / "junk.pth").write_bytes(b"not a checkpoint")
    (tmp_path / "junk.safetensors").write_bytes(b"not a checkpoint")
    dst = str(tmp_path / "out.safetensors")
    run = subprocess.run(
        [sys.executable, "-m", "model.convert_official", str(tmp_path / "junk.pth"), dst, "--config", "tiny"],
        capture_output=True,
        text=True,
        cwd=repo,
        timeout=120,
        check=False,
    )
    lines = run.stderr.splitlines()
    assert run.returncode == 2 and len(lines) == 1, run.stderr
    assert lines[0].startswith(f"python -m model.convert_official: error: {tmp_path / 'junk.pth'}: not a readable")
    for name, why in (("missing.pth", "no such file"), ("junk.safetensors", "not a readable checkpoint")):
        with pytest.raises(SystemExit) as e:
            main([str(tmp_path / name), dst, "--config", "tiny"])
        lines = capsys.readouterr().err.splitlines()
        assert e.value.code == 2 and len(lines) == 1, lines
        assert lines[0].startswith(f"python -m model.convert_official: error: {tmp_path / name}: {why}"), lines
    assert not (tmp_path / "out.safetensors").exists()
