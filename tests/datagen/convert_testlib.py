"""Test helpers shared by the converter tests: run the converter (in-process or as the CLI), read its clips back,
kill it mid-way, compare shard hashes, truncate a native file."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from datagen import convert
from datagen.format import iter_clips
from datagen.format.index import read_index


def shard_hashes(out: Path) -> dict:
    """{shard path: sha256} of a converted dataset's index.json."""
    idx = json.loads((Path(out) / "index.json").read_text())
    return {s["path"]: s["sha256"] for s in idx["shards"]}


def run_convert(dataset: str, root, out, *extra: str, clip_length: int | None = None) -> int:
    """Run the converter in-process (``datagen.convert.run``) on ``root`` -> ``out``; returns its exit code."""
    length = [] if clip_length is None else ["--clip-length", str(clip_length)]
    return convert.run(["--dataset", dataset, "--root", str(root), "--out", str(out), "--no-progress", *length, *extra])


def read_clips(out) -> list:
    """Every clip of a converted dataset, in index.json's shard order."""
    return [c for s in read_index(out)["shards"] for c in iter_clips(Path(out) / s["path"])]


def iter_frames(clips, fields=None):
    """Yield ``(clip, i)`` for every frame of ``clips``; with ``fields`` (a tuple, possibly empty), yield
    ``(clip, i, clip.frame(i, fields))``."""
    for c in clips:
        for i in range(len(c)):
            if fields is None:
                yield c, i
            else:
                yield c, i, c.frame(i, fields)


def truncate(p: Path) -> Path:
    """Cut the file ``p`` to its first half (integer division of its size); returns ``p``."""
    data = Path(p).read_bytes()
    Path(p).write_bytes(data[: len(data) // 2])
    return p


def convert_cmd(dataset: str, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "datagen.convert", "--dataset", dataset, "--out", str(out), "--no-progress", *extra]


def run_cli(cmd: list[str], check: bool = True) -> subprocess.CompletedProcess:
    """Run a CLI; with ``check``, a non-zero exit fails with its exit code and the tail of its output
    (a bare CalledProcessError would hide why a run failed)."""
    env = dict(os.environ, PYOPENGL_PLATFORM="egl")
    res = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if check and res.returncode != 0:
        raise AssertionError(
            f"{' '.join(map(str, cmd))} exited {res.returncode}\n--- stdout (tail)\n{res.stdout[-3000:]}"
            f"\n--- stderr (tail)\n{res.stderr[-3000:]}"
        )
    return res


def kill_after_first_scene_then_resume(cmd: list[str], out: Path, timeout: float = 120.0) -> None:
    """Start ``cmd`` (which writes to ``out``), SIGKILL it as soon as the first scene record exists, check
    that it had not finished, then rerun it with --resume to completion."""
    env = dict(os.environ, PYOPENGL_PLATFORM="egl")
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None and not list(Path(out).glob("scenes/*.json")):
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (Path(out) / "index.json").exists(), "the run finished before it could be killed: make it longer"
    run_cli(cmd + ["--resume"])
    assert not list(Path(out).glob("shards/*.tmp")), "a leftover .tmp shard after resume"


def scaled_truth(scene, scale: float) -> dict:
    """The ground truth of a scene written in units ``scale`` x its metres (static multiview datasets store
    an unknown-scale reconstruction): world_from_cam with scaled translations, scaled depth, K."""
    w2c = scene.world_from_cam.copy()
    w2c[:, :3, 3] *= scale
    return {"world_from_cam": w2c, "depth": (scene.depth_z * np.float32(scale)).astype(np.float32), "K": scene.K_pix}


def stored_track_rows(truth, frames: list[int]) -> np.ndarray:
    """The tracks a clip over ``frames`` stores when no cap applies and every track is valid: those visible
    in at least one of its frames (indices into the truth's tracks, ascending)."""
    return np.nonzero(np.asarray(truth.visible)[frames].any(0))[0]


def assert_tracks_exact(clips, truth, min_rows: int = 20) -> int:
    """Every clip's tracks.npz against the scene's truth (``xyz`` (T, N, 3), ``visible`` (T, N), ``uv(t, W, H)``):
    the stored rows are :func:`stored_track_rows`, all valid, with the true visibility, xyz and (where
    visible) uv. Returns the number of visible track points compared."""
    n = 0
    for c in clips:
        frames = [c.meta(i)["frame_index"] for i in range(len(c))]
        rows = stored_track_rows(truth, frames)
        assert len(rows) > min_rows
        for i, t in enumerate(frames):
            d = c.frame(i, ["tracks"])
            tk, m = d["tracks"], d["meta"]
            assert np.all(tk["valid"])
            np.testing.assert_array_equal(tk["visible"], truth.visible[t, rows])
            np.testing.assert_allclose(tk["xyz"], truth.xyz[t, rows].astype(np.float32), rtol=0, atol=2e-6)
            vis = tk["visible"]
            np.testing.assert_allclose(
                tk["uv"][vis], truth.uv(t, m["width"], m["height"])[rows][vis], rtol=0, atol=1e-4
            )
            n += int(vis.sum())
    return n
