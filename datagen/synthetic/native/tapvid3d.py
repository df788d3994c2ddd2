"""TAPVid-3D npz files of every subset (DriveTrack, PStudio, ADT), written from a synthetic scene (test
fixtures of the ``tapvid3d`` converter). The layout facts and their sources are listed in
``datagen/converters/tapvid3d.py``; the DriveTrack file is :func:`~.waymo_drivetrack.write_drivetrack`'s.

Per subset, as tapnet's generators write them::

    drivetrack  tapvid3d_<segment>_<camera>_<object>.npz   the five common keys + extrinsics_w2c
                (one rigid object's vertex tracks: write_drivetrack)
    pstudio     <sequence>_<camera>.npz                     the five common keys, NO extrinsics_w2c: the
                scene's camera must be static (SceneConfig(static_camera=True)), so that identity poses
                are the truth in camera 0's frame
    adt         <ADT sequence>_<chunk>.npz                  the five common keys, NO extrinsics_w2c by
                default (tapnet's adt_utils.process_vid writes none; the camera moves);
                ``extrinsics=True`` adds them (what the converter needs to give poses);
                fx_fy_cx_cy in the pixel-CORNER convention: cx, cy = OpenCV centre + 0.5

    common keys: images_jpeg_bytes (T,) S<n> (pack_jpegs), queries_xyt (N, 3) float64 (x, y, t) at each
    track's first visible frame, tracks_XYZ (T, N, 3) float64 metres in each frame's camera, visibility
    (T, N) bool, fx_fy_cx_cy (4,) float64

PStudio and ADT tracks are every synthetic track visible at least once (people / objects, not one rigid
body). Frame size, frame count and JPEG quality are the scene's / 95, not the real subsets' (PStudio
640x360 x 150, ADT 512x512 x 300).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from datagen import geometry

from .waymo_drivetrack import drivetrack_filename, pack_jpegs, write_drivetrack

__all__ = ["SUBSETS", "tapvid3d_filename", "tapvid3d_track_rows", "write_tapvid3d"]

SUBSETS = ("drivetrack", "pstudio", "adt")


def tapvid3d_filename(subset: str, i: int = 0) -> str:
    """A file name of ``subset`` in tapvid3d_splits.py's patterns (``i`` makes it unique)."""
    if subset == "drivetrack":
        return drivetrack_filename(segment=f"{1000 + i}_0_000_20_000")
    if subset == "pstudio":
        return f"basketball_{i}.npz"
    if subset == "adt":
        return f"Apartment_release_clean_seq{100 + i}_{i}.npz"
    raise ValueError(f"unknown TAPVid-3D subset {subset!r}; expected one of {SUBSETS}")


def tapvid3d_track_rows(scene) -> np.ndarray:
    """Rows of ``scene.tracks`` a PStudio / ADT fixture holds: those visible at least once."""
    rows = np.nonzero(scene.tracks.visible.any(axis=0))[0]
    if len(rows) == 0:
        raise ValueError("the synthetic scene has no visible track")
    return rows


def write_tapvid3d(
    scene,
    root: str | Path,
    subset: str,
    filename: str | None = None,
    extrinsics: bool | None = None,
    drop_keys: tuple[str, ...] = (),
    jpeg_quality: int = 95,
) -> Path:
    """Write ``scene`` as one ``subset`` npz under ``root`` (created); returns its path. ``extrinsics``:
    None = the subset's own layout (DriveTrack yes, PStudio and ADT no). ``drop_keys`` leaves keys out (a
    broken file). Uncompressed ``np.savez``, as the generators."""
    root = Path(root)
    name = filename or tapvid3d_filename(subset)
    if subset == "drivetrack":
        path = write_drivetrack(scene, root, name, jpeg_quality)
        if extrinsics is False or drop_keys:
            with np.load(path, allow_pickle=False) as z:
                a = {k: z[k] for k in z.files}
            for k in set(drop_keys) | ({"extrinsics_w2c"} if extrinsics is False else set()):
                a.pop(k)
            np.savez(path, **a)
        return path
    if subset not in SUBSETS:
        raise ValueError(f"unknown TAPVid-3D subset {subset!r}; expected one of {SUBSETS}")
    with_extrinsics = bool(extrinsics)
    C = scene.world_from_cam
    if subset == "pstudio" and not with_extrinsics and not np.allclose(C, C[0], atol=1e-12):
        raise ValueError(
            "a PStudio file has no extrinsics_w2c (static dome camera): generate the scene with "
            "SceneConfig(static_camera=True)"
        )
    K = scene.K_pix[0]
    if not np.allclose(scene.K_pix, K):
        raise ValueError("TAPVid-3D has one K per file: the synthetic camera's K must be constant")
    rows = tapvid3d_track_rows(scene)
    tr = scene.tracks
    cam_from_world = geometry.world_from_cam_to_cam_from_world(C)
    T = len(C)
    xyz_cam = np.stack([geometry.transform_points(cam_from_world[t], tr.xyz[t, rows]) for t in range(T)])
    vis = np.asarray(tr.visible[:, rows], bool)
    first = np.argmax(vis, axis=0)
    queries = np.concatenate([tr.uv[first, rows], first[:, None].astype(np.float64)], axis=1)
    f = np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2]], np.float64)
    if subset == "adt":
        f[2:] += 0.5  # OpenCV centres -> ADT's pixel-corner convention
    a = {
        "images_jpeg_bytes": pack_jpegs(scene.rgb, jpeg_quality),
        "queries_xyt": queries.astype(np.float64),
        "tracks_XYZ": xyz_cam.astype(np.float64),
        "visibility": vis,
        "fx_fy_cx_cy": f,
    }
    if with_extrinsics:
        a["extrinsics_w2c"] = cam_from_world.astype(np.float64)
    for k in drop_keys:
        a.pop(k)
    root.mkdir(parents=True, exist_ok=True)
    path = root / name
    np.savez(path, **a)
    return path
