"""Whole batches: contract shapes, dtypes and ranges; mixture; decode only chosen frames; exact resume
with 2 workers and with 2 ranks; ranks read disjoint shards."""

import numpy as np
import pytest
import torch
from loader_testlib import SMALL_SIZES, batch_digest, small_config

from datagen.format import iter_clips
from datagen.format.reader import Clip
from loaders import DENSE_KEYS, DERIVED_SAMPLE_KEYS, SAMPLE_KEYS, VIEW_KEYS, build_loader
from loaders.pipeline import plan_batch
from loaders.streams import resolve_shards

MIX = {
    "datasets": [
        {"name": "synthetic", "path": "synthetic", "weight": 3.0},
        {"name": "static", "path": "static", "weight": 1.0},
    ]
}


def mixed_config(data_root, **over):
    return small_config(data_root, **{**MIX, **over})


def test_batches_follow_the_contract(data_root):
    cfg = mixed_config(data_root, batches_per_epoch=5)
    n = 0
    for batch in build_loader(cfg):
        n += 1
        B, V, _, H, W = batch["images"].shape
        assert [W, H] in SMALL_SIZES and H % 14 == 0 and W % 14 == 0
        assert 2 <= V <= 3 and B == max(1, 6 // V)
        assert set(batch) == set(DENSE_KEYS) | set(VIEW_KEYS) | set(SAMPLE_KEYS) | set(DERIVED_SAMPLE_KEYS) | {
            "dataset",
            "key",
        }
        for k, (c, dt, _) in DENSE_KEYS.items():
            assert (
                batch[k].shape == ((B, V, H, W) if c is None else (B, V, c, H, W))
                and batch[k].dtype == torch.from_numpy(np.zeros(0, dt)).dtype
            ), k
        for k, (c, dt, _) in VIEW_KEYS.items():
            assert batch[k].shape == ((B, V) if c is None else (B, V, c)), k
        for k in (*SAMPLE_KEYS, *DERIVED_SAMPLE_KEYS):
            assert batch[k].shape == (B,), k
        assert len(batch["dataset"]) == B and all(len(k) == V for k in batch["key"])
        im = batch["images"]
        assert im.min() >= 0 and im.max() <= 1
        valid = batch["gt_valid"]
        norms = batch["gt_ray_dirs"].norm(dim=2)
        assert torch.allclose(norms, torch.ones_like(norms), atol=1e-5)
        q = batch["gt_cam_quats"]
        assert torch.allclose(q.norm(dim=-1), torch.ones(B, V), atol=1e-5) and (q[..., 3] >= 0).all()
        assert torch.allclose(q[:, 0], torch.tensor([0.0, 0, 0, 1])) and torch.all(
            batch["gt_cam_trans"][:, 0].abs() < 1e-6
        )
        assert torch.all(batch["gt_pts3d"].abs().sum(2)[~valid] == 0)
        assert torch.all(batch["gt_depth_along_ray"][:, :, 0][valid] > 0)
        assert torch.all(batch["gt_scene_flow"].abs().sum(2)[~batch["gt_flow_valid"]] == 0)
        for m, c in (
            ("ray_dirs", "cond_ray_dirs"),
            ("depth_along_ray", "cond_depth_along_ray"),
            ("cam_quats", "cond_cam_quats"),
            ("cam_trans", "cond_cam_trans"),
            ("doppler", "cond_doppler"),
        ):
            off = ~batch[f"has_{m}"]
            assert torch.all(batch[c][off] == 0), c
        for b, name in enumerate(batch["dataset"]):
            static = name == "static"
            assert batch["scene_flow_coverage"][b] == (3 if static else 2)
            assert bool(batch["is_metric"][b]) is (not static) and not (static and batch["has_doppler"][b].any())
            assert all(k.startswith(f"{name}/") for k in batch["key"][b]) and len(set(batch["key"][b])) == V
    assert n == 5


def test_mixture_frequencies_follow_the_weights(data_root):
    cfg = mixed_config(data_root)
    counts, total = np.zeros(2), 0
    for g in range(1500):
        plan = plan_batch(cfg, 0, 0, 0, g)
        for d in plan.datasets:
            counts[d] += 1
        total += len(plan.datasets)
        assert (plan.width, plan.height) in cfg.resolution.table()
    p = 0.75
    assert abs(counts[0] - total * p) <= 4 * np.sqrt(total * p * (1 - p))
    views = [plan_batch(cfg, 0, 0, 0, g).num_views for g in range(600)]
    assert abs(views.count(2) - 300) <= 4 * np.sqrt(150)
    for batch, g in zip(build_loader(mixed_config(data_root, batches_per_epoch=3)), range(3)):
        assert batch["dataset"] == [cfg.datasets[d].name for d in plan_batch(cfg, 0, 0, 0, g).datasets]


def test_only_chosen_frames_are_decoded(data_root, monkeypatch):
    decoded = []
    orig = Clip.frame

    def spy(self, i, fields=("rgb", "depth", "mask")):
        fields = tuple(fields)
        decoded.append((self.keys[i], fields))
        return orig(self, i, fields)

    monkeypatch.setattr(Clip, "frame", spy)
    used, doppler_given = set(), set()
    for batch in build_loader(mixed_config(data_root, batches_per_epoch=4)):
        for b, keys in enumerate(batch["key"]):
            used |= set(keys)
            doppler_given |= {k for v, k in enumerate(keys) if batch["has_doppler"][b, v]}
    assert decoded and {k for k, _ in decoded} <= used
    assert {k for k, f in decoded if "doppler" in f} <= doppler_given


def _digests(loader, stop=None):
    out = []
    for batch in loader:
        out.append(batch_digest(batch))
        if stop is not None and len(out) == stop:
            break
    return out


@pytest.mark.parametrize("k", [3, 4])
def test_exact_resume_with_two_workers(data_root, k):
    cfg = mixed_config(data_root, num_workers=2, batches_per_epoch=6)
    full = _digests(build_loader(cfg, epoch=1))
    assert len(full) == 6 and len(set(full)) == 6
    first = build_loader(cfg, epoch=1)
    assert _digests(first, stop=k) == full[:k]
    state = first.state_dict()
    assert state["batches"] == k and [w["batches"] for w in state["workers"]] == [(k + 1) // 2, k // 2]
    resumed = build_loader(cfg, epoch=0)
    resumed.load_state_dict(state)
    resumed.set_epoch(1)  # already in epoch 1: keeps the progress
    assert _digests(resumed) == full[k:]


def test_exact_resume_with_two_ranks_and_disjoint_shards(data_root):
    cfg = mixed_config(data_root, batches_per_epoch=4)
    shard_of = {
        c.keys[0].rsplit("_", 1)[0]: u
        for d in cfg.datasets
        for u in resolve_shards(d, data_root)
        for c in iter_clips(u)
    }
    shards = []
    for rank in (0, 1):
        full, seen = [], set()
        for batch in build_loader(cfg, rank=rank, world_size=2):
            full.append(batch_digest(batch))
            seen |= {shard_of[k.rsplit("_", 1)[0]] for keys in batch["key"] for k in keys}
        shards.append(seen)
        first = build_loader(cfg, rank=rank, world_size=2)
        _digests(first, stop=2)
        resumed = build_loader(cfg, rank=rank, world_size=2)
        resumed.load_state_dict(first.state_dict())
        assert _digests(resumed) == full[2:]
        with pytest.raises(ValueError, match="does not fit"):
            build_loader(cfg, rank=1 - rank, world_size=2).load_state_dict(first.state_dict())
    assert shards[0] and shards[1] and not shards[0] & shards[1]


def test_epochs_and_seeds_change_the_batches(data_root):
    cfg = mixed_config(data_root, batches_per_epoch=2)
    a = _digests(build_loader(cfg, epoch=0))
    assert a == _digests(build_loader(cfg, epoch=0))
    assert a != _digests(build_loader(cfg, epoch=1))
    assert a != _digests(build_loader(mixed_config(data_root, batches_per_epoch=2, seed=1), epoch=0))
