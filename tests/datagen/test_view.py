"""python -m datagen.view and the prediction windows of train.evaluate --viz, read back with rerun's own
reader (rerun.chunk.RrdReader): entity paths, row counts, time points and values against the hand-built
shard of test_inspect (poses, K, depth, the moving instance's known motion, track points)."""

import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from test_inspect import MOVING, H, K, T, W, frame, world_from_cam, write_shard

rr = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402

from datagen import view  # noqa: E402
from datagen.view_predictions import K_from_rays, log_window  # noqa: E402


def read_rrd(path):
    """{entity path: {component: [(time point, value), ...]}} of the timeline ``frame``/``view`` rows, plus
    the static rows under time point None."""
    out = defaultdict(lambda: defaultdict(list))
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        names = batch.schema.names
        index = next((n for n in ("frame", "view") if n in names), None)
        times = batch.column(index).to_pylist() if index else [None] * batch.num_rows
        for name in names:
            if ":" not in name:
                continue
            for t, value in zip(times, batch.column(name).to_pylist()):
                out[chunk.entity_path][name].append((t, value))
    return out


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    d = tmp_path_factory.mktemp("view")
    frames = [frame(t) for t in range(T)]
    shard, _ = write_shard(d, [frames])
    out = d / "clip.rrd"
    assert view.main([str(shard), "--out", str(out)]) == 0
    return read_rrd(out), frames


def _by_time(rows):
    return {t: v for t, v in rows}


def test_clip_recording_entities_and_time_points(recording):
    rec, _ = recording
    for path in (
        "/world/camera",
        "/world/camera/image",
        "/world/camera/image/depth",
        "/world/camera/image/mask",
        "/world/points",
        "/world/tracks",
        "/world/tracks/trails",
    ):
        assert path in rec, path
        comps = rec[path]
        times = sorted({t for rows in comps.values() for t, _ in rows if t is not None})
        assert times == list(range(T)), (path, times)
    arrows = _by_time(rec["/world/scene_flow"]["Arrows3D:vectors"])
    assert sorted(arrows) == list(range(T - 1))  # flow t -> t+1: none at the last frame


def test_clip_recording_values_match_the_shard(recording):
    rec, frames = recording
    for t in range(T):  # camera pose (rerun stores 3x3 matrices column-major) and K
        T_ = world_from_cam(t)
        trans = np.array(_by_time(rec["/world/camera"]["Transform3D:translation"])[t]).ravel()
        R = np.array(_by_time(rec["/world/camera"]["Transform3D:mat3x3"])[t]).reshape(3, 3).T
        np.testing.assert_allclose(trans, T_[:3, 3], atol=1e-6)
        np.testing.assert_allclose(R, T_[:3, :3], atol=1e-6)
    Kr = np.array(_by_time(rec["/world/camera/image"]["Pinhole:image_from_camera"])[1]).reshape(3, 3).T
    np.testing.assert_allclose(Kr, K, atol=1e-6)
    # points: every pixel with depth (all but the 4 zero-depth pixels of row 0), row-major
    pts = {t: np.array(v) for t, v in rec["/world/points"]["Points3D:positions"]}
    assert all(len(pts[t]) == H * W - 4 for t in range(T))
    t, row, col = 1, 5, 10
    z = float(frames[t].depth_z[row, col])
    X_cam = z * np.array([(col - K[0, 2]) / K[0, 0], (row - K[1, 2]) / K[1, 1], 1.0])
    X = world_from_cam(t)[:3, :3] @ X_cam + world_from_cam(t)[:3, 3]
    np.testing.assert_allclose(pts[t][row * W + col - 4], X, atol=1e-4)
    # scene flow: only the moving instance (6 x 8 px) moves, +0.1 m in y per frame
    vec = np.array(_by_time(rec["/world/scene_flow"]["Arrows3D:vectors"])[0])
    assert vec.shape == (48, 3)
    np.testing.assert_allclose(vec, np.tile([0.0, 0.1, 0.0], (48, 1)), atol=1e-5)
    assert MOVING == 7
    # tracks: the visible rows 0 and 1 at their world positions; trails grow with the frames
    tracks = _by_time(rec["/world/tracks"]["Points3D:positions"])
    np.testing.assert_allclose(np.array(tracks[2]), frames[2].tracks.xyz[:2], atol=1e-6)
    trails = _by_time(rec["/world/tracks/trails"]["LineStrips3D:strips"])
    assert [len(s) for s in trails[2]] == [3, 3]
    np.testing.assert_allclose(np.array(trails[2][0]), np.stack([f.tracks.xyz[0] for f in frames]), atol=1e-6)


def test_view_errors_are_one_line_exit_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        view.main([str(tmp_path / "missing.tar")])
    assert e.value.code == 2
    assert capsys.readouterr().err.splitlines() == [
        f"python -m datagen.view: error: {tmp_path / 'missing.tar'}: no such file or directory"
    ]
    for argv in ([str(tmp_path), "--out", str(tmp_path / "x.png")], [str(tmp_path), "--trail", "0"]):
        with pytest.raises(SystemExit) as e:
            view.main(argv)
        assert e.value.code == 2
        assert capsys.readouterr().err.splitlines()[-1].startswith("python -m datagen.view: error: ")


def test_prediction_window_cameras_and_points(tmp_path):
    """One window: K read off the rays, the predicted camera = metric_scale * cam_trans, gt and pred clouds."""
    Kt = np.array([[50.0, 0, 2.0], [0, 40.0, 1.5], [0, 0, 1]])
    h, w, V = 4, 5, 2
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    d = np.stack([(u - Kt[0, 2]) / Kt[0, 0], (v - Kt[1, 2]) / Kt[1, 1], np.ones((h, w))])
    rays = (d / np.linalg.norm(d, axis=0)).astype(np.float32)
    np.testing.assert_allclose(K_from_rays(rays), Kt, atol=1e-3)
    s15, c15 = np.sin(np.radians(15)), np.cos(np.radians(15))
    valid = np.ones((1, V, h, w), bool)
    valid[0, 1, 0, 0] = False
    batch = {
        "images": np.full((1, V, 3, h, w), 0.5, np.float32),
        "gt_ray_dirs": np.stack([rays] * V)[None],
        "gt_pts3d": np.arange(V * 3 * h * w, dtype=np.float32).reshape(1, V, 3, h, w),
        "gt_valid": valid,
        "gt_cam_quats": np.array([[[0, 0, 0, 1], [0, s15, 0, c15]]], np.float32),
        "gt_cam_trans": np.array([[[0, 0, 0], [1, 2, 3]]], np.float32),
    }
    out = {
        "pts3d": batch["gt_pts3d"] + 1,
        "cam_quats": batch["gt_cam_quats"],
        "metric_scale": np.array([[2.0]]),
        "cam_trans": batch["gt_cam_trans"] / 2,
    }
    after = np.zeros((V, h, w, 3))
    rec = rr.RecordingStream("any4d_test")
    rec.save(str(tmp_path / "w.rrd"))
    assert log_window(rec, "eval/b/w0", batch, out, after, after + 1, np.ones((V, h, w), bool)) == V
    rec.disconnect()  # finishes the file
    got = read_rrd(tmp_path / "w.rrd")
    for who in ("gt", "pred"):
        trans = _by_time(got[f"/eval/b/w0/{who}/camera"]["Transform3D:translation"])
        np.testing.assert_allclose(np.array(trans[1]).ravel(), [1, 2, 3], atol=1e-5)
        R = np.array(_by_time(got[f"/eval/b/w0/{who}/camera"]["Transform3D:mat3x3"])[1]).reshape(3, 3).T
        np.testing.assert_allclose(
            R,
            [
                [np.cos(np.radians(30)), 0, np.sin(np.radians(30))],
                [0, 1, 0],
                [-np.sin(np.radians(30)), 0, np.cos(np.radians(30))],
            ],
            atol=1e-5,
        )
    gt_pts = _by_time(got["/eval/b/w0/gt/points"]["Points3D:positions"])
    pred_pts = _by_time(got["/eval/b/w0/pred/points"]["Points3D:positions"])
    assert len(gt_pts[0]) == h * w and len(gt_pts[1]) == h * w - 1
    np.testing.assert_allclose(np.array(gt_pts[1][0]), batch["gt_pts3d"][0, 1, :, 0, 1])  # (0, 0) is invalid
    np.testing.assert_allclose(np.array(pred_pts[1][0]), batch["gt_pts3d"][0, 1, :, 0, 1] + 1)


def test_view_cli_subprocess_missing_path_one_line_exit_2(tmp_path):
    missing = tmp_path / "missing.tar"
    r = subprocess.run(
        [sys.executable, "-m", "datagen.view", str(missing)],
        capture_output=True,
        text=True,
        cwd=Path(__file__).resolve().parents[2],
        timeout=120,
        check=False,
    )
    assert r.returncode == 2 and r.stderr.splitlines() == [
        f"python -m datagen.view: error: {missing}: no such file or directory"
    ], r.stderr
