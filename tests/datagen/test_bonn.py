"""Bonn RGB-D Dynamic: synthetic scene -> TUM RGB-D layout (rgb/ and uint16 depth/ PNGs, rgb.txt, depth.txt,
groundtruth.txt) -> converter (through the real driver) -> shards, against the synthetic truth: rgb/depth
association by timestamp (an rgb frame without depth dropped), depth / 5000, constant K, poses (nearest and
interpolated); a missing groundtruth fails its scene alone; the output validates."""

import json

import numpy as np
import pytest
from convert_testlib import iter_frames, read_clips, run_convert

from datagen import geometry, validate
from datagen.converters.bonn import BonnOptions, associate, pose_at, read_groundtruth
from datagen.format.index import read_index
from datagen.synthetic import SceneConfig, generate_scene
from datagen.synthetic.native.bonn import write_bonn

W, H, T, L = 64, 48, 6, 3
SPREAD = (0.03, -0.02, 0.01)


@pytest.fixture(scope="module")
def scene():
    return generate_scene(SceneConfig(seed=7, width=W, height=H, num_frames=T), "b")


def _k_args(K):
    return [
        "--fx",
        repr(float(K[0, 0])),
        "--fy",
        repr(float(K[1, 1])),
        "--cx",
        repr(float(K[0, 2])),
        "--cy",
        repr(float(K[1, 2])),
    ]


@pytest.fixture(scope="module")
def conv(scene, tmp_path_factory):
    base = tmp_path_factory.mktemp("bonn")
    truth = write_bonn(scene, base / "root", "rgbd_bonn_balloon2")
    spread = write_bonn(scene, base / "spread", "rgbd_bonn_crowd2", gt_spread=SPREAD)
    K = _k_args(truth["K"])
    assert run_convert("bonn", base / "root", base / "out", "--max-side", "0", *K, clip_length=L) == 0
    assert (
        run_convert(
            "bonn",
            base / "spread",
            base / "interp",
            "--max-side",
            "0",
            "--pose-lookup",
            "interpolate",
            *K,
            clip_length=L,
        )
        == 0
    )
    assert run_convert("bonn", base / "spread", base / "nearest", "--max-side", "0", *K, clip_length=L) == 0
    return {
        "base": base,
        "truth": truth,
        "spread": spread,
        "out": base / "out",
        "clips": read_clips(base / "out"),
        "interp": read_clips(base / "interp"),
        "nearest": read_clips(base / "nearest"),
    }


def test_associate_is_tum_greedy():
    # 0.00 <-> 0.004 and 0.033 <-> 0.030 (nearest first); 0.5 has nothing within 0.02 s; each stamp once
    assert associate([0.0, 0.033, 0.5], [0.004, 0.030, 0.031], 0.02) == [(0, 0), (1, 2)]
    assert associate([0.0], [0.03], 0.02) == []


def test_native_layout(conv):
    d = conv["truth"]["dir"]
    rgb = [ln for ln in (d / "rgb.txt").read_text().splitlines() if not ln.startswith("#")]
    assert len(rgb) == T + 1 and rgb[0].split()[1].startswith("rgb/") and rgb[0].split()[1].endswith(".png")
    gt = [ln.split() for ln in (d / "groundtruth.txt").read_text().splitlines() if not ln.startswith("#")]
    assert len(gt) == 2 * T and all(len(r) == 8 for r in gt)
    import cv2

    raw = cv2.imread(
        str(d / [ln for ln in (d / "depth.txt").read_text().splitlines() if not ln.startswith("#")][0].split()[1]),
        cv2.IMREAD_UNCHANGED,
    )
    assert raw.dtype == np.uint16 and raw.shape == (H, W)


@pytest.mark.parametrize("which", ["clips", "interp"])
def test_geometry_matches_truth(scene, conv, which):
    truth = conv["truth"] if which == "clips" else conv["spread"]
    frames = list(iter_frames(conv[which]))
    assert len(frames) == T  # the extra rgb frame (no depth within 0.02 s) is dropped
    for t, (c, i) in enumerate(frames):
        m = c.meta(i)
        assert m["timestamp"] == pytest.approx(truth["rgb_stamps"][t], abs=1e-6)
        assert m["depth_timestamp"] == pytest.approx(truth["depth_stamps"][t], abs=1e-6)
        # interpolate: stamps printed to 1 us over a 10 ms gap give a 1e-4 fraction error x SPREAD (3e-6 m)
        assert np.abs(np.asarray(m["cam2world"]) - scene.world_from_cam[t]).max() <= (
            1e-6 if which == "clips" else 1e-5
        )
        np.testing.assert_allclose(m["K"], truth["K"], atol=1e-9)
        depth = c.frame(i, ["depth"])["depth"]
        np.testing.assert_array_equal(depth, truth["depth"][t])
        ok = truth["depth"][t] > 0
        assert (
            ok.mean() > 0.3 and np.abs(depth[ok] - scene.depth_z[t][ok]).max() <= 1e-4 + 2e-6
        )  # quantisation 1/5000 m (+ float32)
    if which == "interp":
        assert len(frames[0][0].meta(frames[0][1])["pose_timestamp"]) == 2


def test_nearest_pose_is_the_nearest_row(scene, conv):
    """With rows at stamp -+ 5 ms and translations -+ SPREAD, nearest takes one of them: SPREAD off."""
    for t, (c, i) in enumerate(iter_frames(conv["nearest"])):
        off = np.asarray(c.meta(i)["cam2world"])[:3, 3] - scene.world_from_cam[t][:3, 3]
        assert np.allclose(np.abs(off), np.abs(SPREAD), atol=1e-6)


def test_pose_lookup_units(scene):
    gt = (
        np.array([0.0, 1.0]),
        np.array([[0.0, 0, 0], [2.0, 0, 0]]),
        np.array([[0, 0, 0, 1.0], [0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4)]]),
    )
    T, used = pose_at(0.5, gt, "interpolate", 0.6)
    np.testing.assert_allclose(T[:3, 3], [1, 0, 0])
    np.testing.assert_allclose(
        T[:3, :3], geometry.quat_to_rotmat([0, 0, np.sin(np.pi / 8), np.cos(np.pi / 8)]), atol=1e-12
    )
    assert used == [0.0, 1.0] and pose_at(0.5, gt, "interpolate", 0.4) is None
    assert pose_at(0.7, gt, "nearest", 0.4)[1] == [1.0] and pose_at(0.5, gt, "nearest", 0.4) is None
    with pytest.raises(ValueError, match="pose_lookup"):
        BonnOptions(pose_lookup="linear")


def test_frame_selection(scene, conv, tmp_path):
    K = _k_args(conv["truth"]["K"])
    assert (
        run_convert(
            "bonn",
            conv["base"] / "root",
            tmp_path / "sel",
            "--frame-start",
            "2",
            "--frame-stop",
            "5",
            *K,
            clip_length=L,
        )
        == 0
    )
    frames = list(iter_frames(read_clips(tmp_path / "sel")))
    assert [c.meta(i)["frame_index"] for c, i in frames] == [2, 3, 4]
    assert frames[0][0].meta(frames[0][1])["timestamp"] == pytest.approx(conv["truth"]["rgb_stamps"][2], abs=1e-6)


def test_output_validates_and_declares_coverage(conv):
    assert validate.main([str(conv["out"])]) == 0
    cov = read_index(conv["out"])["coverage"]
    assert cov["depth"] == {"kind": "dense", "metric": True} and cov["pose"] == {"kind": "dense", "metric": True}
    for q in ("scene_flow", "tracks", "doppler", "dynamic_mask"):
        assert cov[q]["kind"] == "absent"
    rec = json.loads((conv["out"] / "scenes" / "rgbd_bonn_balloon2.json").read_text())
    assert rec["stats"]["rgb_without_depth"] == 1 and rec["stats"]["frames"] == T


def test_missing_groundtruth_fails_its_scene_alone(scene, tmp_path):
    root = tmp_path / "root"
    K = _k_args(write_bonn(scene, root, "rgbd_bonn_good")["K"])
    bad = write_bonn(scene, root, "rgbd_bonn_nogt")["dir"]
    (bad / "groundtruth.txt").unlink()
    far = write_bonn(scene, root, "rgbd_bonn_farposes")["dir"]  # poses 0.5 s away from every image
    gt = far / "groundtruth.txt"
    lines = [
        ln if ln.startswith("#") else f"{float(ln.split()[0]) + 0.5:.6f} " + " ".join(ln.split()[1:])
        for ln in gt.read_text().splitlines()
    ]
    gt.write_text("\n".join(lines) + "\n")
    assert run_convert("bonn", root, tmp_path / "out", *K, clip_length=L) == 1
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert [c["scene"] for c in rep["converted"]] == ["rgbd_bonn_good"]
    failed = {f["scene"]: f for f in rep["failed"]}
    assert failed["rgbd_bonn_nogt"]["file"].endswith("rgbd_bonn_nogt/groundtruth.txt")
    assert "missing groundtruth" in failed["rgbd_bonn_nogt"]["error"]
    assert "without a pose" in failed["rgbd_bonn_farposes"]["error"]
    assert validate.main([str(tmp_path / "out")]) == 0


def test_groundtruth_reader_refuses_bad_rows(tmp_path):
    p = tmp_path / "groundtruth.txt"
    p.write_text("# ground truth\n1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 0\n")
    with pytest.raises(Exception, match="8 fields expected"):
        read_groundtruth(p)
    p.write_text("1.0 0 0 0 0 0 0 2\n")
    with pytest.raises(Exception, match="unit norm"):
        read_groundtruth(p)


def test_manifest_and_split(scene, tmp_path):
    import manifests

    man = manifests.load_manifest("bonn")
    assert man["splits"]["video_depth"]["frames"] == [30, 140] and len(man["splits"]["video_depth"]["scenes"]) == 5
    assert man["source"]["intrinsics"]["fx"] == pytest.approx(542.822841)
    root = tmp_path / "root"
    write_bonn(scene, root, "rgbd_bonn_balloon2")
    with pytest.raises(SystemExit):  # 4 of the split's sequences are missing
        run_convert("bonn", root, tmp_path / "o", "--split", "video_depth", clip_length=L)
