"""KITTI depth: synthetic scene -> depth-benchmark + raw layout -> converter (through the real driver) ->
shards, against the synthetic ground truth; failures reported per drive; validate passes."""

import json

import cv2
import numpy as np
import pytest
from convert_testlib import iter_frames, read_clips, run_convert

from datagen import validate
from datagen.converters.kitti_depth import DEPTH_STEP_M, K_from_calib, KittiDepthOptions
from datagen.format.index import read_index
from datagen.synthetic import SceneConfig, generate_scene
from datagen.synthetic.native.kitti_depth import (
    drive_name,
    encode_depth,
    write_kitti_depth,
)

CFG = SceneConfig(seed=3, width=160, height=90, num_frames=12, fps=10.0)
L = 4
SKIP = 2  # ground truth missing for the first / last 2 frames
FIRST = 5  # raw frame numbers start here


@pytest.fixture(scope="module")
def scene():
    return generate_scene(CFG, "kitti_a")


@pytest.fixture(scope="module")
def fx(scene, tmp_path_factory):
    base = tmp_path_factory.mktemp("kitti")
    w = write_kitti_depth(scene, base / "root", "val", number=2, first_frame=FIRST, gt_skip=SKIP)
    assert (
        run_convert("kitti_depth", base / "root", base / "out", "--max-side", "0", "--rgb-lossless", clip_length=L) == 0
    )
    assert run_convert("kitti_depth", base / "root", base / "small", "--max-side", "80", clip_length=L) == 0
    return {
        "root": base / "root",
        "w": w,
        "out": base / "out",
        "clips": read_clips(base / "out"),
        "small": base / "small",
    }


def test_native_layout(scene, fx):
    w = fx["w"]
    T, H, W = scene.depth_z.shape
    assert sorted(p.name for p in w["img_dir"].iterdir()) == [f"{FIRST + t:010d}.png" for t in range(T)]
    assert sorted(p.name for p in w["gt_dir"].iterdir()) == [f"{FIRST + t:010d}.png" for t in range(SKIP, T - SKIP)]
    raw = cv2.imread(str(w["gt_dir"] / f"{FIRST + 4:010d}.png"), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16 and raw.shape == (H, W)
    z = scene.depth_z[4].astype(np.float64)
    keep = w["keep"][4] & (z > 0)
    np.testing.assert_array_equal(raw[keep], np.rint(z[keep] * 256).astype(np.uint16))
    assert np.all(raw[~keep] == 0) and 0.1 < keep.mean() < 0.5
    K, size = K_from_calib(w["calib"])
    np.testing.assert_allclose(K, scene.K_pix[0], rtol=1e-11)
    assert size == (W, H)
    assert "P_rect_02:" in w["calib"].read_text()


def test_frames_depth_and_K_match_truth(scene, fx):
    clips = fx["clips"]
    T = scene.depth_z.shape[0]
    n = 0
    for c, i, f in iter_frames(clips, ("rgb", "depth", "mask")):
        m = f["meta"]
        t = m["frame_index"] - FIRST
        assert SKIP <= t < T - SKIP
        np.testing.assert_allclose(m["K"], scene.K_pix[t], atol=1e-9)
        np.testing.assert_array_equal(m["cam2world"], np.eye(4))
        d = f["depth"]
        z = scene.depth_z[t]
        keep = fx["w"]["keep"][t] & (z > 0)
        np.testing.assert_array_equal(d > 0, keep)
        assert np.max(np.abs(d[keep] - z[keep])) <= 0.5 * DEPTH_STEP_M + 1e-5
        assert np.array_equal((f["mask"] & 1) > 0, keep)
        np.testing.assert_array_equal(f["rgb"], scene.rgb[t])  # lossless PNG in, --rgb-lossless out
        n += 1
    assert n == T - 2 * SKIP
    assert clips[0].meta(0)["frame_index"] == FIRST + SKIP


def test_output_validates_and_declares_coverage(fx):
    assert validate.main([str(fx["out"])]) == 0
    assert validate.main([str(fx["small"])]) == 0
    idx = read_index(fx["out"])
    cov = idx["coverage"] if "coverage" in idx else json.loads((fx["out"] / "index.json").read_text())["coverage"]
    assert cov["pose"]["kind"] == "absent" and cov["depth"]["kind"] == "sparse" and cov["tracks"]["kind"] == "absent"
    c = read_clips(fx["small"])[0]
    assert max(c.meta(0)["width"], c.meta(0)["height"]) == 80


def test_max_frames_and_split(fx, tmp_path):
    assert (
        run_convert("kitti_depth", fx["root"], tmp_path / "o", "--max-frames", "3", "--split", "val", clip_length=L)
        == 0
    )
    frames = [c.meta(i)["frame_index"] for c, i in iter_frames(read_clips(tmp_path / "o"))]
    assert frames == [FIRST + SKIP + k for k in range(3)]
    with pytest.raises(ValueError):
        KittiDepthOptions(max_frames=-1)


def test_encode_depth_invalid_is_zero():
    z = np.array([[0.0, 1.0], [255.0, -1.0]])
    np.testing.assert_array_equal(encode_depth(z), [[0, 256], [65280, 0]])


@pytest.fixture(scope="module")
def failures(scene, tmp_path_factory):
    base = tmp_path_factory.mktemp("kitti_fail")
    root = base / "root"
    write_kitti_depth(scene, root, "val", number=1)
    bad_depth = write_kitti_depth(scene, root, "val", number=3, date="2011_09_28")
    p8 = bad_depth["gt_dir"] / f"{1:010d}.png"
    cv2.imwrite(str(p8), np.zeros((CFG.height, CFG.width), np.uint8))  # an 8-bit map: not KITTI's encoding
    no_img = write_kitti_depth(scene, root, "val", number=4, date="2011_09_29")
    (no_img["img_dir"] / f"{2:010d}.png").unlink()
    no_calib = write_kitti_depth(scene, root, "val", number=5, date="2011_09_30")
    no_calib["calib"].write_text("calib_time: x\nP_rect_00: 1 0 0 0 0 1 0 0 0 0 1 0\n")
    rc = run_convert("kitti_depth", root, base / "out", clip_length=L)
    report = json.loads((base / "out" / "report.json").read_text())
    return (
        rc,
        report,
        {
            "depth8": (bad_depth, p8),
            "missing_image": (no_img, no_img["img_dir"] / f"{2:010d}.png"),
            "no_P_rect_02": (no_calib, no_calib["calib"]),
        },
    )


EXPECTED = {
    "depth8": "16-bit PNG",
    "missing_image": "missing raw image of ground-truth frame 2",
    "no_P_rect_02": "lacks a numeric P_rect_02",
}


def test_failures_are_isolated(failures):
    rc, report, _cases = failures
    assert rc == 1
    assert [c["scene"] for c in report["converted"]] == [f"val/{drive_name('2011_09_26', 1)}"]
    assert len(report["failed"]) == 3


@pytest.mark.parametrize("case", sorted(EXPECTED))
def test_failure_names_file_and_reason(failures, case):
    _, report, cases = failures
    w, path = cases[case]
    scene = f"val/{w['gt_dir'].parents[2].name}"
    rec = {f["scene"]: f for f in report["failed"]}[scene]
    assert rec["file"] == str(path), rec
    assert EXPECTED[case] in rec["error"], rec
