"""TAPVid-3D export: one ``.npz`` per clip of a converted dataset with tracks, in tapnet's layout.

``python -m datagen.export tapvid3d SHARDS_DIR OUT_DIR [--incomplete-tracks drop|nan] [--overwrite]``

The layout is the one ``datagen/converters/tapvid3d.py`` documents from google-deepmind/tapnet
(``tapnet/tapvid3d/evaluation/evaluate_model.py`` reads the five common keys; the DriveTrack files add
``extrinsics_w2c``). Per clip of T frames and N tracks:

=====================  =====================================================================================
``images_jpeg_bytes``  (T,) ``S<n>`` JPEG bytes: the shard's ``rgb.jpg`` members as they are (``rgb.png``
                       datasets are encoded at quality 95, 4:4:4)
``queries_xyt``        (N, 3) float64 (x, y, t): each track's pixel at its first visible frame
``tracks_XYZ``         (T, N, 3) float64 metres (the shards' units) in EACH frame's camera, OpenCV axes
``visibility``         (T, N) bool, the shards' ``visible``
``fx_fy_cx_cy``        (4,) float64, the clip's K (one per clip, else the clip fails), OpenCV pixel centres
``extrinsics_w2c``     (T, 4, 4) float64 world-to-camera (inverse of the shards' cam2world)
=====================  =====================================================================================

TAPVid-3D trajectories are complete: a position in every frame. Tracks come from ``tracks.npz`` (rows
visible in at least one frame of the clip, so each has a query); a row whose 3D position is unknown
(``valid`` False) in some frame is, by ``--incomplete-tracks``: ``drop`` (default) left out, or ``nan``
kept with NaN there (tapnet's metrics then see NaN; our converter reads it with ``--nonfinite-tracks drop``).
Nothing else is dropped: a clip with no track left is listed as skipped with the reason. The layout has
no 2D tracks: a reader's pixels are the projection of ``tracks_XYZ`` through ``fx_fy_cx_cy``, equal to the
shards' ``uv`` as far as the source's uv and xyz agree (exactly for the synthetic data; PointOdyssey's
float16 annotations disagree by up to ~0.03 px); ``queries_xyt`` carries the shards' own uv.

Read back with our converter (the round trip the tests run): ``python -m datagen.convert --dataset tapvid3d
--root OUT_DIR --subset drivetrack --clip-length T --track-cap 0 --max-side 0`` (``drivetrack``: the subset
whose files carry ``extrinsics_w2c`` and integer pixel centres, as written here). ``OUT_DIR/export.json``
lists the files with the clip key each came from, the policy and the counts.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from .. import geometry
from ..format import Clip, iter_clips
from ..format.codecs import encode_jpg
from ..format.index import read_index, write_json_atomic

POLICIES = ("drop", "nan")


class ExportError(ValueError):
    """A clip cannot be written in the TAPVid-3D layout (names the clip and the reason)."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("shards_dir", type=Path, help="converted dataset folder (index.json, shards/)")
    p.add_argument("out_dir", type=Path, help="folder for the .npz files (created)")
    p.add_argument(
        "--incomplete-tracks",
        choices=POLICIES,
        default="drop",
        help="tracks whose 3D position is unknown in some frame: drop them, or write NaN there",
    )
    p.add_argument("--overwrite", action="store_true", help="replace .npz files already in OUT_DIR")


def file_name(clip: Clip) -> str:
    return f"{clip.dataset}-{clip.scene}-c{clip.clip_id:05d}.npz"


def clip_arrays(clip: Clip, incomplete: str = "drop") -> tuple[dict[str, np.ndarray], dict]:
    """The TAPVid-3D arrays of one clip and its counts ({tracks, dropped_incomplete, nan_entries})."""
    if incomplete not in POLICIES:
        raise ValueError(f"incomplete-tracks policy {incomplete!r} not in {POLICIES}")
    at = f"{clip.shard}: {clip.dataset}/{clip.scene}/c{clip.clip_id:05d}"
    metas = [clip.meta(i) for i in range(len(clip))]
    K = metas[0]["K"]
    if any(not np.array_equal(m["K"], K) for m in metas):
        raise ExportError(f"{at}: K changes within the clip; a TAPVid-3D file has one fx_fy_cx_cy")
    if K[0, 1] != 0:
        raise ExportError(f"{at}: K has skew {K[0, 1]}; fx_fy_cx_cy cannot hold it")
    tr = [clip.frame(i, ("tracks",))["tracks"] for i in range(len(clip))]
    xyz = np.stack([t["xyz"] for t in tr]).astype(np.float64)
    uv = np.stack([t["uv"] for t in tr]).astype(np.float64)
    visible = np.stack([t["visible"] for t in tr])
    valid = np.stack([t["valid"] for t in tr])
    rows = visible.any(0)
    complete = valid.all(0)
    dropped = int((rows & ~complete).sum()) if incomplete == "drop" else 0
    if incomplete == "drop":
        rows &= complete
    rows = np.nonzero(rows)[0]
    cam_from_world = np.stack([geometry.invert_rigid(m["cam2world"]) for m in metas])
    X = np.stack([geometry.transform_points(cam_from_world[t], xyz[t, rows]) for t in range(len(clip))])
    X[~valid[:, rows]] = np.nan
    vis = visible[:, rows]
    first = np.argmax(vis, axis=0)
    n = np.arange(len(rows))
    queries = np.stack([uv[first, rows, 0], uv[first, rows, 1], first.astype(np.float64)], axis=1)
    jpegs = []
    for i in range(len(clip)):
        raw = clip.raw[i]
        jpegs.append(bytes(raw["rgb.jpg"]) if "rgb.jpg" in raw else encode_jpg(clip.frame(i, ("rgb",))["rgb"]))
    arrays = {
        "images_jpeg_bytes": np.array(jpegs, dtype=f"S{max(len(b) for b in jpegs)}"),
        "queries_xyt": queries.astype(np.float64),
        "tracks_XYZ": X,
        "visibility": vis,
        "fx_fy_cx_cy": np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2]], np.float64),
        "extrinsics_w2c": cam_from_world,
    }
    assert np.all(vis[first, n])
    return arrays, {"tracks": len(rows), "dropped_incomplete": dropped, "nan_entries": int(np.isnan(X[..., 0]).sum())}


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    src, out = args.shards_dir, args.out_dir
    if not (src / "index.json").is_file():
        parser.error(f"{src}: no index.json (not a converted dataset folder)")
    try:
        info = read_index(src)
    except ValueError as e:
        parser.error(str(e))
    if "tracks.npz" not in info["fields"]:
        parser.error(
            f"{src}: dataset {info['dataset']!r} has no tracks.npz (fields {info['fields']}): nothing to export"
        )
    if info["coverage"]["pose"]["kind"] == "absent":
        parser.error(f"{src}: dataset {info['dataset']!r} has no camera poses (extrinsics_w2c cannot be written)")
    if out.exists() and not out.is_dir():
        parser.error(f"{out}: exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    files, skipped = [], []
    for s in info["shards"]:
        for clip in iter_clips(src / s["path"]):
            key = f"{clip.dataset}/{clip.scene}/c{clip.clip_id:05d}"
            arrays, counts = clip_arrays(clip, args.incomplete_tracks)
            if counts["tracks"] == 0:
                skipped.append(
                    {
                        "clip": key,
                        "reason": "no track visible in a frame of the clip"
                        + (" and valid in all" if args.incomplete_tracks == "drop" else ""),
                        **counts,
                    }
                )
                continue
            path = out / file_name(clip)
            if path.exists() and not args.overwrite:
                parser.error(f"{path}: exists (pass --overwrite to replace it)")
            tmp = path.with_name(path.name + ".tmp.npz")
            np.savez(tmp, **arrays)
            tmp.replace(path)
            files.append({"file": path.name, "clip": key, "frames": len(clip), **counts})
    write_json_atomic(
        out / "export.json",
        {
            "format": "tapvid3d",
            "source": str(src),
            "dataset": info["dataset"],
            "metric": info["coverage"]["tracks"]["metric"],
            "incomplete_tracks": args.incomplete_tracks,
            "pixel_centres": "integer (OpenCV)",
            "tracks_XYZ": "each frame's camera, OpenCV axes",
            "files": files,
            "skipped": skipped,
        },
    )
    print(
        f"tapvid3d: {len(files)} files written to {out}, {len(skipped)} clips skipped "
        f"({sum(f['dropped_incomplete'] for f in files)} incomplete tracks dropped)"
    )
    return 0
