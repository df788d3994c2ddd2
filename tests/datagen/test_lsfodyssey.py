"""LSFOdyssey: synthetic scene -> SceneTracker's sample layout -> converter (through the real driver) ->
shards, against the synthetic ground truth; failures reported per sample; validate passes."""

import json

import numpy as np
import pytest
from convert_testlib import iter_frames, read_clips, run_convert

from datagen import validate
from datagen.clips import select_tracks
from datagen.converters.lsfodyssey import LSFOdysseyOptions
from datagen.synthetic import SceneConfig, generate_scene
from datagen.synthetic.native.lsfodyssey import write_lsfodyssey

CFG = SceneConfig(seed=2, width=160, height=96, num_frames=8, fps=30.0)
L = 4


@pytest.fixture(scope="module")
def scene():
    return generate_scene(CFG, "lsf_a")


@pytest.fixture(scope="module")
def fx(scene, tmp_path_factory):
    base = tmp_path_factory.mktemp("lsf")
    d = write_lsfodyssey(scene, base / "root", "test", "seq_a", "000003")
    assert (
        run_convert("lsfodyssey", base / "root", base / "out", "--max-side", "0", "--track-cap", "0", clip_length=L)
        == 0
    )
    assert (
        run_convert("lsfodyssey", base / "root", base / "small", "--max-side", "100", "--track-cap", "0", clip_length=L)
        == 0
    )
    return {
        "root": base / "root",
        "dir": d,
        "out": base / "out",
        "small": base / "small",
        "clips": read_clips(base / "out"),
        "small_clips": read_clips(base / "small"),
    }


def test_native_layout(scene, fx):
    d = fx["dir"]
    T, H, W = scene.depth_z.shape
    assert sorted(p.name for p in d.iterdir()) == ["deps.npz", "intris.npz", "rgb.mp4", "track.npz"]
    assert np.load(d / "deps.npz")["deps"].shape == (T, 1, H, W)
    tg = np.load(d / "track.npz")["track_g"]
    assert tg.shape == (T, scene.tracks.xyz.shape[1], 5)
    cam = np.load(d / "intris.npz")
    assert cam["intris"].shape == (T, 3, 3) and cam["extris"].shape == (T, 4, 4)
    np.testing.assert_allclose(cam["intris"][:, 0, 2], W / 2, rtol=1e-6)  # raster c, as PointOdyssey


def test_cameras_depth_rgb_match_truth(scene, fx):
    for clips, s in ((fx["clips"], 1.0), (fx["small_clips"], 100 / 160)):
        for c, i, f in iter_frames(clips, ("rgb", "depth")):
            m = f["meta"]
            t = m["frame_index"]
            assert np.abs(m["cam2world"] - scene.world_from_cam[t]).max() <= 1e-4
            K_true = scene.K_pix[t].copy()
            K_true[:2] *= s
            K_true[:2, 2] = (scene.K_pix[t][:2, 2] + 0.5) * s - 0.5
            np.testing.assert_allclose(m["K"], K_true, atol=1e-3)
            if s == 1.0:
                z = scene.depth_z[t]
                d = f["depth"]
                np.testing.assert_array_equal(d > 0, z > 0)
                assert np.max(np.abs(d - z) / np.maximum(z, 1e-6)) <= 1e-3  # float16 depth
                assert np.mean(np.abs(f["rgb"].astype(float) - scene.rgb[t])) < 8.0  # lossy mp4


def test_tracks_are_the_true_world_points(scene, fx):
    tr = scene.tracks
    n = 0
    for c in fx["clips"]:
        frames = [c.meta(i)["frame_index"] for i in range(len(c))]
        rows = select_tracks(tr.xyz[frames], tr.visible[frames], tr.valid[frames], None, 0)
        for i, t in enumerate(frames):
            g = c.frame(i, ("tracks",))["tracks"]
            assert g["xyz"].shape[0] == len(rows)
            np.testing.assert_array_equal(g["valid"], tr.valid[t, rows])
            np.testing.assert_array_equal(g["visible"], tr.visible[t, rows])
            v = g["valid"]
            assert np.abs(g["xyz"][v] - tr.xyz[t, rows][v]).max() <= 2e-4
            np.testing.assert_allclose(g["uv"][v], tr.uv[t, rows][v], atol=1e-3)
            n += int(v.sum())
    assert n > 100


def test_output_validates_and_declares_coverage(fx):
    assert validate.main([str(fx["out"])]) == 0
    assert validate.main([str(fx["small"])]) == 0
    cov = json.loads((fx["out"] / "index.json").read_text())["coverage"]
    assert (
        cov["tracks"]["kind"] == "sparse" and cov["pose"]["kind"] == "dense" and cov["dynamic_mask"]["kind"] == "absent"
    )
    with pytest.raises(ValueError):
        LSFOdysseyOptions(pixel_centres="centre")


@pytest.fixture(scope="module")
def failures(scene, tmp_path_factory):
    base = tmp_path_factory.mktemp("lsf_fail")
    root = base / "root"
    write_lsfodyssey(scene, root, "test", "seq", "000000")
    cases = {"no_intris": write_lsfodyssey(scene, root, "test", "seq", "000001", drop=("intris.npz",)) / "intris.npz"}
    bad = write_lsfodyssey(scene, root, "test", "seq", "000002")
    np.savez(bad / "track.npz", trajs=np.zeros((CFG.num_frames, 3, 5), np.float32))
    cases["no_track_g"] = bad / "track.npz"
    rc = run_convert("lsfodyssey", root, base / "out", clip_length=L)
    return rc, json.loads((base / "out" / "report.json").read_text()), cases


EXPECTED = {"no_intris": "missing intris.npz", "no_track_g": "lacks required keys ['track_g']"}


def test_failures_are_isolated(failures):
    rc, report, _cases = failures
    assert rc == 1
    assert [c["scene"] for c in report["converted"]] == ["test/seq/000000"]
    assert len(report["failed"]) == 2


@pytest.mark.parametrize("case", sorted(EXPECTED))
def test_failure_names_file_and_reason(failures, case):
    _, report, cases = failures
    path = cases[case]
    rec = {f["scene"]: f for f in report["failed"]}[f"test/seq/{path.parent.name}"]
    assert rec["file"] == str(path), rec
    assert EXPECTED[case] in rec["error"], rec
