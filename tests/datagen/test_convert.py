"""The shared convert driver: failures isolated and reported, resume, parts, workers, kill and rerun."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from convert_testlib import convert_cmd, kill_after_first_scene_then_resume, run_cli, shard_hashes
from toy_dataset import ToyConverter, write_toy_root

import datagen.converters as registry
from datagen import convert, validate


@pytest.fixture
def toy(monkeypatch, tmp_path):
    monkeypatch.setitem(registry.REGISTRY, "toy", lambda: ToyConverter)
    root = tmp_path / "native"
    write_toy_root(root)
    return root


def test_clean_run_index_report_and_validation(toy, tmp_path):
    out = tmp_path / "out"
    assert (
        convert.run(["--dataset", "toy", "--root", str(toy), "--out", str(out), "--clip-length", "2", "--no-progress"])
        == 0
    )
    idx = json.loads((out / "index.json").read_text())
    assert idx["num_scenes"] == 3 and idx["num_frames"] == 12 and idx["num_clips"] == 6
    assert sorted(Path(s["path"]).name for s in idx["shards"]) == [f"toy-scene-{i}-00000.tar" for i in range(3)]
    rep = json.loads((out / "report.json").read_text())
    assert len(rep["converted"]) == 3 and rep["failed"] == []
    assert validate.main([str(out)]) == 0


def test_failed_scenes_are_isolated_named_and_exit_nonzero(toy, tmp_path, capsys):
    (toy / "scene.1" / "frame_002.npz").unlink()
    (toy / "scene.2" / "frame_000.npz").write_bytes(b"PK\x03\x04 truncated")
    out = tmp_path / "out"
    rc = convert.run(["--dataset", "toy", "--root", str(toy), "--out", str(out), "--no-progress"])
    assert rc == 1
    rep = json.loads((out / "report.json").read_text())
    assert [c["scene"] for c in rep["converted"]] == ["scene.0"]
    failed = {f["scene"]: f for f in rep["failed"]}
    assert failed["scene.1"]["file"].endswith("scene.1/frame_002.npz") and "missing frame" in failed["scene.1"]["error"]
    assert failed["scene.2"]["file"].endswith("scene.2/frame_000.npz") and "unreadable" in failed["scene.2"]["error"]
    assert "FAILED scene.1" in capsys.readouterr().out
    idx = json.loads((out / "index.json").read_text())
    assert idx["num_scenes"] == 1 and not list((out / "shards").glob("toy-scene-1-*"))


class EmptySceneToy(ToyConverter):
    """The toy converter, except that scene.1 writes no clip (its 4 source frames are all dropped); with
    ``deselect`` its stats say why (an option's selection), the way DriveTrack's --min-motion-m does."""

    deselect = False
    report_source = True

    def convert_scene(self, scene, writer):
        if scene != "scene.1":
            return super().convert_scene(scene, writer)
        stats = {"clips": 0, **({"source_frames": 4} if self.report_source else {})}
        if self.deselect:
            stats.update(selected=False, reason="fake selection: nothing moves")
        return stats


def _run_toy(monkeypatch, root, out, conv_cls):
    monkeypatch.setitem(registry.REGISTRY, "toy", lambda: conv_cls)
    return convert.run(["--dataset", "toy", "--root", str(root), "--out", str(out), "--no-progress"])


def test_a_scene_yielding_no_frames_from_source_frames_fails(toy, tmp_path, monkeypatch, capsys):
    out = tmp_path / "out"
    assert _run_toy(monkeypatch, toy, out, EmptySceneToy) == 1
    rep = json.loads((out / "report.json").read_text())
    assert [c["scene"] for c in rep["converted"]] == ["scene.0", "scene.2"]
    (f,) = rep["failed"]
    assert f["scene"] == "scene.1" and "0 frames from 4 source frames" in f["error"] and f["file"] is None
    assert "FAILED scene.1" in capsys.readouterr().out
    rec = json.loads((out / "scenes" / "scene-1.json").read_text())
    assert (
        rec["status"] == "failed"
        and rec["exc_type"] == "EmptyScene"
        and rec["stats"] == {"clips": 0, "source_frames": 4}
    )
    assert json.loads((out / "index.json").read_text())["num_scenes"] == 2
    # without a source count in the stats: still a failure, saying so
    EmptySceneToy.report_source = False
    try:
        assert _run_toy(monkeypatch, toy, tmp_path / "out2", EmptySceneToy) == 1
    finally:
        EmptySceneToy.report_source = True
    f = json.loads((tmp_path / "out2" / "report.json").read_text())["failed"][0]
    assert "0 frames from an unreported number of source frames" in f["error"]


def test_a_scene_declared_empty_by_its_stats_is_converted(toy, tmp_path, monkeypatch, capsys):
    class Deselecting(EmptySceneToy):
        deselect = True

    out = tmp_path / "out"
    assert _run_toy(monkeypatch, toy, out, Deselecting) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["failed"] == [] and [c["scene"] for c in rep["converted"]] == ["scene.0", "scene.1", "scene.2"]
    empty = rep["converted"][1]
    assert empty["frames"] == 0 and empty["shards"] == 0 and empty["empty_reason"] == "fake selection: nothing moves"
    assert "1 deselected, no frames" in capsys.readouterr().out
    assert json.loads((out / "index.json").read_text())["num_scenes"] == 3
    assert validate.main([str(out)]) == 0
    # a completed empty scene is skipped on --resume like any other
    assert convert.run(["--dataset", "toy", "--root", str(toy), "--out", str(out), "--resume", "--no-progress"]) == 0
    assert len(json.loads((out / "report.json").read_text())["skipped"]) == 3


def test_source_frame_count_and_declared_emptiness_from_stats(tmp_path):
    assert convert.source_frame_count({"source_frames": 5, "views": 3}) == 5
    assert convert.source_frame_count({"views": 3, "frames": 9}) == 9
    assert convert.source_frame_count({"views": 3}) == 3
    assert convert.source_frame_count({"frames": True}) is None and convert.source_frame_count({}) is None
    conv = ToyConverter(tmp_path, ToyConverter.Options())
    assert conv.empty_scene_reason({}) is None and conv.empty_scene_reason({"selected": False}) is None
    assert conv.empty_scene_reason({"selected": True, "reason": "r"}) is None
    assert conv.empty_scene_reason({"selected": False, "reason": "r"}) == "r"


def test_resume_skips_done_scenes_and_redoes_failed(toy, tmp_path):
    out = tmp_path / "out"
    (toy / "scene.1" / "frame_001.npz").rename(tmp_path / "held.npz")
    assert convert.run(["--dataset", "toy", "--root", str(toy), "--out", str(out), "--no-progress"]) == 1
    first = shard_hashes(out)
    (tmp_path / "held.npz").rename(toy / "scene.1" / "frame_001.npz")
    assert convert.run(["--dataset", "toy", "--root", str(toy), "--out", str(out), "--resume", "--no-progress"]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert [c["scene"] for c in rep["converted"]] == ["scene.1"]
    assert sorted(s["scene"] for s in rep["skipped"]) == ["scene.0", "scene.2"]
    second = shard_hashes(out)
    assert {k: v for k, v in second.items() if k in first} == first and len(second) == 3


def test_redoing_a_scene_keeps_the_shards_of_a_scene_whose_name_extends_it(toy, tmp_path):
    """Scene 'scene-0' is redone on resume; the finished 'scene-0-b' (its name extends the first) keeps its shards."""
    import shutil

    shutil.copytree(toy / "scene.0", toy / "scene.0.b")
    out = tmp_path / "out"
    (toy / "scene.0" / "frame_001.npz").rename(tmp_path / "held.npz")
    assert convert.run(["--dataset", "toy", "--root", str(toy), "--out", str(out), "--no-progress"]) == 1
    kept = out / "shards" / "toy-scene-0-b-00000.tar"
    assert kept.is_file()
    (tmp_path / "held.npz").rename(toy / "scene.0" / "frame_001.npz")
    assert convert.run(["--dataset", "toy", "--root", str(toy), "--out", str(out), "--resume", "--no-progress"]) == 0
    assert kept.is_file()
    idx = json.loads((out / "index.json").read_text())
    assert all((out / s["path"]).is_file() for s in idx["shards"]) and len(idx["shards"]) == 4
    assert validate.main([str(out)]) == 0


def test_parts_compose_into_one_index(toy, tmp_path):
    out_a, out_b = tmp_path / "parts", tmp_path / "whole"
    for i in range(2):
        assert (
            convert.run(
                ["--dataset", "toy", "--root", str(toy), "--out", str(out_a), "--part", f"{i}/2", "--no-progress"]
            )
            == 0
        )
    assert json.loads((out_a / "report-part0of2.json").read_text())["converted"][0]["scene"] == "scene.0"
    assert convert.run(["--dataset", "toy", "--root", str(toy), "--out", str(out_b), "--no-progress"]) == 0
    assert shard_hashes(out_a) == shard_hashes(out_b)
    with pytest.raises(SystemExit):
        convert.run(["--dataset", "toy", "--root", str(toy), "--out", str(out_a), "--part", "2/2"])


def test_unknown_option_and_missing_root_are_refused(toy, tmp_path):
    with pytest.raises(SystemExit):
        convert.run(["--dataset", "toy", "--out", str(tmp_path / "o")])  # needs --root
    with pytest.raises(ValueError, match="unknown"):
        ToyConverter.Options.from_dict({"clip_lenght": 3})
    with pytest.raises(ValueError, match="clip_length"):
        ToyConverter.Options(clip_length=0)


def test_workers_and_kill_then_resume_give_the_same_shards(tmp_path):
    args = ["--num-scenes", "3", "--width", "48", "--height", "36", "--num-frames", "6", "--clip-length", "3"]
    clean, par, killed = tmp_path / "clean", tmp_path / "par", tmp_path / "killed"
    run_cli(convert_cmd("synthetic", clean, *args))
    run_cli(convert_cmd("synthetic", par, *args, "--workers", "2"))
    assert shard_hashes(par) == shard_hashes(clean)
    kill_after_first_scene_then_resume(convert_cmd("synthetic", killed, *args), killed)
    assert shard_hashes(killed) == shard_hashes(clean)


@pytest.mark.parametrize("name", sorted(registry.REGISTRY))
def test_every_registered_converter_loads_with_typed_options(name):
    cls = registry.get_converter(name)
    assert cls.name == name
    assert issubclass(cls.Options, registry.ConvertOptions)
    cls.Options()  # defaults validate
    parser = convert.build_parser(name)
    assert "--max-side" in parser.format_help()
    with pytest.raises(ValueError, match="unknown"):
        registry.get_converter(name + "_nope")


def test_converting_into_a_folder_of_another_format_version_is_refused(toy, tmp_path):
    """A v1 dataset folder gets no v2 scenes mixed in (with or without --resume): the driver stops first."""
    out = tmp_path / "out"
    assert convert.run(["--dataset", "toy", "--root", str(toy), "--out", str(out), "--no-progress"]) == 0
    index = json.loads((out / "index.json").read_text())
    (out / "index.json").write_text(json.dumps({**index, "format_version": 1}))
    before = shard_hashes(out)
    for extra in ([], ["--resume"]):
        with pytest.raises(SystemExit) as exc:
            convert.run(["--dataset", "toy", "--root", str(toy), "--out", str(out), "--no-progress", *extra])
        assert exc.value.code == 2
    assert shard_hashes(out) == before and json.loads((out / "index.json").read_text())["format_version"] == 1


def test_cli_unwritable_out_is_one_line_exit_2(tmp_path):
    """--out under a regular file cannot be created: one stderr line naming it, status 2, no traceback."""
    (tmp_path / "afile").write_text("")
    out = tmp_path / "afile" / "out"
    r = subprocess.run(
        [sys.executable, "-m", "datagen.convert", "--dataset", "synthetic", "--out", str(out), "--no-progress"],
        capture_output=True,
        text=True,
        cwd=Path(__file__).resolve().parents[2],
        timeout=120,
        check=False,
    )
    assert r.returncode == 2, r.stderr
    assert r.stderr.splitlines() == [
        f"python -m datagen.convert: error: --out {out}: cannot create the output folder (Not a directory)"
    ]
