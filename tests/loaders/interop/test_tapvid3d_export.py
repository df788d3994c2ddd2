"""``python -m datagen.export tapvid3d``: the files hold tapnet's layout (keys, dtypes, shapes as
``datagen/converters/tapvid3d.py`` documents them from google-deepmind/tapnet), and our own ``tapvid3d``
converter reads them back to the same tracks. Here beside the interop tests to reuse their session
fixtures (the converted synthetic dataset and the PointOdyssey fixture) instead of converting again.

Round trip, per exported clip: the converter's clip holds the rows the export keeps (visible in some
frame and valid in all: the ``drop`` policy, recomputed here from the source's tracks), in order, with
the same visibility, the same pixels (the projection of the points: the layout stores no 2D tracks),
and the same points in each frame's camera (the converter moves its
world to camera 0 of the file, so camera coordinates are what must agree)."""

import json

import numpy as np
import pytest

from datagen.convert import run as convert
from datagen.export.__main__ import main as export
from loaders.interop import ClipIndex


def camera_points(clip, t):
    m, tr = clip.meta(t), clip.frame(t, ("tracks",))["tracks"]
    cam_from_world = np.linalg.inv(m["cam2world"])
    return tr["xyz"].astype(np.float64) @ cam_from_world[:3, :3].T + cam_from_world[:3, 3], tr


@pytest.mark.parametrize("name", ["synthetic", "pointodyssey"])
def test_export_reads_back_to_the_same_tracks(name, data_root, native_root, tmp_path):
    src = data_root / "synthetic" if name == "synthetic" else native_root / name
    out = tmp_path / "tapvid3d"
    assert export(["tapvid3d", str(src), str(out)]) == 0
    listing = json.loads((out / "export.json").read_text())
    source = ClipIndex(src)
    assert len(listing["files"]) + len(listing["skipped"]) == len(source) and listing["files"]
    by_key = {f"{c.dataset}/{c.scene}/c{c.clip_id:05d}": c for c in map(source.clip, range(len(source)))}

    f0 = listing["files"][0]
    T = f0["frames"]
    with np.load(out / f0["file"], allow_pickle=False) as z:
        assert set(z.files) == {
            "images_jpeg_bytes",
            "queries_xyt",
            "tracks_XYZ",
            "visibility",
            "fx_fy_cx_cy",
            "extrinsics_w2c",
        }
        N = z["queries_xyt"].shape[0]
        assert z["images_jpeg_bytes"].shape == (T,) and z["images_jpeg_bytes"].dtype.kind == "S"
        assert z["images_jpeg_bytes"][0][:2] == b"\xff\xd8"  # JPEG SOI marker
        assert z["tracks_XYZ"].shape == (T, N, 3) and z["tracks_XYZ"].dtype == np.float64
        assert z["visibility"].shape == (T, N) and z["visibility"].dtype == bool
        assert z["fx_fy_cx_cy"].shape == (4,) and z["extrinsics_w2c"].shape == (T, 4, 4)
        q = z["queries_xyt"]
        assert z["visibility"][q[:, 2].astype(int), np.arange(N)].all()  # each query at a visible frame

    back = tmp_path / "back"
    assert (
        convert(
            [
                "--dataset",
                "tapvid3d",
                "--root",
                str(out),
                "--subset",
                "drivetrack",
                "--out",
                str(back),
                "--clip-length",
                str(T),
                "--track-cap",
                "0",
                "--max-side",
                "0",
                "--no-progress",
            ]
        )
        == 0
    )
    read = ClipIndex(back)
    assert len(read) == len(listing["files"])
    stems = {c.scene: c for c in map(read.clip, range(len(read)))}
    for f in listing["files"]:
        orig = by_key[f["clip"]]
        again = stems["drivetrack-" + f["file"][: -len(".npz")]]
        assert len(again) == len(orig) == f["frames"]
        tr = [orig.frame(t, ("tracks",))["tracks"] for t in range(len(orig))]
        keep = np.stack([x["visible"] for x in tr]).any(0) & np.stack([x["valid"] for x in tr]).all(0)
        rows = np.nonzero(keep)[0]
        assert f["tracks"] == len(rows) > 0
        for t in range(len(orig)):
            X, a = camera_points(orig, t)
            Y, b = camera_points(again, t)
            assert b["xyz"].shape[0] == len(rows)
            np.testing.assert_array_equal(b["visible"], a["visible"][rows])
            assert b["valid"].all()
            np.testing.assert_allclose(Y, X[rows], rtol=0, atol=1e-5 * np.abs(X[rows]).max())
            # the layout has no 2D tracks: the pixels read back are the pinhole projection of tracks_XYZ
            # (written here), equal to the source's uv up to how well the source's uv and xyz agree
            # (PointOdyssey's float16 annotations: 0.1 px, see test_peers; synthetic truth: exact)
            vis = b["visible"]
            K = orig.meta(t)["K"]
            uv = X[rows][:, :2] / X[rows][:, 2:] * K[[0, 1], [0, 1]] + K[:2, 2]
            np.testing.assert_allclose(b["uv"][vis], uv[vis], atol=1e-3)
            np.testing.assert_allclose(b["uv"][vis], a["uv"][rows][vis], atol=2e-3 if name == "synthetic" else 0.1)
            np.testing.assert_allclose(again.meta(t)["K"], orig.meta(t)["K"], rtol=1e-12)


def test_export_refuses_a_dataset_without_tracks(data_root, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        export(["tapvid3d", str(data_root / "static"), str(tmp_path / "out")])
    assert e.value.code == 2
    assert "has no tracks.npz" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
