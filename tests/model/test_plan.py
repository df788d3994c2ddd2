"""model.plan against the real network: exact parameter counts, and activation memory, peak memory and FLOPs of
one tiny training step on the CPU measured independently of the plan (within 25 %).

Memory is measured by ``LiveBytes``, a dispatch mode that records every storage an op outputs and releases it
when the storage is freed (storages keep one Python object each, so ``weakref.finalize`` fires with the free);
FLOPs by ``torch.utils.flop_counter.FlopCounterMode`` over forward, losses and backward (recomputation included).
"""

from __future__ import annotations

import weakref

import pytest
import torch
import torch.nn.functional as F
from model_testlib import make_batch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils._pytree import tree_flatten
from torch.utils.flop_counter import FlopCounterMode

from model import build_model
from model.config import make_config
from model.plan import count_parameters, plan_step, summary_lines
from train.losses import LossConfig, any4d_loss

#: The paper architecture's parameter count (Any-4D/Any4D at aa9f1b0, as model/config.py states).
PAPER_PARAMETERS = 613_651_829


class LiveBytes(TorchDispatchMode):
    """Bytes of the storages made by ops while active that are still alive (``cur``) and their maximum (``peak``)."""

    def __init__(self) -> None:
        super().__init__()
        self.live: dict[int, int] = {}
        self.cur = self.peak = 0

    def _free(self, key: int) -> None:
        self.cur -= self.live.pop(key)

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        out = func(*args, **(kwargs or {}))
        for t in tree_flatten(out)[0]:
            if isinstance(t, torch.Tensor):
                s = t.untyped_storage()
                if id(s) not in self.live:
                    self.live[id(s)] = s.nbytes()
                    self.cur += s.nbytes()
                    self.peak = max(self.peak, self.cur)
                    weakref.finalize(s, self._free, id(s))
        return out


def train_batch(b: int, v: int, h: int, w: int, seed: int = 0) -> dict[str, torch.Tensor]:
    """Model inputs with every conditioning modality on, and ground truth for every loss term (all supervised)."""
    g = torch.Generator().manual_seed(seed)
    batch = make_batch(b, v, h, w, seed=seed)
    rays = F.normalize(torch.randn(b, v, 3, h, w, generator=g) + torch.tensor([0, 0, 2.0])[:, None, None], dim=2)
    quats = F.normalize(torch.randn(b, v, 4, generator=g), dim=-1)
    batch.update(
        gt_pts3d=torch.randn(b, v, 3, h, w, generator=g),
        gt_ray_dirs=rays,
        gt_depth_along_ray=1 + torch.rand(b, v, 1, h, w, generator=g),
        gt_cam_quats=quats,
        gt_cam_trans=torch.randn(b, v, 3, generator=g),
        gt_scene_flow=torch.randn(b, v, 3, h, w, generator=g),
        gt_valid=torch.ones(b, v, h, w, dtype=torch.bool),
        gt_flow_valid=torch.ones(b, v, h, w, dtype=torch.bool),
        **{k: torch.ones(b, dtype=torch.bool) for k in ("sup_depth", "sup_rays", "sup_pose", "sup_scene_flow")},
    )
    return batch


def test_parameters_exact_on_the_meta_device():
    cfg = make_config("paper")
    assert count_parameters(cfg) == PAPER_PARAMETERS
    assert plan_step(cfg, 24, 4, 518, 518).parameters == PAPER_PARAMETERS
    tiny = build_model("tiny")
    assert count_parameters(tiny.cfg) == sum(p.numel() for p in tiny.parameters())


#: The measured step: 1 sample x 2 views at 112 x 84 (activations ~6x the tiny model's weights, so the
#: comparison is about them; a CPU step of the tiny model takes a few seconds under the two modes).
B, V, H, W = 1, 2, 84, 112


def _measure(model, batch: dict, amp: str, backward: bool) -> tuple[int, int, int]:
    """(bytes alive at the end of forward + losses, peak bytes, FLOPs counted) of one step on ``batch``, on one
    thread (two OpenMP threads per op thrash on the shared 2-core test machine)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _measure_step(model, batch, amp, backward)
    finally:
        torch.set_num_threads(threads)


def _measure_step(model, batch: dict, amp: str, backward: bool) -> tuple[int, int, int]:
    with LiveBytes() as mem, FlopCounterMode(display=False) as flops:
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=amp == "bf16"):
            pred = model(batch)
        out = any4d_loss(pred, batch, LossConfig())
        del pred
        kept = mem.cur  # what autograd holds for backward (plus the few loss outputs)
        if backward:
            out.total.backward()
        del out
    return kept, mem.peak, flops.get_total_flops()


@pytest.mark.parametrize("ckpt", [False, True])
def test_tiny_step_matches_measured_memory_and_flops(ckpt):
    torch.manual_seed(0)
    model = build_model("tiny", {"gradient_checkpointing": ckpt}).train()
    kept, peak, flops = _measure(model, train_batch(B, V, H, W), "none", backward=True)
    plan = plan_step(model.cfg, B * V, V, W, H, "none", ckpt)
    assert plan.gradient_checkpointing is ckpt and plan.parameters == sum(p.numel() for p in model.parameters())
    # measured: what the step allocates (activations, gradients, transients); the plan's peak also holds the
    # weights (allocated before) and AdamW's two moments (allocated by the optimiser step)
    assert kept == pytest.approx(plan.activation_bytes, rel=0.25)
    assert peak == pytest.approx(plan.peak_bytes - plan.weight_bytes - plan.optimizer_bytes, rel=0.25)
    assert flops == pytest.approx(plan.hardware_flops, rel=0.25)  # counted FLOPs include the recomputation
    assert (plan.recompute_flops > 0) is ckpt


def test_tiny_bf16_forward_matches_measured_activations_and_flops():
    """Under autocast the linears and attention save bfloat16 inputs: fewer bytes than float32, as planned."""
    torch.manual_seed(0)
    model = build_model("tiny").train()
    kept, _, flops = _measure(model, train_batch(B, V, H, W), "bf16", backward=False)
    plan, plan32 = (plan_step(model.cfg, B * V, V, W, H, amp, False) for amp in ("bf16", "none"))
    assert kept == pytest.approx(plan.activation_bytes, rel=0.25)
    assert plan.activation_bytes < plan32.activation_bytes
    assert flops == pytest.approx(plan.forward_flops, rel=0.25)


def test_checkpointing_trades_memory_for_recomputation_at_paper_size():
    cfg = make_config("paper")
    off, on = (plan_step(cfg, 24, 4, 518, 518, "bf16", c) for c in (False, True))
    assert off.model_flops == on.model_flops and on.hardware_flops > off.hardware_flops
    assert on.activation_bytes < off.activation_bytes / 3
    assert off.tokens == on.tokens == 24 * 37 * 37


def test_invalid_sizes_raise():
    cfg = make_config("tiny")
    with pytest.raises(ValueError, match="multiples of the patch size"):
        plan_step(cfg, 6, 3, 113, 84)
    with pytest.raises(ValueError, match="amp"):
        plan_step(cfg, 6, 3, 112, 84, amp="fp16")
    with pytest.raises(ValueError, match="views"):
        plan_step(cfg, 0, 3, 112, 84)


def test_summary_lines_for_the_launcher_name_the_worst_case_and_the_verdict():
    from train.config import resolve_config

    off, on = (
        summary_lines(resolve_config("paper", [f"gradient_checkpointing={c}"]), world_size=8) for c in ("false", "true")
    )
    # activations of 24 views at 518 x 518 without checkpointing alone exceed 80 GiB (issue 25's reading)
    assert "518x518" in off[0] and "DOES NOT fit 80 GiB" in off[1]
    assert "checkpointing on" in on[0] and " fits 80 GiB" in on[1]
