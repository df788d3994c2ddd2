"""The packed batch -> the batch contract, in torch on any device, batched over all B x V views.

Workers send packed batches (``loaders.batch``: the decoded frames of every view at their own size,
crop boxes and small per-view tables); this module makes the contract's planes from them where the
batch is going (the GPU in training), in float32:

- crop and resize: RGB bilinear with pixel-centre alignment (anti-aliased where the view shrinks in both
  axes: ``rgb_area``), mask bits, depth, Doppler and instance ids with the exact centre-aligned nearest
  pick of ``loaders.crop.nearest_indices`` (integer arithmetic: the same pixels on every device);
- images = clip(J (rgb / 255), 0, 1) with J the affine colour jitter of ``loaders.augment`` (its contrast
  centre is the mean luminance of the resized view);
- rays r = K^-1 (u, v, 1) through pixel centres (affine in u and v: a row plus a column, so any K with
  last row 0 0 1, skew included), |r|, unit rays r/|r|, depth along the ray depth_z |r|
  (``geometry.depth_z_to_ray``), points in the reference frame R (r depth_z) + t
  (``geometry.unproject_depth_z`` then ref_from_view), all 0 where ``gt_valid`` is False;
- conditioning = the targets where the has_* flag is set (depth also thinned by the sparse-depth
  pattern), Doppler v_r times the unit ray (NaN = unknown -> 0);
- flow = (M - I) X for the motion row of each reference pixel (``loaders.flow``), then the track splats;
- simulated sensors (``loaders.sensors``) replace the conditioning of the samples that have them.

Everything is a deterministic function of the packed batch (the sparse-depth pattern is a counter-based
hash of (seed, pixel), not a device RNG), so CPU and GPU give the same masks and the same values up to
float32 rounding of the arithmetic.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch

from datagen.format import MASK_DYNAMIC, MASK_IMAGE_INVALID, MASK_VALID

from .augment import LUMA, jitter_matrices
from .batch import COVERAGE_CODES, PASSTHROUGH, STRING_KEYS, from_arena
from .noise import uniform_hash  # noqa: F401  (re-exported: the sparse-depth pattern)
from .rays import pixel_rays as _rays
from .rays import unit_rays
from .sensors import SensorInputs, apply_sensors, sensor_groups

#: The conditioning inputs the sensor simulators may replace.
COND_KEYS = ("cond_ray_dirs", "cond_depth_along_ray", "cond_cam_quats", "cond_cam_trans", "cond_doppler")


#: The float32 precision settings of torch's per-backend API (``fp32_precision``: "ieee" or "tf32"). Only
#: this API is used in the project: torch raises when the legacy pair (``allow_tf32`` /
#: ``set_float32_matmul_precision``) is read after the other was written.
FP32_KNOBS = (torch.backends.cuda.matmul, torch.backends.cudnn.conv, torch.backends.cudnn.rnn)


@contextlib.contextmanager
def exact_float32() -> Iterator[None]:
    """Full float32 matmuls and convolutions inside, whatever the process chose for the model (the trainer
    turns TF32 on, ~5e-4 relative): the targets never depend on the model's precision setting. Sets and
    restores the float32 precision of CUDA matmuls and cuDNN convolutions / RNNs (``FP32_KNOBS``). The
    expansion itself is written with elementwise float32 arithmetic (no einsum on float32), so this guards
    what later edits add; host-side flags only, no sync."""
    saved = [knob.fp32_precision for knob in FP32_KNOBS]
    for knob in FP32_KNOBS:
        knob.fp32_precision = "ieee"
    try:
        yield
    finally:
        for knob, value in zip(FP32_KNOBS, saved):
            knob.fp32_precision = value


def _to_device(t: torch.Tensor, dev: torch.device, non_blocking: bool) -> torch.Tensor:
    """Every host-to-device copy of the expansion goes through here (one place to observe them in tests)."""
    return t.to(dev, non_blocking=non_blocking)


def _nearest_picks(box: list[int], H: int, W: int, dev) -> tuple[torch.Tensor, torch.Tensor]:
    x0, y0, cw, ch = box
    rows = (2 * torch.arange(H, device=dev) + 1) * ch // (2 * H) + y0
    cols = (2 * torch.arange(W, device=dev) + 1) * cw // (2 * W) + x0
    return rows, cols


def resample_views(p: dict, dev: torch.device, crops: list | None = None, area: list | None = None) -> dict:
    """Crop and resize every view's source planes to the batch's (H, W): rgb (B, V, 3, H, W) float32 in
    0..255, mask (B, V, H, W) uint8, depth_z and doppler_vr (B, V, H, W) float32 (0 where absent),
    ref_inst (B, H, W) int64 ids of the reference view (0 where absent)."""
    B, V, H, W = p["shape"]
    f32 = torch.float32
    out = {
        "rgb": torch.empty((B, V, 3, H, W), dtype=f32, device=dev),
        "mask": torch.zeros((B, V, H, W), dtype=torch.uint8, device=dev),
        "depth_z": torch.zeros((B, V, H, W), dtype=f32, device=dev),
        "doppler_vr": torch.zeros((B, V, H, W), dtype=f32, device=dev),
        "ref_inst": torch.zeros((B, H, W), dtype=torch.int64, device=dev),
    }
    crops = p["crop"].tolist() if crops is None else crops  # host lists: no device sync per view
    area = p["rgb_area"].tolist() if area is None else area
    for i in range(B * V):
        b, v = divmod(i, V)
        x0, y0, cw, ch = crops[b][v]
        rgb = _to_device(p["src_rgb"][i], dev, True)[y0 : y0 + ch, x0 : x0 + cw].permute(2, 0, 1)[None].to(f32)
        if (cw, ch) != (W, H):
            rgb = torch.nn.functional.interpolate(
                rgb, size=(H, W), mode="bilinear", align_corners=False, antialias=bool(area[b][v])
            )
        out["rgb"][b, v] = rgb[0]
        rows, cols = _nearest_picks(crops[b][v], H, W, dev)
        for name, key in (("src_mask", "mask"), ("src_depth_z", "depth_z"), ("src_doppler_vr", "doppler_vr")):
            src = p[name][i]
            if src is not None:
                out[key][b, v] = _to_device(src, dev, True).index_select(0, rows).index_select(1, cols)
        if v == 0 and p["src_inst"][i] is not None:
            ids = _to_device(p["src_inst"][i], dev, True).index_select(0, rows).index_select(1, cols)
            out["ref_inst"][b] = ids.to(torch.int64) & 0xFFFF
    return out


def expand_batch(
    packed: dict, device: torch.device | str | None = None, non_blocking: bool = False, exact_inputs: bool = False
) -> dict:
    """The contract batch (``loaders.batch.DENSE_KEYS``, ``VIEW_KEYS``, ``SAMPLE_KEYS``,
    ``DERIVED_SAMPLE_KEYS``, ``dataset``, ``key``) from a packed batch (lists of source planes, or their arena), computed on ``device``
    (default: the CPU). Samples with simulated sensors get their cond_* inputs from ``loaders.sensors``;
    ``exact_inputs`` also returns the exact inputs as ``exact_<cond key>`` (for inspection).

    Targets at full float32 whatever the TF32 settings (:func:`exact_float32`). No device value is read
    back on the host: the decisions (crop boxes, sensor groups, the K check and inverse, sparse thinning)
    come from the packed batch's host tables, and no shape depends on device data (tested with a tensor
    that raises on host reads). The LiDAR simulator is the exception: one 3-number read for its beam count."""
    with exact_float32():
        return _expand_batch(packed, device, non_blocking, exact_inputs)


def _expand_batch(packed: dict, device, non_blocking: bool, exact_inputs: bool) -> dict:
    dev = torch.device(device) if device is not None else torch.device("cpu")
    if "arena" in packed:  # one host-to-device copy for all the planes of the batch
        packed = from_arena({**packed, "arena": _to_device(packed["arena"], dev, non_blocking)})
    crops, area = packed["crop"].tolist(), packed["rgb_area"].tolist()
    groups = sensor_groups(packed)  # from the host tables: no device sync
    # checks and decisions on the host tables (the packed batch's tables are CPU tensors): no device sync
    K_host = packed["K_pix"].to(torch.float64)
    if not bool((K_host[..., 2, :] == K_host.new_tensor([0.0, 0.0, 1.0])).all()):
        raise ValueError("K_pix must have last row 0 0 1")
    Kinv = torch.linalg.inv(K_host) if K_host.device.type == "cpu" else None
    thin = bool((packed["sparse_removal"] > 0).any())
    p = {k: _to_device(v, dev, non_blocking) if torch.is_tensor(v) else v for k, v in packed.items()}
    B, V, H, W = p["shape"]
    f32 = torch.float32
    out: dict = {k: p[k] for k in PASSTHROUGH}
    for k in STRING_KEYS:
        out[k] = p[k]
    bc = lambda m: m.to(torch.bool)[:, :, None, None]  # noqa: E731  (B, V) flag -> (B, V, 1, 1)
    r = resample_views(p, dev, crops, area)

    rgb = r["rgb"]
    # mean luma: float32 row sums (<= W values), then float64 over the rows of the small (B, V, H) table (no
    # full-resolution float64 copy); elementwise arithmetic throughout (no matmul: TF32 never applies)
    lw = [float(c) for c in LUMA]
    rows = (rgb[:, :, 0] * lw[0] + rgb[:, :, 1] * lw[1] + rgb[:, :, 2] * lw[2]).sum(dim=3)  # (B, V, H)
    luma = rows.to(torch.float64).sum(dim=2) / (255.0 * H * W)
    J = jitter_matrices(p["jitter"].to(torch.float64), luma).to(f32)  # (B, V, 3, 4) on [0, 1] RGB
    J[..., :3] *= 1.0 / 255.0
    ident = torch.zeros((3, 4), dtype=f32, device=dev)
    ident[[0, 1, 2], [0, 1, 2]] = 1.0 / 255.0
    J = torch.where(p["jitter_on"][..., None, None], J, ident)
    Jd = J[..., None, None]  # (B, V, 3, 4, 1, 1)
    img = (
        Jd[:, :, :, 0] * rgb[:, :, 0:1]
        + Jd[:, :, :, 1] * rgb[:, :, 1:2]
        + Jd[:, :, :, 2] * rgb[:, :, 2:3]
        + Jd[:, :, :, 3]
    )
    out["images"] = img.clamp_(0.0, 1.0)

    mask = r["mask"]
    valid = (mask & (MASK_VALID | MASK_IMAGE_INVALID)) == MASK_VALID
    out["gt_valid"] = valid
    out["gt_dynamic"] = ((mask & MASK_DYNAMIC) != 0) & p["has_dynamic"][:, None, None, None]
    validf = valid.to(f32)
    dz = r["depth_z"] * validf
    x, y = _rays(p["K_pix"], H, W, None if Kinv is None else _to_device(Kinv, dev, non_blocking))
    unit, norm = unit_rays(x, y)
    out["gt_ray_dirs"] = unit
    depth_ray = dz * norm
    out["gt_depth_along_ray"] = depth_ray[:, :, None]
    # the official normaliser (Any-4D/Any4D any4d/utils/geometry.py, normalize_multiple_pointclouds,
    # avg_dis): sum |p| / (n + 1e-8) over view 0's valid points, clipped at 1e-8; |p| = depth along the ray
    out["ref_point_scale"] = (depth_ray[:, 0].sum(dim=(1, 2)) / (validf[:, 0].sum(dim=(1, 2)) + 1e-8)).clamp_min(1e-8)
    T = p["ref_from_view"].to(f32)
    R, t = T[..., :3, :3], T[..., :3, 3]
    Rd = R[..., None, None]  # (B, V, 3, 3, 1, 1); elementwise R (x, y, 1): full float32 whatever the TF32 setting
    pts = (Rd[:, :, :, 0] * x[:, :, None] + Rd[:, :, :, 1] * y[:, :, None] + Rd[:, :, :, 2]) * dz[:, :, None] + t[
        ..., None, None
    ]
    out["gt_pts3d"] = pts * validf[:, :, None] + 0.0  # + 0: no negative zeros

    zero = torch.zeros((), device=dev, dtype=f32)
    out["cond_ray_dirs"] = torch.where(bc(p["has_ray_dirs"])[:, :, None], unit, zero)
    keep = torch.ones((B, V, H, W), dtype=torch.bool, device=dev)
    removal = p["sparse_removal"]
    if thin:
        u = uniform_hash(p["sparse_seed"], H * W).view(B, V, H, W)
        keep = (u >= removal[:, None, None, None]) | (removal[:, None, None, None] <= 0)
    out["cond_depth_along_ray"] = torch.where(bc(p["has_depth_along_ray"]) & keep, depth_ray, zero)[:, :, None]
    vr = torch.nan_to_num(r["doppler_vr"], nan=0.0)
    out["cond_doppler"] = torch.where(bc(p["has_doppler"])[:, :, None], unit * vr[:, :, None], zero) + 0.0
    if exact_inputs:
        for k in COND_KEYS:
            out[f"exact_{k}"] = out[k].clone()
    inputs = SensorInputs(x=x, y=y, dz=dz, valid=valid, unit=unit, norm=norm, keep=keep, doppler_vr=r["doppler_vr"])
    apply_sensors(p, out, groups, inputs)

    image_ok = (mask[:, 0] & MASK_IMAGE_INVALID) == 0
    flow, flow_valid = _flow(p, valid[:, 0], image_ok, r["ref_inst"], x[:, 0], y[:, 0], dz[:, 0], B, V, H, W)
    out["gt_scene_flow"] = flow
    out["gt_flow_valid"] = flow_valid
    return out


def motion_rows(p: dict, valid: torch.Tensor, inst: torch.Tensor) -> torch.Tensor:
    """(B, HW) int64 motion row of each reference pixel (the table of ``loaders.flow``) from its geometry
    validity and instance ids (B, HW): 0 no rigid flow known, 1 static world, 2 + s instance inst_ids[s]."""
    code = p["scene_flow_coverage"].to(torch.int64)[:, None]
    ids = p["inst_ids"].to(torch.int64)  # (B, S - 2) ascending, padded with int32 max
    if ids.shape[1]:
        pos = torch.searchsorted(ids, inst)
        found = torch.gather(ids, 1, pos.clamp(max=ids.shape[1] - 1)) == inst
        rows = torch.where(inst == 0, 1, torch.where(found, pos + 2, 0))
    else:
        rows = (inst == 0).to(torch.int64)
    moving = (code == COVERAGE_CODES["dense"]) | (code == COVERAGE_CODES["sparse"])
    has_inst = torch.tensor([t is not None for t in p["src_inst"][:: p["shape"][1]]], device=inst.device)
    rows = torch.where(moving & has_inst[:, None], rows, 0)
    rows = torch.where(code == COVERAGE_CODES["static_zero"], 1, rows)
    return rows * valid


def _flow(
    p: dict,
    valid: torch.Tensor,
    image_ok: torch.Tensor,
    inst: torch.Tensor,
    x: torch.Tensor,
    y: torch.Tensor,
    dz: torch.Tensor,
    B: int,
    V: int,
    H: int,
    W: int,
):
    """gt_scene_flow (B, V, 3, H, W) and gt_flow_valid (B, V, H, W) from the motion rows and track splats;
    valid, image_ok, inst, x, y, dz (B, H, W) are the reference view's geometry and image validity, ids,
    rays and masked z depth. A track splats where no known rigid row covers its pixel and the image is valid."""
    HW = H * W
    X = torch.stack([x * dz, y * dz, dz, torch.ones_like(dz)], -1).view(B, HW, 4)  # reference camera points
    idx = motion_rows(p, valid.reshape(B, HW), inst.reshape(B, HW))  # (B, HW)
    M = p["motion"]  # (B, V, S, 3, 4); rows 0 and 1 are zero: only instance pixels (row >= 2) move
    mv = p["motion_valid"].permute(0, 2, 1)  # (B, S, V)
    valid = mv[torch.arange(B, device=idx.device)[:, None], idx].permute(0, 2, 1).contiguous()  # (B, V, HW)
    # every pixel through its own row's motion (rows 0 and 1 are zero), component by component: a gather of the
    # (B, V, HW) coefficient per (i, j), elementwise products (full float32, no TF32), no data-dependent shapes
    Mf = M.reshape(B, V, M.shape[2], 12)
    moving = (idx >= 2)[:, None]  # (B, 1, HW)
    gidx = idx[:, None].expand(B, V, HW)
    comps = []
    for i in range(3):
        acc = torch.gather(Mf[..., 4 * i + 3], 2, gidx)
        for j in range(3):
            acc = acc + torch.gather(Mf[..., 4 * i + j], 2, gidx) * X[:, None, :, j]
        comps.append(torch.where(moving, acc, 0.0) + 0.0)  # + 0: no negative zeros
    flow = torch.stack(comps, 2)  # (B, V, 3, HW)
    pix = p["track_pix"].to(torch.int64)  # (B, V, T)
    if pix.numel():  # splats without boolean indexing: dropped tracks write into a spare column HW
        T = pix.shape[2]
        ok = pix >= 0
        px = pix.clamp_min(0).view(B * V, T)
        bv = torch.arange(B * V, device=pix.device)[:, None].expand(B * V, T)
        flat_valid = valid.view(B * V, HW)
        img_ok = image_ok.reshape(B, HW)[:, None].expand(B, V, HW).reshape(B * V, HW)
        keep = ok.view(B * V, T) & ~torch.gather(flat_valid, 1, px) & torch.gather(img_ok, 1, px)
        dest = torch.where(keep, px, HW)
        flow_x = torch.cat([flow.view(B * V, 3, HW), flow.new_zeros((B * V, 3, 1))], 2)
        flow_x[bv, :, dest] = p["track_flow"].view(B * V, T, 3).to(flow.dtype)
        valid_x = torch.cat([flat_valid, flat_valid.new_zeros((B * V, 1))], 1)
        valid_x[bv, dest] = True
        flow, valid = flow_x[:, :, :HW].contiguous(), valid_x[:, :HW].contiguous()
    return flow.view(B, V, 3, H, W), valid.view(B, V, H, W)
