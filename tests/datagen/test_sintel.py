"""MPI Sintel: synthetic scene -> native layout (final/clean PNGs, binary .dpt depth, .cam cameras) ->
converter (through the real driver) -> shards, against the synthetic truth: depth, K, poses; a bad .dpt
tag and a missing camera file fail their scene alone, named with file and reason; the output validates."""

import json
import struct

import numpy as np
import pytest
from convert_testlib import iter_frames, read_clips, run_convert

from datagen import geometry, validate
from datagen.converters.base import ConversionError
from datagen.converters.sintel import SintelOptions, read_cam, read_dpt
from datagen.format.index import read_index
from datagen.synthetic import SceneConfig, generate_scene
from datagen.synthetic.native.sintel import write_cam, write_dpt, write_sintel

W, H, T, L = 64, 48, 6, 3
SCALE = 2.5  # Sintel stores scene units, not metres


@pytest.fixture(scope="module")
def scene():
    return generate_scene(SceneConfig(seed=5, width=W, height=H, num_frames=T), "s")


@pytest.fixture(scope="module")
def conv(scene, tmp_path_factory):
    base = tmp_path_factory.mktemp("sintel")
    write_sintel(scene, base / "root", "alley_1", scale=SCALE)
    write_sintel(scene, base / "root", "market_2", scale=SCALE)
    assert run_convert("sintel", base / "root", base / "out", "--max-side", "0", clip_length=L) == 0
    assert (
        run_convert(
            "sintel",
            base / "root" / "training",
            base / "small",
            "--max-side",
            "32",
            "--image-pass",
            "clean",
            clip_length=L,
        )
        == 0
    )
    return {"base": base, "out": base / "out", "clips": read_clips(base / "out"), "small": read_clips(base / "small")}


def test_dpt_and_cam_round_trip(tmp_path, scene):
    d = np.random.default_rng(0).uniform(0.5, 80, (5, 7)).astype(np.float32)
    write_dpt(tmp_path / "a.dpt", d)
    raw = (tmp_path / "a.dpt").read_bytes()
    assert struct.unpack("<fii", raw[:12]) == (202021.25, 7, 5) and len(raw) == 12 + 5 * 7 * 4
    np.testing.assert_array_equal(read_dpt(tmp_path / "a.dpt"), d)
    c2w = scene.world_from_cam[2]
    write_cam(tmp_path / "a.cam", scene.K_pix[2], geometry.invert_rigid(c2w))
    assert len((tmp_path / "a.cam").read_bytes()) == 4 + 21 * 8
    K, pose = read_cam(tmp_path / "a.cam")
    np.testing.assert_array_equal(K, scene.K_pix[2])
    np.testing.assert_allclose(pose, c2w, atol=1e-12)


def test_bad_tag_and_truncation_are_refused(tmp_path):
    write_dpt(tmp_path / "bad.dpt", np.ones((3, 4), np.float32), tag=1.0)
    with pytest.raises(ConversionError, match="wrong tag"):
        read_dpt(tmp_path / "bad.dpt")
    write_dpt(tmp_path / "ok.dpt", np.ones((3, 4), np.float32))
    (tmp_path / "cut.dpt").write_bytes((tmp_path / "ok.dpt").read_bytes()[:-4])
    with pytest.raises(ConversionError, match="data bytes"):
        read_dpt(tmp_path / "cut.dpt")
    with pytest.raises(ValueError, match="image_pass"):
        SintelOptions(image_pass="albedo")


@pytest.mark.parametrize("which", ["clips", "small"])
def test_geometry_matches_truth(scene, conv, which):
    frames = [(c, i) for c, i in iter_frames(conv[which]) if c.meta(i)["sequence"] == "alley_1"]
    assert len(frames) == T
    for t, (c, i) in enumerate(frames):
        m = c.meta(i)
        assert m["frame_index"] == t + 1 and m["timestamp"] is None
        want = scene.world_from_cam[t].copy()
        want[:3, 3] *= SCALE
        assert np.abs(np.asarray(m["cam2world"]) - want).max() <= 1e-5
        w, h = m["width"], m["height"]
        assert (w, h) == ((W, H) if which == "clips" else (32, 24))
        np.testing.assert_allclose(m["K"], geometry.resize_K(scene.K_pix[t], w / W, h / H), atol=1e-9)
        depth = c.frame(i, ["depth"])["depth"]
        truth = scene.depth_z[t] * np.float32(SCALE)
        if which == "clips":
            np.testing.assert_allclose(depth, truth, rtol=1e-6)
        else:
            rows, cols = geometry.nearest_indices(H, h), geometry.nearest_indices(W, w)
            np.testing.assert_allclose(depth, truth[rows[:, None], cols[None, :]], rtol=1e-6)


def test_clips_and_sources(conv):
    clips = conv["clips"]
    assert [len(c) for c in clips] == [L] * 4 and all(c.meta(0)["clip_kind"] == "video" for c in clips)
    m = clips[0].meta(0)
    assert m["source_files"] == [
        "final/alley_1/frame_0001.png",
        "depth/alley_1/frame_0001.dpt",
        "camdata_left/alley_1/frame_0001.cam",
    ]
    assert conv["small"][0].meta(0)["image_pass"] == "clean"


def test_output_validates_and_declares_coverage(conv):
    assert validate.main([str(conv["out"])]) == 0
    cov = read_index(conv["out"])["coverage"]
    assert cov["depth"] == {"kind": "dense", "metric": False} and cov["pose"]["kind"] == "dense"
    assert cov["intrinsics"]["kind"] == "dense" and cov["rgb"]["kind"] == "dense"
    for q in ("scene_flow", "tracks", "doppler", "dynamic_mask"):
        assert cov[q]["kind"] == "absent"


def test_failures_are_isolated(scene, tmp_path):
    root = tmp_path / "root"
    write_sintel(scene, root, "good")
    tr = write_sintel(scene, root, "badtag")
    write_dpt(tr / "depth/badtag/frame_0002.dpt", scene.depth_z[1], tag=202021.0)
    write_sintel(scene, root, "nocam")
    (tr / "camdata_left/nocam/frame_0003.cam").unlink()
    assert run_convert("sintel", root, tmp_path / "out", clip_length=L) == 1
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert [c["scene"] for c in rep["converted"]] == ["good"]
    failed = {f["scene"]: f for f in rep["failed"]}
    assert failed["badtag"]["file"].endswith("depth/badtag/frame_0002.dpt") and "wrong tag" in failed["badtag"]["error"]
    assert (
        failed["nocam"]["file"].endswith("camdata_left/nocam/frame_0003.cam")
        and "missing camera" in failed["nocam"]["error"]
    )
    assert validate.main([str(tmp_path / "out")]) == 0


def test_split_from_manifest(scene, tmp_path):
    root = tmp_path / "root"
    write_sintel(scene, root, "alley_2")
    with pytest.raises(SystemExit):
        run_convert(
            "sintel", root, tmp_path / "o", "--split", "video_depth", clip_length=L
        )  # 23 sequences listed, 1 present
