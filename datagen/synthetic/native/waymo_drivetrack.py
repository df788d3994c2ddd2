"""TAPVid-3D DriveTrack npz, written from a synthetic scene (test fixture of the DriveTrack converter).

Layout and encodings (FORMATS.md, "Waymo-DriveTrack")::

    <root>/tapvid3d_<segment>_<camera>_<object>.npz   one file per (Waymo segment, camera, vehicle)
        images_jpeg_bytes  (T,) fixed-width bytes ``S<n>``: one JPEG per frame, NUL-padded to the longest
        fx_fy_cx_cy        (4,) float64 pinhole intrinsics of the full-size frames
        tracks_XYZ         (T, N, 3) float64 metres, each frame's OWN camera (OpenCV axes: x right, y down, z forward)
        visibility         (T, N) bool
        queries_xyt        (N, 3) float64: (x, y, t) pixel and frame of each track's query
        extrinsics_w2c     (T, 4, 4) float64 world-to-camera

What was checked against primary sources (the search tool, google-deepmind/tapnet ``tapnet/tapvid3d/``):

* verified, ``evaluation/evaluate_model.py`` and ``colab/load_and_visualize_tapvid3d_samples.ipynb``: the
  key names above (the README's older names ``intrinsics``/``tracks_xyz`` are not what the files hold);
  the colab's printout of a minival file: 25 frames of 1280x1920x3, ``fx_fy_cx_cy`` float64
  (2082.7, 2082.7, 984.5, 643.3), ``tracks_XYZ`` (25, 256, 3) float64, ``visibility`` bool,
  ``queries_xyt`` float64, ``extrinsics_w2c`` (25, 4, 4) float64; the colab loads with ``np.load``'s
  default ``allow_pickle=False``, so the JPEG array is a plain bytes array, decoded with
  ``cv2.imdecode``; ``queries_xyt`` is (x, y, t) (the metrics get ``queries_xyt[..., ::-1]`` as t, y, x);
  the colab reads ``extrinsics_w2c`` only "if in in_npz.files" (older files may lack it);
* verified, the colab's projection: ``u = fx X / Z + cx``, ``v = fy Y / Z + cy``, drawn at
  ``round(u), round(v)``: OpenCV pixel centres (integer = centre);
* assumed: that Waymo's own calibration (passed through by DriveTrack) uses the same centre convention;
  that every track is visible in at least one frame (its query frame); the JPEG quality (this writer
  uses 95).

The writer picks ONE rigid object of the synthetic scene (the one with the most visible vertex tracks),
keeps its vertex tracks that are visible at least once (DriveTrack's LiDAR points on one vehicle) and
expresses them in each frame's camera.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from datagen import geometry

__all__ = ["write_drivetrack", "drivetrack_filename", "pack_jpegs", "pick_vehicle"]


def drivetrack_filename(
    segment: str = "10017090168044687777_6380_000_6400_000", camera: int = 1, obj: str = "AAAAAAAAAAAAAAAAAAAAAA"
) -> str:
    """``tapvid3d_<segment>_<camera>_<object>.npz`` (segment = Waymo context name, camera = Waymo camera
    id 1..5, object = the 22-character URL-safe base64 object id, as in tapvid3d_splits.py)."""
    return f"tapvid3d_{segment}_{camera}_{obj}.npz"


def pack_jpegs(rgb: np.ndarray, quality: int = 95) -> np.ndarray:
    """Frames (T, H, W, 3) uint8 RGB -> (T,) ``S<n>`` array of JPEG bytes (numpy NUL-pads to the longest)."""
    blobs = []
    for frame in rgb:
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(frame, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        blobs.append(buf.tobytes())
    out = np.array(blobs, dtype=f"S{max(len(b) for b in blobs)}")
    assert out.dtype.kind == "S"
    return out


def pick_vehicle(scene) -> tuple[int, np.ndarray]:
    """(rigid instance id, its track rows visible at least once) with the most visible track entries."""
    tr = scene.tracks
    best = None
    for k in scene.model.rigid_ids:
        rows = np.nonzero((tr.instance == k) & tr.visible.any(axis=0))[0]
        score = int(tr.visible[:, rows].sum())
        if best is None or score > best[0]:
            best = (score, k, rows)
    if best is None or best[0] == 0:
        raise ValueError("the synthetic scene has no visible rigid object to play the vehicle")
    return best[1], best[2]


def write_drivetrack(scene, root: str | Path, filename: str | None = None, jpeg_quality: int = 95) -> Path:
    """Write ``scene`` (:class:`~datagen.synthetic.SyntheticScene`) as one DriveTrack npz under ``root``;
    returns its path. The vehicle is :func:`pick_vehicle`'s object; ``tracks_XYZ[t]`` are its tracked
    vertices in camera t (valid or not: DriveTrack's tracks come from box motion, defined in every frame);
    ``queries_xyt`` the first visible frame's pixel of each track. Uncompressed ``np.savez`` (the
    release's compression is not known)."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    path = root / (filename or drivetrack_filename())
    _, rows = pick_vehicle(scene)
    tr = scene.tracks
    cam_from_world = geometry.world_from_cam_to_cam_from_world(scene.world_from_cam)
    T = len(cam_from_world)
    xyz_cam = np.stack([geometry.transform_points(cam_from_world[t], tr.xyz[t, rows]) for t in range(T)])
    vis = np.asarray(tr.visible[:, rows], bool)
    first = np.argmax(vis, axis=0)
    uv_q = tr.uv[first, rows]
    queries = np.concatenate([uv_q, first[:, None].astype(np.float64)], axis=1)
    K = scene.K_pix[0]
    if not np.allclose(scene.K_pix, K):
        raise ValueError("DriveTrack has one K per file: the synthetic camera's K must be constant")
    np.savez(
        path,
        images_jpeg_bytes=pack_jpegs(scene.rgb, jpeg_quality),
        fx_fy_cx_cy=np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2]], np.float64),
        tracks_XYZ=xyz_cam.astype(np.float64),
        visibility=vis,
        queries_xyt=queries.astype(np.float64),
        extrinsics_w2c=cam_from_world.astype(np.float64),
    )
    return path
