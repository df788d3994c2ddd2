"""One clean native-layout fixture per converter: a synthetic scene written in the dataset's layout with
the writer's defaults, and the converter arguments that convert it at its native size.

Used to justify ``datagen.audit``'s thresholds (bench/audit.py --clean: the largest value of every check
over the clean fixtures of every dataset) and by its false-alarm test. Static multi-view datasets
(BlendedMVS, MegaDepth, ScanNet++) get a scene without moving objects, as their releases hold.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from datagen.synthetic import SceneConfig, generate_scene

#: The datasets whose releases hold no moving objects.
STATIC_DATASETS = ("blendedmvs", "megadepth", "scannetpp")
#: The fixture writers that model rigid objects only.
RIGID_ONLY = ("kubric", "kubric_gcd", "kubric_cotracker3", "vkitti2", "tartanair", "spring", "mvssynth", "bedlam")


def _scene(dataset: str, seed: int, width: int, height: int, frames: int, name: str):
    static = dataset in STATIC_DATASETS
    cfg = SceneConfig(
        seed=seed,
        width=width,
        height=height,
        num_frames=frames,
        fps=10.0,
        num_rigid=0 if static else 2,
        num_nonrigid=0 if static or dataset in RIGID_ONLY else 1,
    )
    return generate_scene(cfg, name)


def _writer(dataset: str) -> Callable:
    """(scene, root) -> extra converter arguments, for one dataset (imports the writer lazily)."""
    import importlib

    def mod(name):
        return importlib.import_module(f"datagen.synthetic.native.{name}")

    def bonn(sc, root):
        K = mod("bonn").write_bonn(sc, root, "rgbd_bonn_audit")["K"]
        return ["--fx", repr(float(K[0, 0])), "--fy", repr(float(K[1, 1])), "--cx", repr(float(K[0, 2]))] + [
            "--cy",
            repr(float(K[1, 2])),
        ]

    writers = {
        "pointodyssey": lambda sc, root: (
            mod("pointodyssey").write_pointodyssey(sc, root, "train"),
            ["--track-cap", "0"],
        )[1],
        "dynamicreplica": lambda sc, root: (mod("dynamicreplica").write_dynamic_replica(sc, root, "valid"), [])[1],
        "kubric": lambda sc, root: (mod("kubric").write_kubric(sc, root), [])[1],
        "vkitti2": lambda sc, root: (mod("vkitti2").write_vkitti2(sc, root, "Scene01", "clone"), [])[1],
        "waymo_drivetrack": lambda sc, root: (mod("waymo_drivetrack").write_drivetrack(sc, root), ["--track-cap", "0"])[
            1
        ],
        "tapvid3d": lambda sc, root: (
            mod("tapvid3d").write_tapvid3d(sc, root / "adt", "adt", extrinsics=True),
            ["--track-cap", "0"],
        )[1],
        "blendedmvs": lambda sc, root: (mod("blendedmvs").write_blendedmvs(sc, root), [])[1],
        "megadepth": lambda sc, root: (mod("megadepth").write_megadepth(sc, root, "0015"), [])[1],
        "scannetpp": lambda sc, root: (mod("scannetpp").write_scannetpp(sc, root, "0a1b2c3d4e"), [])[1],
        "kitti_depth": lambda sc, root: (mod("kitti_depth").write_kitti_depth(sc, root, "val"), [])[1],
        "lsfodyssey": lambda sc, root: (
            mod("lsfodyssey").write_lsfodyssey(sc, root, "test", "seq_a"),
            ["--track-cap", "0"],
        )[1],
        "sintel": lambda sc, root: (mod("sintel").write_sintel(sc, root, "alley_1"), [])[1],
        "bonn": bonn,
        "paralleldomain4d": lambda sc, root: (mod("paralleldomain4d").write_paralleldomain4d(sc, root / "data"), [])[1],
        "sailvos3d": lambda sc, root: (mod("sailvos3d").write_sailvos3d(sc, root, "ah_3a_ext"), [])[1],
        "kubric_gcd": lambda sc, root: (
            mod("kubric").write_gcd(sc.model, root, 0, 2, sc.depth_z.shape[2], sc.depth_z.shape[1], len(sc.depth_z)),
            [],
        )[1],
        "kubric_cotracker3": lambda sc, root: (mod("kubric").write_cotracker(sc, root), [])[1],
        "tartanair": lambda sc, root: (
            mod("tartanair").write_tartanair(sc, root),
            mod("tartanair").raster_intrinsics(sc.K_pix[0]),
        )[1],
        "spring": lambda sc, root: (mod("spring").write_spring(sc, root), [])[1],
        "mvssynth": lambda sc, root: (mod("mvssynth").write_mvssynth(sc, root), [])[1],
        "bedlam": lambda sc, root: (mod("bedlam").write_bedlam(sc, root), [])[1],
        "stereo4d": lambda sc, root: (mod("stereo4d").write_stereo4d(sc, root), [])[1],
        "omniworld_game": lambda sc, root: (mod("omniworld_game").write_omniworld_game(sc, root), [])[1],
        "dynpose100k": lambda sc, root: (mod("dynpose100k").write_dynpose100k(sc, root, drop=()), [])[1],
    }
    return writers[dataset]


#: Datasets with a clean fixture here (every registered converter but ``synthetic``, which renders its own).
DATASETS = (
    "pointodyssey",
    "dynamicreplica",
    "kubric",
    "vkitti2",
    "waymo_drivetrack",
    "tapvid3d",
    "blendedmvs",
    "megadepth",
    "scannetpp",
    "kitti_depth",
    "lsfodyssey",
    "sintel",
    "bonn",
    "paralleldomain4d",
    "sailvos3d",
    "kubric_gcd",
    "kubric_cotracker3",
    "tartanair",
    "spring",
    "mvssynth",
    "bedlam",
    "stereo4d",
    "omniworld_game",
    "dynpose100k",
)


def clean_scene(dataset: str, seed: int = 0, width: int = 64, height: int = 48, frames: int = 6):
    """The synthetic scene a clean fixture of ``dataset`` is written from (static for the static
    multi-view datasets, rigid objects only where the writer models no others)."""
    return _scene(dataset, seed, width, height, frames, f"audit{seed:03d}")


def write_clean_fixture(
    dataset: str, root: str | Path, seed: int = 0, width: int = 64, height: int = 48, frames: int = 6, scene=None
) -> list[str]:
    """Write a clean synthetic scene of ``dataset`` (``scene``, by default :func:`clean_scene`) in its native
    layout under ``root``; returns the extra ``datagen.convert`` arguments (besides --dataset / --root /
    --out) that convert it at native size."""
    if dataset not in DATASETS:
        raise ValueError(f"no clean fixture for {dataset!r}; known: {DATASETS}")
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    sc = clean_scene(dataset, seed, width, height, frames) if scene is None else scene
    return ["--max-side", "0", *_writer(dataset)(sc, root)]
