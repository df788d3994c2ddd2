"""A tiny native layout and its converter, to test the shared convert driver without a renderer.

Layout: <root>/<scene>/cameras.json {"K": 3x3, "world_from_cam": [T x 4x4]} and frame_%03d.npz with
`rgb` (H, W, 3) uint8 and `depth` (H, W) float32 (a fronto-parallel plane at 2 + scene index metres).
"""

import json
from pathlib import Path

import numpy as np

from datagen.clips import clip_windows
from datagen.converters.base import ConversionError, Converter, ConvertOptions
from datagen.format import ClipSample, Coverage, FrameSample


def write_toy_root(root: Path, n_scenes=3, n_frames=4, H=12, W=16):
    for s in range(n_scenes):
        d = root / f"scene.{s}"  # a dot: the driver must sanitise it
        d.mkdir(parents=True)
        poses = []
        for t in range(n_frames):
            T = np.eye(4)
            T[0, 3] = 0.05 * t
            poses.append(T.tolist())
            rng = np.random.default_rng(100 * s + t)
            np.savez(
                d / f"frame_{t:03d}.npz",
                rgb=rng.integers(0, 256, (H, W, 3), dtype=np.uint8),
                depth=np.full((H, W), 2.0 + s, np.float32),
            )
        (d / "cameras.json").write_text(
            json.dumps({"K": [[20, 0, 7.5], [0, 20, 5.5], [0, 0, 1]], "world_from_cam": poses})
        )


class ToyConverter(Converter):
    name = "toy"
    Options = ConvertOptions

    def scenes(self):
        return sorted(p.name for p in self.root.iterdir() if p.is_dir())

    def fields(self):
        return ("frame.json", "rgb.png", "depth.exr", "mask.png")

    def coverage(self):
        return Coverage.of(rgb="dense", depth="dense", intrinsics="dense", pose="dense", scene_flow="static_zero")

    def convert_scene(self, scene, writer):
        d = self.root / scene
        cams = json.loads((d / "cameras.json").read_text())
        n = len(cams["world_from_cam"])
        frames = []
        for t in range(n):
            f = d / f"frame_{t:03d}.npz"
            if not f.exists():
                raise ConversionError(f, "missing frame (cameras.json lists %d frames)" % n)
            try:
                with np.load(f, allow_pickle=False) as z:
                    rgb, depth = z["rgb"], z["depth"]
            except Exception as e:
                raise ConversionError(f, f"unreadable npz ({e})") from e
            if not np.all(np.isfinite(depth)):
                raise ConversionError(f, "non-finite depth")
            frames.append(
                FrameSample(
                    rgb=rgb,
                    K_pix=np.array(cams["K"], float),
                    world_from_cam=np.array(cams["world_from_cam"][t]),
                    frame_index=t,
                    depth_z=depth,
                    source_files=[f"{scene}/{f.name}"],
                )
            )
        for cid, idx in enumerate(clip_windows(n, self.options.clip_length, self.options.clip_stride)):
            writer.add_clip(ClipSample(cid, [frames[i] for i in idx], kind="video"))
        return {"frames": n}
