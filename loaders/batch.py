"""The batch contract as data (every key with its shape, dtype and meaning), and the packed batch that
workers make and ``loaders.expand`` turns into it.

Shapes use B (samples), V (views; view 0 is the reference), H, W (one resolution per batch). Frames:
"ref" is the reference camera (OpenCV axes), "own" each view's camera. Units: metres where the
dataset is metric (``is_metric``), else the dataset's units.
"""

from __future__ import annotations

import numpy as np
import torch

# key: (shape after (B, V) or (B,), dtype, description). "()" = per view scalar-free (B, V); "per sample" = (B,).
DENSE_KEYS: dict[str, tuple[int | None, type, str]] = {
    "images": (3, np.float32, "RGB in [0, 1], colour-jittered (the model normalises)"),
    "cond_ray_dirs": (3, np.float32, "unit ray directions, own camera frame; 0 where has_ray_dirs is False"),
    "cond_depth_along_ray": (1, np.float32, "distance along the ray, 0 = missing (dropped, sparsified or invalid)"),
    "cond_doppler": (
        3,
        np.float32,
        "v_r * unit ray, own camera frame (units of the dataset's doppler_units); 0 where unknown or dropped",
    ),
    "gt_pts3d": (3, np.float32, "points in the ref camera frame; 0 where gt_valid is False"),
    "gt_ray_dirs": (3, np.float32, "unit ray directions through pixel centres, own camera frame"),
    "gt_depth_along_ray": (1, np.float32, "distance along the ray, own camera; 0 where gt_valid is False"),
    "gt_scene_flow": (
        3,
        np.float32,
        "allocentric flow of the REF view's pixels from the ref time to view v's time, ref camera frame; 0 where gt_flow_valid is False",
    ),
    "gt_valid": (None, np.bool_, "valid geometry (mask bit 1) and valid image (not bit 8), own grid"),
    "gt_flow_valid": (None, np.bool_, "gt_scene_flow known, on the REF grid"),
    "gt_dynamic": (
        None,
        np.bool_,
        "moving in the world (mask bit 2), own grid; all False without dynamic_mask coverage",
    ),
}
VIEW_KEYS: dict[str, tuple[int | None, type, str]] = {
    "cond_cam_quats": (4, np.float32, "ref_from_view rotation, x y z w, w >= 0; 0 where has_cam_quats is False"),
    "cond_cam_trans": (3, np.float32, "ref_from_view translation; 0 where has_cam_trans is False"),
    "gt_cam_quats": (4, np.float32, "ref_from_view rotation, x y z w, w >= 0 (view 0: 0 0 0 1)"),
    "gt_cam_trans": (3, np.float32, "ref_from_view translation (view 0: 0)"),
    "has_ray_dirs": (None, np.bool_, "cond_ray_dirs given"),
    "has_depth_along_ray": (None, np.bool_, "cond_depth_along_ray given"),
    "has_cam_quats": (None, np.bool_, "cond_cam_quats given"),
    "has_cam_trans": (None, np.bool_, "cond_cam_trans given"),
    "has_doppler": (None, np.bool_, "cond_doppler given"),
}
SAMPLE_KEYS: dict[str, tuple[type, str]] = {
    "is_metric": (np.bool_, "depth (and so points, translations, flow) in metres"),
    "sup_depth": (np.bool_, "supervise depth along the ray / points (where gt_valid)"),
    "sup_rays": (np.bool_, "supervise ray directions (intrinsics known)"),
    "sup_pose": (np.bool_, "supervise gt_cam_quats / gt_cam_trans"),
    "sup_scene_flow": (np.bool_, "supervise gt_scene_flow (where gt_flow_valid)"),
    "sup_dynamic": (np.bool_, "gt_dynamic is annotated"),
    "scene_flow_coverage": (np.uint8, "how the flow is known: 0 absent, 1 sparse (tracks), 2 dense, 3 static_zero"),
}
#: Per-sample values computed with the planes in ``loaders.expand`` (not by the worker).
DERIVED_SAMPLE_KEYS: dict[str, tuple[type, str]] = {
    "ref_point_scale": (
        np.float32,
        "mean distance of the reference view's valid points from its camera (mean "
        "gt_depth_along_ray of view 0 where gt_valid; 1e-8 when none): the official Any4D "
        "model divides the Doppler input by it",
    ),
}
#: Coverage kinds -> the codes of ``scene_flow_coverage``.
COVERAGE_CODES = {"absent": 0, "sparse": 1, "dense": 2, "static_zero": 3}
#: Non-tensor keys: ``dataset`` (B,) list of str, ``key`` (B,) lists of V frame keys.
STRING_KEYS = ("dataset", "key")


# ---------------------------------------------------------------------------------------------------
# The packed batch: what a worker makes on the CPU. ``loaders.expand.expand_batch`` turns it into the
# contract above on any device (the GPU in training), batched over B x V: crop and resize of every
# plane, rays, points, depth along the ray, conditioning, colour jitter and flow are computed there
# from the decoded frames and small per-view tables. The CPU decodes and draws; nothing image-sized is
# computed or resampled on it, and in the main process the decoded frames are not even copied (in a
# DataLoader worker they are copied once, into one shared-memory arena per batch: ``to_arena``).

#: Decoded source planes, one entry per view (index b * V + v), each at its frame's own size H0 x W0
#: (views differ), or None where the view lacks it. Crop and resize happen in expand_batch.
SOURCE_PLANES: dict[str, tuple[type, str]] = {
    "src_rgb": (np.uint8, "(H0, W0, 3) RGB as decoded"),
    "src_mask": (np.uint8, "(H0, W0) mask.png bits"),
    "src_depth_z": (np.float32, "(H0, W0) z depth, 0 = unknown; None without a depth field"),
    "src_doppler_vr": (np.float32, "(H0, W0) radial velocity (NaN = unknown); only views that keep Doppler"),
    "src_inst": (
        np.int16,
        "(H0, W0) instance ids (inst.png's uint16 stored bit for bit); the reference view only, "
        "and only when rigid flow needs them",
    ),
}
#: Per-view tables, (B, V, ...).
PACKED_VIEW: dict[str, tuple[tuple[int, ...], type, str]] = {
    "crop": ((4,), np.int64, "integer crop x0, y0, cw, ch of the source (loaders.crop.CropBox), resized to W x H"),
    "K_pix": ((3, 3), np.float64, "intrinsics of the output grid (pixel centres at integers), last row 0 0 1"),
    "ref_from_view": ((4, 4), np.float64, "rigid transform, view camera -> reference camera"),
    "jitter": ((4,), np.float32, "colour jitter (brightness, contrast, saturation, hue turns) where jitter_on"),
    "jitter_on": ((), np.bool_, "apply jitter (else images = rgb / 255)"),
    "rgb_area": ((), np.bool_, "shrinking in both axes: anti-aliased RGB resize (else bilinear)"),
    "sparse_seed": ((), np.int64, "32-bit seed of the sparse-depth removal pattern (loaders.expand.uniform_hash)"),
    "sensor_seed": ((), np.int64, "32-bit seed of the view's simulated sensors (loaders.sensors; 0 without)"),
    "view_time": ((), np.float64, "seconds from the reference frame (pose drift of loaders.sensors; 0 without)"),
}
#: Per-sample scalars, (B,).
PACKED_SAMPLE: dict[str, tuple[type, str]] = {
    "sparse_removal": (np.float32, "fraction of valid conditioning depth removed (0: none)"),
    "has_dynamic": (np.bool_, "dynamic_mask coverage: gt_dynamic from mask bit 2, else all False"),
    "sensor_on": (np.bool_, "the sample's conditioning comes from its simulated sensors (``sensors``)"),
}
#: Non-tensor per-sample entry: ``sensors`` (B,) list of loaders.sensors.SensorsConfig or None (the
#: mixture entry's simulated sensors, applied by expand_batch where ``sensor_on``).
#: Ragged tables padded to the batch's largest: (B, S - 2) ids, (B, V, S, ...) motion rows, (B, V, T, ...) splats.
PACKED_RAGGED: dict[str, tuple[tuple[int, ...], type, str]] = {
    "inst_ids": (
        (),
        np.int32,
        "(B, S - 2) ids with a pose at the reference time, ascending, padded with int32 max; "
        "the motion row of id inst_ids[s] is 2 + s",
    ),
    "motion": (
        (3, 4),
        np.float32,
        "per motion row (B, V, S, 3, 4): M - I (M = ref_from_object(view t) "
        "ref_from_object(ref t)^-1, ref frame); flow = (M - I) X for reference camera "
        "points X; row 0 (no rigid flow known) and row 1 (static world) zero",
    ),
    "motion_valid": ((), np.bool_, "flow known for the row (row 0 False, row 1 True, instances: pose at both times)"),
    "track_pix": (
        (),
        np.int32,
        "flat reference-grid pixel of a winning track (-1: padding); splatted where no "
        "known rigid row covers it and the image is valid",
    ),
    "track_flow": ((3,), np.float32, "flow of that pixel, ref frame (view 0: 0)"),
}
#: The contract's per-view and per-sample keys are computed on the CPU and pass through unchanged.
PASSTHROUGH = (*VIEW_KEYS, *SAMPLE_KEYS)


class BatchBuffers:
    """One packed batch, filled sample by sample: small numpy tables (zeroed), the source planes of every
    view (references to the decoded arrays, no copy) and the ragged tables, padded by :meth:`to_torch`."""

    def __init__(self, batch_size: int, num_views: int, height: int, width: int):
        B, V, H, W = batch_size, num_views, height, width
        self.shape = (B, V, H, W)
        self.arrays: dict[str, np.ndarray] = {}
        for k, (shape, dt, _) in PACKED_VIEW.items():
            self.arrays[k] = np.zeros((B, V, *shape), dt)
        for k, (dt, _) in PACKED_SAMPLE.items():
            self.arrays[k] = np.zeros((B,), dt)
        for k, (c, dt, _) in VIEW_KEYS.items():
            self.arrays[k] = np.zeros((B, V) if c is None else (B, V, c), dt)
        for k, (dt, _) in SAMPLE_KEYS.items():
            self.arrays[k] = np.zeros((B,), dt)
        self.planes: dict[str, list[np.ndarray | None]] = {k: [None] * (B * V) for k in SOURCE_PLANES}
        #: per sample: inst_ids (S_b - 2,), motion (V, S_b, 3, 4), motion_valid (V, S_b), track_pix (V, T_b),
        #: track_flow (V, T_b, 3)
        self.ragged: list[dict[str, np.ndarray] | None] = [None] * B
        self.dataset: list[str] = [""] * B
        self.key: list[list[str]] = [[] for _ in range(B)]
        self.sensors: list = [None] * B

    def __getitem__(self, k: str) -> np.ndarray:
        return self.arrays[k]

    def set_plane(self, name: str, b: int, v: int, arr: np.ndarray) -> None:
        want = SOURCE_PLANES[name][0]
        if arr.dtype != want:
            raise TypeError(f"{name}: dtype {arr.dtype}, expected {np.dtype(want)}")
        if not arr.flags.c_contiguous:  # decoders return contiguous arrays; anything else is copied once
            arr = np.ascontiguousarray(arr)
        self.planes[name][b * self.shape[1] + v] = arr

    def clear(self, b: int) -> None:
        """Zero sample b (after a failed attempt)."""
        for a in self.arrays.values():
            a[b] = 0
        V = self.shape[1]
        for lst in self.planes.values():
            lst[b * V : (b + 1) * V] = [None] * V
        self.ragged[b] = None
        self.sensors[b] = None

    def _padded(self) -> dict[str, np.ndarray]:
        B, V = self.shape[:2]
        rows = [r for r in self.ragged if r is not None]
        S = max([r["motion"].shape[1] for r in rows], default=2)
        T = max([r["track_pix"].shape[1] for r in rows], default=0)
        out = {
            "inst_ids": np.full((B, S - 2), np.iinfo(np.int32).max, np.int32),
            "motion": np.zeros((B, V, S, 3, 4), np.float32),
            "motion_valid": np.zeros((B, V, S), np.bool_),
            "track_pix": np.full((B, V, T), -1, np.int32),
            "track_flow": np.zeros((B, V, T, 3), np.float32),
        }
        out["motion_valid"][:, :, 1] = True
        for b, r in enumerate(self.ragged):
            if r is None:
                continue
            for k, (tail, dt, _) in PACKED_RAGGED.items():  # the table's declared dtype and trailing shape
                a = r[k]
                if a.dtype != dt or a.shape[a.ndim - len(tail) :] != tail:
                    raise TypeError(
                        f"ragged {k} of sample {b}: {a.dtype} {a.shape}, expected {np.dtype(dt)} (..., "
                        f"{', '.join(map(str, tail))})"
                    )
            s, t = r["motion"].shape[1], r["track_pix"].shape[1]
            out["inst_ids"][b, : s - 2] = r["inst_ids"]
            out["motion"][b, :, :s] = r["motion"]
            out["motion_valid"][b, :, :s] = r["motion_valid"]
            out["track_pix"][b, :, :t] = r["track_pix"]
            out["track_flow"][b, :, :t] = r["track_flow"]
        return out

    def to_torch(self) -> dict:
        """The packed batch as torch tensors: tables (B, V, ...) / (B, ...), source planes as lists of
        tensors sharing the decoded arrays' memory, ``shape`` (B, V, H, W), ``dataset``, ``key``."""
        out: dict = {k: torch.from_numpy(a) for k, a in self.arrays.items()}
        out.update({k: torch.from_numpy(a) for k, a in self._padded().items()})
        for k, lst in self.planes.items():
            out[k] = [None if a is None else torch.from_numpy(a) for a in lst]
        out["shape"] = self.shape
        out["dataset"] = list(self.dataset)
        out["key"] = [list(k) for k in self.key]
        out["sensors"] = list(self.sensors)
        return out


def _shared_tensor(nbytes: int) -> torch.Tensor:
    storage = torch.empty(0, dtype=torch.uint8)._typed_storage()._new_shared(max(1, nbytes), device="cpu")
    return torch.empty(0, dtype=torch.uint8).new(storage)[:nbytes]


_ALIGN = 64


def to_arena(packed: dict) -> dict:
    """The packed batch with its source planes copied into one shared-memory uint8 tensor (``arena``, with
    ``arena_index`` [(name, view index, byte offset, shape, dtype name)]): one segment per batch for a
    DataLoader worker to send, instead of one per plane. :func:`from_arena` restores the lists."""
    entries, off = [], 0
    for k in SOURCE_PLANES:
        for i, t in enumerate(packed[k]):
            if t is not None:
                entries.append((k, i, off, tuple(t.shape), str(t.dtype).removeprefix("torch.")))
                off += -(-t.numel() * t.element_size() // _ALIGN) * _ALIGN
    arena = _shared_tensor(off)
    for k, i, o, shape, _ in entries:
        t = packed[k][i]
        n = t.numel() * t.element_size()
        arena[o : o + n].view(t.dtype).view(shape).copy_(t)
    out = {k: v for k, v in packed.items() if k not in SOURCE_PLANES}
    out["arena"], out["arena_index"] = arena, entries
    return out


def from_arena(packed: dict) -> dict:
    """Inverse of :func:`to_arena`: source plane lists of views into the arena (no copy)."""
    if "arena" not in packed:
        return packed
    B, V = packed["shape"][:2]
    out = {k: v for k, v in packed.items() if k not in ("arena", "arena_index")}
    for k in SOURCE_PLANES:
        out[k] = [None] * (B * V)
    arena = packed["arena"]
    for k, i, o, shape, dt in packed["arena_index"]:
        dtype = getattr(torch, dt)
        n = int(np.prod(shape)) * torch.empty(0, dtype=dtype).element_size()
        out[k][i] = arena[o : o + n].view(dtype).view(shape)
    return out
