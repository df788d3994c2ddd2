"""A conversion killed with SIGKILL at three moments, each time rerun with ``--resume``, ends with the same
bytes (every shard and index.json) as the uninterrupted conversion of the session's ``fault_data``."""

from __future__ import annotations

import signal
import sys
from pathlib import Path

from faultlib import CONVERT_ARGS, Proc, cli, wait_for


def _shards(out: Path) -> list[str]:
    d = out / "shards"
    return sorted(p.name for p in d.iterdir()) if d.is_dir() else []


def test_conversion_killed_three_times_then_resumed_is_byte_identical(fault_data, tmp_path):
    """Kill points: (1) inside the first shard (only a ``.tar.tmp`` exists), (2) inside scene 0 after its
    second shard was renamed into place, (3) inside scene 1 after scene 0's record was written. A final
    ``--resume`` run completes; it skips the finished scene 0 and redoes scene 1."""
    out = tmp_path / "synthetic"
    argv = [sys.executable, "-m", "datagen.convert", *CONVERT_ARGS, "--out", str(out), "--resume"]
    points = [
        ("inside the first shard", lambda: any(n.endswith(".tar.tmp") for n in _shards(out))),
        ("after scene 0's second shard", lambda: "synthetic-synth0000-00001.tar" in _shards(out)),
        (
            "inside scene 1",
            lambda: (
                (out / "scenes" / "synth0000.json").exists()
                and any(n.startswith("synthetic-synth0001-") for n in _shards(out))
            ),
        ),
    ]
    for i, (what, reached) in enumerate(points):
        proc = Proc(argv, tmp_path / f"convert{i}.log")
        wait_for(reached, 300, proc, what)
        proc.p.send_signal(signal.SIGKILL)
        assert proc.wait() == -signal.SIGKILL, f"{what}: the conversion had ended already"
        assert not (out / "index.json").exists(), f"killed {what}, yet an index was written"
    done = cli(argv)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "2 converted" not in done.stdout and "1 skipped" in done.stdout, done.stdout  # scene 0 kept

    ref = fault_data / "synthetic"
    assert _shards(out) == _shards(ref), "leftover or missing shards after the kills"
    for name in _shards(ref):
        assert (out / "shards" / name).read_bytes() == (ref / "shards" / name).read_bytes(), name
    assert (out / "index.json").read_bytes() == (ref / "index.json").read_bytes()
