"""The official Any4D / MapAnything network as test data: its state-dict layout and a functional
forward pass, both written from the official code's structure (Any-4D/Any4D at aa9f1b0,
``any4d/models/any4d/model.py``; castacks/UniCeption: ``encoders/dinov2.py``, ``dense_rep_encoder.py``,
``global_rep_encoder.py``, ``info_sharing/alternating_attention_transformer.py``,
``prediction_heads/dpt.py``, ``pose_head.py``, ``mlp_head.py``, ``adaptors.py``; the DINOv2 hub model;
``any4d/utils/geometry.py`` for the normalisers), with the official names. Nothing here uses our
modules or our key mapping: it is the independent side of the parity tests.

Sizes come from one of our configs (the official code builds the same structure at any size: the
tests use the ``tiny`` widths so that a forward pass runs in milliseconds).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from model.config import Any4DConfig

IMAGENET_MEAN = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
IMAGENET_STD = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)


# ------------------------------------------------------------------------------------------------
# Layout


def dinov2_layout(dim: int, depth: int, hidden: int, patch: int, grid: int) -> dict[str, tuple[int, ...]]:
    """facebookresearch/dinov2 DinoVisionTransformer (block_chunks=0, LayerScale, MLP FFN) key shapes."""
    shapes = {
        "cls_token": (1, 1, dim),
        "pos_embed": (1, 1 + grid * grid, dim),
        "mask_token": (1, dim),
        "patch_embed.proj.weight": (dim, 3, patch, patch),
        "patch_embed.proj.bias": (dim,),
        "norm.weight": (dim,),
        "norm.bias": (dim,),
    }
    for i in range(depth):
        p = f"blocks.{i}."
        shapes.update(
            {
                p + "norm1.weight": (dim,),
                p + "norm1.bias": (dim,),
                p + "attn.qkv.weight": (3 * dim, dim),
                p + "attn.qkv.bias": (3 * dim,),
                p + "attn.proj.weight": (dim, dim),
                p + "attn.proj.bias": (dim,),
                p + "ls1.gamma": (dim,),
                p + "norm2.weight": (dim,),
                p + "norm2.bias": (dim,),
                p + "mlp.fc1.weight": (hidden, dim),
                p + "mlp.fc1.bias": (hidden,),
                p + "mlp.fc2.weight": (dim, hidden),
                p + "mlp.fc2.bias": (dim,),
                p + "ls2.gamma": (dim,),
            }
        )
    return shapes


def _dense_encoder(prefix: str, in_ch: int, dims: tuple[int, ...], out: int, patch: int) -> dict:
    shapes = {prefix + "conv_in.weight": (dims[0], in_ch * patch * patch, 3, 3), prefix + "conv_in.bias": (dims[0],)}
    for i, (a, b) in enumerate(zip(dims[:-1], dims[1:])):
        p = f"{prefix}encoder.{i}."
        shapes.update(
            {
                p + "conv1.weight": (b, a, 3, 3),
                p + "conv1.bias": (b,),
                p + "conv2.weight": (b, b, 3, 3),
                p + "conv2.bias": (b,),
            }
        )
        if a != b:
            shapes.update({p + "shortcut.weight": (b, a, 1, 1), p + "shortcut.bias": (b,)})
    n = len(dims) - 1
    shapes.update({f"{prefix}encoder.{n}.weight": (out, dims[-1], 1, 1), f"{prefix}encoder.{n}.bias": (out,)})
    shapes.update({prefix + "norm_layer.weight": (out,), prefix + "norm_layer.bias": (out,)})
    return shapes


def global_encoder_linears(prefix: str, n_hidden: int) -> list[str]:
    """The Linear layers of UniCeption's nested GlobalRepresentationEncoder, input to output:
    S1 = Seq(L0, act), S_k = Seq(S_{k-1}, L_{k-1}, act), encoder = Seq(S_n, L_n)."""
    names = [prefix + "encoder" + ".0" * (n_hidden + 1)]
    names += [prefix + "encoder" + ".0" * (n_hidden - k) + ".1" for k in range(1, n_hidden + 1)]
    return names


def _global_encoder(prefix: str, in_ch: int, dims: tuple[int, ...], out: int) -> dict:
    widths = (in_ch, *dims, out)
    shapes = {}
    for name, (a, b) in zip(global_encoder_linears(prefix, len(dims)), zip(widths[:-1], widths[1:])):
        shapes.update({name + ".weight": (b, a), name + ".bias": (b,)})
    shapes.update({prefix + "norm_layer.weight": (out,), prefix + "norm_layer.bias": (out,)})
    return shapes


def _dpt(feature: str, regressor: str, inputs, layers, f: int, hidden: int, out: int) -> dict:
    shapes = {}
    for k, (c, l) in enumerate(zip(inputs, layers)):
        p = f"{feature}input_process.{k}."
        shapes.update({p + "0.0.weight": (l, c, 1, 1), p + "0.0.bias": (l,)})
        if k in (0, 1, 3):
            kernel = {0: 4, 1: 2, 3: 3}[k]
            shapes.update({p + "0.1.weight": (l, l, kernel, kernel), p + "0.1.bias": (l,)})
        shapes[p + "1.weight"] = (f, l, 3, 3)
    for k in range(1, 5):
        p = f"{feature}scratch.refinenet{k}."
        shapes.update({p + "out_conv.weight": (f, f, 1, 1), p + "out_conv.bias": (f,)})
        units = ("resConfUnit2",) if k == 4 else ("resConfUnit1", "resConfUnit2")
        for unit in units:
            for conv in ("conv1", "conv2"):
                shapes.update({f"{p}{unit}.{conv}.weight": (f, f, 3, 3), f"{p}{unit}.{conv}.bias": (f,)})
    shapes.update(
        {
            regressor + "conv1.weight": (hidden, f, 3, 3),
            regressor + "conv1.bias": (hidden,),
            regressor + "conv2.0.weight": (hidden, hidden, 3, 3),
            regressor + "conv2.0.bias": (hidden,),
            regressor + "conv2.2.weight": (out, hidden, 1, 1),
            regressor + "conv2.2.bias": (out,),
        }
    )
    return shapes


def official_layout(cfg: Any4DConfig, source: str = "any4d") -> dict[str, tuple[int, ...]]:
    """Key -> shape of the official model's state dict at ``cfg``'s sizes, one name per tensor
    (``dpt_feature_head.*``, ``input_process.{k}.1``; aliases come from ``aliases``)."""
    enc, cond, trf, hd = cfg.encoder, cfg.conditioning, cfg.transformer, cfg.heads
    D, p, d = enc.embed_dim, enc.patch_size, trf.dim
    dino = dinov2_layout(D, enc.depth, int(D * enc.mlp_ratio), p, enc.pretrain_img_size // p)
    shapes = {f"encoder.model.{k}": s for k, s in dino.items() if k != "mask_token"}  # UniCeption deletes it
    shapes.update(_dense_encoder("ray_dirs_encoder.", 3, cond.dense_dims, D, p))
    shapes.update(_dense_encoder("depth_encoder.", 1, cond.dense_dims, D, p))
    shapes.update(_global_encoder("depth_scale_encoder.", 1, cond.mlp_dims, D))
    shapes.update(_global_encoder("cam_rot_encoder.", 4, cond.mlp_dims, D))
    shapes.update(_global_encoder("cam_trans_encoder.", 3, cond.mlp_dims, D))
    shapes.update(_global_encoder("cam_trans_scale_encoder.", 1, cond.mlp_dims, D))
    if source == "any4d":
        shapes.update(_dense_encoder("scene_flow_encoder.", 3, cond.dense_dims, D, p))
    shapes.update({"fusion_norm_layer.weight": (D,), "fusion_norm_layer.bias": (D,), "scale_token": (D,)})
    shapes.update({"info_sharing.proj_embed.weight": (d, D), "info_sharing.proj_embed.bias": (d,)})
    hid = int(d * trf.mlp_ratio)
    for i in range(trf.depth):
        q = f"info_sharing.self_attention_blocks.{i}."
        shapes.update(
            {
                q + "norm1.weight": (d,),
                q + "norm1.bias": (d,),
                q + "attn.qkv.weight": (3 * d, d),
                q + "attn.qkv.bias": (3 * d,),
                q + "attn.proj.weight": (d, d),
                q + "attn.proj.bias": (d,),
                q + "norm2.weight": (d,),
                q + "norm2.bias": (d,),
                q + "mlp.fc1.weight": (hid, d),
                q + "mlp.fc1.bias": (hid,),
                q + "mlp.fc2.weight": (d, hid),
                q + "mlp.fc2.bias": (d,),
            }
        )
    shapes.update(
        {"info_sharing.norm.weight": (d,), "info_sharing.norm.bias": (d,), "info_sharing.view_pos_table": (1, d)}
    )
    dpt_in = (D, d, d, d)
    args = (dpt_in, hd.dpt_layer_dims, hd.dpt_feature_dim, hd.dpt_hidden_dim)
    shapes.update(_dpt("dpt_feature_head.", "dpt_regressor_head.", *args, 6))
    if source == "any4d":
        shapes.update(_dpt("scene_flow_dpt_feature_head.", "scene_flow_dpt_regressor_head.", *args, 3))
    P = hd.pose_dim
    shapes.update({"pose_head.proj.weight": (P, d, 1, 1), "pose_head.proj.bias": (P,)})
    for i in range(hd.pose_num_res_blocks):
        for j in (1, 2, 3):
            shapes.update(
                {
                    f"pose_head.res_conv.{i}.res_conv{j}.weight": (P, P, 1, 1),
                    f"pose_head.res_conv.{i}.res_conv{j}.bias": (P,),
                }
            )
    for j in (0, 2):
        shapes.update({f"pose_head.more_mlps.{j}.weight": (P, P), f"pose_head.more_mlps.{j}.bias": (P,)})
    shapes.update(
        {
            "pose_head.fc_t.weight": (3, P),
            "pose_head.fc_t.bias": (3,),
            "pose_head.fc_rot.weight": (4, P),
            "pose_head.fc_rot.bias": (4,),
        }
    )
    h = hd.scale_hidden_dim
    shapes.update({"scale_head.proj.weight": (h, d), "scale_head.proj.bias": (h,)})
    for i in range(hd.scale_num_layers):
        shapes.update({f"scale_head.mlp.{i}.0.weight": (h, h), f"scale_head.mlp.{i}.0.bias": (h,)})
    shapes.update({"scale_head.output_proj.weight": (1, h), "scale_head.output_proj.bias": (1,)})
    return shapes


def aliases(key: str) -> list[str]:
    """The other names ``nn.Module.state_dict()`` gives the same tensor in the official model."""
    out = []
    for seq, head in (
        ("dense_head.0.", "dpt_feature_head."),
        ("dense_head.1.", "dpt_regressor_head."),
        ("scene_flow_dense_head.0.", "scene_flow_dpt_feature_head."),
        ("scene_flow_dense_head.1.", "scene_flow_dpt_regressor_head."),
    ):
        if key.startswith(head):
            rest = key[len(head) :]
            names = [rest]
            if rest.startswith("input_process.") and rest.endswith(".1.weight"):
                k = int(rest.split(".")[1])
                names += [f"scratch.layer{k + 1}_rn.weight", f"scratch.layer_rn.{k}.weight"]
            out += [head + n for n in names[1:]] + [seq + n for n in names]
    return out


def re_transposed(key: str) -> bool:
    """The DPT reassemble stages 0 and 1 upsample with a ConvTranspose2d."""
    return key.endswith(("input_process.0.0.1.weight", "input_process.1.0.1.weight"))


def sinusoid_row0(dim: int) -> torch.Tensor:
    """UniCeption's view_pos_table for one position: sin(0) on even channels, cos(0) on odd ones."""
    return torch.tensor([0.0 if j % 2 == 0 else 1.0 for j in range(dim)]).view(1, dim)


def random_official_state(cfg: Any4DConfig, source: str = "any4d", seed: int = 0, with_aliases: bool = True) -> dict:
    """Random tensors in the official layout, scaled so activations keep unit order through the
    network (weights ~ N(0, 1/fan_in), norms near 1), the reference sinusoid as in the code."""
    g = torch.Generator().manual_seed(seed)
    state = {}
    for key, shape in official_layout(cfg, source).items():
        if key == "info_sharing.view_pos_table":
            t = sinusoid_row0(shape[1])
        elif (
            key.endswith(("norm1.weight", "norm2.weight", "norm.weight", "norm_layer.weight"))
            or "ls1" in key
            or "ls2" in key
        ):
            t = 1.0 + 0.1 * torch.randn(shape, generator=g)
        elif key.endswith("weight") and len(shape) >= 2:
            transposed = re_transposed(key)  # ConvTranspose2d (in, out, k, k), stride = kernel: fan-in = in
            fan_in = shape[0] if transposed else math.prod(shape[1:])
            t = torch.randn(shape, generator=g) / math.sqrt(fan_in)
        else:
            t = 0.1 * torch.randn(shape, generator=g)
        state[key] = t
    if with_aliases:
        for key in list(state):
            for alias in aliases(key):
                state[alias] = state[key]
    return state


# ------------------------------------------------------------------------------------------------
# Forward


def dinov2_forward(sd, images, patch, heads, offset=0.1):
    """DINOv2 ``x_norm_patchtokens`` from its state dict: images (N, 3, H, W) in [0, 1] -> (N, D, h, w)."""
    x = F.conv2d(
        (images - IMAGENET_MEAN) / IMAGENET_STD,
        sd["patch_embed.proj.weight"],
        sd["patch_embed.proj.bias"],
        stride=patch,
    )
    n, dim, h0, w0 = x.shape
    x = torch.cat((sd["cls_token"].expand(n, -1, -1), x.flatten(2).transpose(1, 2)), dim=1)
    pos = sd["pos_embed"]
    m = int(math.sqrt(pos.shape[1] - 1))
    if (h0, w0) == (m, m):
        x = x + pos
    else:
        patch_pos = (
            F.interpolate(
                pos[:, 1:].reshape(1, m, m, dim).permute(0, 3, 1, 2),
                scale_factor=((h0 + offset) / m, (w0 + offset) / m),
                mode="bicubic",
                antialias=False,
            )
            .permute(0, 2, 3, 1)
            .reshape(1, -1, dim)
        )
        x = x + torch.cat((pos[:, :1], patch_pos), dim=1)
    depth = len({k.split(".")[1] for k in sd if k.startswith("blocks.")})
    for i in range(depth):
        x = _block(x, {k[len(f"blocks.{i}.") :]: t for k, t in sd.items() if k.startswith(f"blocks.{i}.")}, heads)
    x = F.layer_norm(x, (dim,), sd["norm.weight"], sd["norm.bias"], eps=1e-6)
    return x[:, 1:].transpose(1, 2).reshape(n, dim, h0, w0)


def _block(x, p, heads):
    """Pre-norm attention block (LayerScale when the state dict has ls1/ls2), softmax written out."""
    n, length, dim = x.shape
    y = F.layer_norm(x, (dim,), p["norm1.weight"], p["norm1.bias"], eps=1e-6)
    qkv = (y @ p["attn.qkv.weight"].T + p["attn.qkv.bias"]).reshape(n, length, 3, heads, dim // heads)
    q, k, v = qkv.permute(2, 0, 3, 1, 4)
    attn = ((q * (dim // heads) ** -0.5) @ k.transpose(-2, -1)).softmax(dim=-1)
    y = (attn @ v).transpose(1, 2).reshape(n, length, dim) @ p["attn.proj.weight"].T + p["attn.proj.bias"]
    x = x + (p["ls1.gamma"] * y if "ls1.gamma" in p else y)
    y = F.layer_norm(x, (dim,), p["norm2.weight"], p["norm2.bias"], eps=1e-6)
    y = F.gelu(y @ p["mlp.fc1.weight"].T + p["mlp.fc1.bias"]) @ p["mlp.fc2.weight"].T + p["mlp.fc2.bias"]
    return x + (p["ls2.gamma"] * y if "ls2.gamma" in p else y)


def _sub(sd, prefix):
    return {k[len(prefix) :]: t for k, t in sd.items() if k.startswith(prefix)}


def dense_encoder_forward(p, x, patch):
    """DenseRepresentationEncoder: (N, C, H, W) -> (N, D, h, w)."""
    x = F.conv2d(F.pixel_unshuffle(x, patch), p["conv_in.weight"], p["conv_in.bias"], padding=1)
    i = 0
    while f"encoder.{i}.conv1.weight" in p:
        b = f"encoder.{i}."
        skip = F.conv2d(x, p[b + "shortcut.weight"], p[b + "shortcut.bias"]) if b + "shortcut.weight" in p else x
        y = F.conv2d(
            F.gelu(F.conv2d(x, p[b + "conv1.weight"], p[b + "conv1.bias"], padding=1)),
            p[b + "conv2.weight"],
            p[b + "conv2.bias"],
            padding=1,
        )
        x = F.gelu(y + skip)
        i += 1
    x = F.conv2d(x, p[f"encoder.{i}.weight"], p[f"encoder.{i}.bias"])
    d = x.shape[1]
    return F.layer_norm(x.permute(0, 2, 3, 1), (d,), p["norm_layer.weight"], p["norm_layer.bias"], eps=1e-6).permute(
        0, 3, 1, 2
    )


def global_encoder_forward(p, x, n_hidden):
    """GlobalRepresentationEncoder: (N, C) -> (N, D): Linear (GELU Linear)* then LayerNorm."""
    names = global_encoder_linears("", n_hidden)
    for j, name in enumerate(names):
        x = x @ p[name + ".weight"].T + p[name + ".bias"]
        if j < len(names) - 1:
            x = F.gelu(x)
    return F.layer_norm(x, (x.shape[-1],), p["norm_layer.weight"], p["norm_layer.bias"], eps=1e-6)


def _rcu(p, x):
    return x + F.conv2d(
        F.relu(F.conv2d(F.relu(x), p["conv1.weight"], p["conv1.bias"], padding=1)),
        p["conv2.weight"],
        p["conv2.bias"],
        padding=1,
    )


def dpt_forward(feat, reg, inputs, out_hw):
    """DPTFeature + DPTRegressionProcessor: four (N, C_k, h, w) maps -> (N, out, H, W)."""
    layers = []
    for k, x in enumerate(inputs):
        b = f"input_process.{k}."
        x = F.conv2d(x, feat[b + "0.0.weight"], feat[b + "0.0.bias"])
        if k == 0:
            x = F.conv_transpose2d(x, feat[b + "0.1.weight"], feat[b + "0.1.bias"], stride=4)
        elif k == 1:
            x = F.conv_transpose2d(x, feat[b + "0.1.weight"], feat[b + "0.1.bias"], stride=2)
        elif k == 3:
            x = F.conv2d(x, feat[b + "0.1.weight"], feat[b + "0.1.bias"], stride=2, padding=1)
        layers.append(F.conv2d(x, feat[b + "1.weight"], padding=1))

    def refine(k, x, skip=None):
        r = _sub(feat, f"scratch.refinenet{k}.")
        if skip is not None:
            x = x + _rcu(_sub(r, "resConfUnit1."), skip)
        x = _rcu(_sub(r, "resConfUnit2."), x)
        x = F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=True)
        return F.conv2d(x, r["out_conv.weight"], r["out_conv.bias"])

    path = refine(4, layers[3])[:, :, : layers[2].shape[2], : layers[2].shape[3]]
    path = refine(3, path, layers[2])
    path = refine(2, path, layers[1])
    path = refine(1, path, layers[0])
    x = F.conv2d(path, reg["conv1.weight"], reg["conv1.bias"], padding=1)
    x = F.interpolate(x, size=out_hw, mode="bilinear", align_corners=True)
    x = F.relu(F.conv2d(x, reg["conv2.0.weight"], reg["conv2.0.bias"], padding=1))
    return F.conv2d(x, reg["conv2.2.weight"], reg["conv2.2.bias"])


def pose_forward(p, x):
    """PoseHead + CamTranslationPlusQuatsAdaptor: (N, C, h, w) -> trans (N, 3), unit quats (N, 4)."""
    x = F.conv2d(x, p["proj.weight"], p["proj.bias"])
    i = 0
    while f"res_conv.{i}.res_conv1.weight" in p:
        y = x
        for j in (1, 2, 3):
            y = F.relu(F.conv2d(y, p[f"res_conv.{i}.res_conv{j}.weight"], p[f"res_conv.{i}.res_conv{j}.bias"]))
        x = x + y
        i += 1
    x = x.mean(dim=(2, 3))
    x = F.relu(x @ p["more_mlps.0.weight"].T + p["more_mlps.0.bias"])
    x = F.relu(x @ p["more_mlps.2.weight"].T + p["more_mlps.2.bias"])
    t = x @ p["fc_t.weight"].T + p["fc_t.bias"]
    q = x @ p["fc_rot.weight"].T + p["fc_rot.bias"]
    return t, q / q.norm(dim=-1, keepdim=True).clip(min=1e-8)


def scale_forward(p, token):
    """MLPHead + ScaleAdaptor (exp, clipped below at 1e-8): (B, C) -> (B, 1)."""
    x = token @ p["proj.weight"].T + p["proj.bias"]
    i = 0
    while f"mlp.{i}.0.weight" in p:
        x = F.relu(x @ p[f"mlp.{i}.0.weight"].T + p[f"mlp.{i}.0.bias"])
        i += 1
    return torch.exp(x @ p["output_proj.weight"].T + p["output_proj.bias"]).clip(min=1e-8)


def quat_to_rotmat(q):
    """(x, y, z, w) -> rotation matrix, the formula of any4d/utils/geometry.py."""
    q = q / q.norm(dim=-1, keepdim=True)
    x, y, z, w = q.unbind(-1)
    return torch.stack(
        [
            1 - 2 * (y * y + z * z),
            2 * (x * y - w * z),
            2 * (x * z + w * y),
            2 * (x * y + w * z),
            1 - 2 * (x * x + z * z),
            2 * (y * z - w * x),
            2 * (x * z - w * y),
            2 * (y * z + w * x),
            1 - 2 * (x * x + y * y),
        ],
        -1,
    ).reshape(*q.shape[:-1], 3, 3)


def official_forward(sd: dict, cfg: Any4DConfig, inputs: dict) -> dict:
    """The official forward pass (eval, every input given where its mask says so) on ``inputs``:

    images (B, V, 3, H, W) in [0, 1]; optional ray_dirs (B, V, 3, H, W), depth_along_ray
    (B, V, 1, H, W), cam_quats (B, V, 4) / cam_trans (B, V, 3) relative to view 0, radial_scene_flow
    (B, V, 3, H, W), each with a mask (B, V) under ``mask_<name>`` (the pose has one mask,
    ``mask_cam``); is_metric (B, V); pts3d_cam_0 (B, 3, H, W) and valid_mask_0 (B, H, W), view 0's
    points (needed with Doppler).

    Returns the official outputs, channel-first: ray_directions, depth_along_ray, conf,
    non_ambiguous_mask_logits, scene_flow, pts3d (B, V, C, H, W); cam_trans, cam_quats (B, V, .);
    metric_scaling_factor (B, 1). Depth, flow, points and translations are multiplied by the scale.
    """
    enc, cond, trf = cfg.encoder, cfg.conditioning, cfg.transformer
    images = inputs["images"]
    b, v, _, H, W = images.shape
    patch, heads = enc.patch_size, enc.num_heads
    n_mlp = len(cond.mlp_dims)
    feats = dinov2_forward(_sub(sd, "encoder.model."), images.flatten(0, 1), patch, heads)
    D, h, w = feats.shape[1:]
    x = feats.view(b, v, D, h, w)
    metric = inputs.get("is_metric", torch.zeros(b, v, dtype=torch.bool))

    def dense(prefix, data):
        return dense_encoder_forward(_sub(sd, prefix), data.flatten(0, 1), patch).view(b, v, D, h, w)

    def glob(prefix, data):
        return global_encoder_forward(_sub(sd, prefix), data.reshape(b * v, -1), n_mlp).view(b, v, D)

    def m5(mask):
        return mask.float()[:, :, None, None, None]

    if "ray_dirs" in inputs:
        mask = inputs["mask_ray_dirs"]
        rays = inputs["ray_dirs"] * m5(mask)
        x = x + dense("ray_dirs_encoder.", rays) * m5(mask)
    if "depth_along_ray" in inputs:
        mask = inputs["mask_depth_along_ray"]
        depth = inputs["depth_along_ray"] * m5(mask)
        valid = depth > 0
        factor = ((depth * valid).sum(dim=(2, 3, 4)) / (valid.sum(dim=(2, 3, 4)) + 1e-8)).clip(min=1e-8)  # (B, V)
        depth = depth / factor[..., None, None, None]
        depth = depth / depth.abs().clip(min=1e-8) * torch.log1p(depth.abs())  # apply_log_to_norm
        x = x + dense("depth_encoder.", depth) * m5(mask)
        scale = glob("depth_scale_encoder.", torch.log(factor + 1e-8)[..., None])
        x = x + (scale * (mask & metric).float()[..., None])[..., None, None]
    if "cam_quats" in inputs:
        mask = inputs["mask_cam"]
        identity = torch.tensor([0.0, 0.0, 0.0, 1.0])
        quats = torch.where(mask[..., None], inputs["cam_quats"], identity)
        trans = torch.where(mask[..., None], inputs["cam_trans"], torch.zeros(3))
        dis = trans.norm(dim=-1)
        factor = (dis.sum(dim=1) / ((dis > 0).sum(dim=1) + 1e-8)).clip(min=1e-8)  # (B,)
        rot = glob("cam_rot_encoder.", quats) * mask.float()[..., None]
        tr = glob("cam_trans_encoder.", trans / factor[:, None, None]) * mask.float()[..., None]
        sc = glob("cam_trans_scale_encoder.", torch.log(factor + 1e-8)[:, None].repeat(1, v)[..., None])
        sc = sc * (mask & metric).float()[..., None]
        x = x + (rot + tr + sc)[..., None, None]
    if "radial_scene_flow" in inputs and "scene_flow_encoder.conv_in.weight" in sd:  # (MapAnything has no such path)
        mask = inputs["mask_radial_scene_flow"]
        pts, valid0 = inputs["pts3d_cam_0"], inputs["valid_mask_0"]
        dis = pts.norm(dim=1) * valid0
        norm_factor = (dis.sum(dim=(1, 2)) / (valid0.sum(dim=(1, 2)) + 1e-8)).clip(min=1e-8)  # avg_dis
        flow = inputs["radial_scene_flow"] * m5(mask) / (norm_factor[:, None, None, None, None] + 1e-8)
        x = x + dense("scene_flow_encoder.", flow) * m5(mask)
    x = F.layer_norm(
        x.permute(0, 1, 3, 4, 2), (D,), sd["fusion_norm_layer.weight"], sd["fusion_norm_layer.bias"], eps=1e-6
    )
    fused = x.permute(0, 1, 4, 2, 3)  # (B, V, D, h, w)

    # alternating-attention transformer with the scale token appended
    info = _sub(sd, "info_sharing.")
    d = info["proj_embed.weight"].shape[0]
    n = h * w
    tokens = torch.cat((fused.permute(0, 1, 3, 4, 2).reshape(b, v * n, D), sd["scale_token"].expand(b, 1, D)), dim=1)
    tokens = tokens @ info["proj_embed.weight"].T + info["proj_embed.bias"]
    tokens = torch.cat((tokens[:, :n] + info["view_pos_table"][0], tokens[:, n:]), dim=1)
    taken = []
    for i in range(trf.depth):
        p = _sub(info, f"self_attention_blocks.{i}.")
        if i % 2 == 0:
            tokens = _block(tokens, p, trf.num_heads)
        else:
            views = _block(tokens[:, : v * n].reshape(b * v, n, d), p, trf.num_heads).reshape(b, v * n, d)
            tokens = torch.cat((views, tokens[:, v * n :]), dim=1)
        if i in trf.intermediate_layers or i == trf.depth - 1:
            taken.append(F.layer_norm(tokens, (d,), info["norm.weight"], info["norm.bias"], eps=1e-6))
    maps = [t[:, : v * n].reshape(b, v, h, w, d).permute(0, 1, 4, 2, 3).reshape(b * v, d, h, w) for t in taken]
    scale_token = taken[-1][:, v * n]

    dpt_in = [fused.reshape(b * v, D, h, w), *maps]
    geo = dpt_forward(_sub(sd, "dpt_feature_head."), _sub(sd, "dpt_regressor_head."), dpt_in, (H, W)).view(
        b, v, 6, H, W
    )
    rays = geo[:, :, :3] / geo[:, :, :3].norm(dim=2, keepdim=True).clip(min=1e-8)
    depth = torch.exp(geo[:, :, 3:4])
    conf = 1 + torch.exp(geo[:, :, 4:5])
    logits = geo[:, :, 5:6]
    trans, quats = pose_forward(_sub(sd, "pose_head."), maps[-1])
    trans, quats = trans.view(b, v, 3), quats.view(b, v, 4)
    s = scale_forward(_sub(sd, "scale_head."), scale_token)  # (B, 1)
    out = {}
    if any(k.startswith("scene_flow_dpt_feature_head.") for k in sd):
        flow = dpt_forward(
            _sub(sd, "scene_flow_dpt_feature_head."), _sub(sd, "scene_flow_dpt_regressor_head."), dpt_in, (H, W)
        )
        out["scene_flow"] = flow.view(b, v, 3, H, W) * s.view(b, 1, 1, 1, 1)
    R = quat_to_rotmat(quats)
    pts = torch.einsum("bvij,bvjhw->bvihw", R, rays * depth) + trans[..., None, None]
    sc5 = s.view(b, 1, 1, 1, 1)
    out.update(
        {
            "ray_directions": rays,
            "depth_along_ray": depth * sc5,
            "conf": conf,
            "non_ambiguous_mask_logits": logits,
            "pts3d": pts * sc5,
            "cam_trans": trans * s.view(b, 1, 1),
            "cam_quats": quats,
            "metric_scaling_factor": s,
        }
    )
    return out
