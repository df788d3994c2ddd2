"""PointOdyssey v1.2: synthetic scene -> native layout -> converter (through the real driver) -> shards,
against the synthetic ground truth; failures reported per scene; kill-and-resume gives the same shards.

Float16: PointOdyssey stores every annotation array in float16, so poses, K and tracks cannot match the
truth to 1e-4 through the default (float16) fixture. The tests therefore (a) check the conversion exactly
against the float16 values that were written, (b) measure the float16 error against the truth and bound
it by the float16 spacing (bounds spelled out below), and (c) repeat the comparison with a float32
fixture (``anno_dtype=float32``), where the 1e-4 pose tolerance applies.
"""

import io
import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from convert_testlib import (
    convert_cmd,
    iter_frames,
    kill_after_first_scene_then_resume,
    read_clips,
    run_cli,
    run_convert,
    shard_hashes,
    truncate,
)
from PIL import Image

import manifests
from datagen import geometry, validate
from datagen.clips import select_tracks, stable_seed
from datagen.converters.common import doppler_from_tracks, resize_nearest, resize_uv
from datagen.converters.pointodyssey import DEPTH_STEP_M, PointOdysseyOptions
from datagen.format import MASK_DYNAMIC, MASK_SKY, MASK_VALID
from datagen.format.index import read_index
from datagen.synthetic import SceneConfig, generate_scene
from datagen.synthetic.native.pointodyssey import encode_depth, mask_ids, write_pointodyssey

CFG = SceneConfig(seed=1, width=160, height=90, num_frames=10, fps=30.0)
FPS = 30.0
L = 5  # clip length: two clips per scene


def ulp16(x):
    """Spacing of float16 numbers at |x| (the largest rounding error is half of it)."""
    x = np.abs(np.asarray(x, np.float64)).astype(np.float16)
    return (np.nextafter(x, np.float16(np.inf)) - x).astype(np.float64)


@pytest.fixture(scope="module")
def scene():
    return generate_scene(CFG, "scene_a")


@pytest.fixture(scope="module")
def f16(scene, tmp_path_factory):
    """Native layout (float16 annotations, as released) and its conversion at native size, no track cap."""
    base = tmp_path_factory.mktemp("f16")
    d = write_pointodyssey(scene, base / "root", "train")
    assert (
        run_convert("pointodyssey", base / "root", base / "out", "--max-side", "0", "--track-cap", "0", clip_length=L)
        == 0
    )
    return {
        "root": base / "root",
        "dir": d,
        "out": base / "out",
        "clips": read_clips(base / "out"),
        "anno": dict(np.load(d / "anno.npz")),
    }


@pytest.fixture(scope="module")
def f32(scene, tmp_path_factory):
    base = tmp_path_factory.mktemp("f32")
    d = write_pointodyssey(scene, base / "root", "train", anno_dtype=np.float32)
    assert (
        run_convert("pointodyssey", base / "root", base / "out", "--max-side", "0", "--track-cap", "0", clip_length=L)
        == 0
    )
    assert (
        run_convert(
            "pointodyssey", base / "root", base / "small", "--max-side", "100", "--track-cap", "0", clip_length=L
        )
        == 0
    )
    return {
        "root": base / "root",
        "dir": d,
        "out": base / "out",
        "clips": read_clips(base / "out"),
        "small": read_clips(base / "small"),
        "anno": dict(np.load(d / "anno.npz")),
    }


@pytest.fixture(scope="module")
def f16_small(f16, tmp_path_factory):
    out = tmp_path_factory.mktemp("f16_small")
    assert run_convert("pointodyssey", f16["root"], out, "--max-side", "100", "--track-cap", "0", clip_length=L) == 0
    return read_clips(out)


def _rows(scene, frames):
    """Track rows a clip stores with no cap: select_tracks' candidates (visible once, valid twice)."""
    tr = scene.tracks
    return select_tracks(tr.xyz[frames], tr.visible[frames], tr.valid[frames], None, 0)


# ----------------------------------------------------------------------------------------------------
# native layout
# ----------------------------------------------------------------------------------------------------


def test_native_layout_is_pointodyssey_v12(scene, f16):
    d, anno = f16["dir"], f16["anno"]
    T, H, W = scene.depth_z.shape
    for sub, pat in (
        ("rgbs", "rgb_{:05d}.jpg"),
        ("depths", "depth_{:05d}.png"),
        ("masks", "mask_{:05d}.png"),
        ("normals", "normal_{:05d}.jpg"),
    ):
        assert sorted(p.name for p in (d / sub).iterdir()) == [pat.format(t) for t in range(T)]
    assert set(anno) == {"trajs_2d", "trajs_3d", "visibs", "valids", "intrinsics", "extrinsics"}
    assert all(a.dtype == np.float16 for a in anno.values())
    N = scene.tracks.xyz.shape[1]
    assert anno["trajs_2d"].shape == (T, N, 2) and anno["extrinsics"].shape == (T, 4, 4)
    assert tuple(np.load(d / "info.npz")["trajs_3d"]) == (T, N, 3)
    assert json.loads((d / "scene_info.json").read_text())["assets"][0] == "background"
    # raster convention: cx = OpenCV cx + 0.5 = W / 2 (point_odyssey render_animal.py get_calibration_matrix_K_from_blender,
    # and gen_tracking.py tracking projects trajs_2d with that K and floors it to the pixel index); extrinsics world-to-camera
    np.testing.assert_array_equal(anno["intrinsics"][:, 0, 2], np.float16(W / 2))
    np.testing.assert_allclose(
        anno["extrinsics"].astype(np.float64) @ scene.world_from_cam, np.broadcast_to(np.eye(4), (T, 4, 4)), atol=3e-3
    )
    tr = scene.tracks
    vis = tr.valid[..., None]
    np.testing.assert_array_equal(
        anno["trajs_2d"][vis.repeat(2, -1)], (tr.uv + 0.5).astype(np.float16)[vis.repeat(2, -1)]
    )
    assert np.all(np.isinf(anno["trajs_2d"][~tr.valid]))
    # depth: uint16, floor(z * 65535 / 1000), no surface -> 65535; masks: palette indices = instance + 1
    raw = cv2.imread(str(d / "depths" / "depth_00003.png"), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16 and raw.shape == (H, W)
    z = scene.depth_z[3].astype(np.float64)
    np.testing.assert_array_equal(raw[z > 0], np.floor(z[z > 0] * 65.535).astype(np.uint16))
    assert np.all(raw[z == 0] == 65535) and np.any(z == 0)
    with Image.open(d / "masks" / "mask_00003.png") as im:
        assert im.mode == "P"
        np.testing.assert_array_equal(np.asarray(im), np.where(z > 0, scene.inst[3] + 1, 0))


def test_depth_encoding_has_no_uint16_overflow_and_truncates():
    z = np.array([[0.0, 0.0153, 999.999, 1000.0, 5000.0, 7.5]], np.float32)
    raw = encode_depth(z)
    assert raw.tolist() == [[65535, 1, 65534, 65535, 65535, 491]]
    assert mask_ids(np.array([[0, 3]]), np.array([[0.0, 2.0]])).tolist() == [[0, 4]]


# ----------------------------------------------------------------------------------------------------
# cameras
# ----------------------------------------------------------------------------------------------------


def test_poses_through_float16_measured_and_bounded(scene, f16):
    anno = f16["anno"]
    rot_err, pos_err = [], []
    for c, i, _ in iter_frames(f16["clips"], ()):
        m = c.meta(i)
        t = m["frame_index"]
        # exactly what the float16 numbers say: nearest rotation of R16, then inverted
        M16 = anno["extrinsics"][t].astype(np.float64)
        cfw = np.eye(4)
        cfw[:3, :3] = geometry.nearest_rotation(M16[:3, :3])
        cfw[:3, 3] = M16[:3, 3]
        np.testing.assert_allclose(m["cam2world"], geometry.invert_rigid(cfw), atol=1e-12)
        G = scene.world_from_cam[t]
        rot_err.append(np.abs(m["cam2world"][:3, :3] - G[:3, :3]).max())
        pos_err.append(np.abs(m["cam2world"][:3, 3] - G[:3, 3]).max())
        # bounds: R16 entries are within half a float16 ulp (<= 2^-12 for |r| < 1); the projection stays
        # within that per entry (x2 margin); the camera centre -R^T t errs by |dt| + |dR| |t|
        t_true = geometry.invert_rigid(G)[:3, 3]
        assert rot_err[-1] <= 2 * 2.0**-12
        assert pos_err[-1] <= np.sqrt(3) * ulp16(t_true).max() / 2 + 3 * 2 * 2.0**-12 * np.linalg.norm(t_true)
    print(
        f"\nPointOdyssey float16 extrinsics: max |dR| = {max(rot_err):.2e}, max camera centre error = {max(pos_err):.2e} m"
    )
    assert max(rot_err) > 1e-6  # the fixture really went through float16


def test_poses_exact_with_float32_annotations(scene, f32):
    for c, i, _ in iter_frames(f32["clips"], ()):
        m = c.meta(i)
        G = scene.world_from_cam[m["frame_index"]]
        assert np.abs(m["cam2world"][:3, :3] - G[:3, :3]).max() <= 1e-4
        assert np.abs(m["cam2world"][:3, 3] - G[:3, 3]).max() <= 1e-4


def test_intrinsics_after_resize(scene, f16, f16_small, f32):
    for clips, anno, sw, tol in (
        (f16["clips"], f16["anno"], 1.0, None),
        (f16_small, f16["anno"], 100 / 160, None),
        (f32["clips"], f32["anno"], 1.0, 1e-4),
        (f32["small"], f32["anno"], 100 / 160, 1e-4),
    ):
        for c, i, _ in iter_frames(clips, ()):
            m = c.meta(i)
            t, w, h = m["frame_index"], m["width"], m["height"]
            sx, sy = w / CFG.width, h / CFG.height
            assert np.isclose(sx, sw)
            K_written = geometry.raster_to_opencv_K(anno["intrinsics"][t].astype(np.float64))
            np.testing.assert_allclose(m["K"], geometry.resize_K(K_written, sx, sy), rtol=0, atol=1e-9)
            true = geometry.resize_K(scene.K_pix[t], sx, sy)
            bound = tol if tol is not None else ulp16(scene.K_pix[t][0, 0]) / 2 * sx + 1e-9
            assert np.abs(m["K"] - true).max() <= bound


# ----------------------------------------------------------------------------------------------------
# depth and masks
# ----------------------------------------------------------------------------------------------------


def test_depth_within_native_quantisation(scene, f16):
    for c, i, d in iter_frames(f16["clips"], ("depth", "mask")):
        t = d["meta"]["frame_index"]
        z = scene.depth_z[t]
        has = z > 0
        err = z[has].astype(np.float64) - d["depth"][has]
        assert err.min() >= -1e-6 and err.max() <= DEPTH_STEP_M * (1 + 1e-6) + 1e-6 * z.max()
        np.testing.assert_array_equal((d["mask"] & MASK_VALID) > 0, has)
        np.testing.assert_array_equal((d["mask"] & MASK_SKY) > 0, ~has)
        assert np.all(d["depth"][~has] == 0)


def test_depth_resized_is_nearest_of_native(scene, f16, f16_small):
    for c, i, d in iter_frames(f16_small, ("depth", "mask")):
        t, w, h = d["meta"]["frame_index"], d["meta"]["width"], d["meta"]["height"]
        raw = cv2.imread(str(f16["dir"] / "depths" / f"depth_{t:05d}.png"), cv2.IMREAD_UNCHANGED)
        small = resize_nearest(raw, (w, h))
        want = np.where(small == 65535, 0, small.astype(np.float32) * np.float32(DEPTH_STEP_M))
        np.testing.assert_array_equal(d["depth"], want)
        z = resize_nearest(scene.depth_z[t], (w, h))
        has = z > 0
        assert np.all(np.abs(z[has] - d["depth"][has]) <= DEPTH_STEP_M * (1 + 1e-6) + 1e-6 * z.max())
        np.testing.assert_array_equal((d["mask"] & MASK_SKY) > 0, ~has)


def test_dynamic_mask_matches_truth(scene, f16):
    agree = []
    for c, i, d in iter_frames(f16["clips"], ("mask",)):
        t = d["meta"]["frame_index"]
        has = scene.depth_z[t] > 0
        dyn = (d["mask"] & MASK_DYNAMIC) > 0
        assert not np.any(dyn & ~has)
        assert not np.any(dyn & (scene.inst[t] == 0))  # the static world is never marked
        agree.append((dyn == scene.dynamic[t])[has].mean())
    assert min(agree) >= 0.99 and scene.dynamic.any()


def test_dynamic_threshold_is_effective(f16, tmp_path):
    assert (
        run_convert(
            "pointodyssey", f16["root"], tmp_path / "o", "--max-side", "0", "--moving-threshold", "5.0", clip_length=L
        )
        == 0
    )
    assert not any(np.any(d["mask"] & MASK_DYNAMIC) for _, _, d in iter_frames(read_clips(tmp_path / "o"), ("mask",)))


# ----------------------------------------------------------------------------------------------------
# tracks, scene flow, Doppler
# ----------------------------------------------------------------------------------------------------


def test_tracks_equal_the_written_ones(scene, f16, f16_small):
    anno = f16["anno"]
    for clips, scale in ((f16["clips"], None), (f16_small, 100 / 160)):
        for c in clips:
            frames = [c.meta(i)["frame_index"] for i in range(len(c))]
            rows = _rows(scene, frames)
            for i, t in enumerate(frames):
                tr = c.frame(i, ["tracks"])["tracks"]
                m = c.meta(i)
                np.testing.assert_array_equal(tr["valid"], scene.tracks.valid[t, rows])
                np.testing.assert_array_equal(tr["visible"], scene.tracks.visible[t, rows])
                v = tr["valid"]
                np.testing.assert_array_equal(tr["xyz"][v], anno["trajs_3d"][t, rows][v].astype(np.float32))
                uv = anno["trajs_2d"][t, rows].astype(np.float64) - 0.5
                if scale is not None:
                    uv = resize_uv(uv, m["width"] / CFG.width, m["height"] / CFG.height)
                np.testing.assert_array_equal(tr["uv"][tr["visible"]], uv.astype(np.float32)[tr["visible"]])
                # and the written float16 values are the truth to within half a float16 ulp
                x = scene.tracks.xyz[t, rows][v]
                assert np.all(np.abs(tr["xyz"][v] - x) <= ulp16(x) / 2 + 1e-12)


def test_track_cap_keeps_a_seeded_moving_biased_subset(scene, f16, tmp_path):
    assert (
        run_convert("pointodyssey", f16["root"], tmp_path / "o", "--max-side", "0", "--track-cap", "60", clip_length=L)
        == 0
    )
    for c in read_clips(tmp_path / "o"):
        frames = [c.meta(i)["frame_index"] for i in range(len(c))]
        tr = scene.tracks
        xyz16 = f16["anno"]["trajs_3d"][frames]
        rows = select_tracks(
            xyz16, tr.visible[frames], tr.valid[frames], 60, stable_seed(0, "train-scene_a", c.clip_id)
        )
        assert len(rows) == 60 and len(_rows(scene, frames)) > 60
        for i in range(len(c)):
            got = c.frame(i, ["tracks"])["tracks"]
            np.testing.assert_array_equal(got["xyz"][got["valid"]], xyz16[i, rows][got["valid"]].astype(np.float32))


def test_valids_and_visibs_flags_are_honoured(scene, tmp_path):
    root = tmp_path / "root"
    d = write_pointodyssey(scene, root, "train", "flags", write_normals=False)
    anno = dict(np.load(d / "anno.npz"))
    both = np.nonzero((anno["visibs"][:L] == 1).all(0))[0]  # tracks visible through the first clip
    n_invalid, n_hidden = both[0], both[1]
    anno["valids"][2, n_invalid] = 0  # valid -> not valid (hence not visible either)
    anno["visibs"][3, n_hidden] = 0  # visible -> occluded, still valid
    np.savez(d / "anno.npz", **anno)
    assert run_convert("pointodyssey", root, tmp_path / "o", "--max-side", "0", "--track-cap", "0", clip_length=L) == 0
    c = read_clips(tmp_path / "o")[0]
    vis, val = anno["visibs"][:L] == 1, anno["valids"][:L] > 0.5
    rows = select_tracks(anno["trajs_3d"][:L], vis & val, val, None, 0)
    r_inv, r_hid = np.searchsorted(rows, n_invalid), np.searchsorted(rows, n_hidden)
    for i in range(L):
        tr = c.frame(i, ["tracks"])["tracks"]
        np.testing.assert_array_equal(tr["valid"], val[i, rows])
        np.testing.assert_array_equal(tr["visible"], (vis & val)[i, rows])
    t2, t3 = c.frame(2, ["tracks"])["tracks"], c.frame(3, ["tracks"])["tracks"]
    assert not t2["valid"][r_inv] and not t2["visible"][r_inv] and t3["valid"][r_hid] and not t3["visible"][r_hid]


@pytest.mark.parametrize("which", ["f16", "f32"])
def test_scene_flow_matches_truth_at_track_pixels(scene, f16, f32, which):
    fx = {"f16": f16, "f32": f32}[which]
    tr = scene.tracks
    checked = {"static": 0, "rigid": 0}
    for c in fx["clips"]:
        frames = [c.meta(i)["frame_index"] for i in range(len(c))]
        rows = _rows(scene, frames)
        for a, b in ((0, 1), (0, len(c) - 1), (len(c) - 1, 1)):
            ta, tb = frames[a], frames[b]
            flow, valid, tidx = c.scene_flow(a, b, with_track_index=True)
            assert valid.sum() > 50
            j = rows[tidx[valid]]
            # (1) the tracks' own displacement, within the float16 rounding of both ends
            want = tr.xyz[tb, j] - tr.xyz[ta, j]
            tol = (ulp16(tr.xyz[tb, j]) + ulp16(tr.xyz[ta, j])) / 2 if which == "f16" else 1e-6
            assert np.all(np.abs(flow[valid] - want) <= tol + 1e-9)
            # (2) the analytic dense flow at those pixels (scene.scene_flow): static pixels exactly zero;
            # rigid ones differ only because the pixel centre is not the track's vertex: by at most
            # |R_rel - I| |X_pixel - X_track|
            F, FV = scene.scene_flow(ta, tb)
            X = geometry.unproject_depth_z(scene.depth_z[ta], scene.K_pix[ta], scene.world_from_cam[ta])
            pr, pc = np.nonzero(valid)
            k = tr.instance[j]
            same = (scene.inst[ta][pr, pc] == k) & FV[pr, pc]
            static = same & (k == 0)
            assert np.all(flow[pr[static], pc[static]] == 0) and np.all(F[pr[static], pc[static]] == 0)
            checked["static"] += int(static.sum())
            for kk, P in scene.instance_poses.items():
                sel = same & (k == kk)
                if not sel.any():
                    continue
                Rrel = (P[tb] @ geometry.invert_rigid(P[ta]))[:3, :3]
                gap = np.linalg.norm(X[pr[sel], pc[sel]] - tr.xyz[ta, j[sel]], axis=-1)
                bound = (
                    np.linalg.norm(Rrel - np.eye(3), 2) * gap
                    + np.linalg.norm(np.broadcast_to(tol, want.shape)[sel], axis=-1)
                    + 1e-6
                )
                err = np.linalg.norm(flow[pr[sel], pc[sel]] - F[pr[sel], pc[sel]], axis=-1)
                assert np.all(err <= bound)
                checked["rigid"] += int(sel.sum())
    assert checked["static"] > 50 and checked["rigid"] > 100, checked


@pytest.mark.parametrize("which", ["f16", "f32"])
def test_doppler_matches_analytic_at_track_pixels(scene, f16, f32, which):
    fx = {"f16": f16, "f32": f32}[which]
    anno, tr = fx["anno"], scene.tracks
    errs = []
    T = CFG.num_frames
    for c, i, d in iter_frames(fx["clips"], ("doppler",)):
        t = d["meta"]["frame_index"]
        if t + 1 == T:
            assert np.all(np.isnan(d["doppler"])) and d["meta"]["doppler_next_frame_index"] is None
            continue
        assert d["meta"]["doppler_next_frame_index"] == t + 1
        # which track each pixel shows (the converter splats every visible track of frame t)
        uv16 = anno["trajs_2d"][t].astype(np.float64) - 0.5
        usable = tr.visible[t] & tr.valid[t + 1]
        _, _, idx = geometry.track_scene_flow(uv16, tr.xyz[t], tr.xyz[t + 1], usable, CFG.height, CFG.width)
        pix = (idx >= 0) & (scene.depth_z[t] > 0)
        j = idx[pix]
        # truth: true depth, K and cameras, the tracked point's true motion to frame t + 1, dt = 1 / fps
        P = geometry.unproject_depth_z(scene.depth_z[t], scene.K_pix[t])[pix]
        X = geometry.transform_points(scene.world_from_cam[t], P)
        ego = geometry.egocentric_scene_flow(
            X, X + tr.xyz[t + 1, j] - tr.xyz[t, j], scene.world_from_cam[t], scene.world_from_cam[t + 1]
        )
        vr = geometry.doppler_radial_velocity(P, ego, 1.0 / FPS)
        np.testing.assert_array_equal(np.isfinite(d["doppler"]), pix)
        errs.append(np.abs(d["doppler"][pix] - vr))
        assert np.abs(vr).max() > 0.1  # a moving camera: a real signal to compare
    e = np.concatenate(errs)
    if which == "f32":
        assert e.max() <= 1e-4  # m/s: only the depth quantisation of the unprojected pixel remains
    else:
        # float16 world coordinates (~4 mm here) and cameras, differenced over one frame at 30 fps: bound
        # (2 x sqrt(3) x half-ulp of the points + 2 x camera error) / dt, typical error far below it
        bound = (np.sqrt(3) * ulp16(np.abs(tr.xyz).max()) + 2 * 1e-3 + 2 * 2 * 2.0**-12 * 10) * FPS
        assert e.max() <= bound and np.median(e) <= 0.02
        print(
            f"\nPointOdyssey float16 Doppler error: median {np.median(e):.4f} m/s, max {e.max():.4f} m/s (bound {bound:.3f})"
        )


def test_sparse_doppler_equals_the_dense_geometry_composition():
    rng = np.random.default_rng(0)
    H, W, N = 36, 64, 400
    depth = rng.uniform(1, 8, (H, W)).astype(np.float32)
    depth[rng.random((H, W)) < 0.1] = 0
    K = geometry.make_K(50, 52, 31.2, 17.9)
    c2w_a = np.eye(4)
    c2w_b = np.eye(4)
    c2w_b[:3, :3] = geometry.quat_to_rotmat([0.01, -0.02, 0.005, 1.0])
    c2w_b[:3, 3] = [0.05, -0.01, 0.1]
    uv = rng.uniform(-3, [W + 3, H + 3], (N, 2))
    uv[300:340] = uv[:40]  # exact ties: the lowest index wins
    uv[340:380] = np.rint(uv[40:80]) + 0.1  # same pixel, closer to its centre: wins
    uv[5] = np.nan
    xa = rng.normal(size=(N, 3)) * 3
    xb = xa + rng.normal(size=(N, 3)) * 0.05
    usable = rng.random(N) < 0.8
    flow, fvalid, _ = geometry.track_scene_flow(uv, xa, xb, usable, H, W)
    want = geometry.doppler_from_flow(depth, K, c2w_a, c2w_b, flow, fvalid, 0.1)
    got = doppler_from_tracks(depth, K, c2w_a, c2w_b, uv, xa, xb, usable, 0.1)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6)
    assert np.isfinite(got).sum() > 100


# ----------------------------------------------------------------------------------------------------
# dataset level: validation, stats, splits, options
# ----------------------------------------------------------------------------------------------------


def test_output_validates_and_declares_coverage(f16):
    assert validate.main([str(f16["out"])]) == 0
    idx = read_index(f16["out"])
    assert sorted(idx["fields"]) == sorted(
        ["frame.json", "rgb.jpg", "depth.exr", "mask.png", "tracks.npz", "doppler.exr"]
    )
    cov = idx["coverage"]
    assert cov["depth"] == {"kind": "dense", "metric": True}
    assert (
        cov["scene_flow"]["kind"] == "sparse"
        and cov["doppler"]["kind"] == "sparse"
        and cov["tracks"]["kind"] == "sparse"
    )
    m = f16["clips"][0].meta(0)
    assert m["doppler_units"] == "m/s" and m["doppler_dt_s"] == pytest.approx(1 / 30) and m["timestamp"] is None
    assert m["source_files"][0] == "train/scene_a/rgbs/rgb_00000.jpg"
    rec = json.loads((f16["out"] / "scenes" / "train-scene_a.json").read_text())
    bpf = rec["stats"]["bytes_per_frame"]
    assert set(bpf) == {"frame.json", "rgb.jpg", "depth.exr", "mask.png", "tracks.npz", "doppler.exr"}
    assert all(v > 0 for v in bpf.values()) and rec["stats"]["frames"] == CFG.num_frames


def test_split_option_filters_by_folder_and_manifest(scene, tmp_path):
    root = tmp_path / "root"
    write_pointodyssey(scene, root, "train", "scene_a", write_normals=False)
    write_pointodyssey(scene, root, "val", "scene_b", write_normals=False)
    assert run_convert("pointodyssey", root, tmp_path / "val", "--split", "val", clip_length=L) == 0
    assert [r["scene"] for r in json.loads((tmp_path / "val" / "report.json").read_text())["converted"]] == [
        "val/scene_b"
    ]
    assert run_convert("pointodyssey", root, tmp_path / "all", clip_length=L) == 0
    assert read_index(tmp_path / "all")["num_scenes"] == 2
    with pytest.raises(SystemExit):
        run_convert("pointodyssey", root, tmp_path / "x", "--split", "nonexistent", clip_length=L)
    with pytest.raises(SystemExit):  # a named subset whose scenes are not under the root
        run_convert("pointodyssey", root, tmp_path / "x", "--split", "cut3r_train", clip_length=L)
    man = manifests.load_manifest("pointodyssey")
    assert man["source"]["version"] == "v1.2" and "CC BY-NC-SA" in man["source"]["licence"]
    assert {"train", "val", "test"} <= set(man["splits"]) and man["evaluation"]["any4d"] == "unknown"


def test_options_are_validated():
    with pytest.raises(ValueError, match="nonfinite_tracks"):
        PointOdysseyOptions(nonfinite_tracks="ignore")
    with pytest.raises(ValueError, match="fps"):
        PointOdysseyOptions(fps=0)
    with pytest.raises(ValueError, match="unknown"):
        PointOdysseyOptions.from_dict({"moving_treshold": 0.1})


# ----------------------------------------------------------------------------------------------------
# failures: each broken scene fails alone, named with its file and reason; the others convert
# ----------------------------------------------------------------------------------------------------


def _corrupt_png(p: Path):
    data = p.read_bytes()
    p.write_bytes(
        data[:8] + bytes(np.random.default_rng(0).integers(0, 256, len(data) - 20, dtype=np.uint8)) + data[-12:]
    )


def _edit_anno(d: Path, fn):
    anno = dict(np.load(d / "anno.npz"))
    fn(anno)
    np.savez(d / "anno.npz", **anno)


def _nan_track(anno):
    i = np.argwhere(anno["valids"] > 0.5)[0]
    anno["trajs_3d"][tuple(i)] = np.nan


def _rgb_mask(d: Path):
    with Image.open(d / "masks" / "mask_00001.png") as im:
        im.convert("RGB").save(d / "masks" / "mask_00001.png")


def _v10_layout(d: Path):
    anno = dict(np.load(d / "anno.npz"))
    np.savez(
        d / "annotations.npz",
        trajs_2d=anno["trajs_2d"],
        trajs_3d=anno["trajs_3d"],
        visibilities=anno["visibs"],
        intrinsics=anno["intrinsics"],
        extrinsics=anno["extrinsics"],
    )
    (d / "anno.npz").unlink()


FAILURES = {
    # scene: (break it, expected file suffix, expected words in the reason)
    "truncated_rgb": (lambda d: truncate(d / "rgbs" / "rgb_00003.jpg"), "rgbs/rgb_00003.jpg", "truncated"),
    "corrupt_depth": (lambda d: _corrupt_png(d / "depths" / "depth_00002.png"), "depths/depth_00002.png", "corrupt"),
    "truncated_depth": (lambda d: truncate(d / "depths" / "depth_00006.png"), "depths/depth_00006.png", "truncated"),
    "missing_frame": (
        lambda d: (d / "depths" / "depth_00004.png").unlink(),
        "depths/depth_00004.png",
        "missing frame 4",
    ),
    "extra_frame": (
        lambda d: shutil.copy(d / "rgbs" / "rgb_00000.jpg", d / "rgbs" / "rgb_00010.jpg"),
        "rgbs",
        "mismatched counts",
    ),
    "nan_trajectories": (lambda d: _edit_anno(d, _nan_track), "anno.npz", "non-finite trajectories"),
    "short_extrinsics": (
        lambda d: _edit_anno(d, lambda a: a.update(extrinsics=a["extrinsics"][:-1])),
        "anno.npz",
        "extrinsics 9",
    ),
    "short_intrinsics": (
        lambda d: _edit_anno(d, lambda a: a.update(intrinsics=a["intrinsics"][:-2])),
        "anno.npz",
        "intrinsics 8",
    ),
    "missing_v12_keys": (
        lambda d: _edit_anno(d, lambda a: a.pop("valids")),
        "anno.npz",
        "unknown version: lacks v1.2 keys ['valids']",
    ),
    "v10_layout": (_v10_layout, "annotations.npz", "v1.0 layout"),
    "reflected_extrinsics": (
        lambda d: _edit_anno(d, lambda a: a["extrinsics"][:, :, 0].__imul__(-1)),
        "anno.npz",
        "not a rotation",
    ),
    "rgb_colour_mask": (_rgb_mask, "masks/mask_00001.png", "palette"),
    "truncated_anno": (lambda d: truncate(d / "anno.npz"), "anno.npz", "unreadable npz"),
}


@pytest.fixture(scope="module")
def failures(scene, tmp_path_factory):
    base = tmp_path_factory.mktemp("failures")
    root = base / "root"
    write_pointodyssey(scene, root, "train", "good", write_normals=False)
    for name, (breaker, _, _) in FAILURES.items():
        breaker(write_pointodyssey(scene, root, "train", name, write_normals=False))
    rc = run_convert("pointodyssey", root, base / "out", clip_length=L)
    report = json.loads((base / "out" / "report.json").read_text())
    return rc, report, base


def test_failures_are_isolated_and_exit_nonzero(failures):
    rc, report, base = failures
    assert rc == 1
    assert [c["scene"] for c in report["converted"]] == ["train/good"]
    assert sorted(f["scene"] for f in report["failed"]) == sorted(f"train/{n}" for n in FAILURES)
    assert read_index(base / "out")["num_scenes"] == 1
    assert [p.name for p in (base / "out" / "shards").iterdir()] == ["pointodyssey-train-good-00000.tar"]


@pytest.mark.parametrize("case", sorted(FAILURES))
def test_failure_names_file_and_reason(failures, case):
    _, report, _ = failures
    rec = {f["scene"]: f for f in report["failed"]}[f"train/{case}"]
    _, suffix, words = FAILURES[case]
    assert rec["file"] is not None and rec["file"].endswith(f"train/{case}/{suffix}"), rec
    assert words in rec["error"], rec


def test_nonfinite_tracks_can_be_dropped(scene, tmp_path):
    root = tmp_path / "root"
    d = write_pointodyssey(scene, root, "train", "nan", write_normals=False)
    _edit_anno(d, _nan_track)
    assert run_convert("pointodyssey", root, tmp_path / "o", "--nonfinite-tracks", "drop", clip_length=L) == 0
    assert (
        json.loads((tmp_path / "o" / "scenes" / "train-nan.json").read_text())["stats"]["tracks_nonfinite_dropped"] == 1
    )
    assert validate.main([str(tmp_path / "o")]) == 0


def test_mask_palette_indices_not_colours(tmp_path):
    """A palette PNG read with OpenCV expands to colours; the converter must see indices."""
    from datagen.converters.pointodyssey import _read_mask

    ids = np.array([[0, 1, 2], [3, 2, 1]], np.uint8)
    im = Image.fromarray(ids, mode="P")
    im.putpalette([0, 0, 0, 200, 10, 10, 10, 200, 10, 10, 10, 200] + [0] * 756)
    buf = io.BytesIO()
    im.save(buf, "PNG")
    (tmp_path / "m.png").write_bytes(buf.getvalue())
    np.testing.assert_array_equal(_read_mask(tmp_path / "m.png"), ids)
    assert cv2.imread(str(tmp_path / "m.png"), cv2.IMREAD_UNCHANGED).ndim == 3  # the trap


# ----------------------------------------------------------------------------------------------------
# resume: a killed run, rerun with --resume, gives the shards of one clean run; so do two workers
# ----------------------------------------------------------------------------------------------------


def test_kill_then_resume_and_workers_give_the_same_shards(scene, tmp_path):
    root = tmp_path / "root"
    for k in range(4):
        write_pointodyssey(scene, root, "train", f"s{k}", write_normals=False)
    args = ["--root", str(root), "--clip-length", str(L), "--max-side", "100"]
    clean, par, killed = tmp_path / "clean", tmp_path / "par", tmp_path / "killed"
    run_cli(convert_cmd("pointodyssey", clean, *args))
    run_cli(convert_cmd("pointodyssey", par, *args, "--workers", "2"))
    assert shard_hashes(par) == shard_hashes(clean) and len(shard_hashes(clean)) == 4
    kill_after_first_scene_then_resume(convert_cmd("pointodyssey", killed, *args), killed)
    assert shard_hashes(killed) == shard_hashes(clean)
