"""Spring (Mehl et al., CVPR 2023; Blender renders of the open movie "Spring") -> shard format v2.

Per frame and camera of the train split: an image (1920 x 1080), metric planar depth from the disparity,
K and the camera-to-world pose; a dynamic mask and sparse scene flow (two-frame tracks) from the forward
optical flow and disparity change. The test split ships no disparity, flow or poses and is not read.

``--root`` is the Spring folder holding ``train/``::

    train/<seq>/frame_left/frame_left_%04d.png         RGB PNG, frames numbered from 1
                frame_right/frame_right_%04d.png
                disp1_left/disp1_left_%04d.dsp5         HDF5 'disparity' (2H, 2W): disparity at time t
                disp1_right/disp1_right_%04d.dsp5
                disp2_FW_left/disp2_FW_left_%04d.dsp5   disparity at t + 1 of the point seen at t (BW: t - 1)
                flow_FW_left/flow_FW_left_%04d.flo5     HDF5 'flow' (2H, 2W, 2): optical flow t -> t + 1
                (likewise ..._right, and disp2_BW_* / flow_BW_*)
                cam_data/intrinsics.txt                 one line per frame: fx fy cx cy (image pixels)
                cam_data/extrinsics.txt                 one line per frame: 16 values, a row-major 4 x 4
                (maps/, cam_data/focaldistance.txt: not read)

A scene is ``train/<seq>`` (key name ``train-<seq>``). Both cameras are written, each as its own ``video``
clips (left first), frame.json saying ``camera`` (as vkitti2).

Sources, file:line at a commit: cv-stuttgart/spring_utils @9e9ff91 (``dataloader.py``, ``pointcloud.py``),
cv-stuttgart/flow_library @8454aed (``flow_IO.py``, ``flow_utils.py``), cv-stuttgart/springwebsite @bbfabe8
(``springeval/templates/springeval/faq.html``, below "FAQ"), Junyi42/monst3r @574cc77
(``dust3r/datasets/spring_dataset.py``, below "MonST3R"):

* layout and names: dataloader.py:35, 47-60, 120, 206-210; frames numbered from 1 (range(1, n + 1),
  dataloader.py:100); intrinsics line ``frame - 1`` holds frame ``frame`` (pointcloud.py:76);
* HDF5: ``.dsp5`` holds the dataset 'disparity', ``.flo5`` 'flow' (flow_IO.py:236-241, 404-409);
* 2x ground truth: "given in 4K (double the spatial resolution per dimension), the ground truth vectors
  (disparities, optical flow) relate to the images in full HD resolution" (FAQ:191): values are in image
  pixels; the official loader samples them to image pixels by ``gt[::2, ::2]`` (dataloader.py:62-64, 122-124,
  212-216; MonST3R:174 does the same), which we follow. The sample ``[2r, 2c]`` is the 4K pixel whose centre
  lies a quarter image pixel up and left of image pixel (c, r): the depth map stores it at (c, r) as the
  loader does, and the scene-flow tracks start at its exact position (c - 0.25, r - 0.25). A ground-truth
  array that is not exactly twice the image size fails the scene;
* depth: ``Z = fx B / d`` with fx of intrinsics.txt and B = 0.065 m, "always" (FAQ:187, 195;
  pointcloud.py:9-16); "infinitely distant sky pixels" have zero disparity (FAQ:187) -> depth 0 + the sky bit;
  NaN ground truth occurs "very occasionally" and is ignored (FAQ:199-200) -> invalid. The disparity is
  stored positive for both cameras (dataloader.py:126-128 negates the left one for its own sign);
* intrinsics: per frame (zoom changes them, FAQ:195); ``fx fy cx cy`` used as pixel coordinates with
  integer pixel centres by flow_utils.py:17-30 (``x - cx`` at integer x): ``--pixel-center opencv``
  (default) keeps them; ``raster`` subtracts 0.5 (the Blender renders' own convention is not stated);
* poses: extrinsics.txt is read as the LEFT camera's world-to-camera, OpenCV axes: MonST3R inverts the
  4 x 4 to its camera pose (MonST3R:163-164) and uses it with OpenCV unprojection; no primary source states
  it (unverified). The rig is "orthoparallel" with baseline 0.065 m (FAQ:195): the right camera is the
  left one moved ``baseline_m`` along its +x axis (the left-to-right disparity is negative,
  dataloader.py:126-128, so the right camera sits to the right);
* scene flow: at each valid pixel of frame t (disp1 > 0, disp2_FW > 0, flow finite), the point
  ``X_t = unproject((c - 0.25, r - 0.25), fx_t B / disp1)`` moves to ``X_t+1 = unproject(uv + flow,
  fx_t+1 B / disp2_FW)`` in camera t + 1 (the Spring scene-flow definition: disparity at t + 1 of the point
  seen at t, flow_IO / dataloader.py:206-216). A seeded subset of ``--flow-points`` such pixels per frame
  becomes two-frame tracks (valid at t and t + 1 only; visible at t + 1 where its depth agrees with
  disp1 at t + 1 within ``--visibility-rel-tol``), which give sparse scene flow between consecutive frames
  (``--clip-stride 1``). The backward files are not read;
* dynamic mask: a pixel is dynamic where its world motion to t + 1 exceeds ``--moving-threshold-m``
  (the last frame: to t - 1 through the backward files where present);
* timestamps: no frame rate is stated by the sources read: ``timestamp`` null.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import geometry
from ..clips import stable_seed
from ..format import ClipSample, Coverage, FrameSample, SceneWriter, mask_bits
from .base import ConversionError, Converter, ConvertOptions
from .common import (
    LazyFrames,
    resize_nearest,
    resize_rgb,
    resize_uv,
    scale_factors,
    set_covisibility,
    target_size,
    video_clips,
)
from .native_io import read_hdf5, read_png_rgb, read_text

CAMERAS = ("left", "right")
BASELINE_M = 0.065
#: Offset (image pixels) of the ground-truth sample [2r, 2c] from image pixel (c, r): its 4K pixel's centre.
GT_SAMPLE_OFFSET = -0.25


@dataclass(frozen=True)
class SpringOptions(ConvertOptions):
    cameras: str = "left,right"
    """Comma-separated cameras to convert ('left', 'right')."""
    pixel_center: str = "opencv"
    """Convention of intrinsics.txt's cx, cy: 'opencv' (as flow_utils.inv_project uses them) or 'raster'."""
    baseline_m: float = BASELINE_M
    """Stereo baseline (m) of depth = fx B / d and of the right camera's offset (Spring FAQ: always 0.065)."""
    flow_points: int = 2048
    """Two-frame scene-flow tracks sampled per frame and camera (seeded); 0 = no scene flow."""
    visibility_rel_tol: float = 0.02
    """A track is visible at t + 1 where its depth is within this fraction of the depth there."""
    moving_threshold_m: float = 0.005
    """World motion to the next frame (m) above which a pixel is dynamic."""

    def __post_init__(self):
        super().__post_init__()
        cams = [c.strip() for c in self.cameras.split(",")]
        if not cams or len(set(cams)) != len(cams) or any(c not in CAMERAS for c in cams):
            raise ValueError(f"option cameras must be a comma-separated subset of {CAMERAS}, got {self.cameras!r}")
        if self.pixel_center not in ("raster", "opencv"):
            raise ValueError(f"option pixel_center must be 'raster' or 'opencv', got {self.pixel_center!r}")
        if not (self.baseline_m > 0 and self.flow_points >= 0 and self.visibility_rel_tol > 0):
            raise ValueError("spring options: baseline_m > 0, flow_points >= 0 and visibility_rel_tol > 0 required")
        if not self.moving_threshold_m > 0:
            raise ValueError(f"option moving_threshold_m must be > 0, got {self.moving_threshold_m}")

    @property
    def camera_list(self) -> list[str]:
        return [c.strip() for c in self.cameras.split(",")]


def read_rows(path: Path, width: int, what: str) -> np.ndarray:
    """(N, width) float64 of a whitespace-separated text file, one row per frame (blank lines ignored)."""
    rows = []
    for i, line in enumerate(read_text(path, what).splitlines(), start=1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != width:
            raise ConversionError(path, f"line {i} has {len(parts)} values, expected {width}")
        try:
            rows.append([float(p) for p in parts])
        except ValueError:
            raise ConversionError(path, f"line {i}: not numeric: {line.strip()!r}") from None
    a = np.asarray(rows, np.float64).reshape(-1, width)
    if not len(a) or not np.all(np.isfinite(a)):
        raise ConversionError(path, f"{what}: no rows, or non-finite values")
    return a


def subsample_gt(a: np.ndarray, shape: tuple[int, int], path: Path, what: str) -> np.ndarray:
    """``a[::2, ::2]`` of a ground-truth array at twice the image size ``shape`` (H, W) (spring_utils'
    dataloader); any other size fails."""
    if a.shape[:2] != (2 * shape[0], 2 * shape[1]):
        raise ConversionError(
            path, f"{what} is {a.shape[1]}x{a.shape[0]}, expected twice the image size {2 * shape[1]}x{2 * shape[0]}"
        )
    return a[::2, ::2]


class _Sequence:
    """One train sequence: frame count, per-frame K (native pixels) and both cameras' poses."""

    def __init__(self, conv: "SpringConverter", scene: str):
        self.d, self.o, self.root = conv.root / scene, conv.options, conv.root
        cam_dir = self.d / "cam_data"
        self.T = None
        for cam in self.o.camera_list:
            n = len(list((self.d / f"frame_{cam}").glob(f"frame_{cam}_*.png")))
            if n == 0:
                raise ConversionError(self.d / f"frame_{cam}", f"no frame_{cam}/frame_{cam}_NNNN.png files")
            if self.T is not None and n != self.T:
                raise ConversionError(
                    self.d / f"frame_{cam}", f"mismatched counts: {n} frames, the other camera {self.T}"
                )
            self.T = n
        for t in range(1, self.T + 1):
            for cam in self.o.camera_list:
                if not self.image(cam, t).is_file():
                    raise ConversionError(self.image(cam, t), f"missing image (frames must be 0001..{self.T:04d})")
        intr = read_rows(cam_dir / "intrinsics.txt", 4, "intrinsics.txt")
        extr = read_rows(cam_dir / "extrinsics.txt", 16, "extrinsics.txt")
        for p, a in ((cam_dir / "intrinsics.txt", intr), (cam_dir / "extrinsics.txt", extr)):
            if len(a) != self.T:
                raise ConversionError(p, f"mismatched counts: {len(a)} rows, {self.T} frames")
        if not np.all(intr[:, :2] > 0):
            raise ConversionError(cam_dir / "intrinsics.txt", "non-positive focal length")
        shift = 0.5 if self.o.pixel_center == "raster" else 0.0
        self.K = np.stack([geometry.make_K(fx, fy, cx - shift, cy - shift) for fx, fy, cx, cy in intr])
        left_from_world = extr.reshape(-1, 4, 4)
        try:
            geometry.check_rigid(left_from_world, "extrinsics", atol=1e-4)
        except ValueError as e:
            raise ConversionError(cam_dir / "extrinsics.txt", str(e)) from e
        world_from_left = geometry.invert_rigid(left_from_world)
        offset = np.eye(4)
        offset[0, 3] = self.o.baseline_m
        self.world_from_cam = {"left": world_from_left, "right": world_from_left @ offset}

    def image(self, cam: str, t: int) -> Path:
        return self.d / f"frame_{cam}" / f"frame_{cam}_{t:04d}.png"

    def gt(self, kind: str, cam: str, t: int) -> Path:
        ext = "flo5" if kind.startswith("flow") else "dsp5"
        return self.d / f"{kind}_{cam}" / f"{kind}_{cam}_{t:04d}.{ext}"

    def disparity(self, kind: str, cam: str, t: int, shape: tuple[int, int]) -> np.ndarray:
        p = self.gt(kind, cam, t)
        return subsample_gt(read_hdf5(p, "disparity", f"{kind} disparity", ndim=2), shape, p, kind).astype(np.float64)

    def flow(self, direction: str, cam: str, t: int, shape: tuple[int, int]) -> np.ndarray:
        p = self.gt(f"flow_{direction}", cam, t)
        a = read_hdf5(p, "flow", "optical flow", ndim=3)
        if a.shape[2] != 2:
            raise ConversionError(p, f"optical flow has {a.shape[2]} channels, expected 2")
        return subsample_gt(a, shape, p, "optical flow").astype(np.float64)


class SpringConverter(Converter):
    name = "spring"
    Options = SpringOptions

    def scenes(self) -> list[str]:
        return self.split_folder_scenes(
            lambda d: [p.name for p in d.iterdir() if (p / "frame_left").is_dir() or (p / "frame_right").is_dir()],
            "Spring sequences",
            "<split>/<seq>/frame_left/frame_left_0001.png",
        )

    def coverage(self) -> Coverage:
        return Coverage.of(
            metric=True,
            rgb="dense",
            depth="dense",
            intrinsics="dense",
            pose="dense",
            scene_flow="sparse" if self.options.flow_points else "absent",
            tracks="sparse" if self.options.flow_points else "absent",
            dynamic_mask="dense",
        )

    def extra_meta(self) -> dict:
        return {
            "depth_units": "m",
            "pixel_center": self.options.pixel_center,
            "stereo_baseline_m": self.options.baseline_m,
            "gt_sampling": "gt[::2, ::2] of the 2x ground truth (spring_utils dataloader)",
            "tracks_kind": "two-frame scene-flow tracks (valid at t and t + 1) from disp1, disp2_FW and flow_FW",
            "source_version": "Spring v1.0 train split",
        }

    def convert_scene(self, scene: str, writer: SceneWriter) -> dict:
        o = self.options
        seq = _Sequence(self, scene)
        name = self.scene_name(scene)
        first = read_png_rgb(seq.image(o.camera_list[0], 1), what="image")
        H, W = first.shape[:2]
        size = target_size(W, H, o.max_side)
        sx, sy = scale_factors((W, H), size)
        stats: dict = {"frames": seq.T, "cameras": o.camera_list, "size": list(size)}
        counts = {"sky": 0, "invalid": 0, "flow_points": 0, "dynamic": 0}
        offset = 0
        for cam in o.camera_list:
            wfc = seq.world_from_cam[cam]
            depths: dict[int, tuple] = {}
            samples: dict[int, tuple] = {}

            def depth(t: int, cam=cam, depths=depths) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
                """(z, sky, valid) of frame t (0-based) at native resolution; the last two frames kept."""
                if t not in depths:
                    d1 = seq.disparity("disp1", cam, t + 1, (H, W))
                    with np.errstate(divide="ignore", invalid="ignore"):
                        z = seq.K[t][0, 0] * o.baseline_m / d1
                    sky = d1 == 0
                    valid = np.isfinite(z) & (z > 0) & ~sky
                    depths[t] = (np.where(valid, z, 0.0), sky, valid)
                    for k in sorted(depths)[:-2]:
                        del depths[k]
                return depths[t]

            def frame(t: int, cam=cam, wfc=wfc, samples=samples) -> FrameSample:
                rgb = read_png_rgb(seq.image(cam, t + 1), (H, W), "image")
                z, sky, valid = depth(t)
                counts["sky"] += int(sky.sum())
                counts["invalid"] += int((~valid & ~sky).sum())
                direction, t2 = ("FW", t + 1) if t + 1 < seq.T else ("BW", t - 1)
                dynamic = np.zeros((H, W), bool)
                srcs = [seq.image(cam, t + 1), seq.gt("disp1", cam, t + 1)]
                if 0 <= t2 < seq.T and seq.gt(f"flow_{direction}", cam, t + 1).is_file():
                    m = self._motion(seq, cam, direction, t, t2, z, valid, (H, W))
                    dynamic = m["moving"]
                    srcs += [seq.gt(f"disp2_{direction}", cam, t + 1), seq.gt(f"flow_{direction}", cam, t + 1)]
                    if direction == "FW" and o.flow_points:
                        samples[t] = self._sample(seq, cam, name, t, m, depth(t + 1)[0], (sx, sy))
                        counts["flow_points"] += len(samples[t][0])
                counts["dynamic"] += int(dynamic.sum())
                mask = mask_bits(valid, dynamic=dynamic, sky=sky)
                return FrameSample(
                    rgb=resize_rgb(rgb, size),
                    K_pix=geometry.resize_K(seq.K[t], sx, sy),
                    world_from_cam=wfc[t],
                    frame_index=t + 1,
                    timestamp=None,
                    depth_z=resize_nearest(z.astype(np.float32), size),
                    mask=resize_nearest(mask, size),
                    source_files=[str(p.relative_to(self.root)) for p in srcs],
                    extra={"camera": cam},
                )

            tracks = _ClipTracks(samples) if o.flow_points else None
            n_clips = 0
            for clip in video_clips(name, LazyFrames(seq.T, frame), o, tracks):
                writer.add_clip(set_covisibility(ClipSample(clip.clip_id + offset, clip.frames, clip.kind)))
                n_clips += 1
            offset += n_clips
        stats.update(
            clips=offset,
            sky_pixels=counts["sky"],
            invalid_depth_values=counts["invalid"],
            dynamic_pixels=counts["dynamic"],
            scene_flow_points_sampled=counts["flow_points"],
        )
        return stats

    def _sample(self, seq: _Sequence, cam: str, name: str, t: int, m: dict, z_next: np.ndarray, sxy) -> tuple:
        """A seeded subset of ``flow_points`` of frame t's valid forward motion: (X_t (N, 3), X_t+1 (N, 3) world,
        uv_t (N, 2), uv_t+1 (N, 2) output pixels, visible at t + 1 (N,))."""
        o = self.options
        rows, cols = np.nonzero(m["ok"])
        rng = np.random.default_rng(stable_seed(o.seed, name, cam, t))
        pick = np.sort(rng.choice(len(rows), size=min(o.flow_points, len(rows)), replace=False))
        rows, cols = rows[pick], cols[pick]
        H, W = z_next.shape
        uv2 = m["uv2"][rows, cols]
        c2, r2 = np.rint(uv2[:, 0]).astype(int), np.rint(uv2[:, 1]).astype(int)
        inside = (c2 >= 0) & (c2 < W) & (r2 >= 0) & (r2 < H)
        z_there = np.where(inside, z_next[np.clip(r2, 0, H - 1), np.clip(c2, 0, W - 1)], 0.0)
        z2 = m["z2"][rows, cols]
        vis2 = inside & (z_there > 0) & (np.abs(z_there - z2) <= o.visibility_rel_tol * z2)
        return (
            m["X_t"][rows, cols],
            m["X_2"][rows, cols],
            resize_uv(m["uv"][rows, cols], *sxy),
            resize_uv(uv2, *sxy),
            vis2,
        )

    def _motion(self, seq: _Sequence, cam: str, direction: str, t: int, t2: int, z, valid, shape) -> dict:
        """The world motion of frame t's ground-truth samples to frame t2 (= t +- 1) from disp2 and flow."""
        o = self.options
        n = t + 1
        d2 = seq.disparity(f"disp2_{direction}", cam, n, shape)
        flow = seq.flow(direction, cam, n, shape)
        H, W = shape
        uv = geometry.pixel_grid(H, W) + GT_SAMPLE_OFFSET
        with np.errstate(divide="ignore", invalid="ignore"):
            z2 = seq.K[t2][0, 0] * o.baseline_m / d2
        ok = valid & np.isfinite(z2) & (z2 > 0) & (d2 > 0) & np.all(np.isfinite(flow), axis=-1)
        wfc = seq.world_from_cam[cam]
        rays_t = np.concatenate([uv, np.ones((H, W, 1))], -1) @ np.linalg.inv(seq.K[t]).T
        X_t = geometry.transform_points(wfc[t], rays_t * np.where(ok, z, 0.0)[..., None])
        uv2 = uv + np.where(ok[..., None], flow, 0.0)
        rays_2 = np.concatenate([uv2, np.ones((H, W, 1))], -1) @ np.linalg.inv(seq.K[t2]).T
        X_2 = geometry.transform_points(wfc[t2], rays_2 * np.where(ok, z2, 0.0)[..., None])
        moving = ok & (np.linalg.norm(X_2 - X_t, axis=-1) > o.moving_threshold_m)
        return {"ok": ok, "uv": uv, "uv2": uv2, "X_t": X_t, "X_2": X_2, "z2": z2, "moving": moving}


class _ClipTracks:
    """The ``tracks`` argument of :func:`common.video_clips`, built per clip from the samples its frames
    left in ``samples`` ({frame t: what :meth:`SpringConverter._sample` returns}): indexing one of its four
    parts with a clip's frame indices gives that clip's (xyz, uv, visible, valid) over its L frames, each
    consecutive pair (t, t + 1) of the clip contributing frame t's samples as two-frame tracks. A
    sequence's tracks never sit in memory at once (video_clips builds a clip's frames before its tracks)."""

    def __init__(self, samples: dict):
        self.samples = samples
        self._key, self._arrays = None, None

    def __iter__(self):  # video_clips unpacks (xyz, uv, visible, valid) and indexes each with the clip's frames
        return iter([_Part(self, k) for k in range(4)])

    def build(self, idx) -> tuple[np.ndarray, ...]:
        key = tuple(int(i) for i in np.atleast_1d(idx))
        if key == self._key:
            return self._arrays
        L = len(key)
        parts = [(j, self.samples[t]) for j, t in enumerate(key[:-1]) if key[j + 1] == t + 1 and t in self.samples]
        N = sum(len(p[0]) for _, p in parts)
        xyz = np.zeros((L, N, 3))
        uv = np.full((L, N, 2), np.nan)
        visible = np.zeros((L, N), bool)
        valid = np.zeros((L, N), bool)
        at = 0
        for j, (X1, X2, uv1, uv2, vis2) in parts:
            s = slice(at, at + len(X1))
            xyz[j, s], xyz[j + 1, s] = X1, X2
            uv[j, s], uv[j + 1, s] = uv1, uv2
            visible[j, s], visible[j + 1, s] = True, vis2
            valid[j, s] = valid[j + 1, s] = True
            at += len(X1)
        for t in key:
            self.samples.pop(t, None)
        self._key, self._arrays = key, (xyz, uv, visible, valid)
        return self._arrays


class _Part:
    """One of the four arrays of :class:`_ClipTracks`, indexable by a clip's frame indices."""

    def __init__(self, parent: _ClipTracks, k: int):
        self.parent, self.k = parent, k

    def __getitem__(self, idx):
        return self.parent.build(idx)[self.k]
