"""MegaDepth: static synthetic scene -> MegaDepth v1 native layout (COLMAP text model, h5 depths, one
ordinal map) -> converter (through the real driver) -> shards, against the synthetic ground truth (world
scaled: SfM units, not metric); failures reported per scene; kill-and-resume gives the same shards."""

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

import manifests
from datagen import geometry, validate
from datagen.converters.base import ConversionError
from datagen.converters.common import resize_nearest
from datagen.converters.megadepth import MegaDepthOptions, ordinal_reason, read_images
from datagen.converters.multiview import covisible_groups, neighbours_from_scores, shared_point_covisibility
from datagen.format import MASK_VALID
from datagen.synthetic import SceneConfig, generate_scene
from datagen.synthetic.native.megadepth import image_name, write_megadepth
from convert_testlib import (convert_cmd, scaled_truth, iter_frames, kill_after_first_scene_then_resume, read_clips, run_cli,
                             run_convert, shard_hashes)

CFG = SceneConfig(seed=3, width=128, height=96, num_frames=7, num_rigid=0, num_nonrigid=0)
SCALE = 2.5  # SfM units
SFM = 1.5  # SfM camera size = 1.5 x the dense image size (192 x 144)
ORDINAL = 4  # view whose .h5 is an ordinal map
L = 4
SCENE = "0015/dense0"


def _view(m) -> int:
    """Synthetic view of a frame (the fixture's image ids are 10 + 2 t)."""
    return (m["frame_index"] - 10) // 2


@pytest.fixture(scope="module")
def scene():
    return generate_scene(CFG, "mega")


@pytest.fixture(scope="module")
def truth(scene):
    return scaled_truth(scene, SCALE)


@pytest.fixture(scope="module")
def conv(scene, tmp_path_factory):
    base = tmp_path_factory.mktemp("mega")
    d = write_megadepth(scene, base / "root", "0015", scale=SCALE, sfm_factor=SFM, ordinal_view=ORDINAL)
    assert run_convert("megadepth", base / "root", base / "native", "--max-side", "0", clip_length=L) == 0
    assert run_convert("megadepth", base / "root", base / "small", "--max-side", "112", clip_length=L) == 0
    stats = json.loads((base / "native" / "scenes" / "0015-dense0.json").read_text())["stats"]
    return {"root": base / "root", "dir": d, "native": read_clips(base / "native"), "small": read_clips(base / "small"),
            "out_native": base / "native", "out_small": base / "small", "stats": stats}


# ----------------------------------------------------------------------------------------------------
# native layout
# ----------------------------------------------------------------------------------------------------


def test_native_layout(conv):
    d = conv["dir"]
    T = CFG.num_frames
    assert sorted(p.name for p in (d / "dense0" / "imgs").iterdir()) == sorted(image_name(t) for t in range(T))
    assert sorted(p.name for p in (d / "dense0" / "depths").iterdir()) == sorted(Path(image_name(t)).stem + ".h5" for t in range(T))
    model = d / "sparse" / "manhattan" / "0"
    cams = (model / "cameras.txt").read_text().splitlines()
    assert cams[0].startswith("# Camera list") and cams[2] == f"# Number of cameras: {T}" and len(cams) == 3 + T
    assert cams[3].split()[1:4] == ["SIMPLE_RADIAL", "192", "144"]
    imgs = (model / "images.txt").read_text().splitlines()
    assert len(imgs) == 4 + 2 * T and imgs[3].startswith(f"# Number of images: {T},")
    assert (model / "points3D.txt").read_text().splitlines()[2].startswith("# Number of points:")
    with h5py.File(d / "dense0" / "depths" / (Path(image_name(0)).stem + ".h5")) as h:
        assert h["depth"].dtype == np.float32 and h["depth"].shape == (CFG.height, CFG.width)


# ----------------------------------------------------------------------------------------------------
# cameras, depth
# ----------------------------------------------------------------------------------------------------


def test_poses_against_truth(conv, truth):
    n = 0
    for c, i in iter_frames(conv["native"]):
        m = c.meta(i)
        assert np.abs(m["cam2world"] - truth["world_from_cam"][_view(m)]).max() <= 1e-4
        n += 1
    assert n >= CFG.num_frames - 1


def test_intrinsics_from_sfm_camera_after_resize(conv, truth):
    widths = set()
    for clips in (conv["native"], conv["small"]):
        for c, i in iter_frames(clips):
            m = c.meta(i)
            sx, sy = m["width"] / CFG.width, m["height"] / CFG.height
            np.testing.assert_allclose(m["K"], geometry.resize_K(truth["K"][_view(m)], sx, sy), rtol=0, atol=1e-9)
            assert m["sfm_camera_model"] == "SIMPLE_RADIAL" and m["sfm_distortion_dropped"] == [1e-3]
            widths.add(m["width"])
    assert widths == {128, 112}


def test_depth_exact(conv, truth):
    for clips in (conv["native"], conv["small"]):
        for c, i in iter_frames(clips):
            d = c.frame(i, ["depth", "mask"])
            m = d["meta"]
            want = resize_nearest(truth["depth"][_view(m)], (m["width"], m["height"]))
            np.testing.assert_array_equal(d["depth"], want)  # h5 float32: exact
            np.testing.assert_array_equal((d["mask"] & MASK_VALID) > 0, want > 0)


def test_ordinal_map_is_rejected_with_a_clear_message(conv, tmp_path):
    skipped = conv["stats"]["ordinal_maps_skipped"]
    h5 = f"0015/dense0/depths/{Path(image_name(ORDINAL)).stem}.h5"
    assert list(skipped) == [h5] and "ordinal/semantic map, not depth: only 3 integer levels" in skipped[h5]
    assert all(_view(c.meta(i)) != ORDINAL for c, i in iter_frames(conv["native"]))
    # --ordinal-maps fail: the scene fails, naming the file
    assert run_convert("megadepth", conv["root"], tmp_path / "o", "--ordinal-maps", "fail", clip_length=L) == 1
    rec = json.loads((tmp_path / "o" / "report.json").read_text())["failed"][0]
    assert rec["file"].endswith(h5) and "ordinal/semantic map" in rec["error"]


def test_ordinal_reason():
    rng = np.random.default_rng(0)
    depth = rng.uniform(1, 30, (20, 30)).astype(np.float32)
    depth[:5] = 0
    assert ordinal_reason(depth) is None
    assert ordinal_reason(np.zeros((4, 4), np.float32)) is None  # empty depth (no MVS points) is depth, not ordinal
    assert ordinal_reason(np.round(depth)) is None  # integer-valued but many levels
    assert "negative" in ordinal_reason(np.where(depth > 10, depth, -1.0))
    assert "integer dtype" in ordinal_reason(np.ones((3, 3), np.uint8))
    assert "2 integer levels" in ordinal_reason(np.where(depth > 10, 2.0, 1.0))


# ----------------------------------------------------------------------------------------------------
# covisibility, clips, scene flow, validation
# ----------------------------------------------------------------------------------------------------


def _points_by_image(model: Path) -> dict[int, set[int]]:
    """Independent read of images.txt's POINT3D_IDs (every third number of the 2D-point lines)."""
    lines = [ln for ln in (model / "images.txt").read_text().splitlines() if not ln.startswith("#")]
    return {int(a.split()[0]): {int(float(x)) for x in b.split()[2::3]} - {-1} for a, b in zip(lines[0::2], lines[1::2])}


def test_covisibility_is_shared_point_fraction(conv):
    pts = _points_by_image(conv["dir"] / "sparse" / "manhattan" / "0")
    n_pairs = 0
    for c, i in iter_frames(conv["native"]):
        ids = [c.meta(k)["frame_index"] for k in range(len(c))]
        cov = c.meta(i)["covisibility"]
        for k, s in cov.items():
            a, b = pts[ids[i]], pts[ids[k]]
            assert s == pytest.approx(len(a & b) / len(a), abs=1e-12)
            n_pairs += 1
        assert set(cov) == {k for k in range(len(c)) if k != i and pts[ids[i]] & pts[ids[k]]}
    assert n_pairs > 0


def test_clips_are_best_neighbours_without_the_ordinal_view(conv):
    pts = _points_by_image(conv["dir"] / "sparse" / "manhattan" / "0")
    nb = {v: sorted(((j, len(pts[v] & pts[j]) / len(pts[v])) for j in pts if j != v and len(pts[v] & pts[j]) / len(pts[v]) > 0.01),
                    key=lambda t: (-t[1], t[0])) for v in pts}
    bad = 10 + 2 * ORDINAL
    groups = [[v for v in g if v != bad] for g in covisible_groups(nb, L)]
    got = [[c.meta(i)["frame_index"] for i in range(len(c))] for c in conv["native"]]
    assert got == [g for g in groups if len(g) >= 2]
    assert all(c.meta(0)["clip_kind"] == "multiview" for c in conv["native"])


def test_scene_flow_static_zero_and_not_metric(conv):
    for c in conv["small"]:
        cov = c.meta(0)["coverage"]
        assert cov.get("scene_flow").kind == "static_zero" and not cov.get("depth").metric and not cov.get("pose").metric
        for s in range(len(c)):
            flow, valid = c.scene_flow(s, (s + 1) % len(c))
            assert np.all(flow == 0) and valid.any()
            np.testing.assert_array_equal(valid, (c.frame(s, ["mask"])["mask"] & MASK_VALID) > 0)


def test_validate_passes_with_reprojection(conv):
    for out in (conv["out_native"], conv["out_small"]):
        rep = validate.validate_dataset(out)
        assert rep.ok, rep.errors
        assert rep.pairs_checked > 0 and all(r.get("landed", 0) > 100 for r in rep.reprojection)
        assert validate.main([str(out)]) == 0


def test_shared_point_covisibility_and_groups():
    cov = shared_point_covisibility({1: [5, 6, 7, 8, -1], 2: [5, 6, 9], 3: [9], 4: []})
    assert cov == {1: {2: 0.5}, 2: {1: 2 / 3, 3: 1 / 3}, 3: {2: 1.0}, 4: {}}
    nb = neighbours_from_scores(cov)
    assert nb[2] == [(1, 2 / 3), (3, 1 / 3)]
    assert covisible_groups(nb, 3) == [[1, 2], [3, 2]]
    assert covisible_groups(nb, 3, cover=False) == [[1, 2], [2, 1, 3], [3, 2]]
    assert covisible_groups(nb, 3, min_views=1) == [[1, 2], [3, 2], [4]]


def test_split_and_manifest(conv, tmp_path):
    root = tmp_path / "root"
    shutil.copytree(conv["dir"], root / "0015")
    shutil.copytree(conv["dir"], root / "0100")
    assert run_convert("megadepth", root, tmp_path / "val", "--split", "val",
                       clip_length=L) == 0  # the ordinal view is skipped, not a failure
    assert [r["scene"] for r in json.loads((tmp_path / "val" / "report.json").read_text())["converted"]] == ["0015/dense0"]
    assert run_convert("megadepth", root, tmp_path / "train", "--split", "train", clip_length=L) == 0
    assert [r["scene"] for r in json.loads((tmp_path / "train" / "report.json").read_text())["converted"]] == ["0100/dense0"]
    man = manifests.load_manifest("megadepth")
    assert man["splits"]["val"]["scenes"] == ["0015", "0022"] and man["source"]["metric"] is False


def test_options_are_validated():
    with pytest.raises(ValueError, match="ordinal_maps"):
        MegaDepthOptions(ordinal_maps="ignore")
    with pytest.raises(ValueError, match="min_covisibility"):
        MegaDepthOptions(min_covisibility=1.5)


# ----------------------------------------------------------------------------------------------------
# failures
# ----------------------------------------------------------------------------------------------------


def _edit(p: Path, fn):
    p.write_text(fn(p.read_text()))


def _drop_last_image(text):
    lines = text.splitlines(keepends=True)
    return "".join(lines[:-2])


def _model(d):
    return d / "sparse" / "manhattan" / "0"


FAILURES = {
    "header_count": (lambda d: _edit(_model(d) / "images.txt", _drop_last_image), "sparse/manhattan/0/images.txt",
                     "COLMAP header mismatch: header says 7 records, the file holds 6"),
    "header_columns": (lambda d: _edit(_model(d) / "cameras.txt", lambda t: t.replace("PARAMS[]", "FOCAL, PP")),
                       "sparse/manhattan/0/cameras.txt", "COLMAP header mismatch: column lines"),
    "points_header": (lambda d: _edit(_model(d) / "points3D.txt", lambda t: t.replace("Number of points: ", "Number of points: 9")),
                      "sparse/manhattan/0/points3D.txt", "COLMAP header mismatch"),
    "missing_depth": (lambda d: (d / "dense0" / "depths" / (Path(image_name(2)).stem + ".h5")).unlink(),
                      f"dense0/depths/{Path(image_name(2)).stem}.h5", "missing depth of image"),
    "truncated_h5": (lambda d: (d / "dense0" / "depths" / (Path(image_name(1)).stem + ".h5")).write_bytes(b"\x89HDF\r\n"),
                     f"dense0/depths/{Path(image_name(1)).stem}.h5", "unreadable depth .h5"),
    "unknown_model": (lambda d: _edit(_model(d) / "cameras.txt", lambda t: t.replace("SIMPLE_RADIAL", "FOV", 1)),
                      "sparse/manhattan/0/cameras.txt", "model FOV not supported"),
    "bad_points": (lambda d: _edit(_model(d) / "images.txt", lambda t: t.replace(" -1\n", " \n", 1)),
                   "sparse/manhattan/0/images.txt", "not in triplets"),
}


@pytest.fixture(scope="module")
def failures(conv, tmp_path_factory):
    base = tmp_path_factory.mktemp("mega_fail")
    root = base / "root"
    shutil.copytree(conv["dir"], root / "0015")
    for name, (breaker, _, _) in FAILURES.items():
        shutil.copytree(conv["dir"], root / name)
        breaker(root / name)
    rc = run_convert("megadepth", root, base / "out", "--max-side", "112", clip_length=L)
    return rc, json.loads((base / "out" / "report.json").read_text()), base


def test_failures_are_isolated_and_exit_nonzero(failures):
    rc, report, base = failures
    assert rc == 1
    assert [c["scene"] for c in report["converted"]] == [SCENE]
    assert sorted(f["scene"] for f in report["failed"]) == sorted(f"{n}/dense0" for n in FAILURES)
    assert validate.main([str(base / "out")]) == 0


@pytest.mark.parametrize("case", sorted(FAILURES))
def test_failure_names_file_and_reason(failures, case):
    _, report, _ = failures
    rec = {f["scene"]: f for f in report["failed"]}[f"{case}/dense0"]
    _, suffix, words = FAILURES[case]
    assert rec["file"] is not None and rec["file"].endswith(f"{case}/{suffix}"), rec
    assert words in rec["error"], rec


def test_images_txt_reader_keeps_empty_point_lines(tmp_path):
    hdr = ("# Image list with two lines of data per image:\n#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
           "#   POINTS2D[] as (X, Y, POINT3D_ID)\n# Number of images: 2, mean observations per image: 0.5\n")
    (tmp_path / "images.txt").write_text(hdr + "1 1 0 0 0 0 0 0 1 a.jpg\n\n2 1 0 0 0 1 2 3 1 b c.jpg\n1.5 2.5 7\n")
    im = read_images(tmp_path / "images.txt")
    assert im[1].point3d_ids.tolist() == [] and im[2].point3d_ids.tolist() == [7] and im[2].name == "b c.jpg"
    np.testing.assert_allclose(im[2].cam_from_world[:3, 3], [1, 2, 3])
    (tmp_path / "images.txt").write_text(hdr.replace("Number of images: 2", "Number of images: 3") + "1 1 0 0 0 0 0 0 1 a.jpg\n\n")
    with pytest.raises(ConversionError, match="header says 3 records"):
        read_images(tmp_path / "images.txt")
    (tmp_path / "images.txt").write_text("\n".join(hdr.split("\n")[:3]) + "\n1 1 0 0 0 0 0 0 1 a.jpg\n\n")  # no count line
    assert list(read_images(tmp_path / "images.txt")) == [1]


# ----------------------------------------------------------------------------------------------------
# resume
# ----------------------------------------------------------------------------------------------------


def test_kill_then_resume_gives_the_same_shards(conv, tmp_path):
    root = tmp_path / "root"
    for k in range(24):
        shutil.copytree(conv["dir"], root / f"{k:04d}")
    args = ["--root", str(root), "--clip-length", str(L), "--max-side", "112"]
    clean, killed = tmp_path / "clean", tmp_path / "killed"
    run_cli(convert_cmd("megadepth", clean, *args))
    kill_after_first_scene_then_resume(convert_cmd("megadepth", killed, *args), killed)
    assert shard_hashes(killed) == shard_hashes(clean) and len(shard_hashes(clean)) == 24


@pytest.mark.parametrize("model, params, dropped", [
    ("SIMPLE_PINHOLE", [500.0, 320.0, 240.0], []),
    ("PINHOLE", [500.0, 510.0, 320.0, 240.0], []),
    ("SIMPLE_RADIAL", [500.0, 320.0, 240.0, 1e-3], [1e-3]),
    ("RADIAL", [500.0, 320.0, 240.0, 1e-3, -2e-4], [1e-3, -2e-4]),
    ("OPENCV", [500.0, 510.0, 320.0, 240.0, 0.1, -0.02, 1e-3, 2e-3], [0.1, -0.02, 1e-3, 2e-3]),  # k1 k2 p1 p2
])
def test_dropped_distortion_is_what_follows_the_pinhole_parameters(model, params, dropped):
    from datagen.converters.megadepth import SfMCamera

    assert SfMCamera(model, 640, 480, np.array(params)).distortion() == dropped
