"""Benchmark of the training step (not a test): step time, peak memory, data-wait fraction, MFU.

    python bench/train.py                                    # paper config, CUDA, bf16, 24 views per GPU
    python bench/train.py --grad-ckpt                        # the same with gradient checkpointing
    python bench/train.py --config tiny --device cpu --size 224 168 --views 8   # CPU smoke run
    python bench/train.py --data DATA_ROOT --config tiny --device cpu --size 112 84 --views 6   # through the loader

One step = forward (bf16 autocast on CUDA), ``train.losses.any4d_loss``, backward, grad clip, AdamW
with the trainer's parameter groups. Without ``--data`` the batch is synthetic and resident (the
data-wait fraction is then 0 by construction); with ``--data`` batches come from the ``synthetic``
mixture through ``loaders.build_loader`` (expanded on the device), and the time spent waiting for
each batch is measured. FLOPs per step are counted once with ``torch.utils.flop_counter`` (matmuls,
convolutions, attention; forward and backward); MFU = FLOPs / step time / the device's dense bf16
peak (``--peak-tflops``, default 989 for an H100 SXM; printed only on CUDA).
"""

from __future__ import annotations

import argparse
import resource
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from model import build_model  # noqa: E402
from model.conditioning import MODALITIES  # noqa: E402
from train.config import resolve_config  # noqa: E402
from train.losses import LossConfig, any4d_loss  # noqa: E402
from train.trainer import param_groups  # noqa: E402


def synthetic_batch(b: int, v: int, h: int, w: int, device: torch.device) -> dict:
    """Every key of the batch contract the model and the losses read, random but well formed."""

    def unit(*shape, dim):
        x = torch.randn(*shape, device=device)
        return x / x.norm(dim=dim, keepdim=True)

    rays, quats = unit(b, v, 3, h, w, dim=2), unit(b, v, 4, dim=-1)
    depth = 0.5 + 5 * torch.rand(b, v, 1, h, w, device=device)
    batch = {
        "images": torch.rand(b, v, 3, h, w, device=device),
        "cond_ray_dirs": rays,
        "cond_depth_along_ray": depth,
        "cond_cam_quats": quats,
        "cond_cam_trans": torch.randn(b, v, 3, device=device),
        "cond_doppler": torch.randn(b, v, 3, h, w, device=device),
        "gt_ray_dirs": rays,
        "gt_depth_along_ray": depth,
        "gt_pts3d": rays * depth,
        "gt_cam_quats": quats,
        "gt_cam_trans": torch.randn(b, v, 3, device=device),
        "gt_scene_flow": 0.1 * torch.randn(b, v, 3, h, w, device=device),
        "gt_valid": torch.ones(b, v, h, w, dtype=torch.bool, device=device),
        "gt_flow_valid": torch.ones(b, v, h, w, dtype=torch.bool, device=device),
        "ref_point_scale": depth[:, 0].mean(dim=(1, 2, 3)),
    }
    batch.update({f"has_{m}": torch.ones(b, v, dtype=torch.bool, device=device) for m in MODALITIES})
    batch.update(
        {
            k: torch.ones(b, dtype=torch.bool, device=device)
            for k in ("is_metric", "sup_depth", "sup_rays", "sup_pose", "sup_scene_flow")
        }
    )
    return batch


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default="paper")
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--views", type=int, default=24, help="views per GPU (batch = views // views-per-sample)")
    parser.add_argument("--views-per-sample", type=int, default=4)
    parser.add_argument("--size", type=int, nargs=2, default=(518, 392), metavar=("W", "H"))
    parser.add_argument("--grad-ckpt", action="store_true")
    parser.add_argument("--steps", type=int, default=8, help="timed steps (after --warmup)")
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--data", default=None, help="data root with synthetic/ shards: batches through the loader")
    parser.add_argument("--peak-tflops", type=float, default=989.0, help="dense bf16 peak of the GPU (H100 SXM: 989)")
    args = parser.parse_args()
    device = torch.device(args.device)
    use_bf16 = device.type == "cuda"
    torch.manual_seed(0)
    model = build_model(args.config, {"gradient_checkpointing": args.grad_ckpt}).to(device).train()
    cfg = resolve_config("smoke" if device.type == "cpu" else "paper")
    optimizer = torch.optim.AdamW(param_groups(model, cfg), betas=cfg.optim.betas)
    params = [p for p in model.parameters()]
    w, h = args.size
    v = args.views_per_sample
    b = max(1, args.views // v)
    if args.data:
        from loaders import build_loader, load_mixture

        mixture = load_mixture(
            "synthetic",
            args.data,
            {
                "batches_per_epoch": 10_000,
                "resolution": {"sizes": [[w, h]]},
                "views": {"min_views": v, "max_views": v, "max_views_per_gpu": args.views},
            },
        )
        batches = iter(build_loader(mixture, device=device))
        next_batch = lambda: next(batches)  # noqa: E731
    else:
        fixed = synthetic_batch(b, v, h, w, device)
        next_batch = lambda: fixed  # noqa: E731

    def step(batch):
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=use_bf16):
            pred = model(batch)
        out = any4d_loss(pred, batch, LossConfig())
        out.total.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        optimizer.step()
        optimizer.zero_grad(set_to_none=True)

    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    times, waits = [], []
    try:
        for i in range(args.warmup + args.steps):
            sync(device)
            t0 = time.perf_counter()
            batch = next_batch()
            t1 = time.perf_counter()
            step(batch)
            sync(device)
            if i >= args.warmup:
                times.append(time.perf_counter() - t0)
                waits.append(t1 - t0)
    except torch.OutOfMemoryError:
        print(
            f"{args.config}: out of memory at {args.views} views of {w}x{h}"
            + ("" if args.grad_ckpt else " (try --grad-ckpt)")
        )
        return
    peak = (
        torch.cuda.max_memory_allocated(device)
        if device.type == "cuda"
        else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    ) / 2**30
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    with counter:
        step(next_batch())
    flops = counter.get_total_flops()
    t = statistics.median(times)
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else f"CPU, {torch.get_num_threads()} threads"
    bsz = batch["images"].shape[:2]
    print(
        f"device: {name}; config {args.config}; {bsz[0]} x {bsz[1]} views at {w}x{h}; bf16 {use_bf16}; "
        f"grad ckpt {args.grad_ckpt}; {'loader' if args.data else 'synthetic resident batch'}"
    )
    print(
        f"step: {t * 1e3:.1f} ms (median of {len(times)}), {bsz[0] * bsz[1] / t:.1f} views/s; data wait "
        f"{sum(waits) / sum(times):.1%}; peak memory {peak:.2f} GiB "
        f"({'allocated' if device.type == 'cuda' else 'process RSS'}); {flops / 1e12:.2f} TFLOP per step"
    )
    if device.type == "cuda":
        print(f"MFU: {flops / t / (args.peak_tflops * 1e12):.1%} of {args.peak_tflops:.0f} TFLOP/s")


if __name__ == "__main__":
    main()
