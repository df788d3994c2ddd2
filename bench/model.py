"""Benchmark of the Any4D network (not a test).

Two figures, printed with the device name:
  * inference time for --frames views (default 50) at --infer-size W H (default 518 294), images only,
    in bf16 autocast on CUDA (the paper reports 0.50 s for 50 frames on an H100);
  * peak memory of one training step (forward with every conditioning modality, backward, AdamW
    step) with --train-views views (default 24) at --train-size W H (default 518 392).

    python bench/model.py                                  # paper config on CUDA
    python bench/model.py --config tiny --device cpu       # CPU smoke check

On CPU the memory figure is the process's peak resident set size (includes everything else the
process holds), on CUDA ``torch.cuda.max_memory_allocated`` for the training step alone.
"""

from __future__ import annotations

import argparse
import contextlib
import resource
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from model import build_model  # noqa: E402
from model.conditioning import MODALITIES  # noqa: E402


def synthetic_batch(num_views: int, height: int, width: int, device: torch.device, conditioning: bool) -> dict:
    b, v, h, w = 1, num_views, height, width
    batch = {"images": torch.rand(b, v, 3, h, w, device=device)}
    if not conditioning:
        return batch
    rays = torch.randn(b, v, 3, h, w, device=device)
    quats = torch.randn(b, v, 4, device=device)
    batch.update(
        {
            "cond_ray_dirs": rays / rays.norm(dim=2, keepdim=True),
            "cond_depth_along_ray": 0.5 + 5 * torch.rand(b, v, 1, h, w, device=device),
            "cond_cam_quats": quats / quats.norm(dim=-1, keepdim=True),
            "cond_cam_trans": torch.randn(b, v, 3, device=device),
            "cond_doppler": torch.randn(b, v, 3, h, w, device=device),
            "is_metric": torch.ones(b, dtype=torch.bool, device=device),
        }
    )
    batch.update({f"has_{name}": torch.ones(b, v, dtype=torch.bool, device=device) for name in MODALITIES})
    return batch


def autocast(device: torch.device, dtype: str):
    if dtype == "fp32":
        return contextlib.nullcontext()
    return torch.autocast(device.type, dtype=torch.bfloat16)


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def device_name(device: torch.device) -> str:
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    import platform

    return f"CPU ({platform.processor() or platform.machine()}, {torch.get_num_threads()} threads)"


def bench_inference(model, args, device) -> float:
    width, height = args.infer_size
    batch = synthetic_batch(args.frames, height, width, device, conditioning=False)
    model.eval()
    times = []
    with torch.inference_mode(), autocast(device, args.dtype):
        for i in range(args.warmup + args.repeats):
            sync(device)
            start = time.perf_counter()
            model(batch)
            sync(device)
            if i >= args.warmup:
                times.append(time.perf_counter() - start)
    return min(times)


def bench_train_memory(model, args, device) -> float:
    width, height = args.train_size
    batch = synthetic_batch(args.train_views, height, width, device, conditioning=True)
    model.train()
    model.set_gradient_checkpointing(args.grad_ckpt)
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-5)
    if device.type == "cuda":
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats(device)
    with autocast(device, args.dtype):
        out = model(batch)
    loss = sum(t.float().mean() for t in out.values())
    loss.backward()
    optimizer.step()
    optimizer.zero_grad(set_to_none=True)
    sync(device)
    if device.type == "cuda":
        return torch.cuda.max_memory_allocated(device) / 2**30
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # KiB -> GiB (Linux)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default="paper")
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--dtype", choices=("bf16", "fp32"), default=None, help="default: bf16 on CUDA, fp32 on CPU")
    parser.add_argument("--frames", type=int, default=50)
    parser.add_argument("--infer-size", type=int, nargs=2, default=(518, 294), metavar=("W", "H"))
    parser.add_argument("--train-views", type=int, default=24)
    parser.add_argument("--train-size", type=int, nargs=2, default=(518, 392), metavar=("W", "H"))
    parser.add_argument("--grad-ckpt", action="store_true", help="gradient checkpointing in the training step")
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    device = torch.device(args.device)
    args.dtype = args.dtype or ("bf16" if device.type == "cuda" else "fp32")

    torch.manual_seed(0)
    model = build_model(args.config).to(device)
    params = sum(p.numel() for p in model.parameters())
    print(f"device: {device_name(device)}; config: {args.config} ({params / 1e6:.2f} M params); dtype: {args.dtype}")

    seconds = bench_inference(model, args, device)
    w, h = args.infer_size
    print(
        f"inference: {args.frames} frames at {w}x{h}: {seconds:.3f} s (best of {args.repeats}; paper: 0.50 s on H100)"
    )

    w, h = args.train_size
    try:
        gib = bench_train_memory(model, args, device)
    except torch.OutOfMemoryError:
        print(
            f"training step: {args.train_views} views at {w}x{h}, grad ckpt {args.grad_ckpt}: out of memory"
            + ("" if args.grad_ckpt else " (try --grad-ckpt)")
        )
        return
    what = "peak allocated" if device.type == "cuda" else "process peak RSS"
    print(f"training step: {args.train_views} views at {w}x{h}, grad ckpt {args.grad_ckpt}: {what} {gib:.2f} GiB")


if __name__ == "__main__":
    main()
