"""In-memory frame samples and clips, validated once before they are encoded.

Converters build :class:`FrameSample` objects (already in the format's conventions: OpenCV K_pix,
OpenCV camera-to-world, planar depth) and group them into :class:`ClipSample`. Validation lives here and
is the only place a converter's output is checked before it reaches disk; every error names the field.
``problems()`` lists every violation (``validate()`` raises on the first); ``datagen.validate`` holds
what it reads back from shards to the same rules.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import geometry
from .spec import CLIP_KINDS, MASK_ALL, MASK_DYNAMIC, MASK_IMAGE_INVALID, MASK_SKY, MASK_VALID


class SampleError(ValueError):
    """A frame sample violates the format (shape, dtype, finiteness, convention)."""


def mask_bits(valid, dynamic=None, sky=None, image_invalid=None) -> np.ndarray:
    """The mask.png bit field (H, W) uint8 from boolean maps of one shape (None: that bit is clear
    everywhere): what a converter writes as ``FrameSample.mask``."""
    out = np.where(valid, MASK_VALID, 0).astype(np.uint8)
    for m, bit in ((dynamic, MASK_DYNAMIC), (sky, MASK_SKY), (image_invalid, MASK_IMAGE_INVALID)):
        if m is not None:
            out |= np.where(m, bit, 0).astype(np.uint8)
    return out


@dataclass
class Tracks:
    """Clip-aligned track slice at one frame: row n is the same physical point in every frame of the clip.

    xyz (N, 3) world metres; uv (N, 2) OpenCV pixels; visible (N,) bool (in the image and unoccluded);
    valid (N,) bool (the point's 3D position is known at this frame)."""

    xyz: np.ndarray
    uv: np.ndarray
    visible: np.ndarray
    valid: np.ndarray

    def arrays(self) -> dict[str, np.ndarray]:
        return {"xyz": self.xyz, "uv": self.uv, "visible": self.visible, "valid": self.valid}


@dataclass
class FrameSample:
    """One frame in the format's conventions.

    rgb (H, W, 3) uint8; K_pix (3, 3) OpenCV pixel centres; world_from_cam (4, 4) OpenCV axes;
    depth_z (H, W) float32 planar depth, 0 = invalid (None if the dataset has no depth);
    mask (H, W) uint8 bit field (None: derived from depth, bit 1 where depth > 0);
    inst (H, W) uint16 (0 = static world); instance_poses {id: world_from_object (4, 4)};
    tracks: clip-aligned :class:`Tracks`; doppler (H, W) float32 radial velocity, NaN = unknown;
    covisibility {frame-in-clip: score in [0, 1]}; source_files: provenance (paths relative to the
    dataset root); frame_index: index in the source sequence; timestamp in seconds or None.
    """

    rgb: np.ndarray
    K_pix: np.ndarray
    world_from_cam: np.ndarray
    frame_index: int
    timestamp: float | None = None
    depth_z: np.ndarray | None = None
    mask: np.ndarray | None = None
    inst: np.ndarray | None = None
    instance_poses: dict[int, np.ndarray] = field(default_factory=dict)
    tracks: Tracks | None = None
    doppler: np.ndarray | None = None
    covisibility: dict[int, float] | None = None
    source_files: list[str] = field(default_factory=list)
    extra: dict = field(default_factory=dict)

    @property
    def height(self) -> int:
        return int(self.rgb.shape[0])

    @property
    def width(self) -> int:
        return int(self.rgb.shape[1])

    def problems(self) -> list[tuple[str, str]]:
        """Every violation of the format as (field, message), in check order; empty when the sample is
        good. A malformed array (wrong shape or dtype) stops the checks that would read it."""
        out: list[tuple[str, str]] = []

        def fail(fieldname, msg):
            out.append((fieldname, msg))

        if not (
            isinstance(self.rgb, np.ndarray)
            and self.rgb.dtype == np.uint8
            and self.rgb.ndim == 3
            and self.rgb.shape[2] == 3
        ):
            fail(
                "rgb",
                f"expected (H, W, 3) uint8, got {getattr(self.rgb, 'shape', None)} {getattr(self.rgb, 'dtype', None)}",
            )
            return out  # H and W are unknown
        H, W = self.height, self.width
        K = np.asarray(self.K_pix)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            fail("K_pix", f"expected finite (3, 3), got {K.shape}")
        elif not (K[0, 0] > 0 and K[1, 1] > 0) or np.any(K[2] != [0, 0, 1]) or K[1, 0] != 0:
            fail("K_pix", f"not a pinhole matrix (positive focal lengths, K[1, 0] = 0, last row 0 0 1): {K.tolist()}")
        try:
            geometry.check_rigid(self.world_from_cam, "world_from_cam")
        except ValueError as e:
            fail("world_from_cam", str(e))
        if self.timestamp is not None and not np.isfinite(self.timestamp):
            fail("timestamp", f"not finite: {self.timestamp}")
        depth_ok = False
        if self.depth_z is not None:
            d = self.depth_z
            if not (isinstance(d, np.ndarray) and d.dtype == np.float32 and d.shape == (H, W)):
                fail(
                    "depth_z",
                    f"expected ({H}, {W}) float32, got {getattr(d, 'shape', None)} {getattr(d, 'dtype', None)}",
                )
            else:
                depth_ok = True
                if not np.all(np.isfinite(d)):
                    fail("depth_z", f"{int((~np.isfinite(d)).sum())} non-finite values (use 0 for invalid)")
                if np.any(d < 0):
                    fail("depth_z", "negative depth (use 0 for invalid)")
        if self.mask is not None:
            m = self.mask
            if not (isinstance(m, np.ndarray) and m.dtype == np.uint8 and m.shape == (H, W)):
                fail("mask", f"expected ({H}, {W}) uint8, got {getattr(m, 'shape', None)} {getattr(m, 'dtype', None)}")
            else:
                if np.any(m & ~np.uint8(MASK_ALL)):
                    fail("mask", "uses undefined bits")
                if self.depth_z is None:
                    if np.any(m & MASK_VALID):
                        fail("mask", "valid bit set but the sample has no depth")
                elif depth_ok and np.any((m & MASK_VALID).astype(bool) & (self.depth_z <= 0)):
                    fail("mask", "valid bit set where depth is 0")
        if self.inst is not None:
            if not (isinstance(self.inst, np.ndarray) and self.inst.dtype == np.uint16 and self.inst.shape == (H, W)):
                fail(
                    "inst",
                    f"expected ({H}, {W}) uint16, got {getattr(self.inst, 'shape', None)} {getattr(self.inst, 'dtype', None)}",
                )
        for k, T in self.instance_poses.items():
            if not isinstance(k, (int, np.integer)) or k <= 0:
                fail("instance_poses", f"instance id {k!r} must be a positive int (0 is the static world)")
            try:
                geometry.check_rigid(T, f"instance_poses[{k}]")
            except ValueError as e:
                fail("instance_poses", str(e))
        if self.tracks is not None:
            t = self.tracks
            n = np.asarray(t.xyz).shape[0] if np.asarray(t.xyz).ndim == 2 else -1
            specs = {
                "xyz": ((n, 3), np.float32),
                "uv": ((n, 2), np.float32),
                "visible": ((n,), np.bool_),
                "valid": ((n,), np.bool_),
            }
            shapes_ok = True
            for name, (shape, dtype) in specs.items():
                a = getattr(t, name)
                if not (isinstance(a, np.ndarray) and a.shape == shape and a.dtype == dtype):
                    fail(
                        "tracks",
                        f"{name}: expected {shape} {np.dtype(dtype)}, got {getattr(a, 'shape', None)} {getattr(a, 'dtype', None)}",
                    )
                    shapes_ok = False
            if shapes_ok:
                if np.any(t.visible & ~t.valid):
                    fail("tracks", "visible but not valid")
                if not np.all(np.isfinite(t.xyz[t.valid])):
                    fail("tracks", "non-finite xyz at valid rows")
                if not np.all(np.isfinite(t.uv[t.visible])):
                    fail("tracks", "non-finite uv at visible rows")
        if self.doppler is not None:
            dp = self.doppler
            if not (isinstance(dp, np.ndarray) and dp.dtype == np.float32 and dp.shape == (H, W)):
                fail(
                    "doppler",
                    f"expected ({H}, {W}) float32, got {getattr(dp, 'shape', None)} {getattr(dp, 'dtype', None)}",
                )
            elif np.any(np.isinf(dp)):
                fail("doppler", "infinite values (NaN = unknown)")
        if self.covisibility is not None:
            for j, s in self.covisibility.items():
                if isinstance(j, bool) or not isinstance(j, (int, np.integer)) or j < 0:
                    fail("covisibility", f"frame {j!r} must be a non-negative int (a position in the clip)")
                if not (0.0 <= float(s) <= 1.0):
                    fail("covisibility", f"score {s} for frame {j} outside [0, 1]")
        return out

    def validate(self, where: str = "frame") -> None:
        """Raise :class:`SampleError` naming the offending field (the first of :meth:`problems`)."""
        for fieldname, msg in self.problems():
            raise SampleError(f"{where}: field {fieldname!r}: {msg}")

    def derived_mask(self) -> np.ndarray:
        """The mask to write: the given one, or bit 1 where depth > 0 (0 everywhere without depth)."""
        if self.mask is not None:
            return self.mask
        if self.depth_z is None:
            return np.zeros((self.height, self.width), np.uint8)
        return np.where(self.depth_z > 0, MASK_VALID, 0).astype(np.uint8)


@dataclass
class ClipSample:
    """Frames of one clip, in clip order. ``kind`` is ``video`` (consecutive frames of one camera at a
    stride: the loader samples views in a temporal window) or ``multiview`` (a covisible set of views,
    possibly of several cameras: the loader walks the covisibility scores)."""

    clip_id: int
    frames: list[FrameSample]
    kind: str = "video"

    def problems(self) -> list[tuple[int | None, str | None, str]]:
        """Every violation as (frame position or None for the clip as a whole, field or None, message), in
        check order: the clip kind, then each frame's :meth:`FrameSample.problems` followed by the
        clip-aligned track count (every frame's tracks have as many rows as the first one's)."""
        out: list[tuple[int | None, str | None, str]] = []
        if self.kind not in CLIP_KINDS:
            out.append((None, None, f"clip kind {self.kind!r} not in {CLIP_KINDS}"))
        if not self.frames:
            out.append((None, None, "empty clip"))
        n_tracks = None
        for i, f in enumerate(self.frames):
            found = f.problems()
            out += [(i, fieldname, msg) for fieldname, msg in found]
            beyond = sorted(
                j for j in (f.covisibility or {}) if isinstance(j, (int, np.integer)) and j >= len(self.frames)
            )
            if beyond:
                out.append(
                    (i, "covisibility", f"frames {beyond} are not positions of this {len(self.frames)}-frame clip")
                )
            if f.tracks is not None and isinstance(f.tracks.xyz, np.ndarray) and f.tracks.xyz.ndim == 2:
                n = f.tracks.xyz.shape[0]
                if n_tracks is None:
                    n_tracks = n
                elif n != n_tracks:
                    out.append((i, "tracks", f"{n} rows, frame 0 has {n_tracks} (tracks must be clip-aligned)"))
        return out

    def validate(self, where: str = "clip") -> None:
        """Raise :class:`SampleError` on the first of :meth:`problems`, naming the frame and field."""
        for i, fieldname, msg in self.problems():
            at = where if i is None else f"{where} frame {i}"
            raise SampleError(f"{at}: {msg}" if fieldname is None else f"{at}: field {fieldname!r}: {msg}")
