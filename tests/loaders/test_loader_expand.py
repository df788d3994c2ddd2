"""The device half of the loader (loaders.expand) against independent references: crop + resize of the
source planes (numpy nearest pick, OpenCV bilinear / area), the shared-memory arena, the flow tables of
loaders.flow against the full-frame rules of datagen.geometry, conditioning dropout and sparse depth
through the real sample path, and the image / colour-jitter step."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
from loader_testlib import fill
from test_loader_sample import ALL_COND, expanded, moving_clip

from datagen import geometry
from datagen.format import MASK_DYNAMIC, MASK_IMAGE_INVALID, MASK_VALID
from loaders.augment import draw_jitter
from loaders.batch import COVERAGE_CODES, SOURCE_PLANES, BatchBuffers, from_arena, to_arena
from loaders.config import AugmentConfig
from loaders.crop import CropBox, resize_nearest
from loaders.expand import expand_batch, resample_views
from loaders.flow import pack_reference, pack_views

LUMA = np.array([0.299, 0.587, 0.114])


# ------------------------------------------------------------------------------------------------
# helpers


def packed_planes(boxes, rgb_area, planes):
    """A minimal packed dict for resample_views: boxes[b][v] CropBox (all of one output size), rgb_area
    (B, V) bools, planes {name: list of B * V numpy arrays or None}."""
    B, V = len(boxes), len(boxes[0])
    H, W = boxes[0][0].height, boxes[0][0].width
    p = {
        "shape": (B, V, H, W),
        "crop": torch.tensor([[(bx.x0, bx.y0, bx.cw, bx.ch) for bx in row] for row in boxes], dtype=torch.int64),
        "rgb_area": torch.tensor(rgb_area, dtype=torch.bool),
    }
    for k in SOURCE_PLANES:
        p[k] = [
            None if a is None else torch.from_numpy(np.ascontiguousarray(a)) for a in planes.get(k, [None] * (B * V))
        ]
    return p


def draw_box(rng, W0, H0, W, H, mode):
    if mode == "identity":
        cw, ch = W, H
    elif mode == "up":
        cw = int(rng.integers(max(1, min(W, W0) // 4), min(W - 1, W0) + 1))
        ch = int(rng.integers(max(1, min(H, H0) // 4), min(H - 1, H0) + 1))
    elif mode == "down":
        cw, ch = int(rng.integers(W + 1, W0 + 1)), int(rng.integers(H + 1, H0 + 1))
    else:  # any box: independent aspect, possibly up in one axis and down in the other
        cw, ch = int(rng.integers(1, W0 + 1)), int(rng.integers(1, H0 + 1))
    x0, y0 = int(rng.integers(0, W0 - cw + 1)), int(rng.integers(0, H0 - ch + 1))
    return CropBox(x0, y0, cw, ch, W, H)


def bits(a: np.ndarray) -> np.ndarray:
    """Float32 arrays as their bit patterns (NaN payloads and signed zeros compared exactly)."""
    return np.ascontiguousarray(a, dtype=np.float32).view(np.uint32)


def smooth_rgb(H0, W0, phase=0.0):
    yy, xx = np.mgrid[0:H0, 0:W0].astype(np.float64)
    return (
        np.stack(
            [
                128 + 100 * np.sin(xx / 5 + yy / 7 + phase),
                128 + 100 * np.cos(xx / 4 - phase),
                128 + 90 * np.sin(yy / 3 + 2 * phase),
            ],
            -1,
        )
        .round()
        .astype(np.uint8)
    )


def one_view_packed(rgb: np.ndarray, jitter=None) -> dict:
    """A packed batch of one view with an identity crop (hand-filled buffer, nothing else set)."""
    H, W = rgb.shape[:2]
    buf = BatchBuffers(1, 1, H, W)
    buf["crop"][0, 0] = (0, 0, W, H)
    buf["K_pix"][0, 0] = geometry.make_K(20.0, 20.0, W / 2, H / 2)
    buf["ref_from_view"][0, 0] = np.eye(4)
    if jitter is not None:
        buf["jitter"][0, 0] = jitter
        buf["jitter_on"][0, 0] = True
    buf.set_plane("src_rgb", 0, 0, rgb)
    buf.set_plane("src_mask", 0, 0, np.full((H, W), MASK_VALID, np.uint8))
    buf.ragged[0] = {
        "inst_ids": np.zeros(0, np.int32),
        "motion": np.zeros((1, 2, 3, 4), np.float32),
        "motion_valid": np.array([[False, True]]),
        "track_pix": np.zeros((1, 0), np.int32),
        "track_flow": np.zeros((1, 0, 3), np.float32),
    }
    return buf.to_torch()


def interp_reference(rgb: np.ndarray, box: CropBox) -> np.ndarray:
    """(H, W, 3) float32 in 0..255: pixel-centre bilinear (anti-aliased when shrinking both axes) of the crop."""
    crop = torch.from_numpy(np.ascontiguousarray(rgb[box.y0 : box.y0 + box.ch, box.x0 : box.x0 + box.cw]))
    t = crop.permute(2, 0, 1)[None].float()
    if (box.cw, box.ch) != (box.width, box.height):
        t = torch.nn.functional.interpolate(
            t, size=(box.height, box.width), mode="bilinear", align_corners=False, antialias=box.sx < 1 and box.sy < 1
        )
    return t[0].permute(1, 2, 0).numpy()


# ------------------------------------------------------------------------------------------------
# 1. nearest planes


@pytest.mark.parametrize(
    "src, out, modes, seed",
    [
        ((64, 48), (56, 42), ("down", "identity", "any"), 0),
        ((20, 15), (56, 42), ("up", "up", "any"), 1),
        ((53, 37), (28, 28), ("down", "identity", "up"), 2),
        ((160, 120), (42, 56), ("any", "down", "identity"), 3),
        ((56, 42), (56, 42), ("identity", "any", "up"), 4),
    ],
)
def test_nearest_planes_are_bit_identical_to_resize_nearest(src, out, modes, seed):
    rng = np.random.default_rng(seed)
    (W0, H0), (W, H) = src, out
    B, V = 2, len(modes)
    boxes = [[draw_box(rng, W0, H0, W, H, m) for m in modes] for _ in range(B)]
    planes = {k: [] for k in SOURCE_PLANES}
    for i in range(B * V):
        b, v = divmod(i, V)
        planes["src_rgb"].append(rng.integers(0, 256, (H0, W0, 3), dtype=np.uint8))
        planes["src_mask"].append(rng.integers(0, 256, (H0, W0), dtype=np.uint8))
        depth = rng.uniform(0.5, 9.0, (H0, W0)).astype(np.float32)
        depth[rng.random((H0, W0)) < 0.2] = 0.0
        planes["src_depth_z"].append(None if (b, v) == (1, 1) else depth)  # one view without depth
        dop = rng.normal(0, 3, (H0, W0)).astype(np.float32)
        dop[rng.random((H0, W0)) < 0.2] = np.nan
        dop[rng.random((H0, W0)) < 0.1] = 0.0
        dop[0, 0] = -0.0
        planes["src_doppler_vr"].append(dop if v != 2 else None)  # a view that drops Doppler
        if v == 0:
            ids = rng.choice(np.array([0, 1, 7, 32767, 32768, 40000, 65534, 65535], np.uint16), (H0, W0))
            planes["src_inst"].append(ids.view(np.int16))  # inst.png's uint16 stored bit for bit
        else:
            planes["src_inst"].append(None)
    p = packed_planes(boxes, [[False] * V] * B, planes)
    r = resample_views(p, torch.device("cpu"))
    assert r["mask"].dtype == torch.uint8 and r["depth_z"].dtype == torch.float32 and r["ref_inst"].dtype == torch.int64
    assert r["ref_inst"].shape == (B, H, W)
    for i in range(B * V):
        b, v = divmod(i, V)
        box = boxes[b][v]
        np.testing.assert_array_equal(r["mask"][b, v].numpy(), resize_nearest(planes["src_mask"][i], box))
        for name, key in (("src_depth_z", "depth_z"), ("src_doppler_vr", "doppler_vr")):
            src_plane = planes[name][i]
            want = np.zeros((H, W), np.float32) if src_plane is None else resize_nearest(src_plane, box)
            np.testing.assert_array_equal(bits(r[key][b, v].numpy()), bits(want), err_msg=f"{key} view {(b, v)} {box}")
        if v == 0:
            want = resize_nearest(planes["src_inst"][i].view(np.uint16), box).astype(np.int64)
            np.testing.assert_array_equal(r["ref_inst"][b].numpy(), want)
            assert want.max() > 32767, "the test needs ids above int16's range"
    # the boxes really cover what the parametrisation claims
    for row in boxes:
        for m, box in zip(modes, row):
            if m == "identity":
                assert (box.cw, box.ch) == (W, H)
            elif m == "up":
                assert box.sx > 1 and box.sy > 1
            elif m == "down":
                assert box.sx < 1 and box.sy < 1


def test_nearest_pick_matches_exact_rationals_on_ties():
    """Cases where an output centre falls exactly on a source boundary (cw / W = 2/3, 3/2...): the pick of
    resample_views equals round-half-up of (u' + 0.5) cw / W - 0.5 written with fractions."""
    from fractions import Fraction

    for cw, W in [(2, 3), (3, 2), (4, 6), (6, 4), (5, 5), (1, 7), (7, 1), (14, 28)]:
        box = CropBox(3, 1, cw, cw, W, W)
        code = np.arange(20 * 20, dtype=np.float32).reshape(20, 20)
        p = packed_planes(
            [[box]],
            [[False]],
            {
                "src_rgb": [np.zeros((20, 20, 3), np.uint8)],
                "src_depth_z": [code],
                "src_mask": [None],
                "src_doppler_vr": [None],
                "src_inst": [None],
            },
        )
        got = resample_views(p, torch.device("cpu"))["depth_z"][0, 0].numpy()
        pick = [box.x0 + int(Fraction(2 * u + 1, 2) * cw // W) for u in range(W)]
        want = code[np.array(pick)[:, None] - box.x0 + box.y0, np.array(pick)[None, :]]
        np.testing.assert_array_equal(got, want, err_msg=f"cw={cw} W={W}")


# ------------------------------------------------------------------------------------------------
# 2. RGB


def _rgb_of(box, img, area):
    p = packed_planes(
        [[box]],
        [[area]],
        {"src_rgb": [img], "src_mask": [None], "src_depth_z": [None], "src_doppler_vr": [None], "src_inst": [None]},
    )
    return resample_views(p, torch.device("cpu"))["rgb"][0, 0].permute(1, 2, 0).numpy()


@pytest.mark.parametrize(
    "src, box",
    [((40, 30), (3, 2, 20, 15, 56, 42)), ((64, 48), (10, 7, 17, 29, 28, 56)), ((53, 37), (0, 0, 53, 37, 56, 42))],
)
def test_rgb_upscale_matches_cv2_linear(src, box):
    rng = np.random.default_rng(sum(box))
    W0, H0 = src
    box = CropBox(*box)
    assert box.sx > 1 and box.sy > 1
    for img in (rng.integers(0, 256, (H0, W0, 3), dtype=np.uint8), smooth_rgb(H0, W0)):
        got = _rgb_of(box, img, False)
        crop = np.ascontiguousarray(img[box.y0 : box.y0 + box.ch, box.x0 : box.x0 + box.cw])
        want = cv2.resize(crop, (box.width, box.height), interpolation=cv2.INTER_LINEAR).astype(np.float32)
        err = np.abs(got - want)
        assert err.max() <= 1.0, f"max |torch - cv2 INTER_LINEAR| = {err.max()}"  # measured 0.73..0.76


def test_rgb_identity_crop_is_exact():
    rng = np.random.default_rng(7)
    img = rng.integers(0, 256, (50, 70, 3), dtype=np.uint8)
    for area in (False, True):
        box = CropBox(9, 5, 56, 42, 56, 42)
        got = _rgb_of(box, img, area)
        assert got.dtype == np.float32
        np.testing.assert_array_equal(got, img[5:47, 9:65].astype(np.float32))


@pytest.mark.parametrize("src, out", [((64, 48), (32, 24)), ((60, 44), (28, 21)), ((117, 87), (56, 42))])
def test_rgb_downscale_antialiased_close_to_cv2_area(src, out):
    """Anti-aliased bilinear (a triangle filter) is not a box filter, so it is compared with INTER_AREA on a
    smooth image (measured: mean 0.87-1.32, max 4.9-7.0 levels); on a one-pixel checkerboard the anti-aliased
    result stays grey, while plain bilinear aliases (measured max deviation 2.6 vs 116-121 levels)."""
    W0, H0 = src
    W, H = out
    box = CropBox(0, 0, W0, H0, W, H)
    assert 1.9 <= 1 / box.sx <= 2.2 and 1.9 <= 1 / box.sy <= 2.2
    img = smooth_rgb(H0, W0, 0.3)
    got = _rgb_of(box, img, True)
    want = cv2.resize(img, (W, H), interpolation=cv2.INTER_AREA).astype(np.float32)
    err = np.abs(got - want)
    assert err.mean() < 2.0 and err.max() < 16.0, (err.mean(), err.max())
    yy, xx = np.mgrid[0:H0, 0:W0]
    cb = np.repeat((((xx + yy) % 2) * 255).astype(np.uint8)[..., None], 3, -1)
    assert np.abs(_rgb_of(box, cb, True) - 127.5).max() < 8.0
    if (W0, H0) != (2 * W, 2 * H):  # at exactly 2x plain bilinear averages 2 x 2 blocks too
        assert np.abs(_rgb_of(box, cb, False) - 127.5).max() > 50.0


# ------------------------------------------------------------------------------------------------
# 3. the shared-memory arena


def test_arena_round_trip_and_expand_equality(data_root):
    clip = moving_clip(data_root)
    cond = {**ALL_COND, "sparse_depth_probability": 1.0}
    aug = {"probability": 1.0, "per_view": True}
    buf, _ = fill(data_root, clip, [1, 0, 3], (56, 42), 11, conditioning=cond, augment=aug)
    buf2 = BatchBuffers(2, 3, 42, 56)
    fill(data_root, clip, [1, 0, 3], (56, 42), 11, buf=buf2, b=0, conditioning=cond, augment=aug)
    fill(data_root, clip, [2, 3, 1], (56, 42), 12, buf=buf2, b=1, conditioning=cond, augment=aug)
    packed = buf2.to_torch()
    arena_form = to_arena(packed)
    arena = arena_form["arena"]
    assert arena.dtype == torch.uint8 and arena.dim() == 1 and arena.is_shared()
    assert not any(k in arena_form for k in SOURCE_PLANES)
    restored = from_arena(arena_form)
    lo, hi = arena.data_ptr(), arena.data_ptr() + arena.numel()
    spans = []
    n_planes = 0
    for k in SOURCE_PLANES:
        assert len(restored[k]) == len(packed[k]) == 6
        for i, (orig, back) in enumerate(zip(packed[k], restored[k])):
            if orig is None:
                assert back is None, (k, i)
                continue
            n_planes += 1
            assert back.dtype == orig.dtype and back.shape == orig.shape, (k, i)
            # torch.equal, with NaN (unknown Doppler) equal to itself: the bytes
            assert back.numpy().tobytes() == orig.numpy().tobytes(), (k, i)
            assert torch.equal(
                back.nan_to_num(7.0) if back.is_floating_point() else back,
                orig.nan_to_num(7.0) if orig.is_floating_point() else orig,
            ), (k, i)
            nbytes = back.numel() * back.element_size()
            assert back.untyped_storage().data_ptr() == arena.untyped_storage().data_ptr()
            assert lo <= back.data_ptr() and back.data_ptr() + nbytes <= hi, (k, i)
            assert back.data_ptr() != orig.data_ptr()
            spans.append((back.data_ptr(), back.data_ptr() + nbytes))
    spans.sort()
    assert all(a[1] <= b[0] for a, b in zip(spans, spans[1:])), "planes overlap in the arena"
    # rgb + mask + depth + doppler for all 6 views, inst for the two references
    assert n_planes == 6 * 4 + 2 and restored["src_inst"][0] is not None and restored["src_inst"][3] is not None
    a = expand_batch(packed)
    b = expand_batch(arena_form)
    assert set(a) == set(b)
    for k in a:
        if torch.is_tensor(a[k]):
            assert a[k].dtype == b[k].dtype and a[k].shape == b[k].shape, k
            assert a[k].numpy().tobytes() == b[k].numpy().tobytes(), k
        else:
            assert a[k] == b[k], k
    # the batch buffer of sample 0 alone gives the same sample 0
    one = expand_batch(buf.to_torch())
    for k in one:
        if torch.is_tensor(one[k]) and k not in ("gt_scene_flow", "gt_flow_valid"):  # ragged padding may differ
            assert torch.equal(one[k][0], a[k][0]), k


# ------------------------------------------------------------------------------------------------
# 4. flow tables vs the full-frame rules


def _random_rigid(rng, scale=0.5):
    q = rng.normal(size=4)
    T = np.eye(4)
    T[:3, :3] = geometry.quat_to_rotmat(q / np.linalg.norm(q))
    T[:3, 3] = rng.normal(0, scale, 3)
    return T


def _small_rotation_pose(rng, base):
    """base composed with a small random motion (so flows stay of the order of 0.1-1 m)."""
    q = np.array([*rng.normal(0, 0.15, 3), 1.0])
    D = np.eye(4)
    D[:3, :3] = geometry.quat_to_rotmat(q / np.linalg.norm(q))
    D[:3, 3] = rng.normal(0, 0.3, 3)
    return base @ D


def _flow_case(seed, kind, with_inst=True):
    rng = np.random.default_rng(seed)
    H, W, V = 12, 16, 3
    K = geometry.make_K(14.0, 15.0, 7.3, 5.6)
    K[0, 1] = 0.3  # some skew
    depth = rng.uniform(1.0, 4.0, (H, W)).astype(np.float32)
    mask = np.where(rng.random((H, W)) < 0.8, MASK_VALID, 0)
    mask |= np.where(rng.random((H, W)) < 0.15, MASK_IMAGE_INVALID, 0)
    mask |= np.where(rng.random((H, W)) < 0.3, MASK_DYNAMIC, 0)
    mask = mask.astype(np.uint8)
    depth[(mask & MASK_VALID) == 0] *= rng.random(((mask & MASK_VALID) == 0).sum()) < 0.5  # some 0 where invalid
    inst = rng.integers(0, 6, (H, W)).astype(np.uint16)
    inst[rng.random((H, W)) < 0.1] = 40000  # an id above int16's range, with poses at all times
    world_from_ref = _random_rigid(rng, 1.0)
    ref_from_world = geometry.invert_rigid(world_from_ref)
    base = {k: _random_rigid(rng) for k in (1, 2, 3, 4, 5, 7, 40000)}
    poses = [
        {k: _small_rotation_pose(rng, base[k]) for k in (1, 2, 3, 5, 7, 40000)},  # ref time: 4 lacks a pose
        {k: _small_rotation_pose(rng, base[k]) for k in (1, 2, 4, 5, 7, 40000)},  # view 1: 3 lacks a pose
        {k: _small_rotation_pose(rng, base[k]) for k in (1, 2, 3, 4, 5, 40000)},
    ]  # view 2: all of the image
    N = 60
    uv = (np.round(np.stack([rng.uniform(-1.0, W, N), rng.uniform(-1.0, H, N)], -1) * 8) / 8).astype(np.float32)
    uv[:6] = uv[6:12] + np.float32(0.125)  # some collisions on one pixel
    xyz0 = rng.uniform(-3, 3, (N, 3)).astype(np.float32)
    visible = rng.random(N) < 0.85
    valids = [rng.random(N) < 0.85 for _ in range(V)]
    xyz = [xyz0] + [(xyz0 + rng.normal(0, 0.3, (N, 3))).astype(np.float32) for _ in range(V - 1)]
    tracks = [
        {"uv": uv, "xyz": xyz[v], "visible": visible if v == 0 else rng.random(N) < 0.5, "valid": valids[v]}
        for v in range(V)
    ]

    box = CropBox(0, 0, W, H, W, H)
    ref = pack_reference(kind, box, with_inst, poses[0], ref_from_world, tracks[0])
    ragged = pack_views(ref, poses, tracks)
    buf = BatchBuffers(1, V, H, W)
    for v in range(V):
        buf["crop"][0, v] = (0, 0, W, H)
        buf["K_pix"][0, v] = K
        buf["ref_from_view"][0, v] = np.eye(4)
        buf.set_plane("src_rgb", 0, v, np.zeros((H, W, 3), np.uint8))
        buf.set_plane("src_mask", 0, v, mask)
        buf.set_plane("src_depth_z", 0, v, depth)
    if with_inst:
        buf.set_plane("src_inst", 0, 0, inst.view(np.int16))
    buf["scene_flow_coverage"][0] = COVERAGE_CODES[kind]
    buf.ragged[0] = ragged
    got = expand_batch(buf.to_torch())

    # the full-frame reference, in the reference camera frame
    valid = (mask & (MASK_VALID | MASK_IMAGE_INVALID)) == MASK_VALID
    v_, u_ = np.mgrid[0:H, 0:W].astype(np.float64)
    X = np.stack([u_, v_, np.ones_like(u_)], -1) @ np.linalg.inv(K).T * depth.astype(np.float64)[..., None]
    in_ref = [{k: ref_from_world @ P for k, P in ps.items()} for ps in poses]
    image_ok = (mask & MASK_IMAGE_INVALID) == 0
    want = []
    for v in range(V):
        if kind == "absent":
            want.append((np.zeros((H, W, 3)), np.zeros((H, W), bool), np.zeros((H, W), bool), np.zeros((H, W), bool)))
            continue
        if kind == "static_zero":
            want.append((np.zeros((H, W, 3)), valid.copy(), valid.copy(), np.zeros((H, W), bool)))
            continue
        if with_inst:
            rf, rv = geometry.rigid_scene_flow(X, inst.astype(np.int64), valid, in_ref[0], in_ref[v])
        else:
            rf, rv = np.zeros((H, W, 3)), np.zeros((H, W), bool)
        usable = tracks[0]["visible"] & tracks[0]["valid"] & tracks[v]["valid"]
        tf, tv, _ = geometry.track_scene_flow(
            uv,
            geometry.transform_points(ref_from_world, xyz[0]),
            geometry.transform_points(ref_from_world, xyz[v]),
            usable,
            H,
            W,
        )
        splat = tv & ~rv & image_ok
        flow = np.where(rv[..., None], rf, np.where(splat[..., None], tf, 0.0))
        want.append((flow, rv | splat, rv, splat))
    return got, want, dict(inst=inst, valid=valid, image_ok=image_ok, H=H, W=W)


@pytest.mark.parametrize(
    "kind, with_inst", [("dense", True), ("sparse", True), ("dense", False), ("static_zero", True), ("absent", True)]
)
@pytest.mark.parametrize("seed", [0, 1])
def test_flow_tables_equal_full_frame_rules(seed, kind, with_inst):
    got, want, c = _flow_case(seed, kind, with_inst)
    flow = got["gt_scene_flow"][0].numpy().transpose(0, 2, 3, 1)  # (V, H, W, 3)
    fvalid = got["gt_flow_valid"][0].numpy()
    inst = c["inst"]
    for v, (wflow, wvalid, rigid, splat) in enumerate(want):
        np.testing.assert_array_equal(fvalid[v], wvalid, err_msg=f"{kind} view {v}: flow_valid")
        np.testing.assert_allclose(flow[v], wflow, rtol=0, atol=1e-5, err_msg=f"{kind} view {v}: flow")
        assert np.all(flow[v][~fvalid[v]] == 0)
        if v == 0:
            assert np.all(flow[0] == 0), "the reference view's flow is exactly 0"
        if kind in ("dense", "sparse"):
            # no rigid flow for an id without a pose at the reference time (4), or at view 1's time (3)
            missing = (inst == 4) | ((inst == 3) & (v == 1))
            assert not rigid[missing].any()
            assert np.all(fvalid[v][missing] <= splat[missing]), "only tracks may fill ids without poses"
            assert not fvalid[v][~c["valid"] & ~splat].any()
    if kind in ("dense", "sparse") and with_inst:  # the case exercises every rule
        _, _, rigid1, splat1 = want[1]
        assert rigid1[(inst > 0) & (inst != 3) & (inst != 4)].sum() > 10
        assert np.abs(want[1][0][rigid1 & (inst > 0)]).max() > 0.05, "the test needs real motion"
        assert splat1.sum() > 3 and (splat1 & (inst == 4)).any() | (splat1 & (inst == 3)).any()
        assert want[0][2][inst == 3].any(), "at the reference time id 3 is static (flow 0, valid)"
        assert rigid1[inst == 40000].sum() > 3
    if kind == "static_zero":
        np.testing.assert_array_equal(fvalid, np.broadcast_to(c["valid"], fvalid.shape))
        assert np.all(flow == 0) and c["valid"].any()
    if kind == "absent":
        assert not fvalid.any() and np.all(flow == 0)
    if kind == "dense" and not with_inst:
        assert fvalid[1:].any() and all((fvalid[v] == want[v][3]).all() for v in range(3))


# ------------------------------------------------------------------------------------------------
# 5. conditioning through the real sample path

MIXED = {
    "any_probability": 1.0,
    "keep_ray_dirs": 0.8,
    "keep_depth_along_ray": 0.8,
    "keep_cam_quats": 0.8,
    "keep_cam_trans": 0.8,
    "keep_doppler": 0.8,
    "view_dropout": 0.5,
    "sparse_depth_probability": 0.0,
}


def test_conditioning_dropout_zero_or_target(data_root):
    clip = moving_clip(data_root)
    seen = np.zeros((5, 2), int)  # per modality: (dropped, kept) views
    for seed in range(6):
        frames = [[1, 0, 3], [0, 2, 3], [3, 1, 2]][seed % 3]
        buf, info = fill(data_root, clip, frames, (56, 42), seed, conditioning=MIXED, augment={"probability": 0.0})
        a = expanded(buf)
        for v in range(3):
            pairs = [
                ("ray_dirs", "cond_ray_dirs", "gt_ray_dirs"),
                ("depth_along_ray", "cond_depth_along_ray", "gt_depth_along_ray"),
                ("cam_quats", "cond_cam_quats", "gt_cam_quats"),
                ("cam_trans", "cond_cam_trans", "gt_cam_trans"),
                ("doppler", "cond_doppler", None),
            ]
            for m, (name, cond, gt) in enumerate(pairs):
                has = bool(a[f"has_{name}"][0, v])
                seen[m, int(has)] += 1
                if not has:
                    assert np.all(a[cond][0, v] == 0), (seed, v, name)
                    assert not np.signbit(a[cond][0, v]).any(), (seed, v, name)
                elif gt is not None:
                    np.testing.assert_array_equal(a[cond][0, v], a[gt][0, v], err_msg=f"{seed} {v} {name}")
                else:
                    box, K = info[v]
                    dop = resize_nearest(clip.frame(frames[v], ["doppler"])["doppler"], box)
                    rays = geometry.ray_directions(K, 42, 56)
                    want = np.nan_to_num(rays * dop[..., None], nan=0.0)
                    np.testing.assert_allclose(a[cond][0, v].transpose(1, 2, 0), want, atol=1e-6)
            assert a["gt_depth_along_ray"][0, v].any() and np.abs(a["gt_cam_trans"][0, 1:]).max() > 0
    assert (seen > 0).all(), f"seeds must mix kept and dropped views: {seen.tolist()}"


def test_sparse_depth_keeps_the_configured_fraction(data_root):
    clip = moving_clip(data_root)
    cond = {**ALL_COND, "sparse_depth_probability": 1.0, "sparse_depth_removal": [0.6, 0.6]}
    kept_total = n_total = 0
    for seed, frames in ((0, [1, 0, 3]), (1, [2, 3, 0])):
        buf, _ = fill(data_root, clip, frames, (56, 42), seed, conditioning=cond, augment={"probability": 0.0})
        assert buf["sparse_removal"][0] == np.float32(0.6)
        a = expanded(buf)
        assert a["has_depth_along_ray"][0].all()
        cond_d, gt_d = a["cond_depth_along_ray"][0, :, 0], a["gt_depth_along_ray"][0, :, 0]
        ok = a["gt_valid"][0] & (gt_d > 0)
        keep = cond_d > 0
        assert not keep[~ok].any()
        np.testing.assert_array_equal(cond_d[keep], gt_d[keep])  # kept values are the targets, exactly
        for v in range(3):
            n, k = ok[v].sum(), (keep[v] & ok[v]).sum()
            assert n > 500
            print(f"sparse depth seed {seed} view {v}: kept {k}/{n} = {k / n:.4f}")
            assert abs(k / n - 0.4) <= 4 * np.sqrt(0.4 * 0.6 / n), f"view {v}: kept {k}/{n}"
            kept_total, n_total = kept_total + k, n_total + n
        for v, w in ((0, 1), (0, 2), (1, 2)):  # patterns differ between views: agreement ~ 0.4^2 + 0.6^2
            both = ok[v] & ok[w]
            agree = (keep[v][both] == keep[w][both]).mean()
            print(f"sparse depth seed {seed} views {v},{w}: agreement {agree:.3f}")
            assert agree < 0.7, f"views {v} and {w} share the removal pattern ({agree:.2f} agreement)"
    assert abs(kept_total / n_total - 0.4) <= 4 * np.sqrt(0.4 * 0.6 / n_total)


# ------------------------------------------------------------------------------------------------
# 6. images and colour jitter


def _jitter_reference(rgb01: np.ndarray, params) -> np.ndarray:
    """Colour jitter written out step by step: saturation towards the pixel's luminance, hue rotation of the
    YIQ chroma, contrast around the view's mean luminance, brightness; clipped to [0, 1]."""
    b, c, s, h = (float(x) for x in params)
    mean_luma = float((rgb01 @ LUMA).mean())
    y = rgb01 @ LUMA
    x = s * rgb01 + (1 - s) * y[..., None]
    to_yiq = np.array([[0.299, 0.587, 0.114], [0.595716, -0.274453, -0.321263], [0.211456, -0.522591, 0.311135]])
    yiq = x @ to_yiq.T
    a = 2 * np.pi * h
    i, q = yiq[..., 1].copy(), yiq[..., 2].copy()
    yiq[..., 1], yiq[..., 2] = np.cos(a) * i - np.sin(a) * q, np.sin(a) * i + np.cos(a) * q
    x = yiq @ np.linalg.inv(to_yiq).T
    x = c * x + (1 - c) * mean_luma
    return np.clip(b * x, 0.0, 1.0)


def test_images_without_jitter_are_rgb_over_255(data_root):
    clip = moving_clip(data_root)
    frames = [1, 0, 3]
    for size, seed in (((56, 42), 0), ((28, 28), 1)):
        buf, info = fill(data_root, clip, frames, size, seed, conditioning=ALL_COND, augment={"probability": 0.0})
        assert not buf["jitter_on"].any()
        img = expanded(buf)["images"][0]
        assert img.dtype == np.float32 and img.min() >= 0.0 and img.max() <= 1.0
        for v, (box, _) in enumerate(info):
            rgb = clip.frame(frames[v], ["rgb"])["rgb"]
            want = interp_reference(rgb, box) / np.float32(255.0)
            np.testing.assert_allclose(img[v].transpose(1, 2, 0), want, rtol=0, atol=1e-6)
            assert buf["rgb_area"][0, v] == (box.sx < 1 and box.sy < 1)  # rgb_interpolation 'auto'
    # an identity crop gives the decoded bytes / 255 exactly
    rng = np.random.default_rng(2)
    rgb = rng.integers(0, 256, (14, 28, 3), dtype=np.uint8)
    got = expand_batch(one_view_packed(rgb))["images"][0, 0].numpy().transpose(1, 2, 0)
    np.testing.assert_allclose(got, rgb / 255.0, rtol=0, atol=1e-6)


def test_images_with_per_view_jitter(data_root):
    clip = moving_clip(data_root)
    frames = [1, 0, 3]
    size = (56, 42)
    plain, _ = fill(data_root, clip, frames, size, 3, conditioning=ALL_COND, augment={"probability": 0.0})
    jit, info = fill(
        data_root,
        clip,
        frames,
        size,
        3,
        conditioning=ALL_COND,
        augment={
            "probability": 1.0,
            "per_view": True,
            "brightness": 0.3,
            "contrast": 0.3,
            "saturation": 0.4,
            "hue": 0.1,
        },
    )
    np.testing.assert_array_equal(plain["crop"], jit["crop"])  # same crops: only the augment draw differs
    a0, a1 = expanded(plain)["images"][0], expanded(jit)["images"][0]
    assert jit["jitter_on"][0].all() and len({tuple(j) for j in jit["jitter"][0].tolist()}) == 3
    assert a1.min() >= 0.0 and a1.max() <= 1.0
    for v, (box, _) in enumerate(info):
        assert np.abs(a1[v] - a0[v]).max() > 1e-2, f"view {v} not jittered"
        rgb01 = interp_reference(clip.frame(frames[v], ["rgb"])["rgb"], box).astype(np.float64) / 255.0
        want = _jitter_reference(rgb01, jit["jitter"][0, v])
        np.testing.assert_allclose(a1[v].transpose(1, 2, 0), want, rtol=0, atol=1e-5)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_grey_stays_grey_under_saturation_and_hue(seed):
    rng = np.random.default_rng(seed)
    params = draw_jitter(AugmentConfig(probability=1.0, brightness=0.0, contrast=0.0, saturation=0.6, hue=0.4), rng)
    assert params[0] == 1.0 and params[1] == 1.0 and abs(params[2] - 1) > 1e-3 and abs(params[3]) > 1e-3
    grey = np.repeat(rng.integers(0, 256, (14, 28, 1), dtype=np.uint8), 3, -1)
    img = expand_batch(one_view_packed(grey, params))["images"][0, 0].numpy()
    np.testing.assert_allclose(img, grey.transpose(2, 0, 1) / 255.0, rtol=0, atol=1e-6)
    # the same jitter does change a coloured image (so it was applied)
    colour = smooth_rgb(14, 28, seed)
    img = expand_batch(one_view_packed(colour, params))["images"][0, 0].numpy().transpose(1, 2, 0)
    assert np.abs(img - colour / 255.0).max() > 1e-2
    np.testing.assert_allclose(img, _jitter_reference(colour / 255.0, params), rtol=0, atol=1e-5)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device (run on a GPU machine)")
def test_cuda_expansion_equals_cpu(data_root):
    """On a GPU: the contract made on the device equals the CPU one (masks and ids exactly, values to float32
    rounding), from the list form and from a worker's arena (one host-to-device copy)."""
    clip = moving_clip(data_root)
    cond = {**ALL_COND, "sparse_depth_probability": 1.0}
    buf = BatchBuffers(2, 3, 42, 56)
    fill(data_root, clip, [1, 0, 3], (56, 42), 11, buf=buf, b=0, conditioning=cond, augment={"probability": 1.0})
    fill(data_root, clip, [2, 3, 1], (56, 42), 12, buf=buf, b=1, conditioning=cond, augment={"probability": 1.0})
    packed = buf.to_torch()
    cpu = expand_batch(packed)
    for form in (packed, to_arena(packed)):
        gpu = expand_batch(form, "cuda")
        for k, v in cpu.items():
            if not torch.is_tensor(v):
                assert gpu[k] == v, k
            elif v.is_floating_point():
                assert gpu[k].device.type == "cuda"
                torch.testing.assert_close(gpu[k].cpu(), v, rtol=1e-5, atol=1e-5, msg=k)
            else:
                assert torch.equal(gpu[k].cpu(), v), k
