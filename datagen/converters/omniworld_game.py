"""OmniWorld-Game (Zhou et al. 2025, arXiv:2509.12201): game video clips at 1280 x 720 with per-frame depth,
camera poses, forward optical flow and dynamic-object masks. This converter writes rgb, depth (metric with
the scene's metric scale), K, poses, the dynamic mask, and the optical flow as two-frame tracks (each flow
vector lifted to 3D with the depth at both ends), from which the loader derives sparse scene flow.

``--root`` holds extracted scene folders (``scripts/extract_one_game_scene.sh`` untars a scene's rgb, depth,
flow and "others" archives into ``<scene_id>/``) and, optionally, the release's metadata table::

    <root>/<uid>/color/<f:06d>.png                  RGB
                 depth/<f:06d>.png                  16-bit depth (decoding below)
                 flow/<f:06d>/flow_u_16.png         16-bit forward flow, u and v  (and flow_vis.png, not read)
                 flow/<f:06d>/flow_v_16.png
                 gdino_mask/<f:06d>.png             dynamic-object mask (read with --dynamic-mask gdino)
                 camera/split_<i>.json              focals, cx, cy, quats (w, x, y, z), trans
                 split_info.json                    {"split": [[frame ids of split 0], ...], ...}
                 fps.txt                            source frame rate
    <root>/metadata/OmniWorld-Game_metadata.csv     per-scene "UID", "Metric Scale" (--metric-scale csv)

A scene is one split of one scene folder, ``<uid>/split_<i>`` (each split has its own camera file).

Facts and where they come from
------------------------------

Primary: yangzhou24/OmniWorld @5942b87 (the authors' repository), ``scripts/utils.py`` (below "utils.py")
and ``README.md``:

* layout: README.md:96-110 (folders color/, depth/, flow/ with ``flow_u_16.png / flow_v_16.png /
  flow_vis.png``, camera/ ``split_*.json``, subject_masks/, gdino_mask/ "dynamic-object masks (per
  frame)", fps.txt "source video framerate", split_info.json "how frames are grouped into splits");
  frame files ``<f:06d>.png`` in color/ and depth/: ``scripts/visualize_pcd.py:30-31``.
* split_info.json ``["split"][i]`` is split i's list of frame ids (utils.py:36-51).
* camera/split_<i>.json: ``focals`` (fx = fy), ``cx``, ``cy`` (utils.py:58-62, a scalar or one per
  frame); ``quats`` (S, 4) in (w, x, y, z) order (utils.py:67-69, reordered to SciPy's x, y, z, w) and
  ``trans`` (S, 3), composed as ``[R(q) | t]`` = "OpenCV world-to-camera" (utils.py:43-47, 71-75); here
  ``world_from_cam = invert_rigid([R(q) | t])`` with ``geometry.quat_to_rotmat(q, "wxyz")``.
* pixel centre of K: ``get_pixel`` unprojects pixel (u, v) at ``(u + 0.5, v + 0.5)`` (utils.py:100-111,
  used by ``project`` utils.py:8-16), i.e. K's principal point is in pixel-corner (raster) units: OpenCV
  ``c = cx - 0.5`` (``--pixel-center raster``, default; ``opencv`` keeps cx as is).
* depth PNG: ``d = raw / 65535``; ``d < 0.0015`` too close (invalid), ``d > 65500 / 65535`` sky;
  ``depth = d / (far - d (far - near)) / 0.004`` with near 1, far 1000 (utils.py:80-98); planar z (``project``
  scales K^-1 [u, v, 1] by it, utils.py:12). Invalid -> 0, sky -> 0 + the sky bit.

Not settled by the authors' code (no primary source reached; named options, defaults from the strongest
secondary source, third-party training loaders found through the code search, not citable by name here):

* metric scale (``--metric-scale``, default ``csv``): the depth and translations are in the game's units;
  the loaders multiply both by the per-scene ``Metric Scale`` column of the release's metadata csv (file
  name ``metadata/OmniWorld-Game_metadata.csv`` as in the Hugging Face card's directory tree; the column
  names ``UID`` and ``Metric Scale`` from the loaders: unverified). ``csv``: every scene needs its row
  (metric: true); ``none``: source units, ``metric: false``.
* flow decoding (``--flow-range``, default 300): ``flow = raw / 65535 * 2 R - R`` pixels with R = 300 (the
  loaders' ``flow_range=(-300, 300)``); flow of frame f goes to frame f + 1 (``flow/<f>/`` is the pair
  (f, f + 1) in the loaders' window checks) at the full 1280 x 720 resolution. Unverified.
* gdino_mask: a greyscale or colour PNG, nonzero = dynamic (``--dynamic-mask gdino``); the encoding is
  not documented in the sources reached: unverified.
* subject_masks/, text/, droidclib/ and a camera file's ``invalid_frame`` list (read by one loader, its
  meaning, frame ids or positions, is ambiguous) are not read.

Flow as two-frame tracks: on a grid of ``--flow-stride`` pixels of frame f (valid depth only), the point
``X_f`` (depth_f) and its image ``q = p + flow(p)`` in frame f + 1, lifted with depth_{f+1} at q (bilinear
where the four surrounding pixels are one smooth surface, within 5 %, else the nearest pixel's). Dropped (counted): q outside the image, invalid depth at q, and every seed but the nearest one
(smallest z_f) among those landing on one pixel of f + 1 (a forward z-buffer: with forward flow only,
the other seeds are taken as occluded at f + 1). Each kept seed is a track valid and visible at f and
f + 1 only, in the clip holding both frames (a clip with ``--clip-stride`` > 1 holds no such pair).
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cfg import validate

from .. import geometry
from ..clips import clip_tracks, clip_windows, select_tracks, stable_seed
from ..format import ClipSample, Coverage, FrameSample, SceneWriter, mask_bits
from .base import ConversionError, Converter, ConvertOptions
from .common import resize_nearest, resize_rgb, resize_uv, scale_factors, target_size
from .native_io import read_json, read_png, read_png_rgb, read_text

#: utils.py:89-93: near / far thresholds of the normalised depth and the near / far planes.
NEAR_D, SKY_D = 0.0015, 65500.0 / 65535.0
NEAR_PLANE, FAR_PLANE, DEPTH_DIV = 1.0, 1000.0, 0.004
METADATA_CSV = "metadata/OmniWorld-Game_metadata.csv"


@dataclass(frozen=True)
class OmniWorldGameOptions(ConvertOptions):
    pixel_center: str = "raster"
    """Principal point of the camera json: 'raster' (pixel corners, utils.py get_pixel: c = cx - 0.5) or 'opencv'."""
    metric_scale: str = "csv"
    """'csv': depth and translations times the scene's 'Metric Scale' in --metadata-csv (metric); 'none': source units."""
    metadata_csv: str = METADATA_CSV
    """The release's metadata table, relative to --root (columns 'UID', 'Metric Scale')."""
    flow_range: float = 300.0
    """Flow PNG decoding: flow = raw / 65535 * 2R - R pixels (unverified default R = 300)."""
    flow_stride: int = 8
    """Grid step (native pixels) of the flow seeds turned into two-frame tracks; 0 = flow not read."""
    dynamic_mask: str = "gdino"
    """'gdino': every frame's gdino_mask/<f>.png sets the dynamic bit (nonzero = dynamic); 'none': no dynamic mask."""

    def __post_init__(self):
        super().__post_init__()
        validate.choice(self.pixel_center, "options.pixel_center", ("raster", "opencv"))
        validate.choice(self.metric_scale, "options.metric_scale", ("csv", "none"))
        validate.choice(self.dynamic_mask, "options.dynamic_mask", ("gdino", "none"))
        validate.number(self.flow_range, "options.flow_range", 0.0, lo_open=True)
        validate.integer(self.flow_stride, "options.flow_stride", 0)


def decode_depth(raw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(depth (H, W) float64 in source units, valid, sky) of a uint16 OmniWorld depth PNG (utils.py:80-98)."""
    d = raw.astype(np.float64) / 65535.0
    sky = d > SKY_D
    valid = ~(d < NEAR_D) & ~sky
    depth = d / (FAR_PLANE - d * (FAR_PLANE - NEAR_PLANE)) / DEPTH_DIV
    return np.where(valid, depth, 0.0), valid, sky


def decode_flow(raw_u: np.ndarray, raw_v: np.ndarray, flow_range: float) -> np.ndarray:
    """(H, W, 2) float64 flow (u, v) pixels of the two uint16 flow PNGs: raw / 65535 * 2R - R."""
    return np.stack([raw_u, raw_v], -1).astype(np.float64) / 65535.0 * (2 * flow_range) - flow_range


def read_metric_scales(path: Path) -> dict[str, float]:
    """{UID: Metric Scale} of the release's metadata csv."""
    text = read_text(path, "metadata csv")
    rows = list(csv.DictReader(io.StringIO(text)))
    if not rows or "UID" not in rows[0] or "Metric Scale" not in rows[0]:
        have = sorted(rows[0]) if rows else []
        raise ConversionError(path, f"metadata csv: expected columns 'UID' and 'Metric Scale', got {have}")
    out = {}
    for r in rows:
        try:
            out[r["UID"]] = float(r["Metric Scale"])
        except (TypeError, ValueError) as e:
            raise ConversionError(path, f"metadata csv: Metric Scale {r['Metric Scale']!r} of {r['UID']} ({e})") from e
    return out


def read_fps(path: Path) -> float:
    """The frame rate in fps.txt: a number, or one ``FPS: <number>`` line."""
    text = read_text(path, "fps.txt").strip()
    for cand in [text] + [ln.split(":", 1)[1] for ln in text.splitlines() if ln.strip().lower().startswith("fps")]:
        try:
            v = float(cand)
        except ValueError:
            continue
        if np.isfinite(v) and v > 0:
            return v
    raise ConversionError(path, f"fps.txt: no positive frame rate in {text[:40]!r}")


def read_cameras(path: Path, n: int, pixel_center: str) -> tuple[np.ndarray, np.ndarray]:
    """(K (n, 3, 3) OpenCV, world_from_cam (n, 4, 4) in source units) of camera/split_<i>.json."""
    cam = read_json(path, "camera json")
    if not isinstance(cam, dict) or any(k not in cam for k in ("focals", "cx", "cy", "quats", "trans")):
        got = sorted(cam) if isinstance(cam, dict) else type(cam).__name__
        raise ConversionError(path, f"camera json: expected keys focals, cx, cy, quats, trans, got {got}")
    try:
        f, cx, cy = (np.broadcast_to(np.asarray(cam[k], np.float64), (n,)) for k in ("focals", "cx", "cy"))
        q, t = np.asarray(cam["quats"], np.float64), np.asarray(cam["trans"], np.float64)
    except (TypeError, ValueError) as e:
        raise ConversionError(path, f"camera json: focals / cx / cy not a number or one per frame of {n} ({e})") from e
    if q.shape != (n, 4) or t.shape != (n, 3):
        raise ConversionError(path, f"camera json: quats {q.shape}, trans {t.shape}, expected ({n}, 4), ({n}, 3)")
    if not all(np.all(np.isfinite(a)) for a in (f, cx, cy, q, t)) or np.any(f <= 0):
        raise ConversionError(path, "camera json: non-finite values or focals <= 0")
    norm = np.linalg.norm(q, axis=1)
    if np.any(np.abs(norm - 1) > 1e-3):
        raise ConversionError(path, f"camera json: quats are not unit (norms {norm.min():.4g}..{norm.max():.4g})")
    shift = 0.5 if pixel_center == "raster" else 0.0
    K = np.stack([geometry.make_K(f[i], f[i], cx[i] - shift, cy[i] - shift) for i in range(n)])
    cam_from_world = np.tile(np.eye(4), (n, 1, 1))
    cam_from_world[:, :3, :3] = geometry.quat_to_rotmat(q / norm[:, None], "wxyz")
    cam_from_world[:, :3, 3] = t
    return K, np.stack([geometry.invert_rigid(m) for m in cam_from_world])


def smooth_depth_at(depth: np.ndarray, q: np.ndarray, nearest: np.ndarray, rel: float = 0.05) -> np.ndarray:
    """Depth (M,) at sub-pixel points q (M, 2) (u, v): bilinear between the 4 surrounding pixel centres where
    all four are valid and within ``rel`` of each other (one smooth surface), else ``nearest`` (M,) as given."""
    H, W = depth.shape
    u0, v0 = np.floor(q[:, 0]).astype(np.int64), np.floor(q[:, 1]).astype(np.int64)
    inner = (u0 >= 0) & (v0 >= 0) & (u0 + 1 < W) & (v0 + 1 < H)
    u0c, v0c = np.clip(u0, 0, W - 2), np.clip(v0, 0, H - 2)
    c = np.stack([depth[v0c, u0c], depth[v0c, u0c + 1], depth[v0c + 1, u0c], depth[v0c + 1, u0c + 1]], -1)
    smooth = inner & np.all(c > 0, -1) & (c.max(-1) <= (1 + rel) * c.min(-1))
    a, b = q[:, 0] - u0c, q[:, 1] - v0c
    bil = (1 - a) * (1 - b) * c[:, 0] + a * (1 - b) * c[:, 1] + (1 - a) * b * c[:, 2] + a * b * c[:, 3]
    return np.where(smooth, bil, nearest)


def flow_pair_tracks(
    depth_a: np.ndarray,
    depth_b: np.ndarray,
    flow: np.ndarray,
    K_a: np.ndarray,
    K_b: np.ndarray,
    world_from_a: np.ndarray,
    world_from_b: np.ndarray,
    stride: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
    """Two-frame tracks of the forward flow a -> b (module docstring): (xyz (2, N, 3) world, uv (2, N, 2) native
    pixels, keep: mask over the grid seeds with valid depth at a (row-major), counts of the dropped seeds)."""
    H, W = depth_a.shape
    rows, cols = np.meshgrid(np.arange(0, H, stride), np.arange(0, W, stride), indexing="ij")
    rows, cols = rows.ravel(), cols.ravel()
    za = depth_a[rows, cols]
    seeded = za > 0
    rows, cols, za = rows[seeded], cols[seeded], za[seeded]
    q = np.stack([cols, rows], -1) + flow[rows, cols]
    qc, qr = np.round(q[:, 0]).astype(np.int64), np.round(q[:, 1]).astype(np.int64)
    inside = (qc >= 0) & (qc < W) & (qr >= 0) & (qr < H) & np.all(np.isfinite(q), -1)
    zb = np.zeros(len(q))
    zb[inside] = depth_b[qr[inside], qc[inside]]
    ok = inside & (zb > 0)
    zb[ok] = smooth_depth_at(depth_b, q[ok], zb[ok])
    # forward z-buffer: of the seeds landing on one pixel of b, the nearest one (at a) is the one seen there
    idx = np.nonzero(ok)[0]
    pix = qr[idx] * W + qc[idx]
    order = np.lexsort((za[idx], pix))
    first = np.ones(len(order), bool)
    first[1:] = pix[order][1:] != pix[order][:-1]
    keep = np.zeros(len(q), bool)
    keep[idx[order[first]]] = True
    counts = {
        "seeds": int(seeded.sum()),
        "outside_image": int((~inside).sum()),
        "invalid_depth_at_target": int((inside & ~(zb > 0)).sum()),
        "occluded_at_target": int(ok.sum() - keep.sum()),
    }
    uv_a = np.stack([cols, rows], -1).astype(np.float64)[keep]
    uv_b = q[keep]
    pa = np.concatenate([uv_a, np.ones((len(uv_a), 1))], -1) @ np.linalg.inv(K_a).T * za[keep, None]
    pb = np.concatenate([uv_b, np.ones((len(uv_b), 1))], -1) @ np.linalg.inv(K_b).T * zb[keep, None]
    xyz = np.stack([geometry.transform_points(world_from_a, pa), geometry.transform_points(world_from_b, pb)])
    return xyz, np.stack([uv_a, uv_b]), keep, counts


class OmniWorldGameConverter(Converter):
    name = "omniworld_game"
    Options = OmniWorldGameOptions

    def scenes(self) -> list[str]:
        if self.options.split:
            self.split_spec(self.options.split)
        out = []
        for d in sorted(p for p in self.root.iterdir() if p.is_dir() and (p / "split_info.json").is_file()):
            info = read_json(d / "split_info.json", "split_info.json")
            splits = info.get("split") if isinstance(info, dict) else None
            if not isinstance(splits, list):
                raise ValueError(f"{d / 'split_info.json'}: expected an object with a 'split' list of frame-id lists")
            out += [f"{d.name}/split_{i}" for i in range(len(splits))]
        if not out:
            raise ValueError(
                f"no OmniWorld-Game scenes under {self.root} (expected <root>/<uid>/split_info.json with "
                "color/, depth/, camera/split_<i>.json)"
            )
        return out

    def coverage(self) -> Coverage:
        o = self.options
        flow = "sparse" if o.flow_stride else "absent"
        return Coverage.of(
            metric=o.metric_scale == "csv",
            rgb="dense",
            depth="dense",
            intrinsics="dense",
            pose="dense",
            scene_flow=flow,
            tracks=flow,
            dynamic_mask="dense" if o.dynamic_mask == "gdino" else "absent",
        )

    def extra_meta(self) -> dict:
        o = self.options
        return {
            "depth_units": "m" if o.metric_scale == "csv" else "game units (no metric scale applied)",
            "source_version": "OmniWorld-Game (Hugging Face InternRobotics/OmniWorld)",
            "pixel_center": o.pixel_center,
        }

    def _metric_scale(self, uid: str) -> float:
        if self.options.metric_scale == "none":
            return 1.0
        if not hasattr(self, "_scales"):
            self._scales = read_metric_scales(self.root / self.options.metadata_csv)
        if uid not in self._scales:
            raise ConversionError(self.root / self.options.metadata_csv, f"no row for scene UID {uid!r}")
        s = self._scales[uid]
        if not (np.isfinite(s) and s > 0):
            raise ConversionError(self.root / self.options.metadata_csv, f"Metric Scale of {uid} is {s}, expected > 0")
        return s

    def convert_scene(self, scene: str, writer: SceneWriter) -> dict:
        o = self.options
        uid, split = scene.split("/")
        i = int(split.removeprefix("split_"))
        d = self.root / uid
        ids = read_json(d / "split_info.json", "split_info.json")["split"][i]
        if not isinstance(ids, list) or not ids or not all(isinstance(f, int) and f >= 0 for f in ids):
            raise ConversionError(d / "split_info.json", f"split {i}: expected a non-empty list of frame ids")
        n = len(ids)
        scale = self._metric_scale(uid)
        K_src, world_from_cam = read_cameras(d / "camera" / f"split_{i}.json", n, o.pixel_center)
        world_from_cam[:, :3, 3] *= scale
        fps = read_fps(d / "fps.txt") if (d / "fps.txt").is_file() else None
        rel = lambda p: p.relative_to(self.root).as_posix()

        def native(k: int):
            f = ids[k]
            rgb = read_png_rgb(d / "color" / f"{f:06d}.png", what="color")
            raw = read_png(d / "depth" / f"{f:06d}.png", np.uint16, 1, rgb.shape[:2], "depth")
            z, valid, sky = decode_depth(raw)
            return rgb, z * scale, valid, sky

        W0 = H0 = size = None
        counts = {"seeds": 0, "outside_image": 0, "invalid_depth_at_target": 0, "occluded_at_target": 0}
        missing_flow, n_clips, n_frames = 0, 0, 0
        for clip_id, idx in enumerate(clip_windows(n, o.clip_length, o.clip_stride)):
            nat = [native(k) for k in idx]
            H, W = nat[0][0].shape[:2]
            if W0 is None:
                W0, H0 = W, H
            size = target_size(W, H, o.max_side)
            sx, sy = scale_factors((W, H), size)
            frames = []
            for j, k in enumerate(idx):
                rgb, z, valid, sky = nat[j]
                if rgb.shape[:2] != (H0, W0):
                    raise ConversionError(
                        d / "color" / f"{ids[k]:06d}.png", f"is {rgb.shape[1]}x{rgb.shape[0]}, frame 0 {W0}x{H0}"
                    )
                files = [d / "color" / f"{ids[k]:06d}.png", d / "depth" / f"{ids[k]:06d}.png"]
                dynamic = None
                if o.dynamic_mask == "gdino":
                    p = d / "gdino_mask" / f"{ids[k]:06d}.png"
                    dyn = read_png(p, np.uint8, (1, 3, 4), (H, W), "gdino mask")
                    dynamic = (dyn if dyn.ndim == 2 else dyn[..., :3].max(-1)) > 0
                    files.append(p)
                mask = mask_bits(valid, dynamic=dynamic, sky=sky)
                frames.append(
                    FrameSample(
                        rgb=resize_rgb(rgb, size),
                        K_pix=geometry.resize_K(K_src[k], sx, sy),
                        world_from_cam=world_from_cam[k],
                        frame_index=int(ids[k]),
                        timestamp=None if fps is None else ids[k] / fps,
                        depth_z=resize_nearest(z.astype(np.float32), size),
                        mask=resize_nearest(mask, size),
                        source_files=[rel(p) for p in files],
                    )
                )
            if o.flow_stride:
                L = len(idx)
                parts = []
                for j in range(L - 1):
                    a, b = idx[j], idx[j + 1]
                    if ids[b] != ids[a] + 1:
                        continue
                    fd = d / "flow" / f"{ids[a]:06d}"
                    if not (fd / "flow_u_16.png").is_file() and not (fd / "flow_v_16.png").is_file():
                        missing_flow += 1
                        continue
                    ru = read_png(fd / "flow_u_16.png", np.uint16, 1, (H, W), "flow u")
                    rv = read_png(fd / "flow_v_16.png", np.uint16, 1, (H, W), "flow v")
                    xyz2, uv2, _, c = flow_pair_tracks(
                        nat[j][1] * nat[j][2],
                        nat[j + 1][1] * nat[j + 1][2],
                        decode_flow(ru, rv, o.flow_range),
                        K_src[a],
                        K_src[b],
                        world_from_cam[a],
                        world_from_cam[b],
                        o.flow_stride,
                    )
                    for key in counts:
                        counts[key] += c[key]
                    parts.append((j, xyz2, uv2))
                N = sum(p[1].shape[1] for p in parts)
                xyz = np.zeros((L, N, 3))
                uv = np.full((L, N, 2), np.nan)
                val = np.zeros((L, N), bool)
                at = 0
                for j, xyz2, uv2 in parts:
                    m = xyz2.shape[1]
                    xyz[j : j + 2, at : at + m] = xyz2
                    uv[j : j + 2, at : at + m] = resize_uv(uv2, sx, sy)
                    val[j : j + 2, at : at + m] = True
                    at += m
                chosen = select_tracks(xyz, val, val, o.track_cap or None, stable_seed(o.seed, writer.scene, clip_id))
                for f, t in zip(frames, clip_tracks(xyz, uv, val, val, chosen)):
                    f.tracks = t
            writer.add_clip(ClipSample(clip_id, frames, kind="video"))
            n_clips += 1
            n_frames += len(frames)
        return {
            "frames": n_frames,
            "source_frames": n,
            "clips": n_clips,
            "metric_scale": scale,
            "fps": fps,
            "source_size": [W0, H0],
            "size": None if size is None else list(size),
            "flow_pairs_without_files": missing_flow,
            **{f"flow_{k}": v for k, v in counts.items()},
            "bytes_per_frame": writer.bytes_per_frame(),
        }


__all__ = [
    "OmniWorldGameConverter",
    "OmniWorldGameOptions",
    "decode_depth",
    "decode_flow",
    "flow_pair_tracks",
    "read_cameras",
]
