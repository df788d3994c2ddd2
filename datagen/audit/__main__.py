"""``python -m datagen.audit DIR [--out audit.json] [--report audit.md] [--workers N] [--part i/n]``.

Writes audit.json (default ``DIR/audit.json``; ``DIR/audit-part{i}of{n}.json`` with ``--part``; ``--merge``
combines a finished set of parts into ``DIR/audit.json``) and, with ``--report``, audit.md with a PNG
plot per flagged scene beside it. Prints one summary line per check. DIR (and ``--out``) may be
object-store URLs (``s3://bucket/prefix``, ``datagen.format.storage``); ``--report`` is a local path.
Exit status 0 whether or not frames were flagged (flags are findings, not failures); 1 for a shard that
cannot be read or disagrees with index.json; 2 for a DIR that is not a converted dataset or bad options
(one line on stderr).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from ..cli import parse_part
from ..format import FormatError, storage
from ..format.index import write_json_atomic

PART_RE = re.compile(r"audit-part\d+of\d+\.json")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m datagen.audit", description=__doc__.split("\n\n")[0])
    p.add_argument("dir", help="converted dataset folder or object-store URL (holding index.json)")
    p.add_argument("--out", default=None, help="audit.json path or URL (default DIR/audit.json)")
    p.add_argument("--report", type=Path, default=None, help="also write this audit.md (PNG plots beside it)")
    p.add_argument(
        "--max-plots",
        type=int,
        default=None,
        help="--report: plot only the N scenes with the most flagged frames, one summary row for each other "
        "(default: every flagged scene; a plot takes ~0.17 s)",
    )
    p.add_argument("--workers", type=int, default=1, help="parallel processes (one scene each)")
    p.add_argument("--part", type=parse_part, default=(0, 1), help="audit only scenes i, i+n, ... (sorted by name)")
    p.add_argument(
        "--merge", action="store_true", help="merge DIR/audit-part*of*.json (a finished --part run) into --out"
    )
    args = p.parse_args(argv)
    if args.workers < 1:
        p.error("--workers must be >= 1")
    if args.max_plots is not None and args.max_plots < 0:
        p.error("--max-plots must be >= 0")
    remote = storage.uses_fsspec(args.dir)
    if not remote and not Path(args.dir).is_dir():
        p.exit(2, f"{p.prog}: error: {args.dir}: no such directory\n")
    if not storage.is_file(storage.join(args.dir, "index.json")):
        p.exit(2, f"{p.prog}: error: {args.dir}: no index.json (is this a converted dataset folder?)\n")
    if args.merge:
        from .driver import merge_parts

        files = [storage.join(args.dir, f) for f in storage.list_names(args.dir) if PART_RE.fullmatch(f)]
        try:
            doc = merge_parts([json.loads(storage.read_text(f)) for f in files])
        except ValueError as e:
            p.exit(2, f"{p.prog}: error: {args.dir}: {e}\n")
        out = args.out or storage.join(args.dir, "audit.json")
        write_json_atomic(out, doc)
        print(
            f"{args.dir}: merged {len(files)} parts: {doc['scenes']} scenes, {doc['flagged_frames']} frames flagged -> {out}"
        )
        return 0
    from .driver import audit_dataset

    try:
        doc, results = audit_dataset(args.dir, args.workers, args.part)
    except (FormatError, storage.StorageError) as e:  # a shard that cannot be read, or disagrees with index.json
        print(f"{p.prog}: error: {e}", file=sys.stderr)
        return 1
    i, n = args.part
    out = args.out or storage.join(args.dir, "audit.json" if n == 1 else f"audit-part{i}of{n}.json")
    write_json_atomic(out, json.loads(json.dumps(doc)))
    if args.report is not None:
        from .report import write_report

        write_report(doc, results, args.report, args.max_plots)
    print(
        f"{args.dir}: {doc['scenes']} scenes, {doc['frames_checked']} frames checked; "
        f"{doc['flagged_frames']} frames flagged ({len(doc['flags'])} flags) -> {out}"
    )
    for c, s in doc["per_check"].items():
        if s["frames"]:
            print(
                f"  {c:17s} frames {s['frames']:6d}  flagged {s['flagged']:4d}  median {s['median']:.3g}  max {s['max']:.3g}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
