"""Command line of ``python -m datagen.inspect`` (see the package doc)."""

from __future__ import annotations

import argparse
import tarfile
from pathlib import Path

import cv2

from ..format import storage
from ..format.index import read_index
from ..format.reader import Clip, FormatError, iter_clips
from . import cloud, video
from .sheet import render_sheet


class InspectError(Exception):
    """A user-facing failure: the message names the offending path."""


def resolve_shard(path: str | Path) -> str:
    """A shard ``.tar`` as given, or the first shard listed in a dataset folder's index.json; either may be
    an object-store URL (``s3://...``: a shard object or a dataset prefix), read through ``storage``."""
    p = str(path)
    if storage.is_file(p):
        return p
    if not storage.exists(p):
        raise InspectError(f"{p}: no such file or directory")
    index = storage.join(p, "index.json")
    try:
        shards = read_index(p).get("shards") or []
    except (FileNotFoundError, ValueError) as e:
        raise InspectError(str(e)) from None
    if not shards:
        raise InspectError(f"{index}: lists no shards")
    shard = storage.join(p, shards[0]["path"])
    if not storage.is_file(shard):
        raise InspectError(f"{shard}: first shard of {index} does not exist")
    return shard


def load_clip(shard: str | Path, n: int) -> tuple[Clip, int]:
    """(the n-th clip of the shard, number of clips seen); InspectError if absent or unreadable."""
    if n < 0:
        raise InspectError(f"{shard}: clip index {n} must be >= 0")
    found, count = None, 0
    try:
        for clip in iter_clips(shard):
            if count == n:
                found = clip
            count += 1
    except tarfile.TarError as e:
        raise InspectError(f"{shard}: not a readable tar shard ({e})") from None
    except FormatError as e:
        raise InspectError(f"format error: {e}") from None
    if count == 0:
        raise InspectError(f"{shard}: empty shard (no clips)")
    if found is None:
        raise InspectError(f"{shard}: clip index {n} out of range (the shard has {count} clip{'s' * (count != 1)})")
    return found, count


def _frame_index(i: int, n: int, what: str, where: str) -> int:
    if not -n <= i < n:
        raise InspectError(f"{where}: --pair {what} frame {i} out of range (the clip has {n} frames)")
    return i % n


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m datagen.inspect",
        description="Contact sheet (PNG) and optional point cloud (GLB) of one clip of a shard.",
    )
    p.add_argument(
        "path",
        help="a shard .tar, or a converted dataset folder (its index.json's first shard); either may be an "
        "object-store URL (s3://...)",
    )
    p.add_argument("--out", type=Path, default=None, help="contact sheet PNG to write")
    p.add_argument(
        "--glb", type=Path, default=None, help="write the clip's coloured point cloud and flow vectors as GLB"
    )
    p.add_argument(
        "--video",
        type=Path,
        default=None,
        help="write the clip's frames with its tracks (fading trails) as an MP4 (needs the extra viz)",
    )
    p.add_argument("--trail", type=int, default=10, help="frames of track trail in the video (default 10)")
    p.add_argument(
        "--fps", type=float, default=10.0, help="video frame rate when the clip has no timestamps (default 10)"
    )
    p.add_argument("--clip", type=int, default=0, help="N-th clip of the shard (default 0)")
    p.add_argument(
        "--pair",
        type=int,
        nargs=2,
        metavar=("S", "T"),
        default=None,
        help="scene-flow source and target frame within the clip (default: 0 and the last frame)",
    )
    p.add_argument("--max-frames", type=int, default=8, help="rows of the sheet (default 8)")
    p.add_argument("--tile-width", type=int, default=256, help="tile width in pixels (default 256)")
    p.add_argument("--max-points", type=int, default=200_000, help="point cap of the GLB (default 200000)")
    p.add_argument("--max-vectors", type=int, default=5000, help="flow-vector cap of the GLB (default 5000)")
    return p


def check_args(p: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Option errors found before any file is read: ``p.error`` (one line, exit status 2)."""
    if args.out is None and args.glb is None and args.video is None:
        p.error("nothing to write: give --out sheet.png, --glb cloud.glb and/or --video tracks.mp4")
    if args.max_frames < 1 or args.tile_width < 8 or args.max_points < 1 or args.max_vectors < 1:
        p.error("--max-frames, --max-points and --max-vectors must be >= 1, --tile-width >= 8")
    if args.trail < 0 or not args.fps > 0:
        p.error("--trail must be >= 0 and --fps > 0")
    if args.video is not None and args.video.suffix.lower() != ".mp4":
        p.error(f"--video {args.video}: the video is written as .mp4")


def run(args: argparse.Namespace) -> int:
    shard = resolve_shard(args.path)
    clip, count = load_clip(shard, args.clip)
    n = len(clip)
    where = f"{shard} clip {args.clip}"
    s, t = args.pair if args.pair is not None else (0, n - 1)
    src, tgt = _frame_index(s, n, "source", where), _frame_index(t, n, "target", where)
    if args.out is not None:
        try:
            sheet, layout = render_sheet(
                clip,
                (src, tgt),
                args.max_frames,
                args.tile_width,
                title=f"(#{args.clip} of {count} in {storage.name_of(shard)})",
            )
        except FormatError as e:
            raise InspectError(f"format error: {e}") from None
        args.out.parent.mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(str(args.out), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR)):
            raise InspectError(f"{args.out}: could not write the PNG")
        h, w = layout.size
        print(
            f"wrote {args.out}: contact sheet {w}x{h} px, {layout.rows} frames x {layout.cols} columns "
            f"({clip.dataset}/{clip.scene} clip {clip.clip_id} of {shard}, flow f{src}->f{tgt})"
        )
    if args.video is not None:
        if not clip.has("tracks"):
            raise InspectError(f"{where}: --video: the dataset has no tracks (fields: {sorted(clip.fields())})")
        try:
            frames = video.track_frames(clip, args.trail)
            fps = video.clip_fps(clip, args.fps)
            video.write_video(args.video, frames, fps)
        except FormatError as e:
            raise InspectError(f"format error: {e}") from None
        except ImportError as e:
            raise InspectError(str(e)) from None
        h, w = frames[0].shape[:2]
        print(
            f"wrote {args.video}: {len(frames)} frames {w}x{h} px at {fps:.3g} fps, tracks with "
            f"{args.trail}-frame trails ({clip.dataset}/{clip.scene} clip {clip.clip_id})"
        )
    if args.glb is not None:
        try:
            xyz, rgba, total = cloud.clip_points(clip, args.max_points)
            starts, ends, cand = cloud.flow_vectors(clip, src, tgt, args.max_vectors)
        except FormatError as e:
            raise InspectError(f"format error: {e}") from None
        except (KeyError, ValueError) as e:
            raise InspectError(f"{where}: scene flow f{src}->f{tgt}: {e}") from None
        try:
            cloud.write_glb(args.glb, xyz, rgba, starts, ends)
        except ValueError as e:
            raise InspectError(f"{args.glb}: not written: {where}: {e}") from None
        print(
            f"wrote {args.glb}: {len(xyz)} points (of {total} valid-depth pixels), "
            f"{len(starts)} scene-flow segments f{src}->f{tgt} (of {cand} pixels with non-zero flow)"
        )
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point: 0 ok; bad input (options, a missing or unreadable path, a clip or frame out of range,
    nothing to export): one line ``python -m datagen.inspect: error: ...`` on stderr and status 2."""
    p = build_parser()
    args = p.parse_args(argv)
    check_args(p, args)
    try:
        return run(args)
    except InspectError as e:
        p.exit(2, f"{p.prog}: error: {e}\n")
