"""Analytic cost of one Any4D training step: parameters, activation memory, FLOPs.

``plan_step(cfg, views_per_gpu, views_per_sample, width, height, amp, gradient_checkpointing)`` walks the
network of ``model.any4d`` layer by layer (no tensor is made) and returns a ``StepPlan``:

* parameters, and the bytes of weights, gradients and AdamW's two moments (all float32);
* activation memory kept for backward at the end of the forward pass (the tensors autograd saves):
  without gradient checkpointing, every saved input of every layer; with it, the inputs of the
  checkpointed segments (encoder and transformer blocks, the two DPT stages of each head) plus what the
  layers outside them save, and, during backward, the activations of the largest segment recomputed;
* FLOPs of forward, backward and the recomputation, counted as ``torch.utils.flop_counter`` counts them:
  2 per multiply-add of every matmul and convolution (transposed convolutions over their input grid),
  attention as its two batched matmuls (4 L^2 d per sequence and head group, its backward 2.5x that),
  the backward of a layer 2x its forward (input and weight gradients) and 1x where the input needs no
  gradient (the image and conditioning inputs); elementwise ops, norms and interpolations count 0.

Bytes per saved value follow autocast (``amp="bf16"``): the encoder and the multi-view transformer run
their linears and attention in bfloat16 (2 bytes for the inputs they save), layer norms in float32 (the
cast copy of their input is saved), LayerScale promotes the residual stream to float32; the conditioning,
the heads and the losses run in float32 (autocast disabled there, ``model.any4d``).

One constant is not derived from the layer list: what the head activations, ``compose_points`` and
``train.losses.any4d_loss`` keep per pixel of every view (``TAIL_VALUES_PER_PIXEL`` float32 values, measured once on
the autograd graph of those functions: the ray / depth / point / flow log-errors each keep their inputs,
norms and ratios). It is a few % of the activations at the paper's size without checkpointing.

Peak memory of a step = weights + gradients + AdamW moments + the larger of (activations kept) and
(activations kept - the losses' part + the largest recomputed segment: the losses' backward runs first)
+ the backward transient, taken as twice the largest single activation (a gradient and its input's
gradient live at once);
gradients are counted whole, so the figure is an upper estimate by up to one gradient copy of the
weights. ``tests/model/test_plan.py`` checks parameters exactly and activations, peak memory and FLOPs
within 25 % against measurements of the ``tiny`` config on the CPU; ``bench/gpu.py`` compares the paper
size on a GPU. ``python bench/gpu.py --plan`` prints the table.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import asdict, dataclass, field
from typing import Any

from model.config import Any4DConfig

#: float32 values per pixel of every view that the head activations, compose_points and the losses keep
#: for backward: 72, measured with ``torch.autograd.graph.saved_tensors_hooks`` on the ``tiny`` config
#: (2 x 3 views at 112x84, float32 and bf16 alike) at this commit of model/dpt.py, model/compose.py and
#: train/losses.py; it does not depend on the network's widths.
TAIL_VALUES_PER_PIXEL = 72


@dataclass
class _Ledger:
    """Running totals of one walk over the network."""

    bf16: bool
    fwd: float = 0.0
    bwd: float = 0.0
    recompute: float = 0.0
    saved: float = 0.0  # bytes kept outside checkpointed segments (or everything when not checkpointing)
    largest: float = 0.0  # bytes of the largest single activation
    segments: list = field(default_factory=list)  # (input bytes, internal bytes, largest) per segment
    parts: dict = field(default_factory=dict)  # part -> [fwd, bwd, saved]
    _seg: list | None = None
    _shared: set = field(default_factory=set)

    def op(
        self,
        part: str,
        flops: float,
        saved: float = 0.0,
        out: float = 0.0,
        input_grad: bool = True,
        shared: str | None = None,
    ) -> None:
        """A layer: forward ``flops``, ``saved`` bytes kept for backward (``shared``: a key of a tensor
        several layers save, counted once), ``out`` bytes of its output."""
        bwd = flops * (2.0 if input_grad else 1.0)
        if shared is not None:
            if shared in self._shared:
                saved = 0.0
            self._shared.add(shared)
        self._add(part, flops, bwd, saved, out)

    def attention(self, part: str, seqs: float, length: float, dim: float, heads: int, a: int) -> None:
        """scaled_dot_product_attention over ``seqs`` sequences of ``length`` tokens of width ``dim``:
        saves its output (``a`` bytes a value) and the log-sum-exp (float32, per head and token); q, k, v
        are views of the qkv output saved by the caller."""
        flops = 4.0 * seqs * length * length * dim
        self._add(part, flops, 2.5 * flops, seqs * length * (dim * a + heads * 4), seqs * length * dim * a)

    def _add(self, part: str, fwd: float, bwd: float, saved: float, out: float) -> None:
        self.fwd += fwd
        self.bwd += bwd
        rec = self.parts.setdefault(part, [0.0, 0.0, 0.0])
        rec[0] += fwd
        rec[1] += bwd
        rec[2] += saved
        self.largest = max(self.largest, out)
        if self._seg is not None:
            self._seg[1] += saved
            self._seg[2] = max(self._seg[2], out)
            self._seg[3] += fwd
        else:
            self.saved += saved

    def begin(self, checkpointed: bool, input_bytes: float) -> None:
        """Start a segment that ``torch.utils.checkpoint`` recomputes (when ``checkpointed``)."""
        self._seg = [input_bytes, 0.0, 0.0, 0.0] if checkpointed else None

    def end(self) -> None:
        if self._seg is not None:
            self.segments.append(tuple(self._seg))
            self.recompute += self._seg[3]
        self._seg = None


def _block(
    led: _Ledger,
    part: str,
    seqs: float,
    length: float,
    dim: int,
    heads: int,
    mlp: int,
    layerscale: bool,
    ckpt: bool,
    input_bytes: float,
) -> None:
    """One pre-norm transformer block (``model.vit.Block``) over ``seqs`` sequences of ``length`` tokens."""
    a = 2 if led.bf16 else 4
    t = seqs * length
    led.begin(ckpt, input_bytes)
    led.op(part, 0, t * dim * 4 + t * 8)  # norm1: float32 input, mean, rstd
    led.op(part, 2 * t * dim * 3 * dim, t * dim * a + t * dim * 3 * a, out=t * 3 * dim * a)  # qkv: input, q k v
    led.attention(part, seqs, length, dim, heads, a)
    led.op(part, 2 * t * dim * dim, 0 if led.bf16 else t * dim * 4)  # proj (float32: the transposed copy)
    if layerscale:
        led.op(part, 0, t * dim * a)  # ls1 keeps the proj output
    led.op(part, 0, t * dim * 4 + t * 8)  # norm2
    led.op(part, 2 * t * dim * mlp, t * dim * a, out=t * mlp * a)  # fc1
    led.op(part, 0, t * mlp * a)  # GELU keeps its input
    led.op(part, 2 * t * mlp * dim, t * mlp * a)  # fc2 keeps the GELU output
    if layerscale:
        led.op(part, 0, t * dim * a)  # ls2
    led.end()


def _conv(
    led: _Ledger,
    part: str,
    n: float,
    cin: int,
    cout: int,
    k: int,
    out_px: float,
    in_px: float,
    input_grad: bool = True,
    shared: str | None = None,
    transposed: bool = False,
) -> None:
    """A k x k convolution over ``n`` maps (float32), output grid ``out_px`` pixels, input ``in_px``."""
    grid = in_px if transposed else out_px
    led.op(part, 2 * n * grid * cin * cout * k * k, n * cin * in_px * 4, n * cout * out_px * 4, input_grad, shared)


def _dpt(
    led: _Ledger,
    cfg: Any4DConfig,
    name: str,
    n: float,
    h: int,
    w: int,
    height: int,
    width: int,
    channels: int,
    ckpt: bool,
) -> None:
    hd, trf, enc = cfg.heads, cfg.transformer, cfg.encoder
    f, d, hid = hd.dpt_feature_dim, hd.dpt_layer_dims, hd.dpt_hidden_dim
    hw, h3w3 = h * w, math.ceil(h / 2) * math.ceil(w / 2)
    inputs = (enc.embed_dim, trf.dim, trf.dim, trf.dim)
    keys = ("fused", "transformer_0", "transformer_1", "transformer_2")
    led.begin(ckpt, 0.0)  # its inputs are held anyway (shared with the other head and the pose head)
    for i, (cin, key) in enumerate(zip(inputs, keys)):
        _conv(led, name, n, cin, d[i], 1, hw, hw, shared=key)
    _conv(led, name, n, d[0], d[0], 4, 16 * hw, hw, transposed=True)
    _conv(led, name, n, d[0], f, 3, 16 * hw, 16 * hw)
    _conv(led, name, n, d[1], d[1], 2, 4 * hw, hw, transposed=True)
    _conv(led, name, n, d[1], f, 3, 4 * hw, 4 * hw)
    _conv(led, name, n, d[2], f, 3, hw, hw)
    _conv(led, name, n, d[3], d[3], 3, h3w3, hw)
    _conv(led, name, n, d[3], f, 3, h3w3, h3w3)
    for px, skip in ((h3w3, False), (hw, True), (4 * hw, True), (16 * hw, True)):
        for _ in range(2 if skip else 1):  # residual conv units: ReLU outputs feed the convs
            for _ in range(2):
                led.op(name, 2 * n * px * 9 * f * f, n * f * px * 4, n * f * px * 4)
        _conv(led, name, n, f, f, 1, 4 * px, 4 * px)  # after the 2x upsampling
    _conv(led, name, n, f, hid, 3, 64 * hw, 64 * hw)
    led.end()
    hw_full = height * width
    led.begin(ckpt, n * hid * hw_full * 4)
    led.op(name, 2 * n * hw_full * 9 * hid * hid, n * hid * hw_full * 4, n * hid * hw_full * 4)
    led.op(name, 2 * n * hw_full * hid * channels, n * hid * hw_full * 4, n * channels * hw_full * 4)  # ReLU out
    led.end()


def _walk(cfg: Any4DConfig, batch: int, views: int, height: int, width: int, bf16: bool, ckpt: bool) -> _Ledger:
    enc, cond, trf, hd = cfg.encoder, cfg.conditioning, cfg.transformer, cfg.heads
    led = _Ledger(bf16)
    a = 2 if bf16 else 4
    n = batch * views
    p = enc.patch_size
    h, w = height // p, width // p
    hw, tokens = h * w, h * w + 1
    # image encoder
    led.op("encoder", 2 * n * hw * enc.embed_dim * 3 * p * p, n * 3 * height * width * a, input_grad=False)
    mlp = int(enc.embed_dim * enc.mlp_ratio)
    for i in range(enc.depth):
        in_bytes = n * tokens * enc.embed_dim * (a if i == 0 else 4)
        _block(led, "encoder", n, tokens, enc.embed_dim, enc.num_heads, mlp, True, ckpt, in_bytes)
    led.op("encoder", 0, n * tokens * enc.embed_dim * 4 + n * tokens * 8)  # final norm
    # conditioning (float32): three dense patch encoders, four MLPs, the fusion norm
    dims, dim_enc = cond.dense_dims, enc.embed_dim
    for channels in (3, 1, 3):
        _conv(led, "conditioning", n, channels * p * p, dims[0], 3, hw, hw, input_grad=False)
        for cin, cout in itertools.pairwise(dims):
            _conv(led, "conditioning", n, cin, cout, 3, hw, hw)
            led.op("conditioning", 0, n * cout * hw * 4)  # GELU
            _conv(led, "conditioning", n, cout, cout, 3, hw, hw)
            if cin != cout:
                led.op("conditioning", 2 * n * hw * cin * cout)  # shortcut: shares conv1's input
            led.op("conditioning", 0, n * cout * hw * 4)  # GELU of the sum
        _conv(led, "conditioning", n, dims[-1], dim_enc, 1, hw, hw)
        led.op("conditioning", 0, n * dim_enc * hw * 4 + n * hw * 8)  # its layer norm
    for cin, rows in ((4, n), (3, n), (1, n), (1, batch)):
        widths = (cin, *cond.mlp_dims, dim_enc)
        for i, (x, y) in enumerate(itertools.pairwise(widths)):
            led.op("conditioning", 2 * rows * x * y, rows * (x + y) * 4, input_grad=i > 0)
        led.op("conditioning", 0, rows * dim_enc * 4)
    led.op("conditioning", 0, n * dim_enc * hw * 4 + n * hw * 8, shared=None)  # fusion norm input
    led.op("conditioning", 0, n * dim_enc * hw * 4, shared="fused")  # its output, kept by the consumers
    # multi-view transformer
    d = trf.dim
    led.op("transformer", 2 * n * hw * dim_enc * d, n * hw * dim_enc * 2 if bf16 else 0)  # proj_embed
    mlp = int(d * trf.mlp_ratio)
    for i in range(trf.depth):
        if i % 2 == 0:
            _block(
                led,
                "transformer",
                batch,
                views * hw + 1,
                d,
                trf.num_heads,
                mlp,
                False,
                ckpt,
                batch * (views * hw + 1) * d * a,
            )
        else:
            _block(led, "transformer", n, hw, d, trf.num_heads, mlp, False, ckpt, n * hw * d * a)
    for k in range(3):  # the final norm of the three outputs; their float32 copies feed the heads
        led.op("transformer", 0, n * hw * d * 4 + n * hw * 8)
        led.op("transformer", 0, n * hw * d * 4, shared=f"transformer_{k}")
    # heads (float32)
    _dpt(led, cfg, "geometry_head", n, h, w, height, width, sum(c for _, c, _ in hd.geometry_outputs), ckpt)
    _dpt(led, cfg, "flow_head", n, h, w, height, width, sum(c for _, c, _ in hd.flow_outputs), ckpt)
    pd = hd.pose_dim
    _conv(led, "pose_head", n, d, pd, 1, hw, hw, shared="transformer_2")
    for _ in range(hd.pose_num_res_blocks * 3):
        led.op("pose_head", 2 * n * hw * pd * pd, 2 * n * pd * hw * 4)
    for x, y in ((pd, pd), (pd, pd), (pd, 3), (pd, 4)):
        led.op("pose_head", 2 * n * x * y, n * (x + y) * 4)
    led.op("losses", 0, n * height * width * TAIL_VALUES_PER_PIXEL * 4)
    return led


@dataclass(frozen=True)
class StepPlan:
    """Predicted cost of one training step (forward, losses, backward, AdamW) on one GPU."""

    batch: int
    views_per_sample: int
    width: int
    height: int
    amp: str
    gradient_checkpointing: bool
    parameters: int
    tokens: int
    """Patch tokens per step (views x patches per view)."""
    weight_bytes: float
    grad_bytes: float
    optimizer_bytes: float
    activation_bytes: float
    """Kept for backward at the end of the forward pass."""
    recompute_bytes: float
    """Activations of the largest checkpointed segment while it is recomputed (0 without checkpointing)."""
    transient_bytes: float
    ddp_bytes: float
    """DDP's gradient buckets (a second copy of the gradients unless ``gradient_as_bucket_view``); 0 on one process."""
    peak_bytes: float
    forward_flops: float
    backward_flops: float
    recompute_flops: float
    parts: dict
    """part -> {forward_flops, backward_flops, saved_bytes} (saved without checkpointing)."""

    @property
    def model_flops(self) -> float:
        """FLOPs of the step without recomputation (what MFU divides by)."""
        return self.forward_flops + self.backward_flops

    @property
    def hardware_flops(self) -> float:
        return self.model_flops + self.recompute_flops

    def to_dict(self) -> dict:
        return {**asdict(self), "model_flops": self.model_flops, "hardware_flops": self.hardware_flops}

    def summary(self) -> str:
        gib = 2**30
        ckpt = "on" if self.gradient_checkpointing else "off"
        return (
            f"{self.batch} x {self.views_per_sample} views at {self.width}x{self.height}, {self.amp}, "
            f"checkpointing {ckpt}: {self.parameters / 1e6:.1f} M params; "
            f"activations {self.activation_bytes / gib:.1f} GiB; peak {self.peak_bytes / gib:.1f} GiB; "
            f"{self.model_flops / 1e12:.1f} TFLOP/step (+{self.recompute_flops / 1e12:.1f} recomputed)"
        )

    def table(self) -> list[str]:
        """Markdown rows: memory by kind, FLOPs, and activations and FLOPs by part of the network."""
        gib, tf = 2**30, 1e12
        rows = [
            "| quantity | value |",
            "|---|---|",
            (
                f"| step | {self.batch} samples x {self.views_per_sample} views at {self.width}x{self.height}, "
                f"{self.amp}, gradient checkpointing {'on' if self.gradient_checkpointing else 'off'} |"
            ),
            f"| parameters | {self.parameters:,} |",
            f"| patch tokens / step | {self.tokens:,} |",
        ]
        for name in ("weight", "grad", "optimizer", "ddp", "activation", "recompute", "transient", "peak"):
            rows.append(f"| {name} memory | {getattr(self, name + '_bytes') / gib:.2f} GiB |")
        rows += [
            f"| forward | {self.forward_flops / tf:.2f} TFLOP |",
            f"| backward | {self.backward_flops / tf:.2f} TFLOP |",
            f"| recomputation | {self.recompute_flops / tf:.2f} TFLOP |",
            f"| model FLOPs / step (MFU's numerator) | {self.model_flops / tf:.2f} TFLOP |",
            "",
            "| part | forward TFLOP | backward TFLOP | saved without checkpointing GiB |",
            "|---|---|---|---|",
        ]
        for part, v in self.parts.items():
            rows.append(
                f"| {part} | {v['forward_flops'] / tf:.2f} | {v['backward_flops'] / tf:.2f} | "
                f"{v['saved_bytes'] / gib:.2f} |"
            )
        return rows


@functools.lru_cache(maxsize=8)
def count_parameters(cfg: Any4DConfig) -> int:
    """Parameters of the network of ``cfg`` (built on the meta device: no memory; cached per config)."""
    import torch

    from model.any4d import Any4D

    with torch.device("meta"):
        return sum(p.numel() for p in Any4D(cfg).parameters())


def plan_step(
    cfg: Any4DConfig,
    views_per_gpu: int = 24,
    views_per_sample: int = 4,
    width: int = 518,
    height: int = 392,
    amp: str = "bf16",
    gradient_checkpointing: bool | None = None,
    ddp_buckets: bool = False,
) -> StepPlan:
    """The predicted cost of one training step; batch = max(1, views_per_gpu // views_per_sample) as the
    loader's. ``amp``: ``bf16`` or ``none``; ``gradient_checkpointing`` defaults to the config's;
    ``ddp_buckets``: count DDP's bucket copy of the gradients (several processes, no ``gradient_as_bucket_view``)."""
    if amp not in ("bf16", "none"):
        raise ValueError(f"amp must be 'bf16' or 'none', got {amp!r}")
    p = cfg.encoder.patch_size
    if width % p or height % p or width <= 0 or height <= 0:
        raise ValueError(f"size {width}x{height} must be positive multiples of the patch size {p}")
    if views_per_sample < 1 or views_per_gpu < 1:
        raise ValueError(f"views must be >= 1, got {views_per_gpu} per GPU, {views_per_sample} per sample")
    ckpt = cfg.gradient_checkpointing if gradient_checkpointing is None else gradient_checkpointing
    batch = max(1, views_per_gpu // views_per_sample)
    led = _walk(cfg, batch, views_per_sample, height, width, amp == "bf16", ckpt)
    params = count_parameters(cfg)
    weights = 4.0 * params
    if ckpt:
        activations = led.saved + sum(s[0] for s in led.segments)
        recompute = max((s[1] for s in led.segments), default=0.0)
        transient = 2.0 * max(led.largest, 0.0)
    else:
        activations, recompute, transient = led.saved, 0.0, 2.0 * led.largest
    tail = led.parts["losses"][2]  # released by the losses' backward before any segment is recomputed
    ddp = weights if ddp_buckets else 0.0
    peak = weights * 4 + ddp + max(activations, activations - tail + recompute) + transient
    parts = {k: {"forward_flops": v[0], "backward_flops": v[1], "saved_bytes": v[2]} for k, v in led.parts.items()}
    return StepPlan(
        batch,
        views_per_sample,
        width,
        height,
        amp,
        ckpt,
        params,
        batch * views_per_sample * (height // p) * (width // p),
        weights,
        weights,
        2 * weights,
        activations,
        recompute,
        transient,
        ddp,
        peak,
        led.fwd,
        led.bwd,
        led.recompute,
        parts,
    )


def worst_case(
    cfg: Any4DConfig,
    sizes: list[tuple[int, int]],
    min_views: int,
    max_views: int,
    views_per_gpu: int,
    amp: str,
    gradient_checkpointing: bool | None = None,
    ddp_buckets: bool = False,
) -> StepPlan:
    """The step of largest planned peak memory over the batch shapes a loader can draw: every view count in
    [min_views, max_views] (batch = max(1, views_per_gpu // n)) at every (W, H) of ``sizes``."""
    plans = [
        plan_step(cfg, views_per_gpu, n, w, h, amp, gradient_checkpointing, ddp_buckets)
        for n in range(min_views, max_views + 1)
        for w, h in sizes
    ]
    return max(plans, key=lambda p: p.peak_bytes)


def summary_lines(train_config: Any, world_size: int = 1, gpu_gib: float = 80.0, headroom: float = 0.1) -> list[str]:
    """Lines for ``train.launch --dry-run``: the planned worst-case step of one rank of ``train_config`` (a
    ``train.config.TrainConfig``: its model, mixture views and resolution table, amp and checkpointing) and
    whether it fits ``gpu_gib`` GiB with ``headroom`` to spare. Ranks draw their own shapes, so the worst case
    is what must fit on every rank."""
    from loaders.mixture import load_mixture
    from model.config import make_config

    tc = train_config
    cfg = make_config(tc.model, {**tc.model_overrides, "gradient_checkpointing": tc.gradient_checkpointing})
    mix = load_mixture(tc.mixture, tc.data, {"seed": tc.seed, **tc.mixture_overrides})
    v, sizes = mix.views, list(mix.resolution.table())
    amp = tc.amp if tc.device != "cpu" else "none"  # autocast runs on CUDA only (train.trainer)
    plan = worst_case(cfg, sizes, v.min_views, v.max_views, v.max_views_per_gpu, amp, None, world_size > 1)
    budget = gpu_gib * (1.0 - headroom)
    fits = plan.peak_bytes / 2**30 <= budget
    return [
        f"plan (model.plan, worst case of {len(sizes)} sizes x views {v.min_views}-{v.max_views}): " + plan.summary(),
        (
            f"plan: peak {plan.peak_bytes / 2**30:.1f} GiB {'fits' if fits else 'DOES NOT fit'} {gpu_gib:.0f} GiB "
            f"with {headroom:.0%} headroom ({budget:.1f} GiB)"
        ),
    ]
