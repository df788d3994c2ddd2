"""TAPVid-3D (every subset): synthetic scenes -> native npz per subset (DriveTrack, PStudio without
extrinsics on a static camera, ADT in its pixel-corner K) -> the ``tapvid3d`` converter through the real
driver -> shards, compared with the synthetic GROUND TRUTH (poses, K, tracks, visibility); a file lacking a
required key, or an ADT file without poses, fails alone, named with its file and the key; validate passes.
"""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from convert_testlib import assert_tracks_exact, iter_frames, read_clips, run_convert

import manifests
from datagen import geometry, validate
from datagen.converters.tapvid3d import STATIC_REASON, TapVid3DOptions, detect_subset
from datagen.format.index import read_index
from datagen.synthetic import SceneConfig, generate_scene
from datagen.synthetic.native.tapvid3d import (
    tapvid3d_filename,
    tapvid3d_track_rows,
    write_tapvid3d,
)
from datagen.synthetic.native.waymo_drivetrack import pick_vehicle

CFG = SceneConfig(seed=3, width=128, height=96, num_frames=8, fps=10.0, num_rigid=2, num_nonrigid=1)
L = 4
SUBSETS = ("drivetrack", "pstudio", "adt")
COMMON = {"images_jpeg_bytes", "queries_xyt", "tracks_XYZ", "visibility", "fx_fy_cx_cy"}


def _scene_id(subset, i=0):
    return f"{subset}-{tapvid3d_filename(subset, i)[:-4]}"


def _stats(out, scene):
    return json.loads((Path(out) / "scenes" / f"{scene}.json").read_text())["stats"]


class Truth:
    """Synthetic truth of one fixture file, in the converter's world (camera 0 of the file)."""

    def __init__(self, scene, subset):
        self.scene = scene
        self.rows = pick_vehicle(scene)[1] if subset == "drivetrack" else tapvid3d_track_rows(scene)
        C = scene.world_from_cam
        W = geometry.invert_rigid(C[0])
        self.c2w = W[None] @ C
        self.xyz = np.stack([geometry.transform_points(W, x) for x in scene.tracks.xyz[:, self.rows]])
        self.visible = scene.tracks.visible[:, self.rows]
        self.cam = np.stack(
            [geometry.transform_points(geometry.invert_rigid(self.c2w[t]), self.xyz[t]) for t in range(len(C))]
        )

    def K(self, w, h):
        return geometry.resize_K(self.scene.K_pix[0], w / CFG.width, h / CFG.height)

    def uv(self, t, w, h):
        return geometry.project(self.cam[t], self.K(w, h))[0]


@pytest.fixture(scope="module")
def scenes():
    return {
        "moving": generate_scene(CFG, "moving"),
        "static": generate_scene(dataclasses.replace(CFG, static_camera=True), "static"),
    }


@pytest.fixture(scope="module")
def fx(scenes, tmp_path_factory):
    """The generator's layout (one subfolder per subset): DriveTrack and ADT (with extrinsics) from the
    moving camera, PStudio (no extrinsics) from the static one; converted at native size and max side 100."""
    base = tmp_path_factory.mktemp("tv3d")
    root = base / "tapvid3d_dataset"
    paths = {
        "drivetrack": write_tapvid3d(scenes["moving"], root / "drivetrack", "drivetrack"),
        "pstudio": write_tapvid3d(scenes["static"], root / "pstudio", "pstudio"),
        "adt": write_tapvid3d(scenes["moving"], root / "adt", "adt", extrinsics=True),
    }
    truth = {
        "drivetrack": Truth(scenes["moving"], "drivetrack"),
        "pstudio": Truth(scenes["static"], "pstudio"),
        "adt": Truth(scenes["moving"], "adt"),
    }
    for out, side in (("out", "0"), ("small", "100")):
        assert run_convert("tapvid3d", root, base / out, "--max-side", side, "--track-cap", "0", clip_length=L) == 0
    return {
        "root": root,
        "paths": paths,
        "truth": truth,
        "out": base / "out",
        "small_out": base / "small",
        "clips": read_clips(base / "out"),
        "small": read_clips(base / "small"),
    }


def _by_subset(clips):
    out = {s: [] for s in SUBSETS}
    for c in clips:
        out[c.meta(0)["scene"].split("-", 1)[0]].append(c)
    return out


# ----------------------------------------------------------------------------------------------------
# native layouts
# ----------------------------------------------------------------------------------------------------


def test_native_layouts(scenes, fx):
    keys = {}
    for s, p in fx["paths"].items():
        with np.load(p, allow_pickle=False) as z:
            keys[s] = {k: z[k] for k in z.files}
        assert detect_subset(p.stem) == s
    assert set(keys["drivetrack"]) == COMMON | {"extrinsics_w2c"}
    assert set(keys["pstudio"]) == COMMON  # as the colab's PStudio printout: no extrinsics_w2c
    assert set(keys["adt"]) == COMMON | {"extrinsics_w2c"}  # extrinsics=True (tapnet's ADT has none)
    K = scenes["moving"].K_pix[0]
    np.testing.assert_array_equal(keys["pstudio"]["fx_fy_cx_cy"], [K[0, 0], K[1, 1], K[0, 2], K[1, 2]])
    np.testing.assert_array_equal(keys["adt"]["fx_fy_cx_cy"], [K[0, 0], K[1, 1], K[0, 2] + 0.5, K[1, 2] + 0.5])
    for s, a in keys.items():
        T, N = a["tracks_XYZ"].shape[:2]
        assert a["images_jpeg_bytes"].dtype.kind == "S" and T == CFG.num_frames == len(a["images_jpeg_bytes"])
        assert a["visibility"].dtype == bool and a["queries_xyt"].shape == (N, 3)
        tq = a["queries_xyt"][:, 2].astype(int)
        assert np.all(a["visibility"][tq, np.arange(N)])
    # the PStudio writer refuses a moving camera (no extrinsics could describe it)
    with pytest.raises(ValueError, match="static_camera"):
        write_tapvid3d(scenes["moving"], fx["root"].parent / "x", "pstudio")


# ----------------------------------------------------------------------------------------------------
# round trip against the synthetic truth
# ----------------------------------------------------------------------------------------------------


def test_poses_match_truth(fx):
    for clips in (fx["clips"], fx["small"]):
        by = _by_subset(clips)
        for s in SUBSETS:
            assert by[s], s
            for c in by[s]:
                for i in range(len(c)):
                    m = c.meta(i)
                    G = fx["truth"][s].c2w[m["frame_index"]]
                    assert np.abs(np.asarray(m["cam2world"]) - G).max() <= 1e-6, s
    for s in ("drivetrack", "adt"):
        st = _stats(fx["out"], _scene_id(s))
        assert st["pose_source"].startswith("extrinsics_w2c") and st["subset"] == s
        assert max(st["camera_step_m"]) > 1e-3  # the camera really moves


def test_static_camera_gives_identity_poses_with_the_reason(fx):
    st = _stats(fx["out"], _scene_id("pstudio"))
    assert st["pose_source"] == STATIC_REASON == "static camera (no extrinsics_w2c in the npz)"
    assert st["source_world_from_cam0"] is None and st["camera_step_m"] == [0.0] * (CFG.num_frames - 1)
    for c, i in iter_frames(_by_subset(fx["clips"])["pstudio"]):
        np.testing.assert_array_equal(c.meta(i)["cam2world"], np.eye(4))


def test_intrinsics_exact_after_resize_and_adt_half_pixel(fx):
    for clips, want_w in ((fx["clips"], CFG.width), (fx["small"], 100)):
        for s, cs in _by_subset(clips).items():
            for c, i in iter_frames(cs):
                m = c.meta(i)
                assert m["width"] == want_w
                np.testing.assert_allclose(m["K"], fx["truth"][s].K(m["width"], m["height"]), rtol=0, atol=1e-12)
    assert _stats(fx["out"], _scene_id("adt"))["pixel_centres"] == "half"
    assert _stats(fx["out"], _scene_id("pstudio"))["pixel_centres"] == "integer"


def test_tracks_and_visibility_exact(fx):
    for clips in (fx["clips"], fx["small"]):
        for s, cs in _by_subset(clips).items():
            assert assert_tracks_exact(cs, fx["truth"][s]) > 100, s


def test_sparse_depth_is_the_tracks_z(fx):
    n_pix = 0
    for s, cs in _by_subset(fx["clips"]).items():
        tr = fx["truth"][s]
        for c, i, d in iter_frames(cs, ("depth", "mask")):
            m = d["meta"]
            t, w, h = m["frame_index"], m["width"], m["height"]
            winners, pix = geometry.track_pixel_winners(tr.uv(t, w, h), tr.visible[t], h, w)
            want = np.zeros(h * w, np.float32)
            want[pix] = tr.cam[t, winners, 2].astype(np.float32)
            np.testing.assert_array_equal(d["depth"].reshape(-1), want)
            assert np.array_equal(d["mask"] > 0, d["depth"] > 0)
            n_pix += int((d["depth"] > 0).sum())
    assert n_pix > 500


def test_output_validates_and_declares_coverage(fx):
    assert validate.main([str(fx["out"])]) == 0
    assert validate.main([str(fx["small_out"])]) == 0
    idx = read_index(fx["out"])
    assert sorted(idx["fields"]) == sorted(["frame.json", "rgb.jpg", "depth.exr", "mask.png", "tracks.npz"])
    cov = idx["coverage"]
    assert cov["depth"] == {"kind": "sparse", "metric": True}
    for q, kind in (
        ("rgb", "dense"),
        ("pose", "dense"),
        ("intrinsics", "dense"),
        ("tracks", "sparse"),
        ("doppler", "absent"),
        ("dynamic_mask", "absent"),
    ):
        assert cov[q]["kind"] == kind, q
    assert idx["num_frames"] == 3 * CFG.num_frames
    assert fx["clips"][0].meta(0)["source_files"][0].split("/")[0] in SUBSETS


# ----------------------------------------------------------------------------------------------------
# subsets: detection from the folder layout or the file names, or named
# ----------------------------------------------------------------------------------------------------


def test_subset_from_file_names_or_option(scenes, tmp_path):
    flat = tmp_path / "flat"
    write_tapvid3d(scenes["static"], flat, "pstudio")
    write_tapvid3d(scenes["moving"], flat, "drivetrack")
    assert run_convert("tapvid3d", flat, tmp_path / "o", "--track-cap", "0", clip_length=L) == 0
    assert {_stats(tmp_path / "o", _scene_id(s))["subset"] for s in ("pstudio", "drivetrack")} == {
        "pstudio",
        "drivetrack",
    }
    # an unrecognised name: auto refuses to guess; --subset decides (and the subset's conventions apply)
    odd = tmp_path / "odd"
    write_tapvid3d(scenes["moving"], odd, "adt", filename="video_a.npz", extrinsics=True)
    with pytest.raises(SystemExit):
        run_convert("tapvid3d", odd, tmp_path / "x", clip_length=L)
    assert run_convert("tapvid3d", odd, tmp_path / "named", "--subset", "adt", "--max-side", "0", clip_length=L) == 0
    m = read_clips(tmp_path / "named")[0].meta(0)
    np.testing.assert_allclose(m["K"], scenes["moving"].K_pix[0], atol=1e-12)
    # the root's own name decides where there are no subset subfolders
    named_root = tmp_path / "pstudio"
    write_tapvid3d(scenes["static"], named_root, "pstudio", filename="clip.npz")
    assert run_convert("tapvid3d", named_root, tmp_path / "byname", clip_length=L) == 0
    assert _stats(tmp_path / "byname", "pstudio-clip")["pose_source"] == STATIC_REASON


def test_forced_identity_for_a_static_adt_file(scenes, tmp_path):
    root = tmp_path / "adt"
    write_tapvid3d(scenes["static"], root, "adt")  # tapnet's layout: no extrinsics_w2c
    assert (
        run_convert(
            "tapvid3d", root, tmp_path / "o", "--missing-extrinsics", "identity", "--max-side", "0", clip_length=L
        )
        == 0
    )
    st = _stats(tmp_path / "o", _scene_id("adt"))
    assert st["pose_source"].startswith("assumed static camera (--missing-extrinsics identity")
    tr = Truth(scenes["static"], "adt")
    for c, i in iter_frames(read_clips(tmp_path / "o")):
        np.testing.assert_array_equal(c.meta(i)["cam2world"], np.eye(4))
        np.testing.assert_allclose(c.meta(i)["K"], tr.K(CFG.width, CFG.height), atol=1e-12)
    assert validate.main([str(tmp_path / "o")]) == 0


def test_splits_and_manifest(fx, tmp_path):
    man = manifests.load_manifest("tapvid3d")
    files = man["splits"]["minival"]["files"]
    assert {k: len(v) for k, v in files.items()} == {"adt": 50, "drivetrack": 50, "pstudio": 50}
    assert all(detect_subset(Path(f).stem) == s for s, names in files.items() for f in names)
    assert "Apache" in man["source"]["licence"]
    with pytest.raises(SystemExit):  # the minival files are not under this root
        run_convert("tapvid3d", fx["root"], tmp_path / "x", "--split", "minival", clip_length=L)
    assert run_convert("tapvid3d", fx["root"], tmp_path / "full", "--split", "full_eval", clip_length=L) == 0


def test_options_are_validated():
    for name in ("subset", "missing_extrinsics", "pixel_centres", "nonfinite_tracks"):
        with pytest.raises(ValueError, match=name):
            TapVid3DOptions(**{name: "bogus"})


# ----------------------------------------------------------------------------------------------------
# failures: named with file and key; the others convert
# ----------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def failures(scenes, tmp_path_factory):
    base = tmp_path_factory.mktemp("tv3d_failures")
    root = base / "root"
    good = write_tapvid3d(scenes["static"], root / "pstudio", "pstudio", tapvid3d_filename("pstudio", 1))
    names = {
        "missing_tracks": write_tapvid3d(
            scenes["static"], root / "pstudio", "pstudio", tapvid3d_filename("pstudio", 2), drop_keys=("tracks_XYZ",)
        ),
        "missing_intrinsics": write_tapvid3d(
            scenes["moving"],
            root / "drivetrack",
            "drivetrack",
            tapvid3d_filename("drivetrack", 3),
            drop_keys=("fx_fy_cx_cy",),
        ),
        "adt_without_poses": write_tapvid3d(scenes["moving"], root / "adt", "adt", tapvid3d_filename("adt", 4)),
    }
    rc = run_convert("tapvid3d", root, base / "out", clip_length=L)
    report = json.loads((base / "out" / "report.json").read_text())
    return rc, report, names, good


EXPECTED = {
    "missing_tracks": "lacks required keys ['tracks_XYZ']",
    "missing_intrinsics": "lacks required keys ['fx_fy_cx_cy']",
    "adt_without_poses": "lacks key 'extrinsics_w2c' (adt: its camera moves",
}


def test_failures_are_isolated_and_exit_nonzero(failures):
    rc, report, names, good = failures
    assert rc == 1
    assert [c["scene"] for c in report["converted"]] == [f"pstudio/{good.stem}"]
    assert len(report["failed"]) == len(names)


@pytest.mark.parametrize("case", sorted(EXPECTED))
def test_failure_names_file_and_key(failures, case):
    _, report, names, _ = failures
    rec = {f["scene"]: f for f in report["failed"]}[f"{names[case].parent.name}/{names[case].stem}"]
    assert rec["file"] == str(names[case]), rec
    assert EXPECTED[case] in rec["error"], rec
