"""Session fixtures: a converted synthetic dataset (video clips with rigid and non-rigid motion, tracks,
Doppler) and a hand-built static multi-view dataset (static_zero flow, covisibility, non-metric,
no inst/tracks/Doppler), both small (helpers: loader_testlib.py)."""

from __future__ import annotations

import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from datagen import geometry  # noqa: E402
from datagen.format import MASK_VALID, ClipSample, Coverage, FrameSample, SceneWriter  # noqa: E402
from datagen.format.index import build_index, scene_record_path, write_json_atomic  # noqa: E402

# Synthetic converter settings of the fixture (the scenes are regenerated from them for ground truth).
SYNTH = dict(num_scenes=2, width=64, height=48, num_frames=16, clip_length=4)


@pytest.fixture(scope="session")
def data_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("data")
    from datagen.convert import run

    argv = ["--dataset", "synthetic", "--out", str(root / "synthetic"), "--no-progress", "--max-shard-mb", "0.05"]
    for k, v in SYNTH.items():
        argv += ["--" + k.replace("_", "-"), str(v)]
    assert run(argv) == 0
    _write_static_multiview(root / "static")
    return root


@pytest.fixture(scope="session")
def synth_scenes(data_root):
    """The converter's scenes with their exact ground truth, by scene name."""
    from datagen.synthetic import SceneConfig, generate_scene

    return {
        f"synth{i:04d}": generate_scene(
            SceneConfig(seed=i, width=SYNTH["width"], height=SYNTH["height"], num_frames=SYNTH["num_frames"]),
            name=f"synth{i:04d}",
        )
        for i in range(SYNTH["num_scenes"])
    }


def _write_static_multiview(out: Path) -> None:
    """12 views of a static synthetic world, 3 per multiview clip, one clip per shard, written by hand."""
    from datagen.synthetic import SceneConfig, generate_scene

    sc = generate_scene(SceneConfig(seed=7, width=64, height=48, num_frames=12, num_rigid=0, num_nonrigid=0))
    cov = Coverage.of(
        metric=False, rgb="dense", depth="dense", intrinsics="dense", pose="dense", scene_flow="static_zero"
    )
    fields = ("frame.json", "rgb.jpg", "depth.exr", "mask.png")
    with SceneWriter(out, "static", "world7", fields, cov, max_shard_bytes=40_000) as w:
        for c, frames in enumerate([[0, 1, 2], [3, 4, 5], [6, 7, 8], [9, 10, 11]]):
            samples = []
            for j, t in enumerate(frames):
                covis = {
                    k: geometry.covisibility_score(
                        sc.depth_z[t],
                        sc.K_pix[t],
                        sc.world_from_cam[t],
                        sc.depth_z[t2],
                        sc.K_pix[t2],
                        sc.world_from_cam[t2],
                    )
                    for k, t2 in enumerate(frames)
                    if k != j
                }
                samples.append(
                    FrameSample(
                        rgb=sc.rgb[t],
                        K_pix=sc.K_pix[t],
                        world_from_cam=sc.world_from_cam[t],
                        frame_index=t,
                        depth_z=sc.depth_z[t],
                        mask=np.where(sc.depth_z[t] > 0, MASK_VALID, 0).astype(np.uint8),
                        covisibility=covis,
                    )
                )
            w.add_clip(ClipSample(c, samples, kind="multiview"))
    write_json_atomic(
        scene_record_path(out, "world7"),
        {"scene": "world7", "status": "done", "shards": [s.to_json() for s in w.shards]},
    )
    write_json_atomic(out / "index.json", build_index(out, "static", None, list(fields), cov.to_json()))
