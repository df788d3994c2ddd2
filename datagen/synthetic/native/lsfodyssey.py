"""LSFOdyssey native layout (SceneTracker's long-term scene-flow data from PointOdyssey), written from a
synthetic scene (test fixture of the lsfodyssey converter).

Layout::

    <root>/<split>/<sequence>/<sample>/rgb.mp4      the frames, H.264/MPEG-4 video (this writer: OpenCV 'mp4v')
                                      deps.npz     deps (T, 1, H, W) depth
                                      track.npz    track_g (T, N, 5): u, v, z, visibility, validity
                                      intris.npz   intris (T, 3, 3), extris (T, 4, 4)

Sources (searched public code):

* verified, wwsource/SceneTracker ``data/dataset.py`` ``WWOdyssey.__init__`` / ``get_data_unit``:
  ``<root>/<split>/<seq>/<sample>/`` with ``rgb.mp4`` (read with ``cv2.VideoCapture``, BGR -> RGB),
  ``deps.npz`` key ``deps`` (T, 1, H, W) (fallback key ``track_g``), ``track.npz`` key ``track_g``
  (T, N, 5) sliced as trajs_uv = [..., 0:2], trajs_z = [..., 2:3], visibs = [..., 3:4], valids = [..., 4:5];
  ``intris.npz`` keys ``intris``, ``extris``, read only when ``split != 'train'``. The same reader is in
  DenseTrack3D ``densetrack3d/datasets/lsfodyssey_dataset.py`` (``LSFOdyssey``), which substitutes a
  made-up K for the train split.
* verified, SceneTracker ``run_test.py`` ``validate_odyssey``: evaluated on ``split='test'``; intris
  (T, 3, 3), extris (T, 4, 4); camera points X = z (u - cx) / fx, Y = z (v - cy) / fy, Z = z, so z is
  planar camera depth and uv is in the same pixels as intris; 3D thresholds 0.1-0.8 (metres, assumed).
* assumed (unverified): depth and z in metres; ``extris`` world-to-camera (as PointOdyssey's anno.npz
  ``extrinsics``, from which the data was built); raster pixel centres (c = W / 2) as in PointOdyssey;
  dtypes (this writer: float16 depth, float32 tracks and cameras); how invalid rows of track_g are
  filled (this writer: 0); the video codec and frame rate of the release.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from datagen import geometry

__all__ = ["write_lsfodyssey"]


def write_lsfodyssey(
    scene,
    root: str | Path,
    split: str = "test",
    sequence: str | None = None,
    sample: str = "000000",
    fps: float = 30.0,
    deps_dtype=np.float16,
    track_dtype=np.float32,
    drop: tuple[str, ...] = (),
) -> Path:
    """Write ``scene`` as ``<root>/<split>/<sequence>/<sample>/``; returns the sample folder. ``drop`` names
    files to leave out (failure fixtures)."""
    sequence = scene.name if sequence is None else sequence
    d = Path(root) / split / sequence / sample
    d.mkdir(parents=True, exist_ok=True)
    T, H, W = scene.depth_z.shape
    if "rgb.mp4" not in drop:
        vw = cv2.VideoWriter(str(d / "rgb.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (W, H))
        if not vw.isOpened():
            raise OSError(f"cannot write {d / 'rgb.mp4'}")
        for t in range(T):
            vw.write(cv2.cvtColor(scene.rgb[t], cv2.COLOR_RGB2BGR))
        vw.release()
    if "deps.npz" not in drop:
        np.savez(d / "deps.npz", deps=scene.depth_z[:, None].astype(deps_dtype))
    tr = scene.tracks
    cam_from_world = geometry.world_from_cam_to_cam_from_world(scene.world_from_cam)
    p_cam = np.einsum("tij,tnj->tni", cam_from_world[:, :3, :3], tr.xyz) + cam_from_world[:, None, :3, 3]
    ok = np.asarray(tr.valid, bool) & np.all(np.isfinite(tr.uv), axis=-1)
    uv = np.where(ok[..., None], tr.uv + 0.5, 0.0)
    z = np.where(ok, p_cam[..., 2], 0.0)
    track = np.concatenate(
        [uv, z[..., None], np.asarray(tr.visible, bool)[..., None] & ok[..., None], ok[..., None]], axis=-1
    ).astype(track_dtype)
    if "track.npz" not in drop:
        np.savez(d / "track.npz", track_g=track)
    if "intris.npz" not in drop:
        K_raster = np.stack([geometry.opencv_to_raster_K(K) for K in scene.K_pix])
        np.savez(d / "intris.npz", intris=K_raster.astype(np.float32), extris=cam_from_world.astype(np.float32))
    return d
