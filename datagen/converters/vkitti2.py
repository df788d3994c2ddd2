"""Virtual KITTI 2 (Cabon, Murray, Humenberger 2020; v2.0.3) -> shard format v2.

Input: ``--root`` holding ``SceneXX/<variation>/`` folders (one merged tree), or the download's parallel
trees ``vkitti_2.0.3_<part>/SceneXX/<variation>/...`` side by side (each file is looked up in the merged
tree first, then in every ``vkitti_*`` folder under the root). Layout, options and what the shards hold:
docs/datasets.md (Virtual KITTI 2). A scene is ``SceneXX/<variation>`` (key name ``SceneXX-<variation>``); it owns
both cameras, each written as its own ``video`` clips (Camera_0 clips first, then Camera_1's, numbered
on), each frame's ``frame.json`` saying ``camera``. Why not stereo pairs in one clip: a ``video`` clip
promises one camera at consecutive times, which the temporal-window sampler needs; both cameras share
the world frame, so a multiview sampler can still pair them.

Conventions handled here (each checked by tests/datagen/test_vkitti2.py against synthetic truth):

* cameras: ``extrinsic.txt`` is row-major world-to-camera with OpenCV axes (verified: public loaders,
  NSG's load_vkitti.py and DynOSAM's VirtualKitti loader, invert it), inverted to camera-to-world. With
  both cameras, Camera_1 must sit ``baseline_m`` (0.532725 m, VKITTI2 README) along Camera_0's +x axis
  within ``baseline_tolerance_m``: a transposed, inverted or axis-flipped extrinsic fails the scene;
* intrinsics: ``K[0,2] = 620.5``, ``K[1,2] = 187`` for 1242x375 images is the image centre in OpenCV's
  convention ((W-1)/2, (H-1)/2), so K is taken as OpenCV pixel centres (inferred from the values;
  ``--principal-point raster`` subtracts 0.5 instead), then ``geometry.resize_K``;
* depth: uint16 PNG in centimetres (README), planar z; 65535 = sky/far -> depth 0 and the sky bit;
* instance ids: ``instanceSegmentation`` is an 8-bit palette PNG read as indices with PIL (OpenCV
  would expand the palette to colours); index = trackID + 1, 0 = no vehicle, so inst.png id = trackID + 1;
* object poses: ``pose.txt`` rows (frame, camera, trackID) give a box pose in world and in camera
  space with R = Ry(rotation_*_y) Rx(rotation_*_x) Rz(rotation_*_z) (verified: DynOSAM composes the
  camera-space angles this way; the column names are the ones its loader checks). With
  ``--object-pose-source camera`` (default) world_from_object = world_from_cam @ cam_from_object, else
  the world-space columns are used directly; the other source is compared and the largest difference
  reported in the scene stats. Rows of both cameras for one (frame, track) must agree within
  ``pose_tolerance_m``. The box origin (bottom-face centre) is rigidly attached to the car, so the
  rigid motion between frames, and hence scene flow, does not depend on it;
* dynamic bit: an instance moves at frame t if a corner of its box (width/height/length from pose.txt)
  moves more than ``moving_threshold_m`` to frame t-1 or t+1; with no pose there, bbox.txt's ``isMoving``
  decides (and an instance with neither counts as moving). Disagreements with ``isMoving`` are counted;
* scene flow: dense and exact through inst.png + instance poses (static world: zero). Cross-check: the
  dataset's own ``forwardSceneFlow`` PNG (16-bit, read with OpenCV, x = R, y = G, z = B,
  sf = (v * 2 / 65535 - 1) * 10 m) is compared at native resolution with the egocentric flow the converter
  derives (point in camera(t+1) at t+1 minus point in camera(t) at t, which is what public loaders assume;
  not documented), and with the alternative "world motion expressed in camera(t)"; both errors are
  reported per camera in the scene stats, so a wrong assumption shows up on the first real scene.
  The forward optical flow PNG (B = 0 invalid, flow = (2 / 65535 [R, G] - 1) [W-1, H-1]) is
  cross-checked the same way;
* Doppler: dense, from the rigid flow to the next frame (NaN on the last frame, on sky and on instances
  without a pose at t or t+1), in m/s with dt = 1 / ``fps``: VKITTI2 ships no timestamps; 10 fps is
  assumed (the KITTI tracking sequences it clones were recorded at 10 Hz). frame.json timestamps are null.

Frames are decoded lazily, one clip at a time (Scene20 has 837 frames per camera).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from .. import geometry
from ..format import ClipSample, Coverage, FrameSample, SceneWriter, mask_bits
from .base import ConversionError, Converter, ConvertOptions
from .common import LazyFrames, resize_nearest, resize_rgb, scale_factors, set_covisibility, target_size, video_clips
from .native_io import read_palette_indices, read_pil, read_png, read_text

DEPTH_SKY = 65535
SCENE_FLOW_RANGE_M = 10.0
CAMERAS = (0, 1)
#: Column names of the text files, as in the v2.0.3 headers (verified in public loaders); a header that
#: differs fails the scene (unknown version).
INTRINSIC_COLUMNS = ("frame", "cameraID", "K[0,0]", "K[1,1]", "K[0,2]", "K[1,2]")
EXTRINSIC_COLUMNS = (
    "frame",
    "cameraID",
    "r1,1",
    "r1,2",
    "r1,3",
    "t1",
    "r2,1",
    "r2,2",
    "r2,3",
    "t2",
    "r3,1",
    "r3,2",
    "r3,3",
    "t3",
    "0",
    "0",
    "0",
    "1",
)
POSE_COLUMNS = (
    "frame",
    "cameraID",
    "trackID",
    "alpha",
    "width",
    "height",
    "length",
    "world_space_X",
    "world_space_Y",
    "world_space_Z",
    "rotation_world_space_y",
    "rotation_world_space_x",
    "rotation_world_space_z",
    "camera_space_X",
    "camera_space_Y",
    "camera_space_Z",
    "rotation_camera_space_y",
    "rotation_camera_space_x",
    "rotation_camera_space_z",
)
BBOX_COLUMNS = (
    "frame",
    "cameraID",
    "trackID",
    "left",
    "right",
    "top",
    "bottom",
    "number_pixels",
    "truncation_ratio",
    "occupancy_ratio",
    "isMoving",
)
#: frames/<modality>/Camera_c/<prefix>_%05d.<ext>; the README lists the folders in lower case
#: (classsegmentation), the archives use camel case: both are accepted.
MODALITIES = {
    "rgb": ("rgb", "rgb", "jpg"),
    "depth": ("depth", "depth", "png"),
    "inst": ("instanceSegmentation", "instancegt", "png"),
    "flow": ("forwardFlow", "flow", "png"),
    "sceneflow": ("forwardSceneFlow", "sceneFlow", "png"),
}
_DEPTH_LUT = np.arange(65536, dtype=np.float32) / np.float32(100.0)
_DEPTH_LUT[0] = 0.0
_DEPTH_LUT[DEPTH_SKY] = 0.0


@dataclass(frozen=True)
class VKITTI2Options(ConvertOptions):
    cameras: str = "0,1"
    """Comma-separated cameras to convert (0 = left, 1 = right)."""
    fps: float = 10.0
    """Frame rate (Hz) for Doppler's frame interval: VKITTI2 has no timestamps (10 Hz assumed, as KITTI)."""
    object_pose_source: Literal["camera", "world"] = "camera"
    """Which pose.txt columns define world_from_object: 'camera' (camera-space box pose composed with the
    camera pose) or 'world' (the world-space columns)."""
    pose_tolerance_m: float = 0.01
    """Largest disagreement (metres, box corners) between the two cameras' rows of one (frame, track)."""
    moving_threshold_m: float = 1e-3
    """A box corner moving more than this to the previous or next frame makes the instance dynamic."""
    baseline_m: float = 0.532725
    """Expected position of Camera_1 along Camera_0's +x axis (VKITTI2 README)."""
    baseline_tolerance_m: float = 0.01
    """Largest deviation of Camera_1's position in Camera_0 from (baseline_m, 0, 0)."""
    principal_point: Literal["opencv", "raster"] = "opencv"
    """Pixel-centre convention of intrinsic.txt: 'opencv' (cx = 620.5 for W = 1242 is (W-1)/2) or 'raster'."""
    check_flow_pngs: bool = True
    """Cross-check forwardSceneFlow / forwardFlow PNGs against the converted motion (scene stats)."""

    def __post_init__(self):
        super().__post_init__()
        cams = self.camera_list
        if not cams or len(set(cams)) != len(cams):
            raise ValueError(f"option cameras must be a comma-separated subset of {CAMERAS}, got {self.cameras!r}")
        if self.object_pose_source not in ("camera", "world"):
            raise ValueError(f"option object_pose_source must be 'camera' or 'world', got {self.object_pose_source!r}")
        if self.principal_point not in ("opencv", "raster"):
            raise ValueError(f"option principal_point must be 'opencv' or 'raster', got {self.principal_point!r}")
        if not (
            self.fps > 0
            and self.pose_tolerance_m > 0
            and self.moving_threshold_m > 0
            and self.baseline_m > 0
            and self.baseline_tolerance_m > 0
        ):
            raise ValueError(
                "vkitti2 options: fps, pose_tolerance_m, moving_threshold_m, baseline_m and "
                "baseline_tolerance_m must be > 0"
            )

    @property
    def camera_list(self) -> list[int]:
        out = []
        for c in self.cameras.split(","):
            c = c.strip()
            if c not in ("0", "1"):
                raise ValueError(f"option cameras must be a comma-separated subset of {CAMERAS}, got {self.cameras!r}")
            out.append(int(c))
        return out


def euler_yxz_to_rotmat(y: float, x: float, z: float) -> np.ndarray:
    """R = Ry(y) Rx(x) Rz(z) (VKITTI2 pose.txt angles, radians)."""
    cy, sy, cx, sx, cz, sz = np.cos(y), np.sin(y), np.cos(x), np.sin(x), np.cos(z), np.sin(z)
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Ry @ Rx @ Rz


def decode_scene_flow(bgr: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint16 as read by OpenCV (BGR) -> (H, W, 3) float64 metres (x, y, z)."""
    rgb = bgr[..., ::-1].astype(np.float64)  # cast before scaling: uint16 * 2 would wrap
    return (rgb * 2.0 / 65535.0 - 1.0) * SCENE_FLOW_RANGE_M


def decode_optical_flow(bgr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 3) uint16 as read by OpenCV (BGR) -> flow (H, W, 2) pixels (x, y), valid (H, W) bool."""
    H, W = bgr.shape[:2]
    valid = bgr[..., 0] != 0
    flow = (bgr[..., 2:0:-1].astype(np.float64) * 2.0 / 65535.0 - 1.0) * np.array([W - 1, H - 1])
    return np.where(valid[..., None], flow, 0.0), valid


def _box_corners(dims: np.ndarray) -> np.ndarray:
    """(8, 3) corners of a box (length along x, height along y, width along z) around its origin."""
    length, height, width = dims
    s = np.array([[i, j, k] for i in (-0.5, 0.5) for j in (-0.5, 0.5) for k in (-0.5, 0.5)])
    return s * np.array([length, height, width])


def _corner_motion(A: np.ndarray, B: np.ndarray, dims: np.ndarray) -> float:
    c = _box_corners(dims)
    return float(np.linalg.norm(geometry.transform_points(A, c) - geometry.transform_points(B, c), axis=1).max())


class _Variation:
    """One scene folder: text files parsed and checked, per-frame files located."""

    def __init__(self, conv: "VKITTI2Converter", scene: str):
        self.root, self.scene, self.o = conv.root, scene, conv.options
        self.bases = [self.root] + sorted(p for p in self.root.glob("vkitti*") if p.is_dir())
        self.cams = self.o.camera_list
        extr = self._table("extrinsic.txt", EXTRINSIC_COLUMNS)
        self.T = self._frame_count(extr)
        present_cams = sorted({int(r[1]) for r in extr})
        missing = [c for c in self.cams if c not in present_cams]
        if missing:
            raise ConversionError(self.text_path("extrinsic.txt"), f"no rows for camera(s) {missing}")
        self.cam_from_world = self._per_frame(
            extr, "extrinsic.txt", lambda r: np.array(r[2:18], np.float64).reshape(4, 4)
        )
        intr = self._table("intrinsic.txt", INTRINSIC_COLUMNS)
        self.K_native = self._per_frame(intr, "intrinsic.txt", self._K)
        self.world_from_cam = {}
        present_cams = sorted(self.cam_from_world)  # cameras with a complete set of rows
        for c in present_cams:
            wfc = []
            for t in range(self.T):  # text precision: each rotation within 1e-4 of orthonormal, re-orthonormalised
                try:
                    wfc.append(
                        geometry.world_from_rounded_cam_from_world(
                            self.cam_from_world[c][t], 1e-4, row_tol=0.0, name=f"frame {t} camera {c}: extrinsic"
                        )
                    )
                except ValueError as e:
                    raise ConversionError(self.text_path("extrinsic.txt"), str(e)) from e
            self.world_from_cam[c] = np.stack(wfc)
        self.baseline = self._check_baseline(present_cams)
        self._objects()

    # -- files -------------------------------------------------------------------------------------
    def _locate(self, rel: Path) -> Path:
        for b in self.bases:
            if (b / rel).exists():
                return b / rel
        return self.root / rel

    def text_path(self, name: str) -> Path:
        return self._locate(Path(self.scene) / name)

    def frame_path(self, modality: str, cam: int, t: int) -> Path:
        folder, prefix, ext = MODALITIES[modality]
        name = f"{prefix}_{t:05d}.{ext}"
        for f in (folder, folder.lower()):
            p = self._locate(Path(self.scene) / "frames" / f / f"Camera_{cam}" / name)
            if p.exists():
                return p
        return self._locate(Path(self.scene) / "frames" / folder / f"Camera_{cam}" / name)

    def _table(self, name: str, columns: tuple[str, ...]) -> list[list[str]]:
        path = self.text_path(name)
        lines = read_text(path, name).splitlines()
        if not lines or tuple(lines[0].split()) != columns:
            got = lines[0] if lines else "<empty file>"
            raise ConversionError(
                path, f"unknown column header {got!r} (expected {' '.join(columns)!r}: another version?)"
            )
        rows = []
        for i, line in enumerate(lines[1:], start=2):
            parts = line.split()
            if not parts:
                continue
            if len(parts) != len(columns):
                raise ConversionError(path, f"line {i} has {len(parts)} fields, the header {len(columns)}")
            rows.append(parts)
        return rows

    def _frame_count(self, extr: list[list[str]]) -> int:
        frames = sorted({self._int(r[0], "extrinsic.txt") for r in extr})
        if not frames:
            raise ConversionError(self.text_path("extrinsic.txt"), "no frames")
        if frames != list(range(len(frames))):
            gaps = sorted(set(range(frames[-1] + 1)) - set(frames))
            raise ConversionError(
                self.text_path("extrinsic.txt"), f"missing frame(s) {gaps[:5]} (frames must be 0..T-1)"
            )
        return len(frames)

    def _int(self, s: str, name: str) -> int:
        try:
            return int(s)
        except ValueError:
            raise ConversionError(self.text_path(name), f"expected an integer, got {s!r}") from None

    def _per_frame(self, rows: list[list[str]], name: str, parse) -> dict[int, list[np.ndarray]]:
        """{camera: [value at frame t for t < T]}, requiring exactly one row per (frame, camera)."""
        out: dict[int, dict[int, np.ndarray]] = {}
        for r in rows:
            t, c = self._int(r[0], name), self._int(r[1], name)
            try:
                v = parse(r)
            except ValueError as e:
                raise ConversionError(self.text_path(name), f"frame {t} camera {c}: {e}") from None
            if c in out and t in out[c]:
                raise ConversionError(self.text_path(name), f"duplicate row for frame {t} camera {c}")
            out.setdefault(c, {})[t] = v
        for c in self.cams:
            got = sorted(out.get(c, {}))
            if got != list(range(self.T)):
                raise ConversionError(
                    self.text_path(name),
                    f"mismatched counts: camera {c} has rows for {len(got)} "
                    f"frames, extrinsic.txt for {self.T} (frames must be 0..T-1)",
                )
        return {c: [v[t] for t in range(self.T)] for c, v in out.items() if sorted(v) == list(range(self.T))}

    def _K(self, r: list[str]) -> np.ndarray:
        fx, fy, cx, cy = (float(v) for v in r[2:6])
        if not (np.isfinite([fx, fy, cx, cy]).all() and fx > 0 and fy > 0):
            raise ValueError(f"bad intrinsics {r[2:6]}")
        shift = 0.5 if self.o.principal_point == "raster" else 0.0
        return geometry.make_K(fx, fy, cx - shift, cy - shift)

    def _check_baseline(self, present: list[int]) -> list[float] | None:
        if not all(c in present for c in CAMERAS):
            return None
        rel = np.stack(
            [geometry.invert_rigid(self.world_from_cam[0][t]) @ self.world_from_cam[1][t] for t in range(self.T)]
        )
        pos = rel[:, :3, 3]
        err = np.abs(pos - [self.o.baseline_m, 0.0, 0.0]).max()
        if err > self.o.baseline_tolerance_m:
            t = int(np.abs(pos - [self.o.baseline_m, 0.0, 0.0]).max(axis=1).argmax())
            raise ConversionError(
                self.text_path("extrinsic.txt"),
                f"Camera_1 sits at {pos[t].round(4).tolist()} in Camera_0 "
                f"at frame {t}, expected ({self.o.baseline_m}, 0, 0) within {self.o.baseline_tolerance_m} m: "
                "not world-to-camera OpenCV extrinsics?",
            )
        return pos.mean(axis=0).tolist()

    # -- objects -----------------------------------------------------------------------------------
    def _objects(self) -> None:
        path = self.text_path("pose.txt")
        rows = self._table("pose.txt", POSE_COLUMNS)
        self.dims: dict[int, np.ndarray] = {}
        by_key: dict[
            tuple[int, int], dict[int, tuple[np.ndarray, np.ndarray]]
        ] = {}  # (t, inst) -> {cam: (chosen, other)}
        for r in rows:
            t, c, track = (self._int(v, "pose.txt") for v in r[:3])
            try:
                v = np.array(r[3:], np.float64)
            except ValueError as e:
                raise ConversionError(path, f"frame {t} camera {c} track {track}: {e}") from None
            if not np.all(np.isfinite(v)):
                raise ConversionError(path, f"frame {t} camera {c} track {track}: non-finite values")
            if not 0 <= t < self.T or c not in self.world_from_cam or track < 0 or track > 254:
                raise ConversionError(
                    path,
                    f"row for frame {t} camera {c} track {track} outside the scene's "
                    f"{self.T} frames, cameras {sorted(self.world_from_cam)} or palette ids",
                )
            _, width, height, length = v[:4]
            wfo = np.eye(4)
            wfo[:3, :3] = euler_yxz_to_rotmat(*v[7:10])
            wfo[:3, 3] = v[4:7]
            cfo = np.eye(4)
            cfo[:3, :3] = euler_yxz_to_rotmat(*v[13:16])
            cfo[:3, 3] = v[10:13]
            via_cam = self.world_from_cam[c][t] @ cfo
            chosen, other = (via_cam, wfo) if self.o.object_pose_source == "camera" else (wfo, via_cam)
            inst = track + 1
            self.dims[inst] = np.array([length, height, width])
            by_key.setdefault((t, inst), {})[c] = (chosen, other)
        self.poses: list[dict[int, np.ndarray]] = [{} for _ in range(self.T)]
        self.source_disagreement_m = 0.0
        self.camera_disagreement_m = 0.0
        for (t, inst), per_cam in sorted(by_key.items()):
            first = min(per_cam)
            chosen = per_cam[first][0]
            for c, (P, other) in per_cam.items():
                d = _corner_motion(P, chosen, self.dims[inst])
                self.camera_disagreement_m = max(self.camera_disagreement_m, d)
                if d > self.o.pose_tolerance_m:
                    raise ConversionError(
                        path,
                        f"frame {t} track {inst - 1}: Camera_{c}'s row puts the box {d:.3g} m "
                        f"from Camera_{first}'s (tolerance {self.o.pose_tolerance_m} m)",
                    )
                self.source_disagreement_m = max(self.source_disagreement_m, _corner_motion(P, other, self.dims[inst]))
            self.poses[t][inst] = chosen
        self.is_moving = self._bbox_moving()
        self.moving: list[set[int]] = []
        self.moving_disagreements = 0
        for t in range(self.T):
            ids = set(self.poses[t]) | {k for (tt, k) in self.is_moving if tt == t}
            m = set()
            for k in ids:
                nb = [self.poses[s][k] for s in (t - 1, t + 1) if 0 <= s < self.T and k in self.poses[s]]
                if k in self.poses[t] and nb:
                    mv = any(_corner_motion(self.poses[t][k], P, self.dims[k]) > self.o.moving_threshold_m for P in nb)
                    if (t, k) in self.is_moving and self.is_moving[(t, k)] != mv:
                        self.moving_disagreements += 1
                else:
                    mv = self.is_moving.get((t, k), True)
                if mv:
                    m.add(k)
            self.moving.append(m)

    def _bbox_moving(self) -> dict[tuple[int, int], bool]:
        """(frame, inst id) -> isMoving (True if any camera's row says so); {} without bbox.txt."""
        if not self.text_path("bbox.txt").is_file():
            return {}
        out: dict[tuple[int, int], bool] = {}
        for r in self._table("bbox.txt", BBOX_COLUMNS):
            t, track = self._int(r[0], "bbox.txt"), self._int(r[2], "bbox.txt")
            if r[10] not in ("True", "False"):
                raise ConversionError(
                    self.text_path("bbox.txt"), f"frame {t} track {track}: isMoving {r[10]!r} is not True/False"
                )
            out[(t, track + 1)] = out.get((t, track + 1), False) or r[10] == "True"
        return out


class _Camera:
    """One camera's frames: ``frame(t)`` builds frame t (common.LazyFrames lists them for video_clips);
    collects the flow PNG cross-check stats."""

    def __init__(self, src: _Variation, cam: int):
        self.src, self.cam, self.o = src, cam, src.o
        first = read_pil(src.frame_path("rgb", cam, 0), "rgb", convert="RGB")
        self.H, self.W = first.shape[:2]
        self.size = target_size(self.W, self.H, self.o.max_side)
        sx, sy = scale_factors((self.W, self.H), self.size)
        self.K = [geometry.resize_K(K, sx, sy) for K in src.K_native[cam]]
        self.checks: dict[int, dict] = {}

    def _native(self, t: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        s, c = self.src, self.cam
        rgb = read_pil(s.frame_path("rgb", c, t), "rgb", convert="RGB")
        if rgb.shape != (self.H, self.W, 3):
            raise ConversionError(s.frame_path("rgb", c, t), f"rgb is {rgb.shape}, frame 0 is {(self.H, self.W, 3)}")
        raw = read_png(s.frame_path("depth", c, t), np.uint16, 1, (self.H, self.W), "depth")
        inst = read_palette_indices(s.frame_path("inst", c, t), what="instanceSegmentation", png=False)
        if inst.shape != (self.H, self.W):
            raise ConversionError(
                s.frame_path("inst", c, t), f"instanceSegmentation is {inst.shape}, expected {(self.H, self.W)}"
            )
        depth = _DEPTH_LUT[raw]
        inst = np.where(depth > 0, inst, 0).astype(np.uint16)
        return rgb, raw, depth, inst

    def frame(self, t: int) -> FrameSample:
        s, c, o = self.src, self.cam, self.o
        rgb, raw, depth, inst = self._native(t)
        if o.check_flow_pngs and t + 1 < s.T:
            self.checks[t] = self._check_flow_pngs(t, depth, inst)
        w, h = self.size
        depth_o = resize_nearest(depth, (w, h))
        inst_o = resize_nearest(inst, (w, h))
        sky_o = resize_nearest((raw == DEPTH_SKY).astype(np.uint8), (w, h)) > 0
        valid = depth_o > 0
        dynamic = np.isin(inst_o, sorted(s.moving[t])) & valid
        mask = mask_bits(valid, dynamic=dynamic, sky=sky_o)
        K, wfc = self.K[t], s.world_from_cam[c]
        doppler = np.full((h, w), np.nan, np.float32)
        if t + 1 < s.T:
            X = geometry.unproject_depth_z(depth_o, K, wfc[t])
            flow, fvalid = geometry.rigid_scene_flow(X, inst_o, valid, s.poses[t], s.poses[t + 1])
            doppler = geometry.doppler_from_flow(depth_o, K, wfc[t], wfc[t + 1], flow, fvalid, 1.0 / o.fps)
        sources = [
            str(s.frame_path(m, c, t).relative_to(self._base_of(s.frame_path(m, c, t))))
            for m in ("rgb", "depth", "inst")
        ]
        return FrameSample(
            rgb=resize_rgb(np.ascontiguousarray(rgb), (w, h)),
            K_pix=K,
            world_from_cam=wfc[t],
            frame_index=t,
            timestamp=None,
            depth_z=depth_o,
            mask=mask,
            inst=inst_o,
            instance_poses=dict(s.poses[t]),
            doppler=doppler,
            source_files=sources,
            extra={"camera": f"Camera_{c}", "doppler_next_frame_index": t + 1 if t + 1 < s.T else None},
        )

    def _base_of(self, p: Path) -> Path:
        for b in sorted(self.src.bases, key=lambda b: -len(b.parts)):
            if p.is_relative_to(b):
                return b
        return self.src.root

    def _check_flow_pngs(self, t: int, depth: np.ndarray, inst: np.ndarray) -> dict:
        """Compare the dataset's forward scene flow / optical flow at frame t (native resolution) with
        the motion the converter derives from depth, instance poses and cameras."""
        s, c = self.src, self.cam
        sf = decode_scene_flow(
            read_png(s.frame_path("sceneflow", c, t), np.uint16, 3, (self.H, self.W), "forwardSceneFlow")
        )
        of, of_valid = decode_optical_flow(
            read_png(s.frame_path("flow", c, t), np.uint16, 3, (self.H, self.W), "forwardFlow")
        )
        K, wfc = s.K_native[c][t], s.world_from_cam[c]
        X = geometry.unproject_depth_z(depth, K, wfc[t])
        flow, fvalid = geometry.rigid_scene_flow(X, inst, depth > 0, s.poses[t], s.poses[t + 1])
        ego = geometry.egocentric_scene_flow(X, X + flow, wfc[t], wfc[t + 1])
        in_cam_t = flow @ geometry.invert_rigid(wfc[t])[:3, :3].T
        ok = fvalid & np.all(np.abs(ego) < SCENE_FLOW_RANGE_M, axis=-1)
        uv2, z2 = geometry.project(geometry.transform_points(geometry.invert_rigid(wfc[t + 1]), X + flow), K)
        of_mine = uv2 - geometry.pixel_grid(self.H, self.W)
        of_ok = fvalid & of_valid & (z2 > 0)
        return {
            "sf_pixels": int(ok.sum()),
            "sf_err_ego": np.abs(sf - ego).max(axis=-1)[ok],
            "sf_err_cam_t": np.abs(sf - in_cam_t).max(axis=-1)[ok],
            "of_pixels": int(of_ok.sum()),
            "of_err": np.linalg.norm(of - of_mine, axis=-1)[of_ok],
        }

    def check_stats(self) -> dict | None:
        if not self.checks:
            return None
        cat = {
            k: np.concatenate([v[k] for v in self.checks.values()]) for k in ("sf_err_ego", "sf_err_cam_t", "of_err")
        }

        def q(a, p):
            return float(np.percentile(a, p)) if a.size else None

        return {
            "frames_checked": len(self.checks),
            "sceneflow_pixels": int(sum(v["sf_pixels"] for v in self.checks.values())),
            "sceneflow_ego_err_m": {
                "median": q(cat["sf_err_ego"], 50),
                "p99": q(cat["sf_err_ego"], 99),
                "max": q(cat["sf_err_ego"], 100),
            },
            "sceneflow_world_motion_in_cam_t_err_m": {"median": q(cat["sf_err_cam_t"], 50)},
            "sceneflow_png_matches_egocentric": bool(cat["sf_err_ego"].size and q(cat["sf_err_ego"], 50) < 0.01),
            "optical_flow_pixels": int(cat["of_err"].size),
            "optical_flow_err_px": {"median": q(cat["of_err"], 50), "p99": q(cat["of_err"], 99)},
        }


class VKITTI2Converter(Converter):
    name = "vkitti2"
    Options = VKITTI2Options
    has_inst = True

    def scenes(self) -> list[str]:
        """``SceneXX/<variation>`` for every folder holding extrinsic.txt (merged tree or vkitti_* parts);
        with ``--split`` only the manifest split's scenes and variations."""
        bases = [self.root] + sorted(p for p in self.root.glob("vkitti*") if p.is_dir())
        found = sorted(
            {f"{p.parent.parent.name}/{p.parent.name}" for b in bases for p in b.glob("Scene*/*/extrinsic.txt")}
        )
        if self.options.split:
            spec = self.split_spec(self.options.split)
            found = [s for s in found if s.split("/")[0] in spec["scenes"] and s.split("/")[1] in spec["variations"]]
        if not found:
            raise ValueError(
                f"no Virtual KITTI 2 scenes under {self.root} (expected SceneXX/<variation>/extrinsic.txt, "
                "or vkitti_2.0.3_textgt/SceneXX/<variation>/extrinsic.txt)"
            )
        return found

    def coverage(self) -> Coverage:
        # scene_flow: dense and exact through inst.png + instance poses (static world zero); no tracks.
        return Coverage.of(
            metric=True,
            rgb="dense",
            depth="dense",
            intrinsics="dense",
            pose="dense",
            scene_flow="dense",
            doppler="dense",
            dynamic_mask="dense",
            tracks="absent",
        )

    def extra_meta(self) -> dict:
        return {
            "doppler_units": "m/s",
            "doppler_dt_s": 1.0 / self.options.fps,
            "frame_rate_hz_assumed": self.options.fps,
            "depth_units": "m",
            "source_version": "Virtual KITTI 2.0.3",
        }

    def convert_scene(self, scene: str, writer: SceneWriter) -> dict:
        src = _Variation(self, scene)
        name = self.scene_name(scene)
        stats = {
            "frames": src.T,
            "cameras": [f"Camera_{c}" for c in src.cams],
            "camera1_in_camera0_m": src.baseline,
            "tracks_with_poses": len(src.dims),
            "object_pose_source": self.options.object_pose_source,
            "world_vs_camera_pose_max_diff_m": src.source_disagreement_m,
            "camera_rows_max_diff_m": src.camera_disagreement_m,
            "is_moving_disagreements": src.moving_disagreements,
            "flow_png_checks": {},
        }
        offset = 0
        for c in src.cams:
            cam = _Camera(src, c)
            stats["size"] = list(cam.size)
            n = 0
            for clip in video_clips(name, LazyFrames(src.T, cam.frame), self.options):
                writer.add_clip(set_covisibility(ClipSample(clip.clip_id + offset, clip.frames, clip.kind)))
                n += 1
            offset += n
            stats["flow_png_checks"][f"Camera_{c}"] = cam.check_stats()
        stats["clips"] = offset
        return stats
