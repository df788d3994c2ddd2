"""TartanAir v1 and v2 (Wang et al., IROS 2020; AirSim / Unreal Engine) -> shard format v2.

Geometry of a stereo rig on long drone-like trajectories: per frame and camera an image, metric planar
depth, K and the camera-to-world pose. No scene flow, tracks, Doppler or dynamic mask: the release's
optical flow is computed from depth and camera motion with dynamic objects masked out (data_type.md:62),
so it carries no object motion; it is read only as a cross-check of the pose and depth conventions.

``--root`` holds the environments (one folder each; the folders may sit one level deeper, as some
archives unpack them). v1::

    <env>/{Easy,Hard}/P<nnn>/image_left/%06d_left.png          RGB PNG, 640 x 480
                             image_right/%06d_right.png
                             depth_left/%06d_left_depth.npy    float (H, W) metres, planar z
                             depth_right/%06d_right_depth.npy
                             pose_left.txt, pose_right.txt      one line per frame: tx ty tz qx qy qz qw
                             flow/%06d_%06d_flow.npy            left camera, t -> t + 1, (H, W, 2) float32
                             flow/%06d_%06d_mask.npy            uint8
                             (seg_left/, seg_right/: not read)

v2 (castacks/tartanairpy @e8535a8: ``Data_easy`` / ``Data_hard`` level folders, tartanair/dataset.py:245-311,
customizer.py:66-67; 12 pinhole cameras ``{l,r}cam_{front,left,right,back,top,bottom}``, 640 x 640, FOV 90,
f = 320, c = (320, 320), baseline 0.25 m, 10 Hz, docs/modalities.rst:4-26)::

    <env>/Data_{easy,hard}/P<nnn>/image_<cam>/%06d_<cam>.png
                                  depth_<cam>/%06d_<cam>_depth.png   4 x 8-bit PNG of the float32's bytes
                                  pose_<cam>.txt                      v1's format (docs/modalities.rst:88-91)

The depth PNG is decoded as tartanairpy does: ``cv2.imread(..., IMREAD_UNCHANGED).view('<f4')``
(reader.py:43, customizer.py:576 for the file name, docs/modalities.rst:63-78). v2 timestamps are t / 10 s.

A scene is ``<env>/<Easy|Hard>/P<nnn>`` (key name ``<env>-<Easy|Hard>-P<nnn>``). Both cameras are written,
each as its own ``video`` clips (left clips first, then the right's, numbered on), each frame.json saying
``camera`` (as vkitti2: a video clip is one camera at consecutive times; both share the world frame).
A camera whose image folder is absent (a left-only download) is skipped and listed in the stats. v2: the
cameras of ``--cameras`` (default the forward pair lcam_front, rcam_front), each rcam_X checked against lcam_X.

Sources (castacks/tartanair_tools @841584a, file:line):

* layout: README.md:21-46 (the directory tree, file names as above);
* intrinsics: data_type.md:21-31, fx = fy = 320, cx = 320, cy = 240, 640 x 480, FOV 90 deg. There is no
  intrinsics file, so these are options (``--fx --fy --cx --cy``). cx = 320 = W / 2 with fx = W / 2 /
  tan(45 deg) puts the image edges at 0 and W, the raster convention (pixel centres at +0.5); with
  ``--pixel-center raster`` (default) OpenCV c = c - 0.5. No source states the pixel convention: this is
  our reading (``opencv`` keeps the values as they are);
* depth: data_type.md:35-45, metres, the sky sphere at a large distance (e.g. 10000) rather than
  infinity; planar z: the release turns it into disparity as ``80 / depth`` = fx x baseline / depth
  (data_type.md:44-45), which holds for planar depth only. Depth >= ``--sky-depth-m`` (default 1000 m; no
  source gives a threshold) is written 0 with the sky bit; non-finite or <= 0 is written 0;
* stereo: baseline 0.25 m (data_type.md:37); the right camera must sit ``baseline_m`` along the left
  camera's +x (OpenCV) axis within ``baseline_tolerance_m`` in every frame, else the scene fails;
* pose: data_type.md:75-87 (README.md:232): one line per frame, ``tx ty tz qx qy qz qw``, the camera's
  position and orientation in the world frame, and "the camera motion is defined in the NED frame": camera
  x forward, y right, z down. So ``world_from_cam_ned = [R(q) | t]`` and the OpenCV camera is
  ``geometry.ned_to_opencv_world_from_cam`` of it. The world frame (NED: z down) is kept as it is. The
  number of lines must equal the number of frames (data_type.md:79);
* flow: data_type.md:60-71, "dynamic objects and occlusions are masked by the mask file". Which mask
  value means valid is not stated: ``--flow-valid-value`` (default 0, unverified). With ``--check-flow``
  (default on), the flow at valid, non-sky pixels is compared with the reprojection of the left depth
  through the two poses, and the median / p99 error (px) is reported in the scene stats;
* timestamps: v1 ships none (frame numbers only): ``timestamp`` null; v2 t / 10 s (10 Hz).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import geometry
from ..format import ClipSample, Coverage, FrameSample, SceneWriter, mask_bits
from .base import ConversionError, Converter, ConvertOptions
from .common import LazyFrames, resize_nearest, resize_rgb, scale_factors, set_covisibility, target_size, video_clips
from .native_io import read_npy, read_png, read_png_rgb, read_text

CAMERAS = ("left", "right")
#: TartanAir v2's 12 pinhole cameras: two stereo sets of six directions (tartanairpy docs/modalities.rst:4).
CAMERAS_V2 = tuple(f"{side}cam_{d}" for side in "lr" for d in ("front", "left", "right", "back", "top", "bottom"))
LEVELS = ("Easy", "Hard")
#: Level folder names of the two layouts: v1 ``Easy`` / ``Hard``, v2 ``Data_easy`` / ``Data_hard``.
LEVEL_DIRS = {"Easy": ("Easy", "Data_easy"), "Hard": ("Hard", "Data_hard")}
TRAJ_RE = re.compile(r"^P\d+$")
#: The release's intrinsics per layout (fx, fy, cx, cy as stated): v1 data_type.md:21-25 (640 x 480),
#: v2 tartanairpy docs/modalities.rst:19-24 (640 x 640).
RELEASE_K = {"v1": (320.0, 320.0, 320.0, 240.0), "v2": (320.0, 320.0, 320.0, 320.0)}
#: v2 frame rate: "The images are sampled at 10 Hz" (docs/modalities.rst:26); v1 states none.
FPS_V2 = 10.0


@dataclass(frozen=True)
class TartanAirOptions(ConvertOptions):
    cameras: str = ""
    """Comma-separated cameras to convert: v1 'left', 'right'; v2 'lcam_front', 'rcam_front', ... (the 12
    ``{l,r}cam_{front,left,right,back,top,bottom}``); one whose image folder is absent is skipped. Empty =
    the stereo pair facing forward (v1 left,right; v2 lcam_front,rcam_front)."""
    levels: str = "Easy,Hard"
    """Comma-separated difficulty levels to convert ('Easy', 'Hard'; MonST3R trains on Hard only)."""
    fx: float = 0.0
    """Focal length x (pixels) of the native images; 0 = the release's (320 for v1 and v2)."""
    fy: float = 0.0
    """Focal length y (pixels); 0 = the release's (320)."""
    cx: float = 0.0
    """Principal point x as the release states it; 0 = the release's (320 at 640 wide)."""
    cy: float = 0.0
    """Principal point y as the release states it; 0 = the release's (v1 240 at 480 high, v2 320 at 640)."""
    pixel_center: str = "raster"
    """Convention of cx, cy: 'raster' (cx = W / 2 is the image centre: OpenCV c = c - 0.5) or 'opencv'."""
    sky_depth_m: float = 1000.0
    """Depth at or above this (metres) is the sky sphere: written 0 with the sky bit."""
    baseline_m: float = 0.25
    """Expected position of the right camera along the left camera's +x axis (data_type.md)."""
    baseline_tolerance_m: float = 0.01
    """Largest deviation of the right camera's position in the left camera from (baseline_m, 0, 0)."""
    check_flow: bool = True
    """Compare the release's left optical flow (where present) with the depth + pose reprojection."""
    flow_valid_value: int = 0
    """Value of the flow mask at valid pixels (unverified; the release only says the mask masks out)."""

    def __post_init__(self):
        super().__post_init__()
        cams = self.camera_list
        if len(set(cams)) != len(cams) or any(c not in CAMERAS + CAMERAS_V2 for c in cams):
            raise ValueError(
                f"option cameras must be a comma-separated subset of {CAMERAS} (v1) or {CAMERAS_V2} (v2), "
                f"got {self.cameras!r}"
            )
        lv = [v.strip() for v in self.levels.split(",")]
        if not lv or len(set(lv)) != len(lv) or any(v not in LEVELS for v in lv):
            raise ValueError(f"option levels must be a comma-separated subset of {LEVELS}, got {self.levels!r}")
        if self.pixel_center not in ("raster", "opencv"):
            raise ValueError(f"option pixel_center must be 'raster' or 'opencv', got {self.pixel_center!r}")
        if not (self.fx >= 0 and self.fy >= 0 and self.sky_depth_m > 0 and self.baseline_m > 0):
            raise ValueError("tartanair options: fx, fy >= 0 (0 = the release's), sky_depth_m and baseline_m > 0")
        if not self.baseline_tolerance_m > 0 or not 0 <= self.flow_valid_value <= 255:
            raise ValueError("tartanair options: baseline_tolerance_m must be > 0, flow_valid_value in 0..255")

    @property
    def camera_list(self) -> list[str]:
        return [c.strip() for c in self.cameras.split(",") if c.strip()]

    def cameras_for(self, layout: str) -> list[str]:
        """The cameras to convert in a trajectory of ``layout`` ('v1' / 'v2')."""
        own = CAMERAS if layout == "v1" else CAMERAS_V2
        chosen = self.camera_list or (["left", "right"] if layout == "v1" else ["lcam_front", "rcam_front"])
        return [c for c in chosen if c in own]


def stereo_pairs(cams: list[str]) -> list[tuple[str, str]]:
    """(left, right) camera pairs among ``cams``: v1 (left, right), v2 (lcam_X, rcam_X)."""
    pairs = [("left", "right")] + [(c, "r" + c[1:]) for c in CAMERAS_V2 if c.startswith("l")]
    return [(a, b) for a, b in pairs if a in cams and b in cams]


def decode_depth_png(bgra: np.ndarray) -> np.ndarray:
    """(H, W) float32 of a TartanAir v2 depth PNG read by OpenCV (H, W, 4 uint8): the four bytes of each pixel,
    in the order OpenCV returns them, are one little-endian float32 (tartanairpy reader.py:43, docs/modalities.rst:68-78)."""
    return np.ascontiguousarray(bgra).view("<f4")[..., 0]


def parse_pose_file(path: Path) -> np.ndarray:
    """(T, 4, 4) world_from_cam with NED camera axes from a TartanAir pose file (``tx ty tz qx qy qz qw`` per
    line; blank lines ignored)."""
    rows = []
    for i, line in enumerate(read_text(path, "pose file").splitlines(), start=1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 7:
            raise ConversionError(path, f"line {i} has {len(parts)} values, expected 7 (tx ty tz qx qy qz qw)")
        try:
            v = np.array([float(p) for p in parts])
        except ValueError:
            raise ConversionError(path, f"line {i}: not numeric: {line.strip()!r}") from None
        if not np.all(np.isfinite(v)) or abs(np.linalg.norm(v[3:]) - 1.0) > 1e-3:
            raise ConversionError(path, f"line {i}: non-finite values or a quaternion of norm != 1: {line.strip()!r}")
        rows.append(v)
    if not rows:
        raise ConversionError(path, "pose file: no poses")
    v = np.stack(rows)
    out = np.broadcast_to(np.eye(4), (len(v), 4, 4)).copy()
    out[:, :3, :3] = geometry.quat_to_rotmat(v[:, 3:], "xyzw")
    out[:, :3, 3] = v[:, :3]
    return out


class _Camera:
    """One camera of a trajectory: its frame files, checked complete, and its OpenCV poses."""

    def __init__(self, d: Path, cam: str, layout: str):
        self.d, self.cam, self.layout = d, cam, layout
        img_dir = d / f"image_{cam}"
        frames = {}
        for p in img_dir.glob(f"*_{cam}.png"):
            stem = p.name[: -len(f"_{cam}.png")]
            if stem.isdigit():
                frames[int(stem)] = p
        if not frames:
            raise ConversionError(img_dir, f"no image_{cam}/NNNNNN_{cam}.png files")
        idx = sorted(frames)
        if idx != list(range(len(idx))):
            gaps = sorted(set(range(idx[-1] + 1)) - set(idx))[:5]
            raise ConversionError(img_dir, f"missing frame(s) {gaps} (frames must be 000000..{idx[-1]:06d})")
        self.T = len(idx)
        pose_path = d / f"pose_{cam}.txt"
        ned = parse_pose_file(pose_path)
        if len(ned) != self.T:
            raise ConversionError(pose_path, f"mismatched counts: {len(ned)} poses, {self.T} image_{cam} frames")
        self.world_from_cam = geometry.ned_to_opencv_world_from_cam(ned)

    def image(self, t: int) -> Path:
        return self.d / f"image_{self.cam}" / f"{t:06d}_{self.cam}.png"

    def depth(self, t: int) -> Path:
        ext = "npy" if self.layout == "v1" else "png"
        return self.d / f"depth_{self.cam}" / f"{t:06d}_{self.cam}_depth.{ext}"


class TartanAirConverter(Converter):
    name = "tartanair"
    Options = TartanAirOptions

    def scenes(self) -> list[str]:
        """``<env>/<level>/P<nnn>`` for every trajectory folder with an image folder, the environments at
        the root or one level deeper; with ``--split``, the manifest split's trajectories."""
        found = set()
        levels = {d for v in self.options.levels.split(",") for d in LEVEL_DIRS[v.strip()]}
        for pattern in ("*/*/*", "*/*/*/*"):
            for p in self.root.glob(pattern):
                if p.parent.name in levels and TRAJ_RE.match(p.name) and p.is_dir():
                    if any((p / f"image_{c}").is_dir() for c in CAMERAS + CAMERAS_V2):
                        found.add(str(p.relative_to(self.root)))
        found = sorted(found)
        if self.options.split:
            wanted = self.split_spec(self.options.split)["scenes"]
            by_tail = {"/".join(s.split("/")[-3:]): s for s in found}
            missing = [s for s in wanted if s not in by_tail]
            if missing:
                raise ValueError(
                    f"split {self.options.split!r} lists trajectories missing under {self.root}: {missing}"
                )
            found = sorted(by_tail[s] for s in wanted)
        if not found:
            raise ValueError(
                f"no TartanAir trajectories under {self.root} (expected <env>/Easy|Hard/P000/image_left/000000_left.png, "
                "or v2 <env>/Data_easy|Data_hard/P000/image_lcam_front/000000_lcam_front.png)"
            )
        return found

    def scene_name(self, scene: str) -> str:
        from ..format import sanitize_name

        return sanitize_name("-".join(scene.split("/")[-3:]))

    def coverage(self) -> Coverage:
        return Coverage.of(metric=True, rgb="dense", depth="dense", intrinsics="dense", pose="dense")

    def extra_meta(self) -> dict:
        return {"depth_units": "m", "pixel_center": self.options.pixel_center, "source_version": "TartanAir v1 / v2"}

    @staticmethod
    def layout_of(d: Path) -> str:
        """'v2' for a trajectory under ``Data_easy`` / ``Data_hard`` or with ``image_<l|r>cam_*`` folders, else 'v1'."""
        if d.parent.name.startswith("Data_") or any((d / f"image_{c}").is_dir() for c in CAMERAS_V2):
            return "v2"
        return "v1"

    def native_K(self, layout: str = "v1") -> np.ndarray:
        o = self.options
        fx, fy, cx, cy = (v or r for v, r in zip((o.fx, o.fy, o.cx, o.cy), RELEASE_K[layout]))
        shift = 0.5 if o.pixel_center == "raster" else 0.0
        return geometry.make_K(fx, fy, cx - shift, cy - shift)

    def convert_scene(self, scene: str, writer: SceneWriter) -> dict:
        o = self.options
        d = self.root / scene
        layout = self.layout_of(d)
        wanted = o.cameras_for(layout)
        cams, absent = [], []
        for c in wanted:
            if (d / f"image_{c}").is_dir():
                cams.append(_Camera(d, c, layout))
            else:
                absent.append(c)
        if not cams:
            raise ConversionError(d, f"none of the cameras {wanted} ({layout} layout) has an image folder")
        stats: dict = {
            "layout": layout,
            "frames": {c.cam: c.T for c in cams},
            "cameras": [c.cam for c in cams],
            "cameras_absent": absent,
        }
        by_name = {c.cam: c for c in cams}
        for a, b in stereo_pairs(list(by_name)):
            stats[f"{b}_in_{a}_m"] = self._check_baseline(by_name[a], by_name[b])
        K_native = self.native_K(layout)
        fps = FPS_V2 if layout == "v2" else None
        counts = {"sky": 0, "invalid": 0}
        flow_err: list[np.ndarray] = []
        flow_pairs = 0
        offset = 0
        for cam in cams:
            first = read_png_rgb(cam.image(0), what=f"image_{cam.cam}")
            H, W = first.shape[:2]
            if not (0 <= K_native[0, 2] < W and 0 <= K_native[1, 2] < H):
                raise ConversionError(
                    cam.image(0), f"principal point {K_native[:2, 2].tolist()} outside the {W}x{H} image (--cx/--cy?)"
                )
            size = target_size(W, H, o.max_side)
            K = geometry.resize_K(K_native, *scale_factors((W, H), size))

            def frame(t: int, cam=cam, H=H, W=W, size=size, K=K) -> FrameSample:
                rgb = read_png_rgb(cam.image(t), (H, W), f"image_{cam.cam}")
                z, sky = self._depth(cam, t, (H, W), counts)
                if o.check_flow and cam.cam == "left" and t + 1 < cam.T:  # v1 ships flow for the left camera
                    err = self._flow_error(cam, t, z)
                    if err is not None:
                        flow_err.append(err)
                mask = mask_bits(z > 0, sky=sky)
                return FrameSample(
                    rgb=resize_rgb(rgb, size),
                    K_pix=K,
                    world_from_cam=cam.world_from_cam[t],
                    frame_index=t,
                    timestamp=None if fps is None else t / fps,
                    depth_z=resize_nearest(z, size),
                    mask=resize_nearest(mask, size),
                    source_files=[str(p.relative_to(self.root)) for p in (cam.image(t), cam.depth(t))],
                    extra={"camera": cam.cam},
                )

            n = 0
            for clip in video_clips(self.scene_name(scene), LazyFrames(cam.T, frame), o):
                writer.add_clip(set_covisibility(ClipSample(clip.clip_id + offset, clip.frames, clip.kind), False))
                n += 1
            offset += n
            stats["size"] = list(size)
        flow_pairs = len(flow_err)
        cat = np.concatenate(flow_err) if flow_err else np.zeros(0)
        stats.update(
            clips=offset,
            sky_pixels=counts["sky"],
            invalid_depth_values=counts["invalid"],
            flow_check={
                "pairs": flow_pairs,
                "pixels": int(cat.size),
                "median_px": float(np.median(cat)) if cat.size else None,
                "p99_px": float(np.percentile(cat, 99)) if cat.size else None,
            },
        )
        return stats

    def _depth(self, cam: _Camera, t: int, shape: tuple[int, int], counts: dict) -> tuple[np.ndarray, np.ndarray]:
        path = cam.depth(t)
        if cam.layout == "v1":
            raw = read_npy(path, "depth", kinds="f", shape=shape).astype(np.float32)
        else:
            raw = decode_depth_png(read_png(path, np.uint8, 4, shape, "depth"))
        sky = np.isfinite(raw) & (raw >= self.options.sky_depth_m)
        valid = np.isfinite(raw) & (raw > 0) & ~sky
        counts["sky"] += int(sky.sum())
        counts["invalid"] += int((~valid & ~sky).sum())
        return np.where(valid, raw, 0.0).astype(np.float32), sky

    def _check_baseline(self, left: _Camera, right: _Camera) -> list[float]:
        o = self.options
        if left.T != right.T:
            raise ConversionError(
                right.d / "pose_right.txt", f"mismatched counts: {right.T} right, {left.T} left frames"
            )
        rel = geometry.invert_rigid(left.world_from_cam) @ right.world_from_cam
        dev = np.abs(rel[:, :3, 3] - [o.baseline_m, 0.0, 0.0]).max(axis=1)
        if dev.max() > o.baseline_tolerance_m:
            t = int(dev.argmax())
            raise ConversionError(
                right.d / f"pose_{right.cam}.txt",
                f"the right camera sits at {rel[t, :3, 3].round(4).tolist()} in the left camera at frame {t}, "
                f"expected ({o.baseline_m}, 0, 0) within {o.baseline_tolerance_m} m: not NED camera poses?",
            )
        return rel[:, :3, 3].mean(axis=0).tolist()

    def _flow_error(self, cam: _Camera, t: int, z: np.ndarray) -> np.ndarray | None:
        """|release flow - reprojected flow| (px) at the valid non-sky pixels of left frame t, or None
        without the flow files."""
        base = cam.d / "flow" / f"{t:06d}_{t + 1:06d}"
        fpath, mpath = Path(f"{base}_flow.npy"), Path(f"{base}_mask.npy")
        if not fpath.is_file():
            return None
        H, W = z.shape
        flow = read_npy(fpath, "optical flow", "f", (H, W, 2)).astype(np.float64)
        ok = z > 0
        if mpath.is_file():
            ok &= read_npy(mpath, "flow mask", "ui", (H, W)) == self.options.flow_valid_value
        K = self.native_K()
        X = geometry.unproject_depth_z(z, K, cam.world_from_cam[t])
        uv, z2 = geometry.project(geometry.transform_points(geometry.invert_rigid(cam.world_from_cam[t + 1]), X), K)
        ok &= (z2 > 0) & np.all(np.isfinite(flow), axis=-1)
        return np.linalg.norm(flow - (uv - geometry.pixel_grid(H, W)), axis=-1)[ok]
