"""The expansion's device properties, checked on the CPU: targets at full float32 under the trainer's TF32
settings (against a float64 reference written here), and no device value read on the host (``sync_trap``)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from loader_testlib import fill
from sync_trap import HostRead, HostReadTrap, TrappingTorch, trap
from test_loader_sample import ALL_COND, moving_clip

from loaders import expand
from loaders.batch import BatchBuffers, to_arena


@pytest.fixture(scope="module")
def packed(data_root):
    """Two samples of a moving clip: every conditioning input, sparse depth, colour jitter, track splats."""
    clip = moving_clip(data_root)
    cond = {**ALL_COND, "sparse_depth_probability": 1.0}
    buf = BatchBuffers(2, 3, 42, 56)
    fill(data_root, clip, [1, 0, 3], (56, 42), 11, buf=buf, b=0, conditioning=cond, augment={"probability": 1.0})
    fill(data_root, clip, [2, 3, 1], (56, 42), 12, buf=buf, b=1, conditioning=cond, augment={"probability": 1.0})
    return buf.to_torch()


@pytest.fixture
def trainer_tf32():
    """The process-wide precision settings of a CUDA trainer (train.trainer.configure_precision), restored after."""
    from train.trainer import configure_precision

    saved = [knob.fp32_precision for knob in expand.FP32_KNOBS]
    configure_precision(torch.device("cuda"))
    yield
    for knob, value in zip(expand.FP32_KNOBS, saved):
        knob.fp32_precision = value


def test_targets_are_full_float32_under_tf32(packed, trainer_tf32, monkeypatch):
    """With TF32 on for the process, the expansion runs with it off (seen from inside) and restores it; the
    points and depths along the ray equal a float64 reference (K^-1 (u, v, 1) z, then ref_from_view) to 1e-6
    of the point's distance."""
    tf32 = ["tf32", "tf32"]
    assert [torch.backends.cuda.matmul.fp32_precision, torch.backends.cudnn.conv.fp32_precision] == tf32
    seen = []
    real = expand.resample_views

    def spy(*a, **k):
        seen.append([knob.fp32_precision for knob in expand.FP32_KNOBS])
        return real(*a, **k)

    monkeypatch.setattr(expand, "resample_views", spy)
    out = expand.expand_batch(packed)
    assert seen == [["ieee", "ieee", "ieee"]]
    assert [torch.backends.cuda.matmul.fp32_precision, torch.backends.cudnn.conv.fp32_precision] == tf32

    H, W = packed["shape"][2:]
    depth_z = real(packed, torch.device("cpu"))["depth_z"].numpy().astype(np.float64)  # nearest picks: exact
    valid = out["gt_valid"].numpy()
    K = packed["K_pix"].numpy().astype(np.float64)
    T = packed["ref_from_view"].numpy().astype(np.float64)
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    pix = np.stack([u, v, np.ones_like(u)], -1)  # (H, W, 3)
    rays = np.einsum("bvij,hwj->bvhwi", np.linalg.inv(K), pix)
    cam = rays * depth_z[..., None]
    want = (np.einsum("bvij,bvhwj->bvhwi", T[..., :3, :3], cam) + T[:, :, None, None, :3, 3]) * valid[..., None]
    got = out["gt_pts3d"].numpy().transpose(0, 1, 3, 4, 2).astype(np.float64)
    dist = np.linalg.norm(want, axis=-1, keepdims=True)
    assert valid.sum() > 1000 and dist.max() > 1.0
    assert np.all(np.abs(got - want) <= 1e-6 * dist + 1e-12), np.abs(got - want).max()
    want_ray = np.linalg.norm(rays, axis=-1) * depth_z * valid
    got_ray = out["gt_depth_along_ray"].numpy().astype(np.float64).reshape(want_ray.shape)
    assert np.all(np.abs(got_ray - want_ray) <= 1e-6 * want_ray + 1e-12)


@pytest.mark.parametrize("form", ["lists", "arena"])
def test_expansion_reads_no_device_value(packed, form, monkeypatch):
    """Every tensor the expansion moves to or makes on the device is a HostReadTrap: no .item / float / bool / tolist /
    nonzero / boolean indexing of device data happens (each would be a sync on CUDA), and the result equals
    the plain expansion's exactly."""
    plain = expand.expand_batch(packed)
    src = to_arena(packed) if form == "arena" else packed
    moved = []

    def to_trap(t, dev, non_blocking):
        moved.append(t.numel())
        return trap(t.to(dev))

    monkeypatch.setattr(expand, "_to_device", to_trap)
    monkeypatch.setattr(expand, "torch", TrappingTorch())  # device allocations are traps too
    trapped = expand.expand_batch(src)
    assert len(moved) > 10
    with HostReadTrap.disarmed():
        for k, v in plain.items():
            if torch.is_tensor(v):
                assert type(trapped[k]) is HostReadTrap, k
                assert torch.equal(trapped[k].as_subclass(torch.Tensor), v), k
            else:
                assert trapped[k] == v, k


def test_the_trap_catches_each_kind_of_read():
    """The checker itself: every read form raises, arithmetic propagates the trap, disarmed reads work."""
    u = trap(torch.tensor([1.0, -2.0, 3.0])) * 2 + torch.ones(3)
    assert type(u) is HostReadTrap
    reads = [
        lambda: bool(u.any()),
        lambda: float(u.sum()),
        lambda: int(u[0]),
        lambda: u.sum().item(),
        lambda: u.tolist(),
        lambda: u.nonzero(),
        lambda: u[u > 0],
        lambda: torch.unique(u),
        lambda: u.__setitem__(u > 0, 0.0),
        lambda: u.masked_select(u > 0),
    ]
    for read in reads:
        with pytest.raises(HostRead):
            read()
    with HostReadTrap.disarmed():
        assert u.tolist() == [3.0, -3.0, 7.0]
