"""Preview CLI: contract tensors plus keys in pickle-free npz, a PNG sheet, byte-identical reruns."""

import subprocess
import sys
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest

from loaders import DENSE_KEYS, DERIVED_SAMPLE_KEYS, SAMPLE_KEYS, VIEW_KEYS
from datagen.inspect.sheet import BG, LINE_H
from loaders.preview import HEADER_H, MASK_COLOURS, main


def test_preview_is_deterministic_and_complete(data_root, tmp_path):
    args = ["--data", str(data_root), "--batches", "2", "--seed", "3",
            "--mixture", str(data_root.parent / "preview.yaml")]
    (data_root.parent / "preview.yaml").write_text(
        "batches_per_epoch: 1\ndatasets: [{name: synthetic, path: synthetic, weight: 1.0}]\n"
        "resolution: {sizes: [[56, 42], [42, 56]]}\nviews: {min_views: 2, max_views: 3, max_views_per_gpu: 6}\n")
    assert main(args + ["--out", str(tmp_path / "a")]) == 0
    assert main(args + ["--out", str(tmp_path / "b")]) == 0
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert names == ["batch_0000.npz", "batch_0000.png", "batch_0001.npz", "batch_0001.png"]
    for n in names:
        assert (tmp_path / "a" / n).read_bytes() == (tmp_path / "b" / n).read_bytes(), n
    with np.load(tmp_path / "a" / "batch_0000.npz", allow_pickle=False) as z:
        assert set(z.files) == set(DENSE_KEYS) | set(VIEW_KEYS) | set(SAMPLE_KEYS) | set(DERIVED_SAMPLE_KEYS) | {"dataset", "key"}
        B, V = z["images"].shape[:2]
        assert z["key"].shape == (B, V) and z["key"].dtype.kind == "U" and z["dataset"].dtype.kind == "U"
        assert str(z["key"][0, 0]).startswith("synthetic/")
    with zipfile.ZipFile(tmp_path / "a" / "batch_0000.npz") as zf:
        assert {i.date_time for i in zf.infolist()} == {(1980, 1, 1, 0, 0, 0)}
    sheet = cv2.imread(str(tmp_path / "a" / "batch_0000.png"))
    with np.load(tmp_path / "a" / "batch_0000.npz", allow_pickle=False) as z:
        H, W = z["images"].shape[-2:]
    # a header band, then a row per view: 4 tiles at 2x + the label column
    assert sheet.shape[:2] == (HEADER_H + B * V * H * 2, 4 * W * 2 + 98)
    rgb = sheet[..., ::-1]
    band = rgb[:HEADER_H]
    assert np.all(band[0] == BG) and np.all(band[-1] == BG)  # margins
    text_rows = band[:LINE_H]  # the column headers: text (bright pixels) over every column
    for c in range(5):
        x0, x1 = c * 2 * W, (c * 2 * W + 2 * W if c < 4 else sheet.shape[1])
        assert (text_rows[:, x0:x1].min(-1) > 180).sum() >= 10, f"no header text over column {c}"
    for name, color in MASK_COLOURS:  # the mask legend: each colour's swatch, in the legend line
        assert (np.all(band[LINE_H:] == color, -1)).sum() >= 50, name
    # a different seed gives different batches; a single dataset folder works as --data too
    assert main(["--data", str(data_root / "synthetic"), "--batches", "1", "--seed", "4", "--out", str(tmp_path / "c")]) == 0
    assert (tmp_path / "c" / "batch_0000.npz").read_bytes() != (tmp_path / "a" / "batch_0000.npz").read_bytes()


def test_preview_shows_simulated_inputs_next_to_exact(data_root, tmp_path):
    """--sensors: the npz adds the exact inputs, the sheet four columns (exact / simulated depth and v_r)."""
    (data_root.parent / "preview_all.yaml").write_text(
        "batches_per_epoch: 1\ndatasets: [{name: synthetic, path: synthetic, weight: 1.0}]\n"
        "resolution: {sizes: [[56, 42]]}\nviews: {min_views: 2, max_views: 2, max_views_per_gpu: 4}\n"
        "conditioning: {any_probability: 1.0, keep_ray_dirs: 1.0, keep_depth_along_ray: 1.0, keep_cam_quats: 1.0,"
        " keep_cam_trans: 1.0, keep_doppler: 1.0}\n")
    args = ["--data", str(data_root), "--batches", "1", "--seed", "3", "--mixture", str(data_root.parent / "preview_all.yaml")]
    assert main(args + ["--out", str(tmp_path / "s"), "--sensors", "automotive"]) == 0
    with np.load(tmp_path / "s" / "batch_0000.npz", allow_pickle=False) as z:
        exact = {k for k in z.files if k.startswith("exact_")}
        assert exact == {"exact_cond_ray_dirs", "exact_cond_depth_along_ray", "exact_cond_cam_quats",
                         "exact_cond_cam_trans", "exact_cond_doppler"}
        d, e = z["cond_depth_along_ray"], z["exact_cond_depth_along_ray"]
        assert 0 < (d > 0).sum() < (e > 0).sum()  # LiDAR: a sparse subset of the dense exact depth
        B, V, _, H, W = z["images"].shape
    sheet = cv2.imread(str(tmp_path / "s" / "batch_0000.png"))
    assert sheet.shape[:2] == (HEADER_H + B * V * H * 2, 8 * W * 2 + 98)
    depth_sim = sheet[HEADER_H:, 5 * 2 * W:6 * 2 * W]
    depth_exact = sheet[HEADER_H:, 4 * 2 * W:5 * 2 * W]
    assert (depth_sim.max(-1) > 0).mean() < (depth_exact.max(-1) > 0).mean()  # the sparse tile is mostly black


def test_preview_bad_input_is_one_line_exit_2(tmp_path, capsys):
    """A missing --data folder (as a subprocess), a folder that holds no dataset, an unknown preset: one stderr
    line, status 2."""
    r = subprocess.run([sys.executable, "-m", "loaders.preview", "--data", str(tmp_path / "missing"), "--out",
                        str(tmp_path / "out")], capture_output=True, text=True, cwd=Path(__file__).resolve().parents[2],
                       timeout=120)
    assert r.returncode == 2 and r.stderr.splitlines() == [
        f"python -m loaders.preview: error: --data {tmp_path / 'missing'}: no such directory"], r.stderr
    cases = ((["--data", str(tmp_path)], f"{tmp_path / 'synthetic' / 'index.json'}: no index.json"),
             (["--data", str(tmp_path), "--mixture", "no_such_preset"], "unknown mixture preset 'no_such_preset'"))
    for argv, why in cases:
        with pytest.raises(SystemExit) as e:
            main([*argv, "--out", str(tmp_path / "out")])
        lines = capsys.readouterr().err.splitlines()
        assert e.value.code == 2 and len(lines) == 1, lines
        assert lines[0].startswith(f"python -m loaders.preview: error: {why}"), lines
    assert not (tmp_path / "out").exists()
