"""What ``train.launch --dry-run`` says about memory: the analytic plan (``model.plan``) of the worst-case step
one rank of a training config can draw, and whether it fits a GPU of a given size.

Here rather than in ``model.plan`` because it reads a ``train.config.TrainConfig`` and its mixture
(``loaders``), which the model layer must not import (``tests/test_architecture.py``)."""

from __future__ import annotations

from loaders.mixture import load_mixture
from model.config import make_config
from model.plan import worst_case
from train.config import TrainConfig


def summary_lines(
    train_config: TrainConfig, world_size: int = 1, gpu_gib: float = 80.0, headroom: float = 0.1
) -> list[str]:
    """Lines for ``train.launch --dry-run``: the planned worst-case step of one rank of ``train_config`` (a
    ``train.config.TrainConfig``: its model, mixture views and resolution table, amp and checkpointing) and
    whether it fits ``gpu_gib`` GiB with ``headroom`` to spare. Ranks draw their own shapes, so the worst case
    is what must fit on every rank."""

    tc = train_config
    cfg = make_config(tc.model, {**tc.model_overrides, "gradient_checkpointing": tc.gradient_checkpointing})
    mix = load_mixture(tc.mixture, tc.data, {"seed": tc.seed, **tc.mixture_overrides})
    v, sizes = mix.views, list(mix.resolution.table())
    amp = tc.amp if tc.device != "cpu" else "none"  # autocast runs on CUDA only (train.trainer)
    # no DDP bucket copy of the gradients: the trainer's DDP uses gradient_as_bucket_view (train.trainer.wrap_ddp)
    plan = worst_case(cfg, sizes, v.min_views, v.max_views, v.max_views_per_gpu, amp, None, ddp_buckets=False)
    budget = gpu_gib * (1.0 - headroom)
    fits = plan.peak_bytes / 2**30 <= budget
    return [
        f"plan (model.plan, worst case of {len(sizes)} sizes x views {v.min_views}-{v.max_views}): " + plan.summary(),
        (
            f"plan: peak {plan.peak_bytes / 2**30:.1f} GiB {'fits' if fits else 'DOES NOT fit'} {gpu_gib:.0f} GiB "
            f"with {headroom:.0%} headroom ({budget:.1f} GiB)"
        ),
    ]
