"""Convert an official Any4D or MapAnything checkpoint to our layout, once.

    python -m model.convert_official any4d_4v_combined.pth any4d.safetensors
    python -m model.convert_official model.safetensors mapanything_init.safetensors --source mapanything

The output is a ``.safetensors`` file in our key layout with the config in its metadata: loading it
(``model.checkpoint.load_model``) is fast and reads no pickle. The load report is printed; the
conversion fails (exit code 1) unless the checkpoint matches the config exactly, apart from what a
MapAnything file cannot have (Doppler encoder, scene-flow head: kept at their initialisation, seeded
by ``--seed``). Bad input (a missing or unreadable file, a bad ``--set``) is one line on stderr and exit
code 2.
"""

from __future__ import annotations

import argparse
import pickle
import sys
from pathlib import Path

import torch
from safetensors import SafetensorError

from model.any4d import Any4D
from model.checkpoint import save_weights
from model.config import CONFIGS, make_config, parse_overrides
from model.official import SOURCES, map_official_state_dict, read_official_state_dict


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m model.convert_official", description=__doc__.split("\n\n")[0])
    parser.add_argument("src", type=Path, help="official checkpoint (.pth with ['model'], or .safetensors)")
    parser.add_argument("dst", type=Path, help="output .safetensors in our layout")
    parser.add_argument("--config", default="paper", choices=sorted(CONFIGS), help="architecture (default: paper)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override, repeatable")
    parser.add_argument("--source", default="auto", choices=SOURCES, help="checkpoint kind (default: detected)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the parts a MapAnything file lacks")
    args = parser.parse_args(argv)
    if args.dst.suffix != ".safetensors":
        parser.error("the output must be a .safetensors file")
    if not args.src.is_file():
        parser.exit(2, f"{parser.prog}: error: {args.src}: no such file\n")
    try:
        cfg = make_config(args.config, parse_overrides(args.set))
    except (ValueError, KeyError, TypeError) as exc:
        parser.error(f"--set: {exc}")
    torch.manual_seed(args.seed)
    try:  # read first, so that an unreadable file (status 2) is told apart from a mismatch (status 1)
        state = read_official_state_dict(args.src)
    except (
        OSError,
        ValueError,
        RuntimeError,
        EOFError,
        IndexError,
        KeyError,
        pickle.UnpicklingError,
        SafetensorError,
    ) as exc:
        parser.exit(2, f"{parser.prog}: error: {args.src}: not a readable checkpoint ({exc})\n")
    # load_official's steps on the state read above (strict: any missing, unexpected or mismatched key fails)
    model = Any4D(cfg)
    mapped, report = map_official_state_dict(state, model, args.source)
    if not report.ok:
        print(
            f"{parser.prog}: error: {args.src} does not match the {args.config} config: {report.summary()}",
            file=sys.stderr,
        )
        return 1
    model.load_state_dict(mapped, strict=False)
    model.eval()
    print(report.summary())
    args.dst.parent.mkdir(parents=True, exist_ok=True)
    save_weights(model, args.dst, metadata={"converted_from": args.src.name, "source": report.source})
    print(f"wrote {args.dst} ({sum(t.numel() for t in model.state_dict().values()):,} values, config {args.config})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
