"""ParallelDomain-4D: synthetic scene -> GCD's DGP layout (scene JSON with camera datums and a lidar datum,
calibration JSON, RGBA PNGs, depth npz with sky at 1e5 m) from two rig cameras -> converter (through the real
driver) -> shards, against the synthetic truth: camera-to-world poses from the DGP quaternion dict, K from the
calibration, planar depth with sky -> 0 + sky bit, per-camera video clips and one-time multiview clips; a datum
whose rgb is missing is skipped and counted (or fails with --missing-files fail); distortion fails; the output
validates."""

import json

import numpy as np
import pytest
from convert_testlib import iter_frames, read_clips, run_convert

from datagen import validate
from datagen.format import MASK_SKY, MASK_VALID
from datagen.format.index import read_index
from datagen.synthetic import SceneConfig, generate_scene
from datagen.synthetic.native.paralleldomain4d import frame_number, write_paralleldomain4d

W, H, T, L = 64, 48, 4, 2
DROP = (1, 2)  # camera1's frame 2 has no rgb file


@pytest.fixture(scope="module")
def conv(tmp_path_factory):
    base = tmp_path_factory.mktemp("pd4d")
    scene = generate_scene(SceneConfig(seed=3, width=W, height=H, num_frames=T), "pd")
    truth = write_paralleldomain4d(scene, base / "root" / "data", drop=(DROP,))
    assert (
        run_convert(
            "paralleldomain4d",
            base / "root",
            base / "out",
            "--max-side",
            "0",
            "--multiview-stride",
            "2",
            "--rgb-lossless",
            clip_length=L,
        )
        == 0
    )
    return {"base": base, "truth": truth, "out": base / "out", "clips": read_clips(base / "out")}


def test_native_layout(conv):
    d = conv["truth"]["dir"]
    meta = json.loads(next(d.glob("scene_*.json")).read_text())
    images = [e["datum"]["image"] for e in meta["data"] if "image" in e["datum"]]
    assert len(images) == 2 * T and len(meta["data"]) == 2 * T + 1
    assert images[0]["filename"] == f"rgb/camera0/{5:018d}.png"
    assert images[0]["annotations"]["6"].startswith("depth/camera0/")
    assert set(images[0]["pose"]["rotation"]) == {"qw", "qx", "qy", "qz"}
    z = np.load(d / images[0]["annotations"]["6"])["data"]
    assert z.dtype == np.float32 and z.shape == (H, W) and z.max() == 1e5
    import cv2

    assert cv2.imread(str(d / images[0]["filename"]), cv2.IMREAD_UNCHANGED).shape == (H, W, 4)


def test_geometry_matches_truth(conv):
    cams = conv["truth"]["cameras"]
    seen = set()
    for c, i in iter_frames(conv["clips"]):
        m = c.meta(i)
        cam, t = m["camera"], (m["frame_index"] - 5) // 10
        assert m["frame_index"] == frame_number(t) and m["timestamp"] == pytest.approx(t / 10.0)  # 10 fps
        truth = cams[cam]
        np.testing.assert_allclose(m["cam2world"], truth.world_from_cam[t], atol=1e-6)
        np.testing.assert_allclose(m["K"], truth.K_pix, atol=1e-9)
        f = c.frame(i, ["depth", "mask", "rgb"])
        sky = truth.depth_z[t] <= 0
        assert sky.any() and (~sky).mean() > 0.3
        np.testing.assert_array_equal(f["depth"][~sky], truth.depth_z[t][~sky])
        assert np.all(f["depth"][sky] == 0)
        np.testing.assert_array_equal(f["mask"] & MASK_SKY > 0, sky)
        np.testing.assert_array_equal(f["mask"] & MASK_VALID > 0, ~sky)
        np.testing.assert_array_equal(f["rgb"], truth.rgb[t])  # lossless PNG in and out
        seen.add((cam, t, m["clip_kind"]))
    videos = {(cam, t) for cam, t, kind in seen if kind == "video"}
    # camera1 keeps frames 0, 1, 3: one clip of 2, frame 3 left over
    assert videos == {(cam, t) for cam in cams for t in range(T)} - {("camera1", DROP[1]), ("camera1", 3)}
    multi = sorted((t, cam) for cam, t, kind in seen if kind == "multiview")
    assert multi == [(0, "camera0"), (0, "camera1")]  # frame numbers 5, 25 (stride 2); 25 only in camera0


def test_cameras_see_one_world(conv):
    """Camera1's frame-0 depth, unprojected with its pose, reprojects onto camera0's depth at static pixels
    (an independent check of the pose convention: a camera-axis error would break it)."""
    from datagen import geometry

    clip = next(c for c in conv["clips"] if c.meta(0)["clip_kind"] == "multiview")
    f = [clip.frame(i, ["depth"]) for i in range(2)]
    K = np.asarray(f[0]["meta"]["K"])
    X = geometry.unproject_depth_z(f[1]["depth"], K, np.asarray(f[1]["meta"]["cam2world"]))
    p = geometry.transform_points(geometry.invert_rigid(np.asarray(f[0]["meta"]["cam2world"])), X[f[1]["depth"] > 0])
    uv, z = geometry.project(p, K)
    col, row = np.rint(uv[:, 0]).astype(int), np.rint(uv[:, 1]).astype(int)
    ok = (z > 0) & (col >= 0) & (col < W) & (row >= 0) & (row < H)
    d0 = f[0]["depth"][row[ok], col[ok]]
    close = np.abs(d0 - z[ok]) < 0.02 * z[ok]
    assert ok.sum() > 500 and close.mean() > 0.8


def test_stats_validate_and_coverage(conv):
    rec = json.loads((conv["out"] / "scenes" / "scene_000000.json").read_text())
    assert rec["stats"]["datums_missing_files"] == 1 and rec["stats"]["frames"] == 2 * T - 1
    assert validate.main([str(conv["out"])]) == 0
    cov = read_index(conv["out"])["coverage"]
    assert cov["depth"] == {"kind": "dense", "metric": True} and cov["pose"]["kind"] == "dense"
    for q in ("scene_flow", "tracks", "doppler", "dynamic_mask"):
        assert cov[q]["kind"] == "absent"


def test_missing_files_fail_policy_and_distortion(conv, tmp_path):
    base = conv["base"] / "root" / "data"
    assert run_convert("paralleldomain4d", base, tmp_path / "strict", "--missing-files", "fail", clip_length=L) == 1
    fail = json.loads((tmp_path / "strict" / "report.json").read_text())["failed"][0]
    assert fail["file"].endswith(f"rgb/camera1/{frame_number(DROP[1]):018d}.png") and "missing file" in fail["error"]
    calib = next((base / "scene_000000" / "calibration").glob("*.json"))
    c = json.loads(calib.read_text())
    c["intrinsics"][1] = dict(c["intrinsics"][1], k1=0.1)
    root = tmp_path / "distorted"
    import shutil

    shutil.copytree(base / "scene_000000", root / "scene_000000")
    (root / "scene_000000" / "calibration" / calib.name).write_text(json.dumps(c))
    assert run_convert("paralleldomain4d", root, tmp_path / "o2", clip_length=L) == 1
    fail = json.loads((tmp_path / "o2" / "report.json").read_text())["failed"][0]
    assert "not a pinhole camera" in fail["error"] and fail["file"].endswith(calib.name)


def test_camera_selection(conv, tmp_path):
    assert (
        run_convert("paralleldomain4d", conv["base"] / "root", tmp_path / "one", "--cameras", "camera1", clip_length=L)
        == 0
    )
    assert {c.meta(i)["camera"] for c, i in iter_frames(read_clips(tmp_path / "one"))} == {"camera1"}
