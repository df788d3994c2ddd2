"""``python -m datagen.export FORMAT SHARDS_DIR OUT_DIR [options]`` (formats: datagen.export.EXPORTERS)."""

from __future__ import annotations

import argparse
import sys

from . import EXPORTERS


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m datagen.export", description=__doc__)
    sub = p.add_subparsers(dest="format", required=True, metavar="FORMAT")
    for name, module in EXPORTERS.items():
        sp = sub.add_parser(name, help=module.__doc__.split("\n", 1)[0])
        module.add_arguments(sp)
        sp.set_defaults(subparser=sp)
    return p


def main(argv: list[str] | None = None) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    return EXPORTERS[args.format].run(args, args.subparser)


if __name__ == "__main__":
    sys.exit(main())
