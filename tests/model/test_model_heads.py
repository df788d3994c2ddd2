"""DPT head, pose head and scale head in isolation."""

from __future__ import annotations

import pytest
import torch

from model.dpt import DPTHead, get_activation
from model.heads import PoseHead, ScaleHead

OUTPUTS = (("ray_dirs", 3, "unit"), ("depth_along_ray", 1, "exp"), ("conf", 1, "one_plus_exp"), ("raw", 2, "linear"))


def make_head():
    torch.manual_seed(0)
    return DPTHead((12, 8, 8, 8), OUTPUTS, feature_dim=8, layer_dims=(4, 4, 8, 8), hidden_dim=4)


@pytest.mark.parametrize("grid,image", [((2, 3), (28, 42)), ((3, 3), (42, 42)), ((5, 2), (70, 28))])
def test_dpt_full_resolution_outputs(grid, image):
    head = make_head()
    feats = [torch.randn(2, c, *grid) for c in (12, 8, 8, 8)]
    out = head(feats, image)
    assert list(out) == ["ray_dirs", "depth_along_ray", "conf", "raw"]
    assert out["ray_dirs"].shape == (2, 3, *image) and out["raw"].shape == (2, 2, *image)
    assert torch.allclose(out["ray_dirs"].norm(dim=1), torch.ones(2, *image), atol=1e-5)
    assert (out["depth_along_ray"] > 0).all() and (out["conf"] > 1).all()


def test_dpt_activation_table():
    x = torch.tensor([[[[0.0]], [[3.0]], [[4.0]]]])
    assert torch.allclose(get_activation("unit")(x).flatten(), torch.tensor([0.0, 0.6, 0.8]))
    assert torch.equal(get_activation("linear")(x), x)
    assert torch.allclose(get_activation("one_plus_exp")(torch.zeros(1)), torch.tensor([2.0]))
    assert torch.isfinite(get_activation("exp")(torch.tensor([1e4]))).all()
    with pytest.raises(ValueError, match="unknown DPT output activation 'sigmoid'"):
        get_activation("sigmoid")
    with pytest.raises(ValueError, match="unknown DPT output activation"):
        DPTHead((8, 8, 8, 8), (("x", 1, "tanh"),))
    # the names the config accepts are exactly the table's (config validates without importing torch code)
    from model.config import ACTIVATION_NAMES
    from model.dpt import ACTIVATIONS

    assert sorted(ACTIVATION_NAMES) == sorted(ACTIVATIONS)


def test_dpt_channel_groups_come_from_one_conv():
    """The groups are consecutive channels of the last conv, so editing one output's weights moves
    only that output."""
    head = make_head()
    feats = [torch.randn(1, c, 2, 2) for c in (12, 8, 8, 8)]
    before = head(feats, (28, 28))
    with torch.no_grad():
        head.conv2[-1].bias[5:] += 1.0  # the 'raw' group (channels 5, 6)
    after = head(feats, (28, 28))
    assert torch.allclose(after["raw"], before["raw"] + 1.0, atol=1e-5)
    for name in ("ray_dirs", "depth_along_ray", "conf"):
        assert torch.equal(after[name], before[name])


def test_pose_head_outputs():
    torch.manual_seed(0)
    trans, quats = PoseHead(8, 16, 2)(torch.randn(5, 8, 3, 4))
    assert trans.shape == (5, 3) and quats.shape == (5, 4)
    assert torch.allclose(quats.norm(dim=-1), torch.ones(5), atol=1e-6) and (quats[:, 3] >= 0).all()


def test_pose_head_average_pools_over_patches():
    """Average pooling: permuting the patch positions leaves the pose unchanged."""
    torch.manual_seed(0)
    head = PoseHead(8, 16, 2)
    feats = torch.randn(1, 8, 3, 4)
    shuffled = feats.flatten(2)[..., torch.randperm(12)].view(1, 8, 3, 4)
    assert all(torch.allclose(a, b, atol=1e-6) for a, b in zip(head(feats), head(shuffled)))


def test_scale_head_positive():
    scale = ScaleHead(8, 16)(torch.randn(3, 8))
    assert scale.shape == (3, 1) and (scale > 0).all()
