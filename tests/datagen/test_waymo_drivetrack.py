"""Waymo-DriveTrack (TAPVid-3D npz): synthetic scene -> native npz -> converter (through the real driver)
-> shards, compared with the synthetic GROUND TRUTH; failures reported per scene; kill-and-resume gives
the same shards.

The fixture's vehicle is one rigid object of the synthetic scene; its tracks are its vertex tracks, so the
truth for every quantity is the synthetic model: camera poses and K, the vertices' positions, the object's
world_from_object poses (scene.instance_poses), visibility.
"""

import json
import re
from pathlib import Path

import numpy as np
import pytest
from convert_testlib import (
    assert_tracks_exact,
    convert_cmd,
    iter_frames,
    kill_after_first_scene_then_resume,
    read_clips,
    run_cli,
    run_convert,
    shard_hashes,
    stored_track_rows,
)

import manifests
from datagen import geometry, validate
from datagen.converters.waymo_drivetrack import DriveTrackOptions
from datagen.format import MASK_DYNAMIC, MASK_VALID
from datagen.format.index import read_index
from datagen.synthetic import SceneConfig, generate_scene
from datagen.synthetic.native.waymo_drivetrack import drivetrack_filename, pack_jpegs, pick_vehicle, write_drivetrack

CFG = SceneConfig(seed=3, width=128, height=96, num_frames=8, fps=10.0, num_rigid=2, num_nonrigid=0)
FPS = 10.0
L = 4  # clip length: two clips per file
FILE = drivetrack_filename()
STEM = FILE[:-4]


def _stats(out, stem=STEM):
    return json.loads((Path(out) / "scenes" / f"{stem}.json").read_text())["stats"]


class Truth:
    """The synthetic ground truth restricted to the fixture's vehicle, at an output size."""

    def __init__(self, scene, recentre=True):
        self.scene = scene
        self.k, self.rows = pick_vehicle(scene)
        tr = scene.tracks
        C = scene.world_from_cam
        # the converter's world: camera 0 of the file (recentre) or the source world
        self.world_from_src = geometry.invert_rigid(C[0]) if recentre else np.eye(4)
        self.c2w = self.world_from_src[None] @ C
        self.xyz_src = tr.xyz[:, self.rows]
        self.xyz = np.stack([geometry.transform_points(self.world_from_src, x) for x in self.xyz_src])
        self.visible = tr.visible[:, self.rows]
        self.cam = np.stack(
            [geometry.transform_points(geometry.invert_rigid(C[t]), self.xyz_src[t]) for t in range(len(C))]
        )
        self.poses = self.world_from_src[None] @ scene.instance_poses[self.k]

    def K(self, w, h):
        return geometry.resize_K(self.scene.K_pix[0], w / CFG.width, h / CFG.height)

    def uv(self, t, w, h):
        return geometry.project(self.cam[t], self.K(w, h))[0]


@pytest.fixture(scope="module")
def scene():
    return generate_scene(CFG, "vehicle")


@pytest.fixture(scope="module")
def truth(scene):
    return Truth(scene)


@pytest.fixture(scope="module")
def fx(scene, tmp_path_factory):
    """Native npz and its conversions: native size, max side 100, and without recentring; no track cap."""
    base = tmp_path_factory.mktemp("dt")
    path = write_drivetrack(scene, base / "root")
    assert (
        run_convert(
            "waymo_drivetrack", base / "root", base / "out", "--max-side", "0", "--track-cap", "0", clip_length=L
        )
        == 0
    )
    assert (
        run_convert(
            "waymo_drivetrack", base / "root", base / "small", "--max-side", "100", "--track-cap", "0", clip_length=L
        )
        == 0
    )
    assert (
        run_convert(
            "waymo_drivetrack",
            base / "root",
            base / "src",
            "--max-side",
            "100",
            "--track-cap",
            "0",
            "--no-recentre",
            clip_length=L,
        )
        == 0
    )
    return {
        "root": base / "root",
        "path": path,
        "out": base / "out",
        "clips": read_clips(base / "out"),
        "small": read_clips(base / "small"),
        "src": read_clips(base / "src"),
        "small_out": base / "small",
    }


# ----------------------------------------------------------------------------------------------------
# native layout
# ----------------------------------------------------------------------------------------------------


def test_native_layout_is_tapvid3d_drivetrack(scene, truth, fx):
    assert re.fullmatch(r"tapvid3d_\d+_\d+_\d+_\d+_\d+_[1-5]_[A-Za-z0-9_-]{22}\.npz", fx["path"].name)
    with np.load(fx["path"], allow_pickle=False) as z:
        a = {k: z[k] for k in z.files}
    assert set(a) == {"images_jpeg_bytes", "fx_fy_cx_cy", "tracks_XYZ", "visibility", "queries_xyt", "extrinsics_w2c"}
    T, N = CFG.num_frames, len(truth.rows)
    img = a["images_jpeg_bytes"]
    assert img.dtype.kind == "S" and img.shape == (T,)
    raw = img.tobytes()
    w = img.dtype.itemsize
    padded = [raw[t * w : (t + 1) * w] for t in range(T)]
    assert any(p.endswith(b"\x00") for p in padded)  # shorter JPEGs are NUL-padded in the fixed-width array
    assert a["fx_fy_cx_cy"].dtype == np.float64 and a["tracks_XYZ"].shape == (T, N, 3) and a["visibility"].dtype == bool
    K = scene.K_pix[0]
    np.testing.assert_array_equal(a["fx_fy_cx_cy"], [K[0, 0], K[1, 1], K[0, 2], K[1, 2]])
    # tracks are in EACH frame's camera; extrinsics are world-to-camera
    for t in range(T):
        world = geometry.transform_points(geometry.invert_rigid(a["extrinsics_w2c"][t]), a["tracks_XYZ"][t])
        np.testing.assert_allclose(world, truth.xyz_src[t], atol=1e-9)
    q = a["queries_xyt"]
    tq = q[:, 2].astype(int)
    assert np.all(a["visibility"][tq, np.arange(N)])
    np.testing.assert_allclose(q[:, :2], scene.tracks.uv[tq, truth.rows], atol=1e-9)


def test_pack_jpegs_is_fixed_width_bytes(scene):
    arr = pack_jpegs(scene.rgb[:3])
    assert arr.dtype.kind == "S" and arr.shape == (3,)
    assert all(bytes(b).startswith(b"\xff\xd8") and bytes(b).endswith(b"\xff\xd9") for b in arr)


# ----------------------------------------------------------------------------------------------------
# cameras
# ----------------------------------------------------------------------------------------------------


def test_poses_match_truth(scene, truth, fx):
    src_truth = Truth(scene, recentre=False)
    for clips, tr in ((fx["clips"], truth), (fx["small"], truth), (fx["src"], src_truth)):
        for c, i, _ in iter_frames(clips, ()):
            m = c.meta(i)
            G = tr.c2w[m["frame_index"]]
            assert np.abs(np.asarray(m["cam2world"]) - G).max() <= 1e-4
    np.testing.assert_allclose(truth.c2w[0], np.eye(4), atol=1e-12)  # recentred: camera 0 is the world
    stats = _stats(fx["out"])
    np.testing.assert_allclose(stats["source_world_from_cam0"], scene.world_from_cam[0], atol=1e-8)
    assert fx["clips"][0].meta(0)["world_origin"] == "camera 0 of the file"


def test_intrinsics_exact_after_resize(truth, fx):
    for clips, want_w in ((fx["clips"], CFG.width), (fx["small"], 100)):
        for c, i, _ in iter_frames(clips, ()):
            m = c.meta(i)
            assert m["width"] == want_w
            np.testing.assert_allclose(m["K"], truth.K(m["width"], m["height"]), rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------------------------------
# sparse depth, masks, instance ids
# ----------------------------------------------------------------------------------------------------


def test_sparse_depth_is_the_tracks_z(truth, fx):
    n_pix = 0
    for clips in (fx["clips"], fx["small"]):
        for c, i, d in iter_frames(clips, ("depth", "mask", "inst")):
            m = d["meta"]
            t, w, h = m["frame_index"], m["width"], m["height"]
            winners, pix = geometry.track_pixel_winners(truth.uv(t, w, h), truth.visible[t], h, w)
            want = np.zeros(h * w, np.float32)
            want[pix] = truth.cam[t, winners, 2].astype(np.float32)
            np.testing.assert_array_equal(d["depth"].reshape(-1), want)
            has = d["depth"] > 0
            np.testing.assert_array_equal((d["mask"] & MASK_VALID) > 0, has)
            np.testing.assert_array_equal(d["inst"], np.where(has, 1, 0))
            n_pix += int(has.sum())
    assert n_pix > 200


def test_dynamic_bit_matches_truth(scene, truth, fx, tmp_path):
    # a vanishing threshold: the vehicle is dynamic where the synthetic truth says it moves
    assert (
        run_convert(
            "waymo_drivetrack",
            fx["root"],
            tmp_path / "lo",
            "--max-side",
            "0",
            "--moving-threshold",
            "1e-6",
            clip_length=L,
        )
        == 0
    )
    seen = 0
    for c, i, d in iter_frames(read_clips(tmp_path / "lo"), ("depth", "mask")):
        t = d["meta"]["frame_index"]
        has = d["depth"] > 0
        want = truth.k in scene.model.moving_ids(t)
        assert want and np.all(((d["mask"] & MASK_DYNAMIC) > 0)[has] == want)
        assert not np.any((d["mask"] & MASK_DYNAMIC) & ~has)
        seen += int(has.sum())
    assert seen > 100
    assert (
        run_convert(
            "waymo_drivetrack",
            fx["root"],
            tmp_path / "hi",
            "--max-side",
            "0",
            "--moving-threshold",
            "5.0",
            clip_length=L,
        )
        == 0
    )
    assert not any(np.any(d["mask"] & MASK_DYNAMIC) for _, _, d in iter_frames(read_clips(tmp_path / "hi"), ("mask",)))


# ----------------------------------------------------------------------------------------------------
# tracks, instance poses, scene flow, Doppler
# ----------------------------------------------------------------------------------------------------


def test_tracks_exact(truth, fx):
    for clips in (fx["clips"], fx["small"]):
        assert_tracks_exact(clips, truth)


def test_instance_poses_match_the_objects_true_motion(truth, fx):
    ref = _stats(fx["out"])["reference_frame"]
    got_ref = np.asarray(_pose_at(fx["clips"], ref))
    for c, i, _ in iter_frames(fx["clips"], ()):
        m = c.meta(i)
        t = m["frame_index"]
        P = np.asarray(m["instance_poses"][1])  # the reader gives int ids
        # the object frame differs from the synthetic one by a fixed transform: compare relative motion
        want = truth.poses[t] @ geometry.invert_rigid(truth.poses[ref])
        np.testing.assert_allclose(P @ geometry.invert_rigid(got_ref), want, atol=1e-6)
    assert _stats(fx["out"])["rigidity_residual_max_m"] <= 1e-6 and _stats(fx["out"])["frames_without_pose"] == 0


def _pose_at(clips, t):
    for c in clips:
        for i in range(len(c)):
            m = c.meta(i)
            if m["frame_index"] == t:
                return m["instance_poses"][1]
    raise KeyError(t)


def test_scene_flow_at_track_pixels_is_the_objects_rigid_motion(truth, fx):
    checked = 0
    for clips in (fx["clips"], fx["small"]):
        for c in clips:
            n = len(c)
            for a, b in ((0, 1), (0, n - 1), (n - 1, 1)):
                ma, mb = c.meta(a), c.meta(b)
                ta, tb = ma["frame_index"], mb["frame_index"]
                flow, valid = c.scene_flow(a, b)
                d = c.frame(a, ["depth"])["depth"]
                np.testing.assert_array_equal(valid, d > 0)
                # analytic: the point seen at each pixel (the shards' depth on the true camera) moved
                # with the object's true pose from ta to tb
                X = geometry.unproject_depth_z(d, truth.K(ma["width"], ma["height"]), truth.c2w[ta])
                M = truth.poses[tb] @ geometry.invert_rigid(truth.poses[ta])
                want = geometry.transform_points(M, X[valid]) - X[valid]
                assert np.abs(flow[valid] - want).max() <= 1e-4
                if ta != tb:
                    assert np.abs(want).max() > 1e-3  # the vehicle really moves
                checked += int(valid.sum())
    assert checked > 300


def test_scene_flow_falls_back_to_tracks_without_poses(truth, fx, tmp_path):
    """A rigidity tolerance no fit meets: no instance poses, flow comes from the tracks (sparse)."""
    assert (
        run_convert(
            "waymo_drivetrack",
            fx["root"],
            tmp_path / "o",
            "--max-side",
            "0",
            "--track-cap",
            "0",
            "--rigidity-tol",
            "1e-300",
            clip_length=L,
        )
        == 0
    )
    assert _stats(tmp_path / "o")["frames_without_pose"] == CFG.num_frames
    for c in read_clips(tmp_path / "o"):
        assert all(not c.meta(i)["instance_poses"] for i in range(len(c)))
        frames = [c.meta(i)["frame_index"] for i in range(len(c))]
        rows = stored_track_rows(truth, frames)
        flow, valid, tidx = c.scene_flow(0, len(c) - 1, with_track_index=True)
        assert valid.sum() > 20
        j = rows[tidx[valid]]
        want = truth.xyz[frames[-1], j] - truth.xyz[frames[0], j]
        assert np.abs(flow[valid] - want).max() <= 1e-5
    assert validate.main([str(tmp_path / "o")]) == 0


def test_doppler_matches_an_independent_computation(truth, fx):
    errs, T = [], CFG.num_frames
    for clips in (fx["clips"], fx["small"]):
        for c, i, d in iter_frames(clips, ("depth", "doppler")):
            m = d["meta"]
            t, w, h = m["frame_index"], m["width"], m["height"]
            if t + 1 == T:
                assert np.all(np.isnan(d["doppler"])) and m["doppler_next_frame_index"] is None
                continue
            winners, pix = geometry.track_pixel_winners(truth.uv(t, w, h), truth.visible[t], h, w)
            np.testing.assert_array_equal(np.flatnonzero(np.isfinite(d["doppler"])), pix)
            # by hand: the pixel's point (true K, depth) in camera t, displaced by its track's true world
            # motion to t + 1, seen from camera t + 1; radial velocity p . (p' - p) / |p| / dt
            row, col = np.divmod(pix, w)
            z = d["depth"].reshape(-1)[pix].astype(np.float64)
            Kinv = np.linalg.inv(truth.K(w, h))
            p = (np.stack([col, row, np.ones_like(col)], -1) @ Kinv.T) * z[:, None]
            Xw = p @ truth.c2w[t][:3, :3].T + truth.c2w[t][:3, 3]
            Xw1 = Xw + truth.xyz[t + 1, winners] - truth.xyz[t, winners]
            w2c1 = np.linalg.inv(truth.c2w[t + 1])
            p1 = Xw1 @ w2c1[:3, :3].T + w2c1[:3, 3]
            vr = np.sum(p * (p1 - p), -1) / np.linalg.norm(p, axis=-1) * FPS
            errs.append(np.abs(d["doppler"].reshape(-1)[pix] - vr))
            assert np.abs(vr).max() > 0.1
    e = np.concatenate(errs)
    assert len(e) > 200 and e.max() <= 1e-4
    assert fx["clips"][0].meta(0)["doppler_units"] == "m/s" and fx["clips"][0].meta(0)["doppler_dt_s"] == pytest.approx(
        0.1
    )


# ----------------------------------------------------------------------------------------------------
# dataset level: validation, stats, selection, splits, options
# ----------------------------------------------------------------------------------------------------


def test_output_validates_and_declares_coverage(fx):
    assert validate.main([str(fx["out"])]) == 0
    assert validate.main([str(fx["small_out"])]) == 0
    idx = read_index(fx["out"])
    assert sorted(idx["fields"]) == sorted(
        ["frame.json", "rgb.jpg", "depth.exr", "mask.png", "inst.png", "tracks.npz", "doppler.exr"]
    )
    cov = idx["coverage"]
    assert cov["depth"] == {"kind": "sparse", "metric": True}
    for q, kind in (
        ("rgb", "dense"),
        ("pose", "dense"),
        ("intrinsics", "dense"),
        ("scene_flow", "sparse"),
        ("tracks", "sparse"),
        ("doppler", "sparse"),
        ("dynamic_mask", "sparse"),
    ):
        assert cov[q]["kind"] == kind, q
    m = fx["clips"][0].meta(0)
    assert m["timestamp"] is None and m["source_files"] == [FILE]
    s = _stats(fx["out"])
    assert s["frames"] == CFG.num_frames and s["selected"] is True and s["tracks"] > 20
    assert len(s["camera_step_m"]) == CFG.num_frames - 1 and len(s["rigidity_residual_m"]) == CFG.num_frames
    assert s["vehicle_motion_m"] > 0.05 and all(v > 0 for v in s["bytes_per_frame"].values())


def test_min_motion_selection(fx, tmp_path):
    motion = _stats(fx["out"])["vehicle_motion_m"]
    assert (
        run_convert("waymo_drivetrack", fx["root"], tmp_path / "none", "--min-motion-m", str(motion * 2), clip_length=L)
        == 0
    )
    s = _stats(tmp_path / "none")
    assert s["selected"] is False and s["frames"] == 0 and "min_motion_m" in s["reason"]
    assert read_index(tmp_path / "none")["num_frames"] == 0
    assert (
        run_convert("waymo_drivetrack", fx["root"], tmp_path / "all", "--min-motion-m", str(motion / 2), clip_length=L)
        == 0
    )
    assert _stats(tmp_path / "all")["selected"] is True and read_index(tmp_path / "all")["num_frames"] == CFG.num_frames


def test_splits_and_manifest(fx, tmp_path):
    man = manifests.load_manifest("waymo_drivetrack")
    mini = man["splits"]["minival"]["files"]
    assert len(mini) == 50 == len(set(mini)) and man["source"]["counts"] == {"full_eval": 2407, "minival": 50}
    assert all(re.fullmatch(r"tapvid3d_\d+_\d+_\d+_\d+_\d+_[1-5]_[A-Za-z0-9_-]{22}\.npz", f) for f in mini)
    assert "Apache" in man["source"]["licence"] and "Waymo" in man["source"]["licence"]
    assert man["evaluation"]["any4d"] == "unknown"
    with pytest.raises(SystemExit):  # the minival files are not under this root
        run_convert("waymo_drivetrack", fx["root"], tmp_path / "x", "--split", "minival", clip_length=L)
    with pytest.raises(SystemExit):
        run_convert("waymo_drivetrack", fx["root"], tmp_path / "x", "--split", "nonexistent", clip_length=L)
    assert run_convert("waymo_drivetrack", fx["root"], tmp_path / "full", "--split", "full_eval", clip_length=L) == 0


def test_options_are_validated():
    with pytest.raises(ValueError, match="nonfinite_tracks"):
        DriveTrackOptions(nonfinite_tracks="ignore")
    with pytest.raises(ValueError, match="fps"):
        DriveTrackOptions(fps=0)
    with pytest.raises(ValueError, match="unknown"):
        DriveTrackOptions.from_dict({"min_motion": 1.0})


# ----------------------------------------------------------------------------------------------------
# failures: each broken file fails alone, named with its file and reason; the others convert
# ----------------------------------------------------------------------------------------------------


def _edit(path: Path, fn):
    with np.load(path, allow_pickle=False) as z:
        a = {k: z[k] for k in z.files}
    fn(a)
    np.savez(path, **a)


def _set_jpeg(a, t, data):
    blobs = [bytes(b) for b in a["images_jpeg_bytes"]]
    blobs[t] = data
    a["images_jpeg_bytes"] = np.array(blobs, dtype=f"S{max(len(b) for b in blobs)}")


def _truncate_jpeg(a):
    _set_jpeg(a, 2, bytes(a["images_jpeg_bytes"][2])[:300])


def _corrupt_jpeg(a):
    data = bytes(a["images_jpeg_bytes"][3])
    _set_jpeg(
        a, 3, data[:2] + bytes(np.random.default_rng(0).integers(0, 256, len(data) - 4, dtype=np.uint8)) + data[-2:]
    )


def _nan_track(a):
    a["tracks_XYZ"][2, 5, 1] = np.nan


def _pickled(a):
    a["images_jpeg_bytes"] = np.array([bytes(b) for b in a["images_jpeg_bytes"]], dtype=object)


def _reflect(a):
    a["extrinsics_w2c"][:, :, 0] *= -1


FAILURES = {
    # case: (break the npz's arrays, expected words in the reason)
    "truncated_jpeg": (_truncate_jpeg, "images_jpeg_bytes[2]: truncated"),
    "corrupt_jpeg": (_corrupt_jpeg, "images_jpeg_bytes[3]: corrupt JPEG"),
    "nan_tracks": (_nan_track, "non-finite trajectories"),
    "short_visibility": (lambda a: a.update(visibility=a["visibility"][:-1]), "mismatched counts"),
    "short_extrinsics": (lambda a: a.update(extrinsics_w2c=a["extrinsics_w2c"][:-2]), "extrinsics_w2c 6"),
    "pickled_object_array": (_pickled, "pickled object array"),
    "no_extrinsics": (lambda a: a.pop("extrinsics_w2c"), "lacks keys ['extrinsics_w2c']"),
    "reflected_extrinsics": (_reflect, "not a rotation"),
    "wrong_resolution_K": (lambda a: a["fx_fy_cx_cy"].__imul__(4.0), "outside the 128x96 frames"),
}


def _segment(i: int) -> str:
    return f"{1000 + i}_0_000_20_000"


@pytest.fixture(scope="module")
def failures(scene, tmp_path_factory):
    base = tmp_path_factory.mktemp("failures")
    root = base / "root"
    names = {}
    write_drivetrack(scene, root, drivetrack_filename(_segment(99)))
    for i, (case, (breaker, _)) in enumerate(FAILURES.items()):
        p = write_drivetrack(scene, root, drivetrack_filename(_segment(i)))
        _edit(p, breaker)  # np.savez pickles object arrays (the pickled_object_array case)
        names[case] = p
    (root / drivetrack_filename(_segment(98))).write_bytes(b"PK\x03\x04 truncated")
    rc = run_convert("waymo_drivetrack", root, base / "out", clip_length=L)
    report = json.loads((base / "out" / "report.json").read_text())
    return rc, report, names, root


def test_failures_are_isolated_and_exit_nonzero(failures):
    rc, report, names, root = failures
    assert rc == 1
    assert [c["scene"] for c in report["converted"]] == [drivetrack_filename(_segment(99))[:-4]]
    assert len(report["failed"]) == len(FAILURES) + 1
    bad = {f["scene"]: f for f in report["failed"]}[drivetrack_filename(_segment(98))[:-4]]
    assert "unreadable npz" in bad["error"]


@pytest.mark.parametrize("case", sorted(FAILURES))
def test_failure_names_file_and_reason(failures, case):
    _, report, names, _ = failures
    rec = {f["scene"]: f for f in report["failed"]}[names[case].stem]
    assert rec["file"] == str(names[case]), rec
    assert FAILURES[case][1] in rec["error"], rec


def test_nonfinite_tracks_can_be_dropped(scene, tmp_path):
    p = write_drivetrack(scene, tmp_path / "root")
    _edit(p, _nan_track)
    assert (
        run_convert("waymo_drivetrack", tmp_path / "root", tmp_path / "o", "--nonfinite-tracks", "drop", clip_length=L)
        == 0
    )
    assert _stats(tmp_path / "o")["tracks_nonfinite_dropped"] == 1
    assert validate.main([str(tmp_path / "o")]) == 0


# ----------------------------------------------------------------------------------------------------
# resume: a killed run, rerun with --resume, gives the shards of one clean run
# ----------------------------------------------------------------------------------------------------


def test_kill_then_resume_gives_the_same_shards(scene, tmp_path):
    root = tmp_path / "root"
    for k in range(5):
        write_drivetrack(scene, root, drivetrack_filename(_segment(k)))
    args = ["--root", str(root), "--clip-length", str(L), "--max-side", "100"]
    clean, killed = tmp_path / "clean", tmp_path / "killed"
    run_cli(convert_cmd("waymo_drivetrack", clean, *args))
    assert len(shard_hashes(clean)) == 5
    kill_after_first_scene_then_resume(convert_cmd("waymo_drivetrack", killed, *args), killed)
    assert shard_hashes(killed) == shard_hashes(clean)
