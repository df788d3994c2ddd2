"""Benchmark of reading an official checkpoint at the paper's size (not a test).

Writes a random checkpoint in the official Any4D layout (613,651,829 parameters, float32, the aliased
duplicate names a ``state_dict()`` holds, and run metadata that ``torch.load(weights_only=True)``
refuses, so the restricted reader runs, as it will on a training checkpoint), then times:

  * ``load_official`` (read + alias reduction + mapping + load into the ``paper`` network);
  * writing our safetensors (``save_weights``), and ``load_model`` of that file.

    python bench/checkpoint.py [--dir DIR] [--keep]

The layout comes from the parity tests' description of the official model
(``tests/model/official_reference.py``). Peak memory is the process's peak resident set size.
Needs about 5 GB of disk and 8 GB of memory.
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "model"))

from official_reference import aliases, official_layout  # noqa: E402

from model.checkpoint import load_model, save_weights  # noqa: E402
from model.config import make_config  # noqa: E402
from model.official import load_official  # noqa: E402


def peak_rss_gib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dir", type=Path, default=None, help="where to write the files (default: a temp dir)")
    parser.add_argument("--keep", action="store_true", help="keep the files")
    args = parser.parse_args()
    tmp = tempfile.TemporaryDirectory(dir=args.dir) if not args.keep else None
    out = Path(tmp.name) if tmp else (args.dir or Path(tempfile.mkdtemp()))

    g = torch.Generator().manual_seed(0)
    state = {k: torch.randn(s, generator=g) * 0.02 for k, s in official_layout(make_config("paper")).items()}
    for key in list(state):
        for alias in aliases(key):
            state[alias] = state[key]
    src = out / "any4d_paper_random.pth"
    t0 = time.perf_counter()
    torch.save({"model": state, "args": argparse.Namespace(model="any4d"), "epoch": 1}, src)
    print(
        f"wrote {src.name}: {src.stat().st_size / 2**30:.2f} GiB, {len(state)} keys, in {time.perf_counter() - t0:.1f} s"
    )
    del state

    t0 = time.perf_counter()
    model, report = load_official(src)
    t_load = time.perf_counter() - t0
    print(f"load_official: {t_load:.1f} s ({report.summary()}); peak RSS so far {peak_rss_gib():.1f} GiB")
    dst = out / "any4d_paper.safetensors"
    t0 = time.perf_counter()
    save_weights(model, dst)
    print(f"save_weights: {time.perf_counter() - t0:.1f} s, {dst.stat().st_size / 2**30:.2f} GiB")
    del model
    t0 = time.perf_counter()
    load_model(dst)
    print(f"load_model (safetensors): {time.perf_counter() - t0:.1f} s; peak RSS {peak_rss_gib():.1f} GiB")
    if tmp:
        tmp.cleanup()


if __name__ == "__main__":
    main()
