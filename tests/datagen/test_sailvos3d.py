"""SAIL-VOS 3D: synthetic scene -> native layout (BMP images, camera yaml K/Rt in OpenGL axes, NDC-encoded depth
npy with sky 24e-5, row-vector rage matrices P / P_inv) -> converter (through the real driver) -> shards,
against the synthetic truth: camera-to-world poses, K (raster principal point -> OpenCV), planar depth from the
inverse projection, sky -> 0 + sky bit; an image without camera and a frame without depth are skipped and
counted; a yaml K that disagrees with P fails its scene alone; the output validates."""

import json

import numpy as np
import pytest
from convert_testlib import iter_frames, read_clips, run_convert

from datagen import validate
from datagen.converters.sailvos3d import ndc_depth_to_z
from datagen.format import MASK_SKY, MASK_VALID
from datagen.format.index import read_index
from datagen.synthetic import SceneConfig, generate_scene
from datagen.synthetic.native.sailvos3d import NEAR, projection_row, write_sailvos3d

W, H, T, L = 64, 48, 5, 2
DROP = 3  # frame 3 has no depth file


@pytest.fixture(scope="module")
def scene():
    return generate_scene(SceneConfig(seed=11, width=W, height=H, num_frames=T), "sv")


@pytest.fixture(scope="module")
def conv(scene, tmp_path_factory):
    base = tmp_path_factory.mktemp("sailvos")
    truth = write_sailvos3d(scene, base / "root", "ah_3a_ext", drop_depth=(DROP,))
    assert (
        run_convert("sailvos3d", base / "root", base / "out", "--max-side", "0", "--rgb-lossless", clip_length=L) == 0
    )
    return {"base": base, "truth": truth, "out": base / "out", "clips": read_clips(base / "out")}


def test_ndc_depth_analytic():
    """A hand-made projection: NDC depth near / z for z = 2 m at every pixel, whatever the pixel."""
    K = np.array([[50.0, 0, 31.5], [0, 50.0, 23.5], [0, 0, 1]])
    raw = np.full((4, 6), 6 * (NEAR / 2.0 + 4e-5), np.float32)
    z = ndc_depth_to_z(raw, np.linalg.inv(projection_row(K, 6, 4)))
    np.testing.assert_allclose(z, 2.0, rtol=1e-6)


def test_native_layout(conv):
    d = conv["truth"]["dir"]
    lines = (d / "camera" / "000000.yaml").read_text().splitlines(keepends=True)
    assert len(lines) == 8 and lines[0] == "K:\n" and lines[4] == "Rt:\n"
    assert len(lines[5][3:-2].split(",")) == 4  # the slice MVSAnywhere's load_pose reads
    raw = np.load(d / "depth" / "000000.npy")
    assert raw.dtype == np.float32 and raw.shape == (H, W) and np.any(raw == np.float32(24e-5))
    assert (d / "images" / "000000.bmp").read_bytes()[:2] == b"BM"


def test_geometry_matches_truth(scene, conv):
    truth = conv["truth"]
    frames = list(iter_frames(conv["clips"]))
    assert [c.meta(i)["frame_index"] for c, i in frames] == [0, 1, 2, 4]  # frame 3 (no depth) skipped
    for c, i in frames:
        m = c.meta(i)
        t = m["frame_index"]
        assert m["timestamp"] is None
        np.testing.assert_allclose(m["cam2world"], scene.world_from_cam[t], atol=1e-6)
        np.testing.assert_allclose(m["K"], truth["K"], atol=1e-9)
        f = c.frame(i, ["depth", "mask", "rgb"])
        sky = truth["depth"][t] <= 0
        assert sky.any() and (~sky).mean() > 0.3
        np.testing.assert_allclose(f["depth"][~sky], truth["depth"][t][~sky], rtol=2e-5)  # float32 NDC encoding
        assert np.all(f["depth"][sky] == 0)
        np.testing.assert_array_equal(f["mask"] & MASK_SKY > 0, sky)
        np.testing.assert_array_equal(f["mask"] & MASK_VALID > 0, ~sky)
        np.testing.assert_array_equal(f["rgb"], scene.rgb[t])


def test_skips_counted_validate_and_coverage(conv):
    stats = json.loads((conv["out"] / "scenes" / "ah_3a_ext.json").read_text())["stats"]
    assert stats["images_without_camera"] == 1 and stats["frames_without_depth_or_matrices"] == 1
    assert stats["frames"] == T - 1
    assert validate.main([str(conv["out"])]) == 0
    cov = read_index(conv["out"])["coverage"]
    assert cov["depth"] == {"kind": "dense", "metric": True} and cov["intrinsics"]["kind"] == "dense"
    for q in ("scene_flow", "tracks", "doppler", "dynamic_mask"):
        assert cov[q]["kind"] == "absent"


def test_pixel_center_option(conv, tmp_path):
    assert (
        run_convert(
            "sailvos3d",
            conv["base"] / "root",
            tmp_path / "o",
            "--max-side",
            "0",
            "--pixel-center",
            "opencv",
            clip_length=L,
        )
        == 0
    )
    K = np.asarray(read_clips(tmp_path / "o")[0].meta(0)["K"])
    np.testing.assert_allclose(K[:2, 2], conv["truth"]["K"][:2, 2] + 0.5, atol=1e-9)


def test_projection_disagreement_fails_its_scene_alone(scene, tmp_path):
    root = tmp_path / "root"
    write_sailvos3d(scene, root, "good")
    bad = write_sailvos3d(scene, root, "bad")["dir"]
    y = bad / "camera" / "000001.yaml"
    lines = y.read_text().splitlines(keepends=True)
    row = [float(v) for v in lines[1][3:-2].split(",")]
    lines[1] = "- [" + ", ".join(repr(v) for v in [row[0] * 1.5] + row[1:]) + "]\n"  # fx 1.5 x P's
    y.write_text("".join(lines))
    assert run_convert("sailvos3d", root, tmp_path / "out", clip_length=L) == 1
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert [c["scene"] for c in rep["converted"]] == ["good"]
    fail = rep["failed"][0]
    assert fail["scene"] == "bad" and fail["file"].endswith("bad/camera/000001.yaml") and "disagree" in fail["error"]
