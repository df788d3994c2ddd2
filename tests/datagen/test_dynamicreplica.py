"""Dynamic Replica: synthetic scene -> native DR layout -> converter -> shards, against synthetic truth.

The camera test checks the written PyTorch3D viewpoint with PyTorch3D's documented formulas written out
by hand (not through datagen.geometry), so writer and converter cannot share a wrong convention.
"""

from __future__ import annotations

import gzip
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from convert_testlib import convert_cmd, kill_after_first_scene_then_resume, run_cli, shard_hashes, truncate
from PIL import Image

from datagen import convert, geometry, validate
from datagen.converters.base import ConversionError
from datagen.converters.common import resize_nearest
from datagen.converters.dynamicreplica import DynamicReplicaConverter, DynamicReplicaOptions
from datagen.format import MASK_DYNAMIC, MASK_VALID, iter_clips
from datagen.synthetic import SceneConfig, generate_scene
from datagen.synthetic.native.dynamicreplica import annotation_path, write_dynamic_replica

W, H, T, FPS = 96, 72, 10, 30.0
OUT_W, OUT_H = 64, 48  # --max-side 64: the round trip exercises the resize
SEQ_A, SEQ_B = "a1b2c3-3_obj", "d4e5f6-7_obj"


@pytest.fixture(scope="module")
def native(tmp_path_factory):
    """A valid split with two stereo sequences; returns (root, {seq: (scene, written)})."""
    root = tmp_path_factory.mktemp("dr") / "root"
    out = {}
    for seed, seq in ((5, SEQ_A), (6, SEQ_B)):
        sc = generate_scene(
            SceneConfig(seed=seed, width=W, height=H, num_frames=T, fps=FPS, tracks_per_object=120, static_tracks=120),
            name=seq,
        )
        out[seq] = (sc, write_dynamic_replica(sc, root, split="valid"))
    return root, out


@pytest.fixture(scope="module")
def converted(native, tmp_path_factory):
    root, _ = native
    out = tmp_path_factory.mktemp("dr_out") / "out"
    rc = convert.run(
        [
            "--dataset",
            "dynamicreplica",
            "--root",
            str(root),
            "--out",
            str(out),
            "--max-side",
            str(OUT_W),
            "--clip-length",
            "4",
            "--no-progress",
        ]
    )
    assert rc == 0
    clips = [c for s in sorted((out / "shards").glob("*.tar")) for c in iter_clips(s)]
    return out, clips


def _records(root, split="valid"):
    with gzip.open(annotation_path(root, split), "rt") as f:
        return json.load(f)


def _write_records(root, records, split="valid"):
    with gzip.open(annotation_path(root, split), "wt") as f:
        json.dump(records, f)


def _sx():
    return OUT_W / W, OUT_H / H


# ---------------------------------------------------------------------------------------------------
# Native layout
# ---------------------------------------------------------------------------------------------------


def test_written_viewpoint_matches_pytorch3d_conventions_by_hand(native):
    """Unproject rendered pixels with the generator's OpenCV camera, then project them with the record's
    PyTorch3D camera as PyTorch3D documents it: X_cam = X_world @ R + T (+X left, +Y up, +Z forward),
    NDC x = f_x X/Z + p_x, screen x = W/2 - s x_ndc with s = min(W, H)/2 and the image edges at 0 and W
    (pixel centres at +0.5, pytorch3d issue #1543); the pixel must come back."""
    root, seqs = native
    recs = {(r["camera_name"], r["frame_number"]): r for r in _records(root) if r["sequence_name"] == SEQ_A}
    written = seqs[SEQ_A][1]
    s = min(W, H) / 2.0
    for cam in ("left", "right"):
        truth = written.cameras[cam]
        fx, fy, cx, cy = truth.K_pix[0, 0], truth.K_pix[1, 1], truth.K_pix[0, 2], truth.K_pix[1, 2]
        for t in (0, T - 1):
            vp = recs[(cam, t)]["viewpoint"]
            assert vp["intrinsics_format"] == "ndc_isotropic"
            rows, cols = np.nonzero(truth.depth_z[t] > 0)
            z = truth.depth_z[t][rows, cols].astype(np.float64)
            X_cv = np.stack([(cols - cx) / fx * z, (rows - cy) / fy * z, z], axis=1)
            Rc, tc = truth.world_from_cam[t][:3, :3], truth.world_from_cam[t][:3, 3]
            X_world = X_cv @ Rc.T + tc
            X_p3d = X_world @ np.array(vp["R"]) + np.array(vp["T"])  # row vectors
            np.testing.assert_allclose(X_p3d[:, 2], z, rtol=1e-9)  # +Z forward: the same planar depth
            np.testing.assert_allclose(X_p3d[:, 0], -X_cv[:, 0], atol=1e-9)  # +X left
            np.testing.assert_allclose(X_p3d[:, 1], -X_cv[:, 1], atol=1e-9)  # +Y up
            (f_x, f_y), (p_x, p_y) = vp["focal_length"], vp["principal_point"]
            x_ndc = f_x * X_p3d[:, 0] / X_p3d[:, 2] + p_x
            y_ndc = f_y * X_p3d[:, 1] / X_p3d[:, 2] + p_y
            u_screen, v_screen = W / 2.0 - s * x_ndc, H / 2.0 - s * y_ndc
            np.testing.assert_allclose(u_screen - 0.5, cols, atol=1e-6)
            np.testing.assert_allclose(v_screen - 0.5, rows, atol=1e-6)


def test_written_depth_and_flow_encodings(native):
    """Depth PNG = float16 bits of the rendered depth; forward flow PNG (H, 2W) = u | v in float16 bits,
    equal at static pixels to the reprojection of the pixel's point into the next frame (by hand)."""
    root, seqs = native
    written = seqs[SEQ_A][1]
    truth = written.cameras["left"]
    d = f"{SEQ_A}_source_left"
    t = 2
    bits = np.array(Image.open(written.split_dir / d / "depths" / f"{d}_{t:04d}.geometric.png"))
    assert bits.dtype == np.uint16 and bits.shape == (H, W)
    np.testing.assert_array_equal(bits.view(np.float16), truth.depth_z[t].astype(np.float16))
    flow = (
        np.array(Image.open(written.split_dir / d / "flow_forward" / f"{d}_{t:04d}.png"))
        .view(np.float16)
        .astype(np.float64)
    )
    assert flow.shape == (H, 2 * W)
    mask = np.array(Image.open(written.split_dir / d / "flow_forward_mask" / f"{d}_{t:04d}.png")) > 0
    static = (truth.inst[t] == 0) & (truth.depth_z[t] > 0)
    assert np.all(mask[static])
    K = truth.K_pix
    rows, cols = np.nonzero(static)
    z = truth.depth_z[t][rows, cols].astype(np.float64)
    X = np.stack([(cols - K[0, 2]) / K[0, 0] * z, (rows - K[1, 2]) / K[1, 1] * z, z], 1)
    Xw = X @ truth.world_from_cam[t][:3, :3].T + truth.world_from_cam[t][:3, 3]
    c2 = np.linalg.inv(truth.world_from_cam[t + 1])
    X2 = Xw @ c2[:3, :3].T + c2[:3, 3]
    u2 = K[0, 0] * X2[:, 0] / X2[:, 2] + K[0, 2]
    v2 = K[1, 1] * X2[:, 1] / X2[:, 2] + K[1, 2]
    np.testing.assert_allclose(flow[rows, cols], u2 - cols, atol=2e-3, rtol=1e-3)
    np.testing.assert_allclose(flow[rows, W + cols], v2 - rows, atol=2e-3, rtol=1e-3)
    recs = [r for r in _records(root) if r["sequence_name"] == SEQ_A]
    assert [r["camera_name"] for r in recs] == ["left"] * T + ["right"] * T
    last = [r for r in recs if r["frame_number"] == T - 1 and r["camera_name"] == "left"][0]
    assert last["flow_forward"] is None and recs[0]["flow_backward"] is None
    assert all(r["trajectories"] is None for r in recs if r["camera_name"] == "right")


# ---------------------------------------------------------------------------------------------------
# Round trip against ground truth
# ---------------------------------------------------------------------------------------------------


def _frames(clips, seq):
    """[(clip, i, meta)] of one sequence's frames."""
    return [(c, i, c.meta(i)) for c in clips if c.scene == f"valid-{seq}" for i in range(len(c))]


def test_round_trip_cameras_depth_inst_and_masks(native, converted):
    _, seqs = native
    out, clips = converted
    sx, sy = _sx()
    seen = set()
    for seq, (sc, written) in seqs.items():
        for clip, i, m in _frames(clips, seq):
            cam, t = m["camera"], m["frame_index"]
            truth = written.cameras[cam]
            seen.add((seq, cam, t))
            assert m["clip_kind"] == "video"
            assert m["timestamp"] == pytest.approx(t / FPS, abs=1e-12)
            wfc = m["cam2world"]
            assert np.abs(wfc[:3, :3] - truth.world_from_cam[t][:3, :3]).max() <= 1e-4
            assert np.abs(wfc[:3, 3] - truth.world_from_cam[t][:3, 3]).max() <= 1e-4
            np.testing.assert_allclose(m["K"], geometry.resize_K(truth.K_pix, sx, sy), rtol=0, atol=1e-9)
            d = clip.frame(i, ["depth", "mask", "inst"])
            want = resize_nearest(truth.depth_z[t], (OUT_W, OUT_H))
            ok = want >= 1e-5
            np.testing.assert_array_equal(d["depth"] > 0, ok)
            np.testing.assert_allclose(d["depth"][ok], want[ok], rtol=2.0**-11, atol=0)
            inst = resize_nearest(truth.inst[t], (OUT_W, OUT_H))
            np.testing.assert_array_equal(d["inst"], np.where(ok, inst, 0))
            moving = sc.model.moving_ids(t)
            np.testing.assert_array_equal((d["mask"] & MASK_DYNAMIC) > 0, np.isin(inst, moving) & ok)
            np.testing.assert_array_equal((d["mask"] & MASK_VALID) > 0, ok)
    assert len(seen) == 2 * 2 * T
    assert validate.main([str(out)]) == 0


def _written_rows(sc, xyz_clip0, t0):
    """Indices into the written trajectories of the shard's rows (matched by their exact float32 xyz)."""
    written = sc.tracks.xyz[t0].astype(np.float32)
    lookup = {tuple(p): n for n, p in enumerate(written)}
    return np.array([lookup[tuple(p)] for p in xyz_clip0])


def test_round_trip_tracks_scene_flow_and_doppler(native, converted):
    _, seqs = native
    _, clips = converted
    sx, sy = _sx()
    for seq, (sc, written) in seqs.items():
        truth = written.cameras["left"]
        K = geometry.resize_K(truth.K_pix, sx, sy)
        left = [c for c in clips if c.scene == f"valid-{seq}" and c.meta(0)["camera"] == "left"]
        right = [c for c in clips if c.scene == f"valid-{seq}" and c.meta(0)["camera"] == "right"]
        assert left and right and all(c.frame(0, ["tracks"])["tracks"]["xyz"].shape == (0, 3) for c in right)
        n_checked = n_doppler = 0
        for clip in left:
            frames = [clip.frame(i, ["tracks", "depth", "doppler", "inst"]) for i in range(len(clip))]
            ts = [f["meta"]["frame_index"] for f in frames]
            rows = _written_rows(sc, frames[0]["tracks"]["xyz"][frames[0]["tracks"]["valid"]], ts[0])
            for f, t in zip(frames, ts):
                tr = f["tracks"]
                assert tr["valid"].all()
                np.testing.assert_array_equal(tr["xyz"], sc.tracks.xyz[t][rows].astype(np.float32))
                uv_native = sc.tracks.uv[t][rows]  # what the writer stored, minus its +0.5
                uv_want = np.stack([(uv_native[:, 0] + 0.5) * sx - 0.5, (uv_native[:, 1] + 0.5) * sy - 0.5], 1)
                inside = np.all((uv_want >= -0.5) & (uv_want < [OUT_W - 0.5, OUT_H - 0.5]), axis=1)
                np.testing.assert_array_equal(tr["visible"], sc.tracks.visible[t][rows] & inside)
                vis = tr["visible"]
                np.testing.assert_allclose(tr["uv"][vis], uv_want[vis], atol=1e-4)
            # scene flow frame 0 -> last, at the source's track pixels
            flow, fvalid = clip.scene_flow(0, len(clip) - 1)
            t0, t1 = ts[0], ts[-1]
            tr0 = frames[0]["tracks"]
            _, _, winner = geometry.track_scene_flow(
                tr0["uv"], tr0["xyz"], frames[-1]["tracks"]["xyz"], tr0["visible"], OUT_H, OUT_W
            )
            for r, c in zip(*np.nonzero(winner >= 0)):
                n = rows[winner[r, c]]
                assert fvalid[r, c]
                if frames[0]["inst"][r, c] == 0:  # the static environment: exactly zero
                    np.testing.assert_array_equal(flow[r, c], 0.0)
                else:  # the analytic motion of that surface point
                    np.testing.assert_allclose(flow[r, c], sc.tracks.xyz[t1][n] - sc.tracks.xyz[t0][n], atol=1e-5)
                    n_checked += 1
            # Doppler at track pixels: v_r = p . v / |p| / dt from the truth (depth, cameras, point motion)
            for f, t in zip(frames, ts):
                if t + 1 >= T:
                    assert np.all(np.isnan(f["doppler"]))
                    continue
                tr = f["tracks"]
                _, _, winner = geometry.track_scene_flow(tr["uv"], tr["xyz"], tr["xyz"], tr["visible"], OUT_H, OUT_W)
                depth_true = resize_nearest(truth.depth_z[t], (OUT_W, OUT_H)).astype(np.float64)
                for r, c in zip(*np.nonzero(winner >= 0)):
                    n = rows[winner[r, c]]
                    z = depth_true[r, c]
                    if z < 1e-5:  # the nearest pixel after the resize sees no surface: Doppler unknown
                        assert np.isnan(f["doppler"][r, c])
                        continue
                    p = np.array([(c - K[0, 2]) / K[0, 0] * z, (r - K[1, 2]) / K[1, 1] * z, z])
                    Xw = truth.world_from_cam[t][:3, :3] @ p + truth.world_from_cam[t][:3, 3]
                    Xw2 = Xw + (sc.tracks.xyz[t + 1][n] - sc.tracks.xyz[t][n])
                    c2w = truth.world_from_cam[t + 1]
                    p2 = c2w[:3, :3].T @ (Xw2 - c2w[:3, 3])
                    v_r = p @ (p2 - p) / np.linalg.norm(p) * FPS
                    assert f["doppler"][r, c] == pytest.approx(v_r, rel=5e-3, abs=2e-3)
                    n_doppler += 1
                assert np.all(np.isnan(f["doppler"][winner < 0]))
        assert n_checked > 20 and n_doppler > 100


# ---------------------------------------------------------------------------------------------------
# Options, conventions, failures
# ---------------------------------------------------------------------------------------------------


def _copy(native, tmp_path) -> Path:
    root, _ = native
    dst = tmp_path / "root"
    shutil.copytree(root, dst)
    return dst


def _left(seq, t, sub, name_fmt):
    d = f"{seq}_source_left"
    return Path("valid") / d / sub / name_fmt.format(d=d, t=t)


def _rewrite_traj(path: Path, **changes):
    d = torch.load(path, weights_only=True)
    for k, fn in changes.items():
        d[k] = fn(d[k])
    torch.save(d, path)


def test_traj_2d_in_opencv_convention_is_detected(native, converted, tmp_path):
    root = _copy(native, tmp_path)
    for p in (root / "valid" / f"{SEQ_A}_source_left" / "trajectories").glob("*.pth"):
        _rewrite_traj(p, traj_2d=lambda a: torch.cat([a[:, :2] - 0.5, a[:, 2:]], 1))
    out = tmp_path / "out"
    assert (
        convert.run(
            [
                "--dataset",
                "dynamicreplica",
                "--root",
                str(root),
                "--out",
                str(out),
                "--max-side",
                str(OUT_W),
                "--clip-length",
                "4",
                "--scenes",
                f"valid/{SEQ_A}",
                "--no-progress",
            ]
        )
        == 0
    )
    stats = json.loads((out / "scenes" / f"valid-{SEQ_A}.json").read_text())["stats"]
    assert stats["traj_2d_pixel_center"] == 0.0
    ref = {c.keys[0]: c for c in converted[1] if c.scene == f"valid-{SEQ_A}"}
    for s in (out / "shards").glob("*.tar"):
        for c in iter_clips(s):
            a, b = c.frame(0, ["tracks"])["tracks"], ref[c.keys[0]].frame(0, ["tracks"])["tracks"]
            np.testing.assert_allclose(a["uv"][a["visible"]], b["uv"][b["visible"]], atol=1e-4)
    # forcing the other convention, or a shifted traj_2d, is refused
    opts = DynamicReplicaOptions(traj_2d_pixel_center="raster", max_side=OUT_W)
    with pytest.raises(ConversionError, match="traj_2d does not match"):
        DynamicReplicaConverter(root, opts).convert_scene(f"valid/{SEQ_A}", _NullWriter())


class _NullWriter:
    def add_clip(self, clip):
        clip.validate()


def test_options_and_splits_are_validated(native, tmp_path):
    root, _ = native
    with pytest.raises(ValueError, match="cameras"):
        DynamicReplicaOptions(cameras="left,centre")
    with pytest.raises(ValueError, match="traj_2d_pixel_center"):
        DynamicReplicaOptions(traj_2d_pixel_center="half")
    with pytest.raises(ValueError, match="unknown Dynamic Replica split"):
        DynamicReplicaConverter(root, DynamicReplicaOptions(split="val")).scenes()
    with pytest.raises(ValueError, match="no ground truth"):
        DynamicReplicaConverter(root, DynamicReplicaOptions(split="real")).scenes()
    with pytest.raises(ValueError, match="train/frame_annotations_train.jgz"):
        DynamicReplicaConverter(root, DynamicReplicaOptions(split="train")).scenes()
    conv = DynamicReplicaConverter(root, DynamicReplicaOptions(split="valid", cameras="left"))
    assert conv.scenes() == [f"valid/{SEQ_A}", f"valid/{SEQ_B}"]
    n_clips = []
    conv.convert_scene(
        f"valid/{SEQ_A}", type("W", (), {"add_clip": lambda self, c: n_clips.append(c.frames[0].extra["camera"])})()
    )
    assert set(n_clips) == {"left"}


def _drop_record(cam, frame):
    def f(recs):
        return [
            r
            for r in recs
            if not (r["sequence_name"] == SEQ_B and r["camera_name"] == cam and r["frame_number"] == frame)
        ]

    return f


def _edit_record(cam, frame, fn):
    def f(recs):
        for r in recs:
            if r["sequence_name"] == SEQ_B and r["camera_name"] == cam and r["frame_number"] == frame:
                fn(r)
        return recs

    return f


# case: (what to damage: "files" (a function of the root) or "records" (a function of the record list),
#        the file the report must name (relative to the root), a phrase of the reason)
FAILURES = {
    "truncated_image": (
        "files",
        lambda root: truncate(root / _left(SEQ_B, 3, "images", "{d}-{t:04d}.png")),
        _left(SEQ_B, 3, "images", "{d}-{t:04d}.png"),
        "truncated",
    ),
    "corrupt_depth": (
        "files",
        lambda root: (root / _left(SEQ_B, 1, "depths", "{d}_{t:04d}.geometric.png")).write_bytes(b"\x89PNG garbage"),
        _left(SEQ_B, 1, "depths", "{d}_{t:04d}.geometric.png"),
        "unreadable",
    ),
    "missing_image_file": (
        "files",
        lambda root: (root / _left(SEQ_B, 5, "images", "{d}-{t:04d}.png")).unlink(),
        _left(SEQ_B, 5, "images", "{d}-{t:04d}.png"),
        "missing image",
    ),
    "missing_frame_record": (
        "records",
        _drop_record("left", 4),
        Path("valid/frame_annotations_valid.jgz"),
        "missing frame(s) [4]",
    ),
    "mismatched_camera_counts": (
        "records",
        _drop_record("right", T - 1),
        Path("valid/frame_annotations_valid.jgz"),
        "mismatched frame counts",
    ),
    "unknown_intrinsics_format": (
        "records",
        _edit_record("right", 2, lambda r: r["viewpoint"].update(intrinsics_format="screen")),
        Path("valid/frame_annotations_valid.jgz"),
        "unknown intrinsics_format",
    ),
    "unknown_record_version": (
        "records",
        _edit_record("left", 0, lambda r: r.pop("viewpoint")),
        Path("valid/frame_annotations_valid.jgz"),
        "unknown annotation version",
    ),
    "nan_trajectories": (
        "files",
        lambda root: _rewrite_traj(
            root / _left(SEQ_B, 6, "trajectories", "{t:06d}.pth"),
            traj_3d_world=lambda a: a.index_fill(0, torch.tensor([3]), float("nan")),
        ),
        _left(SEQ_B, 6, "trajectories", "{t:06d}.pth"),
        "non-finite",
    ),
    "mismatched_track_counts": (
        "files",
        lambda root: _rewrite_traj(
            root / _left(SEQ_B, 2, "trajectories", "{t:06d}.pth"),
            **{k: (lambda a: a[:-1]) for k in ("traj_2d", "traj_3d_world", "verts_inds_vis", "instances")},
        ),
        _left(SEQ_B, 2, "trajectories", "{t:06d}.pth"),
        "N must be fixed",
    ),
}


@pytest.mark.parametrize("case", sorted(FAILURES))
def test_failure_names_the_file_and_the_other_scene_finishes(native, tmp_path, case):
    root = _copy(native, tmp_path)
    kind, damage, bad_file, reason = FAILURES[case]
    if kind == "records":
        _write_records(root, damage(_records(root)))
    else:
        damage(root)
    out = tmp_path / "out"
    rc = convert.run(
        ["--dataset", "dynamicreplica", "--root", str(root), "--out", str(out), "--max-side", "32", "--no-progress"]
    )
    assert rc == 1
    rep = json.loads((out / "report.json").read_text())
    assert [c["scene"] for c in rep["converted"]] == [f"valid/{SEQ_A}"]
    (failed,) = rep["failed"]
    assert failed["scene"] == f"valid/{SEQ_B}"
    assert failed["file"] is not None and Path(failed["file"]) == root / bad_file, failed
    assert reason in failed["error"], failed["error"]


class _Payload:
    """Unpickling this runs open(marker, 'w'): a file appears if the loader executes pickled code."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_malicious_trajectory_pickle_is_refused_and_never_runs(native, tmp_path):
    root = _copy(native, tmp_path)
    marker = tmp_path / "payload_ran"
    bad = root / _left(SEQ_B, 0, "trajectories", "{t:06d}.pth")
    d = torch.load(bad, weights_only=True)
    d["extra"] = _Payload(marker)
    torch.save(d, bad)
    with pytest.raises(ConversionError) as e:
        DynamicReplicaConverter(root, DynamicReplicaOptions(max_side=32)).convert_scene(f"valid/{SEQ_B}", _NullWriter())
    assert e.value.path == str(bad) and "weights_only" in e.value.reason
    out = tmp_path / "out"
    assert (
        convert.run(
            ["--dataset", "dynamicreplica", "--root", str(root), "--out", str(out), "--max-side", "32", "--no-progress"]
        )
        == 1
    )
    assert json.loads((out / "report.json").read_text())["failed"][0]["file"] == str(bad)
    assert not marker.exists()


def test_resume_redoes_only_the_failed_scene(native, tmp_path):
    root = _copy(native, tmp_path)
    img = root / _left(SEQ_B, 3, "images", "{d}-{t:04d}.png")
    good = img.read_bytes()
    truncate(img)
    out = tmp_path / "out"
    args = ["--dataset", "dynamicreplica", "--root", str(root), "--out", str(out), "--max-side", "32", "--no-progress"]
    assert convert.run(args) == 1
    first = shard_hashes(out)
    img.write_bytes(good)
    assert convert.run(args + ["--resume"]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert [c["scene"] for c in rep["converted"]] == [f"valid/{SEQ_B}"]
    assert [s["scene"] for s in rep["skipped"]] == [f"valid/{SEQ_A}"]
    second = shard_hashes(out)
    assert {k: v for k, v in second.items() if k in first} == first and len(second) == 2


def test_kill_and_rerun_gives_identical_shards(native, tmp_path):
    root, _ = native
    args = ["--root", str(root), "--max-side", "0", "--clip-length", "2", "--rgb-lossless"]
    clean, killed = tmp_path / "clean", tmp_path / "killed"
    run_cli(convert_cmd("dynamicreplica", clean, *args))
    kill_after_first_scene_then_resume(convert_cmd("dynamicreplica", killed, *args), killed)
    assert shard_hashes(killed) == shard_hashes(clean)


def test_pickled_instance_map_path_is_never_unpickled(native, tmp_path):
    """Real downloads hold instance_id_maps/*.pkl beside the PNGs: a record naming the .pkl is read from
    the PNG next to it, and the pickle is never opened."""
    root = _copy(native, tmp_path)
    marker = tmp_path / "payload_ran"
    recs = _records(root)
    for r in recs:
        if r["sequence_name"] == SEQ_A and r["instance_id_map_path"]:
            pkl = Path(r["instance_id_map_path"]).with_suffix(".pkl")
            (root / "valid" / pkl).write_bytes(__import__("pickle").dumps(_Payload(marker)))
            r["instance_id_map_path"] = str(pkl)
    _write_records(root, recs)
    got = []
    DynamicReplicaConverter(root, DynamicReplicaOptions(max_side=32, cameras="left")).convert_scene(
        f"valid/{SEQ_A}", type("W", (), {"add_clip": lambda self, c: got.extend(f.inst for f in c.frames)})()
    )
    assert not marker.exists() and any((g > 0).any() for g in got)
