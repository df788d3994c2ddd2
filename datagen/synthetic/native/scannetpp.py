"""ScanNet++ DSLR native layout, written from a static synthetic scene (test fixture of the ScanNet++
converter).

Layout and encodings (FORMATS.md, "ScanNet++")::

    <root>/data/<scene>/dslr/resized_images/DSC%05d.JPG      fisheye RGB JPEG (OPENCV_FISHEYE camera)
                        dslr/resized_anon_masks/DSC%05d.png  uint8, 255 = valid, 0 = anonymised
                        dslr/nerfstudio/transforms.json      intrinsics + OpenGL c2w in a permuted world
                        dslr/colmap/{cameras,images,points3D}.txt  COLMAP text model, w2c in the mesh frame
                        scans/mesh_aligned_0.05.ply          the static world in the mesh frame

How each file is made, and which facts were checked (search tool, public code and issue threads):

* fisheye images: the scene is rendered by a WIDE pinhole camera at the same pose and distorted with
  OpenCV's fisheye model: every fisheye pixel (OpenCV centres) is taken through
  ``cv2.fisheye.undistortPoints`` to its normalised ray and sampled (bilinear) from the wide render. The
  resized DSLR images of the release are full-frame fisheye JPEGs (1752 x 1168); verified that the
  official ``dslr/undistort.py`` reads ``fl_x, fl_y, cx, cy, k1..k4, w, h`` from transforms.json and
  undistorts with ``cv2.fisheye`` (so the camera model is OpenCV's fisheye).
* masks: 255 valid, 0 anonymised (official ``dslr/undistort.py`` keeps 255 only); a few blobs of 0.
* transforms.json: ``T = P c2w_mesh_opencv diag(1, -1, -1, 1)`` with ``P = [[0,1,0],[1,0,0],[0,0,-1]]``
  acting on the world (rows: x <-> y swapped, z negated) and the OpenGL camera axes on the right.
  Verified numerically against the colmap/images.txt and transforms.json values that a user quoted for
  scene 56a0ec536c, DSC03534 (nerfstudio PR #2498 thread), and the maintainers' statement that the file
  follows the nerfstudio (OpenGL) convention (scannetpp issue #50); it is nerfstudio's
  ``colmap_to_json`` (swap world rows 0/1, negate row 2, flip camera y/z). ``frames`` and
  ``test_frames`` hold ``file_path``, ``mask_path``, ``transform_matrix`` (the nerfstudio ScanNet++
  dataparser reads exactly these); ``is_bad`` (false) is written as the release does (unverified).
* intrinsics: COLMAP's pixel convention (centre of the top-left pixel at (0.5, 0.5)): cx, cy written
  here are the OpenCV centre + 0.5; transforms.json carries the same numbers as cameras.txt (nerfstudio
  copies them; unverified for the release).
* colmap: ``cameras.txt`` ``1 OPENCV_FISHEYE W H fx fy cx cy k1 k2 k3 k4``; ``images.txt``
  ``ID QW QX QY QZ TX TY TZ CAM_ID NAME`` world-to-camera in the mesh frame plus an (empty) 2D-points
  line (verified: scannetpp ``common/utils/colmap.py``, ``Image.world_to_camera`` used by
  ``common/render.py`` with the mesh); ``points3D.txt`` a few mesh vertices.
* mesh: the synthetic static world moved into the mesh frame by ``mesh_from_world`` (a rigid transform
  chosen here so that the mesh frame differs from the synthetic world), PLY with vertex colours.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from datagen import geometry
from datagen.synthetic.native.megadepth import CAMERAS_HEADER, IMAGES_HEADER

__all__ = [
    "NS_WORLD_PERMUTATION",
    "DEFAULT_FISHEYE",
    "DEFAULT_MESH_FROM_WORLD",
    "write_scannetpp",
    "transform_matrix_from_c2w",
    "fisheye_K",
]

#: transforms.json world = P mesh world (a rotation by 180 degrees about (1, 1, 0) / sqrt(2); its own inverse).
NS_WORLD_PERMUTATION = np.array(
    [[0.0, 1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)

#: (focal / width, k1, k2, k3, k4, principal point offset from the centre in px): a strong fisheye like
#: the DSLR's (focal 0.5 W here, horizontal field of view ~100 degrees).
DEFAULT_FISHEYE = {"focal_over_width": 0.5, "k": (0.04, -0.02, 0.006, -0.001), "pp_offset": (0.7, -0.4)}


def _rot(axis, deg):
    return cv2.Rodrigues(np.asarray(axis, np.float64) * math.radians(deg))[0]


DEFAULT_MESH_FROM_WORLD = np.eye(4)
DEFAULT_MESH_FROM_WORLD[:3, :3] = _rot([0, 0, 1], 35.0) @ _rot([1, 0, 0], 90.0)
DEFAULT_MESH_FROM_WORLD[:3, 3] = [2.5, -1.25, 0.8]


def transform_matrix_from_c2w(world_from_cam_mesh: np.ndarray) -> np.ndarray:
    """OpenCV camera-to-world in the mesh frame (..., 4, 4) -> ScanNet++ transforms.json matrix."""
    return NS_WORLD_PERMUTATION @ np.asarray(world_from_cam_mesh, np.float64) @ geometry.OPENGL_FROM_OPENCV


def fisheye_K(width: int, height: int, fisheye: dict = DEFAULT_FISHEYE) -> tuple[np.ndarray, np.ndarray]:
    """(K (3, 3) in OpenCV pixel centres, D (4,)) of the fixture's fisheye camera."""
    f = fisheye["focal_over_width"] * width
    dx, dy = fisheye["pp_offset"]
    return geometry.make_K(f, f * 1.001, (width - 1) / 2 + dx, (height - 1) / 2 + dy), np.asarray(
        fisheye["k"], np.float64
    )


def _wide_pinhole(K: np.ndarray, D: np.ndarray, width: int, height: int, supersample: int):
    """Rays of every fisheye pixel and a pinhole K covering them all at ``supersample`` x the size."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    pts = np.stack([u, v], -1).reshape(-1, 1, 2)
    xy = cv2.fisheye.undistortPoints(pts, K, D).reshape(height, width, 2)
    Wd, Hd = width * supersample, height * supersample
    margin = 2.0
    f = min((Wd / 2 - margin) / np.abs(xy[..., 0]).max(), (Hd / 2 - margin) / np.abs(xy[..., 1]).max())
    K_wide = geometry.make_K(f, f, (Wd - 1) / 2, (Hd - 1) / 2)
    map_x = (f * xy[..., 0] + K_wide[0, 2]).astype(np.float32)
    map_y = (f * xy[..., 1] + K_wide[1, 2]).astype(np.float32)
    return K_wide, (Wd, Hd), map_x, map_y


def _anon_mask(rng: np.random.Generator, width: int, height: int, blobs: int) -> np.ndarray:
    m = np.full((height, width), 255, np.uint8)
    for _ in range(blobs):
        c = (int(rng.integers(width // 6, 5 * width // 6)), int(rng.integers(height // 6, 5 * height // 6)))
        cv2.circle(m, c, int(rng.integers(max(2, width // 24), max(3, width // 10))), 0, -1)
    return m


def _write_colmap(
    d: Path,
    K_colmap: np.ndarray,
    D: np.ndarray,
    width: int,
    height: int,
    names: list[str],
    cam_from_world_mesh: np.ndarray,
    points: np.ndarray,
) -> None:
    d.mkdir(parents=True, exist_ok=True)
    fx, fy, cx, cy = K_colmap[0, 0], K_colmap[1, 1], K_colmap[0, 2], K_colmap[1, 2]
    params = " ".join(repr(float(p)) for p in (fx, fy, cx, cy, *D))
    (d / "cameras.txt").write_text(CAMERAS_HEADER.format(n=1) + f"1 OPENCV_FISHEYE {width} {height} {params}\n")
    lines = []
    for i, (name, T) in enumerate(zip(names, cam_from_world_mesh)):
        q = geometry.rotmat_to_quat(T[:3, :3], order="wxyz")
        vals = " ".join(repr(float(x)) for x in (*q, *T[:3, 3]))
        lines.append(f"{i + 1} {vals} 1 {name}\n\n")  # an empty POINTS2D line
    (d / "images.txt").write_text(IMAGES_HEADER.format(n=len(names), m=0) + "".join(lines))
    pl = [
        "# 3D point list with one line of data per point:",
        "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)",
        f"# Number of points: {len(points)}",
    ]
    pl += [f"{i + 1} {p[0]!r} {p[1]!r} {p[2]!r} 128 128 128 0.5" for i, p in enumerate(points.astype(float))]
    (d / "points3D.txt").write_text("\n".join(pl) + "\n")


def write_scannetpp(
    scene,
    root: str | Path,
    scene_id: str,
    width: int = 120,
    height: int = 80,
    mesh_from_world: np.ndarray = DEFAULT_MESH_FROM_WORLD,
    fisheye: dict = DEFAULT_FISHEYE,
    test_frames: int = 2,
    first_number: int = 101,
    anon_blobs: int = 2,
    supersample: int = 3,
    seed: int = 0,
) -> Path:
    """Write ``<root>/data/<scene_id>/`` from a static :class:`~datagen.synthetic.SyntheticScene` (its
    default trajectory's poses; its own images are not used): ``width`` x ``height`` fisheye images
    ``DSC%05d.JPG`` numbered from ``first_number`` in steps of 2; the last ``test_frames`` go to
    ``test_frames``. Returns the scene folder. Truth for tests: camera-to-world in the mesh frame is
    ``mesh_from_world @ scene.world_from_cam[t]``; the fisheye (K, D) is :func:`fisheye_K`."""
    model = scene.model
    if model.rigid_ids or model.nonrigid_ids:
        raise ValueError("ScanNet++ is static: generate the scene with num_rigid=0, num_nonrigid=0")
    base = Path(root) / "data" / scene_id
    dslr = base / "dslr"
    for sub in ("resized_images", "resized_anon_masks", "nerfstudio"):
        (dslr / sub).mkdir(parents=True, exist_ok=True)
    (base / "scans").mkdir(parents=True, exist_ok=True)

    K, D = fisheye_K(width, height, fisheye)
    K_wide, (Wd, Hd), map_x, map_y = _wide_pinhole(K, D, width, height, supersample)
    rng = np.random.default_rng(seed)
    T = len(scene.world_from_cam)
    names = [f"DSC{first_number + 2 * t:05d}" for t in range(T)]
    c2w_mesh = np.asarray(mesh_from_world, np.float64) @ np.asarray(scene.world_from_cam, np.float64)
    for t, name in enumerate(names):
        wide = model.render(float(scene.timestamps[t]), scene.world_from_cam[t], K_wide, Wd, Hd).rgb
        fish = cv2.remap(wide, map_x, map_y, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        Image.fromarray(fish).save(dslr / "resized_images" / f"{name}.JPG", quality=95)
        Image.fromarray(_anon_mask(rng, width, height, anon_blobs)).save(dslr / "resized_anon_masks" / f"{name}.png")

    K_colmap = geometry.opencv_to_raster_K(K)  # COLMAP: the top-left pixel's centre is at (0.5, 0.5)
    frames = [
        {
            "file_path": f"{n}.JPG",
            "mask_path": f"{n}.png",
            "is_bad": False,
            "transform_matrix": transform_matrix_from_c2w(c2w_mesh[t]).tolist(),
        }
        for t, n in enumerate(names)
    ]
    n_test = min(test_frames, max(0, T - 1))
    transforms = {
        "fl_x": float(K_colmap[0, 0]),
        "fl_y": float(K_colmap[1, 1]),
        "cx": float(K_colmap[0, 2]),
        "cy": float(K_colmap[1, 2]),
        "w": width,
        "h": height,
        "camera_model": "OPENCV_FISHEYE",
        "k1": float(D[0]),
        "k2": float(D[1]),
        "k3": float(D[2]),
        "k4": float(D[3]),
        "frames": frames[: T - n_test],
        "test_frames": frames[T - n_test :],
        "has_mask": True,
    }
    (dslr / "nerfstudio" / "transforms.json").write_text(json.dumps(transforms, indent=4))

    mesh = model.static_mesh()
    mesh.vertices = geometry.transform_points(mesh_from_world, np.asarray(mesh.vertices, np.float64))
    _write_colmap(
        dslr / "colmap",
        K_colmap,
        D,
        width,
        height,
        [f"{n}.JPG" for n in names],
        geometry.invert_rigid(c2w_mesh),
        np.asarray(mesh.vertices)[:: max(1, len(mesh.vertices) // 50)],
    )
    mesh.export(base / "scans" / "mesh_aligned_0.05.ply")
    return base
