"""Readers of a COLMAP text model (``cameras.txt``, ``images.txt``, ``points3D.txt``), shared by the
converters whose releases ship one (MegaDepth's SfM models, ScanNet++'s ``dslr/colmap``).

Format as COLMAP's text export writes it: a ``#`` comment header naming the columns and (from COLMAP)
the record count; ``cameras.txt`` one line per camera ``CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]``;
``images.txt`` two lines per image, ``IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME`` (world-to-camera,
quaternion w first) and the 2D points (possibly empty); the name is the rest of the line, so a name
with (single) spaces is kept. The header's column lines and count are checked, so a file of another
writer or version, or a truncated one, fails naming the file (:class:`~datagen.converters.base.ConversionError`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import numpy as np

from .. import geometry
from .base import ConversionError
from .native_io import read_text

#: COLMAP camera models: name -> (number of params, index of fx, fy (None: = fx), cx, cy).
CAMERA_MODELS = {
    "SIMPLE_PINHOLE": (3, 0, None, 1, 2),
    "PINHOLE": (4, 0, 1, 2, 3),
    "SIMPLE_RADIAL": (4, 0, None, 1, 2),
    "RADIAL": (5, 0, None, 1, 2),
    "OPENCV": (8, 0, 1, 2, 3),
    "OPENCV_FISHEYE": (8, 0, 1, 2, 3),
}
_COLUMNS = {
    "cameras.txt": ["CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]"],
    "images.txt": ["IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME", "POINTS2D[] as (X, Y, POINT3D_ID)"],
    "points3D.txt": ["POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)"],
}
_COUNT_RE = {
    "cameras.txt": r"Number of cameras:\s*(\d+)",
    "images.txt": r"Number of images:\s*(\d+)",
    "points3D.txt": r"Number of points:\s*(\d+)",
}


def read_colmap_text(path: Path) -> list[str]:
    """Data lines of a COLMAP text file (comment header removed, empty 2D-point lines kept), after checking
    the header's column lines and record count. ConversionError naming the file on a mismatch."""
    lines = read_text(path, f"COLMAP model file {path.name}").splitlines()
    k = 0
    while k < len(lines) and lines[k].startswith("#"):
        k += 1
    header = [ln.lstrip("#").strip() for ln in lines[:k]]
    data = lines[k:]
    while data and not data[-1].strip() and path.name != "images.txt":
        data.pop()
    want = _COLUMNS[path.name]
    cols = [h for h in header if "," in h and not h.startswith("Number")]
    if [re.sub(r"\s+", " ", c) for c in cols] != want:
        raise ConversionError(
            path, f"COLMAP header mismatch: column lines {cols}, expected {want} (another writer or version?)"
        )
    m = next((re.search(_COUNT_RE[path.name], h) for h in header if re.search(_COUNT_RE[path.name], h)), None)
    if path.name == "images.txt":
        if len(data) % 2 == 1 and data:  # the last image's empty 2D-point line may be missing
            data.append("")
        records = len(data) // 2
    else:
        records = len(data)
    # COLMAP writes the count line (MegaDepth's 3- and 4-line headers include it); other writers omit it
    n = records if m is None else int(m.group(1))
    if records != n:
        raise ConversionError(
            path, f"COLMAP header mismatch: header says {n} records, the file holds {records} (truncated?)"
        )
    return data


@dataclass
class SfMCamera:
    model: str
    width: int
    height: int
    params: np.ndarray

    def K_raster(self) -> np.ndarray:
        _, fx, fy, cx, cy = CAMERA_MODELS[self.model]
        p = self.params
        return geometry.make_K(p[fx], p[fx] if fy is None else p[fy], p[cx], p[cy])

    def distortion(self) -> list[float]:
        """The parameters after the pinhole ones (what the undistorted MegaDepth images no longer need)."""
        _, *idx = CAMERA_MODELS[self.model]
        return self.params[max(i for i in idx if i is not None) + 1 :].tolist()


@dataclass
class SfMImage:
    image_id: int
    cam_from_world: np.ndarray
    camera_id: int
    name: str
    point3d_ids: np.ndarray


def read_cameras(path: Path, models: Iterable[str] | None = None) -> dict[int, SfMCamera]:
    """{camera id: SfMCamera} of ``cameras.txt``; ``models`` (default: every one of CAMERA_MODELS) are the
    camera models a converter accepts."""
    known = sorted(CAMERA_MODELS if models is None else models)
    if not set(known) <= set(CAMERA_MODELS):
        raise ValueError(f"read_cameras: models {sorted(set(known) - set(CAMERA_MODELS))} are not in CAMERA_MODELS")
    out = {}
    for ln in read_colmap_text(path):
        tok = ln.split()
        try:
            cid, model, w, h = int(tok[0]), tok[1], int(tok[2]), int(tok[3])
            params = np.array([float(v) for v in tok[4:]], dtype=np.float64)
        except (ValueError, IndexError):
            raise ConversionError(path, f"malformed camera line {ln!r}") from None
        if model not in known:
            raise ConversionError(path, f"camera {cid}: model {model} not supported (known: {known})")
        if len(params) != CAMERA_MODELS[model][0] or not np.all(np.isfinite(params)) or w <= 0 or h <= 0:
            raise ConversionError(
                path, f"camera {cid}: {model} needs {CAMERA_MODELS[model][0]} finite params, got {tok[4:]}"
            )
        out[cid] = SfMCamera(model, w, h, params)
    return out


def read_images(path: Path, unit_tolerance: float | None = None) -> dict[int, SfMImage]:
    """{image id: SfMImage} of ``images.txt``; the quaternion is normalised. With ``unit_tolerance`` a
    quaternion whose norm differs from 1 by more is refused (COLMAP writes unit quaternions)."""
    data = read_colmap_text(path)
    out = {}
    for a, b in zip(data[0::2], data[1::2]):
        tok = a.split()
        try:
            iid = int(tok[0])
            q = np.array([float(v) for v in tok[1:5]])
            t = np.array([float(v) for v in tok[5:8]])
            cid, name = int(tok[8]), " ".join(tok[9:])
            pts = np.array([float(v) for v in b.split()], dtype=np.float64)
        except (ValueError, IndexError):
            raise ConversionError(path, f"malformed image record {a!r}") from None
        if (
            not name
            or len(pts) % 3
            or not np.all(np.isfinite(q))
            or not np.all(np.isfinite(t))
            or np.linalg.norm(q) < 1e-6
        ):
            raise ConversionError(
                path, f"image {tok[0]}: malformed record (name, quaternion, or 2D points not in triplets)"
            )
        if unit_tolerance is not None and abs(np.linalg.norm(q) - 1) > unit_tolerance:
            raise ConversionError(path, f"image {name}: non-unit quaternion {q.tolist()}")
        cfw = np.eye(4)
        cfw[:3, :3] = geometry.quat_to_rotmat(q / np.linalg.norm(q), order="wxyz")
        cfw[:3, 3] = t
        out[iid] = SfMImage(iid, cfw, cid, name, pts[2::3].astype(np.int64))
    return out
