"""A 4D viewer: one clip of a shard as a rerun recording.

    python -m datagen.view PATH [--clip N] [--out clip.rrd | --spawn] [--max-points N] [--max-arrows N] [--trail N]

PATH is a shard ``.tar`` or a converted dataset folder (then the first shard of its index.json), as for
``datagen.inspect``. ``--out`` writes a ``.rrd`` file (open it with ``rerun clip.rrd``); ``--spawn`` starts
the rerun viewer and streams to it; neither: ``OUT = clip<N>.rrd`` in the working directory. Needs the
optional extra ``viz`` (``pip install -e .[viz]``: rerun-sdk).

What is logged (entity paths; timeline ``frame`` = frame index within the clip, plus ``time`` in seconds
when the clip has timestamps). The world is the format's world frame, OpenCV axes declared with
``ViewCoordinates.RDF`` (x right, y down, z forward), so coordinates read back equal the data:

* ``world/camera``: the camera pose of the frame (``Transform3D`` from cam2world, translation in metres
  or the source's units); ``world/camera/image``: its pinhole (``K`` in pixels, OpenCV pixel centres)
  with the frame's ``rgb`` image, ``depth`` (``DepthImage``, planar z-depth, ``meter=1``) and ``mask``
  (``SegmentationImage``: 1 valid static, 2 valid dynamic, 3 sky/far, 4 image invalid, 0 nothing; labels
  in an ``AnnotationContext``), so the viewer draws the frustum with its image.
* ``world/points``: the frame's pixels with valid geometry unprojected to the world
  (:func:`datagen.geometry.unproject_depth_z`), coloured by rgb; a seeded uniform subset of at most
  ``--max-points`` per frame.
* ``world/scene_flow``: ``Arrows3D`` from X(t) to X(t+1) (allocentric scene flow of frame t to the next
  frame, :meth:`Clip.scene_flow`), every k-th pixel with non-zero flow so that at most ``--max-arrows``
  remain (:func:`datagen.inspect.cloud.flow_vectors`); not logged at the clip's last frame.
* ``world/tracks``: the visible track points at the frame (world xyz), one hashed colour per track row
  (:func:`datagen.inspect.colors.id_color`, the contact sheet's colours), class id = track row;
  ``world/tracks/trails``: for each of them a line through its valid positions over the last
  ``--trail`` frames.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from . import geometry
from .format import storage
from .format.reader import Clip, FormatError
from .format.spec import MASK_DYNAMIC, MASK_IMAGE_INVALID, MASK_SKY, MASK_VALID
from .inspect import cloud
from .inspect.cli import InspectError, load_clip, resolve_shard
from .inspect.colors import id_color

PROG = "python -m datagen.view"
#: The ``mask`` segmentation classes: (id, label, RGB).
MASK_CLASSES = (
    (0, "no geometry", (0, 0, 0)),
    (1, "valid static", (60, 170, 60)),
    (2, "valid dynamic", (235, 60, 40)),
    (3, "sky / far", (90, 160, 235)),
    (4, "image invalid", (210, 0, 210)),
)


def import_rerun():
    """The ``rerun`` module, or ImportError with the install hint (the optional extra ``viz``)."""
    try:
        import rerun as rr
    except ImportError:
        raise ImportError("the 4D viewer needs rerun-sdk: pip install -e .[viz]") from None
    return rr


def mask_classes(mask: np.ndarray) -> np.ndarray:
    """mask.png bit field (H, W) uint8 -> the class ids of :data:`MASK_CLASSES` (H, W) uint8."""
    out = np.zeros(mask.shape, np.uint8)
    valid = (mask & MASK_VALID) > 0
    out[valid] = 1
    out[valid & ((mask & MASK_DYNAMIC) > 0)] = 2
    out[(mask & MASK_SKY) > 0] = 3
    out[(mask & MASK_IMAGE_INVALID) > 0] = 4
    return out


def _set_time(rec, frame: int, timestamp) -> None:
    rec.set_time("frame", sequence=frame)
    if timestamp is not None:
        rec.set_time("time", duration=float(timestamp))


def log_camera(rec, path: str, rgb: np.ndarray, K_pix: np.ndarray, world_from_cam: np.ndarray) -> None:
    """A camera at ``path`` (pose from cam2world, OpenCV axes) with its pinhole and image at ``path/image``."""
    rr = import_rerun()
    rec.log(path, rr.Transform3D(translation=world_from_cam[:3, 3], mat3x3=world_from_cam[:3, :3]))
    H, W = rgb.shape[:2]
    rec.log(
        f"{path}/image",
        rr.Pinhole(
            image_from_camera=K_pix, width=W, height=H, camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=0.3
        ),
    )
    rec.log(f"{path}/image", rr.Image(rgb))


def log_clip(rec, clip: Clip, max_points: int = 50_000, max_arrows: int = 2_000, trail: int = 8, seed: int = 0) -> dict:
    """Log ``clip`` into the recording stream ``rec`` (module doc); returns counts of what was logged."""
    rr = import_rerun()
    rec.log("world", rr.ViewCoordinates.RDF, static=True)
    rec.log(
        "world/camera/image/mask",
        rr.AnnotationContext([(i, name, color) for i, name, color in MASK_CLASSES]),
        static=True,
    )
    n = len(clip)
    has_depth, has_tracks = clip.has("depth"), clip.has("tracks")
    fields = ["rgb", "mask"] + ["depth"] * has_depth + ["tracks"] * has_tracks
    rng = np.random.default_rng(seed)
    history: list[dict] = []
    counts = {"frames": n, "points": 0, "arrows": 0, "tracks": 0}
    for i in range(n):
        d = clip.frame(i, fields)
        m = d["meta"]
        _set_time(rec, i, m.get("timestamp"))
        log_camera(rec, "world/camera", d["rgb"], m["K"], m["cam2world"])
        rec.log("world/camera/image/mask", rr.SegmentationImage(mask_classes(d["mask"])))
        if has_depth:
            rec.log("world/camera/image/depth", rr.DepthImage(d["depth"], meter=1.0))
            valid = ((d["mask"] & MASK_VALID) > 0) & (d["depth"] > 0)
            sel = np.flatnonzero(valid)
            if sel.size > max_points:
                sel = np.sort(rng.choice(sel, size=max_points, replace=False))
            X = geometry.unproject_depth_z(d["depth"], m["K"], m["cam2world"]).reshape(-1, 3)[sel]
            rec.log("world/points", rr.Points3D(X, colors=d["rgb"].reshape(-1, 3)[sel], radii=rr.Radius.ui_points(2.0)))
            counts["points"] += int(sel.size)
        if i + 1 < n and m["coverage"].get("scene_flow").kind != "absent":
            starts, ends, _ = cloud.flow_vectors(clip, i, i + 1, max_arrows)
            rec.log("world/scene_flow", rr.Arrows3D(origins=starts, vectors=ends - starts, colors=(255, 40, 40)))
            counts["arrows"] += len(starts)
        elif i + 1 == n:
            rec.log("world/scene_flow", rr.Clear(recursive=False))
        if has_tracks:
            t = d["tracks"]
            history = (history + [t])[-max(1, trail) :]
            rows = np.flatnonzero(t["visible"] & t["valid"])
            rec.log(
                "world/tracks",
                rr.Points3D(t["xyz"][rows], colors=id_color(rows), class_ids=rows, radii=rr.Radius.ui_points(5.0)),
            )
            strips = []
            for r in rows:
                pts = [h["xyz"][r] for h in history if h["valid"][r]]
                strips.append(np.asarray(pts, np.float32).reshape(-1, 3))
            rec.log(
                "world/tracks/trails", rr.LineStrips3D(strips, colors=id_color(rows), radii=rr.Radius.ui_points(1.5))
            )
            counts["tracks"] = max(counts["tracks"], int(rows.size))
    return counts


def open_recording(app_id: str, out: Path | None, spawn: bool):
    """A recording stream saving to ``out`` (.rrd) or streaming to a spawned viewer."""
    rr = import_rerun()
    rec = rr.RecordingStream(app_id)
    if spawn:
        rec.spawn()
    else:
        out.parent.mkdir(parents=True, exist_ok=True)
        rec.save(str(out))
    return rec


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description="One clip of a shard as a rerun recording (4D viewer).")
    p.add_argument("path", type=Path, help="a shard .tar, or a converted dataset folder (its index.json's first shard)")
    p.add_argument("--clip", type=int, default=0, help="N-th clip of the shard (default 0)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--out", type=Path, default=None, help="the .rrd file to write (default clip<N>.rrd)")
    g.add_argument("--spawn", action="store_true", help="start the rerun viewer and stream to it instead")
    p.add_argument("--max-points", type=int, default=50_000, help="points per frame (default 50000)")
    p.add_argument("--max-arrows", type=int, default=2_000, help="scene-flow arrows per frame (default 2000)")
    p.add_argument("--trail", type=int, default=8, help="frames of track trail (default 8)")
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point: 0 ok; bad input (path, clip, options, missing rerun-sdk): one line on stderr, status 2."""
    p = build_parser()
    args = p.parse_args(argv)
    if args.max_points < 1 or args.max_arrows < 1 or args.trail < 1:
        p.error("--max-points, --max-arrows and --trail must be >= 1")
    if args.out is not None and args.out.suffix != ".rrd":
        p.error(f"--out {args.out}: a rerun recording ends in .rrd")
    try:
        import_rerun()
        shard = resolve_shard(args.path)
        clip, count = load_clip(shard, args.clip)
        out = None if args.spawn else (args.out or Path(f"clip{args.clip}.rrd"))
        rec = open_recording("any4d_view", out, args.spawn)
        counts = log_clip(rec, clip, args.max_points, args.max_arrows, args.trail)
        rec.disconnect()  # flushes and finishes the .rrd (its footer)
    except (ImportError, InspectError) as e:
        p.exit(2, f"{p.prog}: error: {e}\n")
    except FormatError as e:
        p.exit(2, f"{p.prog}: error: format error: {e}\n")
    where = "the spawned viewer" if args.spawn else str(out)
    print(
        f"wrote {where}: {clip.dataset}/{clip.scene} clip {clip.clip_id} (#{args.clip} of {count} in {storage.name_of(shard)}): "
        f"{counts['frames']} frames, {counts['points']} points, {counts['arrows']} scene-flow arrows, "
        f"up to {counts['tracks']} tracks per frame"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
