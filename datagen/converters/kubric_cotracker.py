"""CoTracker3's Kubric MOVi-F export: ``<seq>/frames/*.png``, ``<seq>/<seq>.npy`` (a pickled dict, read with
a restricted unpickler), ``<seq>/depths/``; tracks instead of instance poses. Conventions and sources:
:mod:`datagen.converters.kubric`.
"""

from __future__ import annotations

import functools
import io
import pickle
import re
from pathlib import Path

import numpy as np

from .. import geometry
from ..format import FrameSample, SceneWriter, mask_bits
from .base import ConversionError
from .common import (
    LazyFrames,
    doppler_from_tracks,
    resize_nearest,
    resize_rgb,
    resize_uv,
    scale_factors,
    set_covisibility,
    target_size,
    video_clips,
)
from .kubric_core import KubricOptions, depth_validity, kubric_K, kubric_poses, read_rgb
from .native_io import read_bytes, read_png


def cotracker_scenes(root: Path) -> list[str]:
    """Sequence folders of a CoTracker3 root: those holding ``<seq>/<seq>.npy``, sorted."""
    return sorted(p.name for p in root.iterdir() if p.is_dir() and (p / f"{p.name}.npy").is_file())


class _NumpyOnlyUnpickler(pickle.Unpickler):
    """Admits only what a dict of numpy arrays needs; anything else (os.system, eval, ...) is refused."""

    ALLOWED = {
        ("numpy.core.multiarray", "_reconstruct"),
        ("numpy._core.multiarray", "_reconstruct"),
        ("numpy.core.multiarray", "scalar"),
        ("numpy._core.multiarray", "scalar"),
        ("numpy", "ndarray"),
        ("numpy", "dtype"),
        ("builtins", "dict"),
        ("builtins", "list"),
        ("builtins", "tuple"),
        ("builtins", "set"),
        ("builtins", "frozenset"),
        ("collections", "OrderedDict"),
    }

    def find_class(self, module, name):
        if (module, name) in self.ALLOWED:
            return super().find_class(module, name)
        if module in ("numpy", "numpy.dtypes") and re.fullmatch(r"[A-Za-z0-9]+DType", name):  # numpy 2 dtype classes
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refused global {module}.{name} (only numpy arrays, dicts, lists and scalars)")


def load_restricted_npy(path: Path):
    """Object of a ``.npy`` holding a pickled object (``np.save`` of a dict) or a plain pickle, unpickled
    with :class:`_NumpyOnlyUnpickler`; a 0-d object array is unwrapped (``.item()``)."""
    data = read_bytes(path, "annotation file")
    f = io.BytesIO(data)
    try:
        if data.startswith(b"\x93NUMPY"):
            version = np.lib.format.read_magic(f)
            read_header = (
                np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
            )
            shape, _, dtype = read_header(f)
            if dtype != object:  # noqa: E721 (a numpy dtype compared with the object dtype, not a type check)
                return np.lib.format.read_array(io.BytesIO(data), allow_pickle=False)
        obj = _NumpyOnlyUnpickler(f).load()
    except pickle.UnpicklingError as e:
        raise ConversionError(path, f"unsafe or corrupt pickle: {e}") from e
    except Exception as e:
        raise ConversionError(path, f"unreadable pickled dict ({type(e).__name__}: {e})") from e
    if isinstance(obj, np.ndarray) and obj.dtype == object and obj.shape == ():
        obj = obj.item()
    return obj


class CoTrackerScene:
    KEYS = ("coords", "visibility", "coords_depth", "segmentations", "camera")

    def __init__(self, root: Path, seq: str, o: KubricOptions):
        self.root, self.seq, self.o = root, seq, o
        self.dir = root / seq
        self.npy = self.dir / f"{seq}.npy"
        annot = load_restricted_npy(self.npy)
        if not isinstance(annot, dict):
            raise ConversionError(self.npy, f"expected a pickled dict, got {type(annot).__name__}")
        missing = [k for k in self.KEYS if k not in annot]
        if missing:
            raise ConversionError(self.npy, f"missing keys {missing} (has {sorted(annot)})")
        fdir = self.dir / "frames"
        self.frame_files = sorted(fdir.glob("*.png")) if fdir.is_dir() else []
        if not self.frame_files:
            raise ConversionError(fdir, "no frames/*.png")
        self.H, self.W = read_png(self.frame_files[0], what="frame").shape[:2]
        coords = np.asarray(annot["coords"])
        if coords.ndim != 3 or coords.shape[2] != 2:
            raise ConversionError(self.npy, f"coords: shape {coords.shape}, expected (N, T, 2)")
        N, T = coords.shape[:2]
        self.T, self.N = T, N
        if len(self.frame_files) != T:
            raise ConversionError(fdir, f"mismatched counts: {len(self.frame_files)} frames, coords has {T}")
        occluded = np.asarray(annot["visibility"])
        cdepth = np.asarray(annot["coords_depth"], np.float64)
        for k, a in (("visibility", occluded), ("coords_depth", cdepth)):
            if a.shape != (N, T):
                raise ConversionError(self.npy, f"{k}: shape {a.shape}, expected {(N, T)}")
        seg = np.asarray(annot["segmentations"])
        if seg.shape[:3] != (T, self.H, self.W):
            raise ConversionError(self.npy, f"segmentations: shape {seg.shape}, expected {(T, self.H, self.W, 1)}")
        self.seg = seg.reshape(T, self.H, self.W).astype(np.uint16)
        cam = annot["camera"]
        if not isinstance(cam, dict) or "positions" not in cam or "quaternions" not in cam:
            raise ConversionError(self.npy, "camera lacks positions / quaternions")
        self.world_from_cam = geometry.opengl_to_opencv_world_from_cam(
            kubric_poses(self.npy, cam["positions"], cam["quaternions"], "camera", T)
        )
        self.K_native = kubric_K(self.npy, cam, self.W, self.H)
        self.fps = float(annot["frame_rate"]) if "frame_rate" in annot else o.cotracker_fps
        self.depth, self.depth_map_kind = self._depth_maps(annot)
        self.size = target_size(self.W, self.H, o.max_side)
        self.sx, self.sy = scale_factors((self.W, self.H), self.size)
        self.K = geometry.resize_K(self.K_native, self.sx, self.sy)
        self.cos = geometry.ray_directions(self.K_native, self.H, self.W)[..., 2]  # ray depth -> z, per pixel
        coords = np.transpose(coords, (1, 0, 2)).astype(np.float64)
        occluded = np.transpose(occluded).astype(bool)
        cdepth = np.transpose(cdepth)
        self.valid = np.all(np.isfinite(coords), -1) & np.isfinite(cdepth) & (cdepth > 0)
        self.depth_kind, self.offset, self.decision = self._decide(coords, cdepth, occluded)
        uv = coords - self.offset
        self.xyz = self._unproject(uv, cdepth, self.depth_kind)
        inside = (uv[..., 0] > -0.5) & (uv[..., 0] < self.W - 0.5) & (uv[..., 1] > -0.5) & (uv[..., 1] < self.H - 0.5)
        self.visible = self.valid & ~occluded & inside
        self.uv_out = resize_uv(np.where(self.valid[..., None], uv, 0.0), self.sx, self.sy).astype(np.float32)
        self.xyz = np.where(self.valid[..., None], self.xyz, 0.0).astype(np.float32)

    def _depth_maps(self, annot) -> tuple[list, str]:
        """(per-frame depth maps, their kind). ``depths/*.npy`` are planar z, whatever ``coords_depth`` is:
        the releaser converted Kubric's ray distance to "depth to camera plane (z value)" (co-tracker issue
        #153; its example: 44.60 in depths/000.npy against coords_depth 49.96 at one track). Without
        ``depths/``, the dict's ``depth`` is Kubric MOVi's uint16 encoding of the ray distance over
        ``metadata.depth_range`` (google-research/kubric ``challenges/movi/movi_f.py``
        ``load_scene_directory``: ``convert_float_to_uint16(depth, min, max)``; ``_DESCRIPTION``: "Distance
        of each pixel from the center of the camera ... depth = sample["depth"] / 65535 * (maxv - minv) +
        minv"; ``challenges/point_tracking/dataset.py`` ``track_points`` decodes it the same way)."""
        ddir = self.dir / "depths"
        if ddir.is_dir():
            files = sorted(ddir.glob("*.npy"))
            if len(files) != self.T:
                raise ConversionError(ddir, f"mismatched counts: {len(files)} depth maps, coords has {self.T} frames")
            return files, "z"
        if "depth" not in annot:
            raise ConversionError(ddir, "no depths/ folder and no 'depth' key in the dict")
        d = np.asarray(annot["depth"])
        if d.shape[:3] != (self.T, self.H, self.W) or d.ndim not in (3, 4) or (d.ndim == 4 and d.shape[3] != 1):
            raise ConversionError(self.npy, f"depth: shape {d.shape}, expected {(self.T, self.H, self.W, 1)}")
        if d.dtype != np.uint16:
            raise ConversionError(
                self.npy,
                f"depth: dtype {d.dtype}; expected Kubric MOVi's uint16 encoding of the ray "
                "distance with metadata.depth_range (another encoding has no documented kind)",
            )
        md = annot.get("metadata")
        rng = md.get("depth_range") if isinstance(md, dict) else None
        if rng is None:
            raise ConversionError(
                self.npy,
                "depth is uint16 (Kubric MOVi's encoding) but the dict has no metadata.depth_range "
                "to decode it with ([min, max] metres; without it the values are not metres)",
            )
        try:
            lo, hi = (float(x) for x in np.asarray(rng, np.float64).reshape(-1))
        except (TypeError, ValueError) as e:
            raise ConversionError(self.npy, f"metadata.depth_range: expected [min, max], got {rng!r}") from e
        if not (np.isfinite(lo) and np.isfinite(hi) and 0 <= lo < hi):
            raise ConversionError(self.npy, f"metadata.depth_range [{lo}, {hi}]: expected finite 0 <= min < max metres")
        ray = d.reshape(self.T, self.H, self.W).astype(np.float64) * ((hi - lo) / 65535.0) + lo
        return list(ray.astype(np.float32)), "ray"

    def _depth(self, t: int) -> np.ndarray:
        d = self.depth[t]
        if isinstance(d, Path):
            try:
                d = np.load(d, allow_pickle=False)
            except Exception as e:
                raise ConversionError(self.depth[t], f"unreadable depth npy ({type(e).__name__}: {e})") from e
            d = np.asarray(d, np.float32)
            d = d.reshape(d.shape[:2]) if d.ndim == 3 else d
            if d.shape != (self.H, self.W):
                raise ConversionError(self.depth[t], f"depth map shape {d.shape}, expected {(self.H, self.W)}")
        return d

    def _unproject(self, uv: np.ndarray, d: np.ndarray, kind: str) -> np.ndarray:
        rays = np.concatenate([uv, np.ones_like(uv[..., :1])], -1) @ np.linalg.inv(self.K_native).T
        if kind == "ray":
            rays = rays / np.linalg.norm(rays, axis=-1, keepdims=True)
        p = rays * d[..., None]
        return np.stack([geometry.transform_points(self.world_from_cam[t], p[t]) for t in range(self.T)])

    def _decide(self, coords, cdepth, occluded):
        """Kind of ``coords_depth`` and pixel offset of ``coords``: the hypothesis under which background
        tracks (segment 0 at their pixel, visible) stay put in the world. Undecidable (static camera, no
        such tracks): ray + raster, Kubric's own conventions (``point_tracking/dataset.py``: ``reproject``
        takes "the distance between the points and the camera center"; the tracks are raster coordinates,
        ``estimate_occlusion_by_depth_and_segment`` subtracts 0.5), recorded as assumed. Only the tracks
        follow this decision; the depth maps have their own kinds (``_depth_maps``)."""
        o = self.o
        kinds = ("ray", "z") if o.cotracker_depth == "auto" else (o.cotracker_depth,)
        offsets = (
            (0.5, 0.0)
            if o.cotracker_pixel_center == "auto"
            else ({"raster": 0.5, "opencv": 0.0}[o.cotracker_pixel_center],)
        )
        if len(kinds) == 1 and len(offsets) == 1:
            return kinds[0], offsets[0], "given"
        vis = self.valid & ~occluded
        moving_cam = np.abs(self.world_from_cam - self.world_from_cam[0]).max() > 1e-6
        scores = {}
        for off in offsets:
            # background tracks under this pixel convention: segment 0 at their nearest pixel when visible
            col = np.clip(np.rint(np.nan_to_num(coords[..., 0]) - off), 0, self.W - 1).astype(int)
            row = np.clip(np.rint(np.nan_to_num(coords[..., 1]) - off), 0, self.H - 1).astype(int)
            bg = vis & (self.seg[np.arange(self.T)[:, None], row, col] == 0)
            sel = np.nonzero(bg.sum(0) >= 2)[0]
            if len(sel) < 3 or not moving_cam:
                return kinds[0], offsets[0], "assumed (static camera or too few background tracks)"
            m = bg[:, sel]
            for k in kinds:
                X = self._unproject(coords[:, sel] - off, np.where(m, cdepth[:, sel], 1.0), k)
                centre = np.nanmedian(np.where(m[..., None], X, np.nan), axis=0)
                spread = np.nanmax(np.where(m, np.linalg.norm(X - centre, axis=-1), np.nan), axis=0)
                scores[(k, off)] = float(np.median(spread))
        ranked = sorted(scores, key=scores.get)
        best = ranked[0]
        if len(ranked) > 1 and not scores[best] < 0.5 * scores[ranked[1]]:
            return kinds[0], offsets[0], f"assumed (ambiguous: {scores})"
        return (
            best[0],
            best[1],
            "detected (median static-track spread per hypothesis: "
            f"{ {f'{a}/{b}': v for (a, b), v in scores.items()} })",
        )

    def _frame(self, t: int) -> FrameSample:
        o = self.o
        rgb = read_rgb(self.frame_files[t], (self.H, self.W))
        dm = self._depth(t)
        src = self.depth[t] if isinstance(self.depth[t], Path) else self.npy
        valid, sky = depth_validity(src, dm, o.max_depth)
        z = dm.astype(np.float64)
        if self.depth_map_kind == "ray":  # the maps' own kind (depths/ z, dict depth ray), not coords_depth's
            z = z * self.cos
        z = np.where(valid, z, 0.0).astype(np.float32)
        size = self.size
        rgb = resize_rgb(rgb, size)
        z, seg, valid, sky = (
            resize_nearest(a, size) for a in (z, self.seg[t], valid.astype(np.uint8), sky.astype(np.uint8))
        )
        valid, sky = valid.astype(bool), sky.astype(bool)
        dyn = np.isin(seg, self.moving_segments(t)) & valid
        mask = mask_bits(valid, dynamic=dyn, sky=sky)
        if t + 1 < self.T:
            dt = 1.0 / self.fps
            bg = valid & (seg == 0)
            doppler = geometry.doppler_from_flow(
                z, self.K, self.world_from_cam[t], self.world_from_cam[t + 1], np.zeros(z.shape + (3,)), bg, dt
            )
            usable = self.visible[t] & self.valid[t + 1]
            dtr = doppler_from_tracks(
                z,
                self.K,
                self.world_from_cam[t],
                self.world_from_cam[t + 1],
                self.uv_out[t],
                self.xyz[t],
                self.xyz[t + 1],
                usable,
                dt,
            )
            doppler = np.where(np.isnan(doppler), dtr, doppler)
        else:
            doppler = np.full(z.shape, np.nan, np.float32)
        rel = lambda p: str(p.relative_to(self.root))  # noqa: E731
        files = [rel(self.frame_files[t]), rel(src) if isinstance(src, Path) else rel(self.npy)]
        return FrameSample(
            rgb=rgb,
            K_pix=self.K,
            world_from_cam=self.world_from_cam[t],
            frame_index=t,
            timestamp=t / self.fps,
            depth_z=z,
            mask=mask,
            inst=seg,
            instance_poses={},
            doppler=doppler,
            source_files=list(dict.fromkeys(files + [rel(self.npy)])),
            extra={"doppler_next_frame_index": t + 1 if t + 1 < self.T else None},
        )

    @functools.cached_property
    def _track_segments(self) -> np.ndarray:
        """(N,) segment each track lands on most often where visible (-1: never visible)."""
        votes = np.zeros((self.N, int(self.seg.max(initial=0)) + 1), np.int64)
        uv = self.uv_out.astype(np.float64)
        ratio = (self.W / self.size[0], self.H / self.size[1])
        for t in range(self.T):
            n = np.nonzero(self.visible[t])[0]
            col = np.clip(np.rint((uv[t, n, 0] + 0.5) * ratio[0] - 0.5), 0, self.W - 1).astype(int)
            row = np.clip(np.rint((uv[t, n, 1] + 0.5) * ratio[1] - 0.5), 0, self.H - 1).astype(int)
            np.add.at(votes, (n, self.seg[t, row, col]), 1)
        lab = votes.argmax(1)
        lab[votes.max(1) == 0] = -1
        return lab

    def moving_segments(self, t: int) -> np.ndarray:
        """Segments (> 0) with a track that moves more than ``moving_threshold`` m to the previous or next frame."""
        lab = self._track_segments
        moving = np.zeros(self.N, bool)
        for s in (t - 1, t + 1):
            if 0 <= s < self.T:
                ok = self.valid[t] & self.valid[s]
                moving |= ok & (
                    np.linalg.norm(self.xyz[s].astype(np.float64) - self.xyz[t], axis=-1) > self.o.moving_threshold
                )
        return np.unique(lab[moving & (lab > 0)])

    def convert(self, writer: SceneWriter) -> dict:
        frames = LazyFrames(self.T, self._frame)
        n = 0
        for clip in video_clips(writer.scene, frames, self.o, (self.xyz, self.uv_out, self.visible, self.valid)):
            writer.add_clip(set_covisibility(clip))
            n += 1
        return {
            "frames": self.T,
            "clips": n,
            "tracks": self.N,
            "source_size": [self.W, self.H],
            "size": list(self.size),
            "depth_kind": self.depth_kind,
            "depth_map_kind": self.depth_map_kind,
            "pixel_offset": self.offset,
            "convention_decision": self.decision,
        }
