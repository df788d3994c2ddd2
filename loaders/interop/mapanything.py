"""Views for MapAnything from our shards: the DUSt3R views plus what MapAnything's base dataset reads.

MapAnything's datasets subclass ``BaseDataset`` (facebookresearch/map-anything f7ebafb,
``mapanything/datasets/base/base_dataset.py``) and implement ``_get_views(idx, num_views_to_sample,
resolution)`` (line 172) returning view dicts as the DUSt3R family's (``img``, ``depthmap``,
``camera_pose`` cam2world, ``camera_intrinsics``, ``dataset``, ``label``, ``instance``: e.g.
``mapanything/datasets/wai/blendedmvs.py`` lines 155-167) with, optionally:

=======================  ========================================================================
``non_ambiguous_mask``   (H, W) bool, False on sky/far (mask bit 4) and invalid image content (bit 8);
                         read at base_dataset.py lines 512-514 and 549-552 (cast to valid_mask's dtype;
                         when absent they derive it from ``depthmap < 0``, lines 553-557)
``prior_depth_z``        (H, W) float32 planar depth prior (``priors=("depth",)``): the shards' depth,
                         0 where invalid; read at lines 508-510 and turned into
                         ``prior_depth_along_ray`` at 540-546
``is_metric_scale``      bool: the shards' depth coverage is metric
``is_synthetic``         bool: from :data:`SYNTHETIC` by dataset name (or given)
=======================  ========================================================================

The crop is the principal-point crop of :mod:`loaders.interop.common` at exactly the requested (W, H),
portrait or landscape: MapAnything's ``_set_resolutions`` (lines 181-209) has no W >= H assertion and its
``_crop_resize_if_necessary`` (lines 211-312) no portrait swap; it also skips the centred crop when the
window is not larger than the resolution (lines 256-259), which this adapter does not: its window is
always centred on the principal point. Their ``aug_crop`` (``self._rng.integers(0, aug_crop)`` pixels
added to the rescale target, lines 271-273) is applied when given (``aug_crop=``, pass the base class's
``self.aug_crop``), drawn per view from the generator passed to :meth:`MapAnythingViews.get_views`.
Their colour ``transform`` and ``data_norm_type`` stay in their ``__getitem__`` (lines 517-521); their
``__init__`` raises ``Unknown data_norm_type`` unless one is given (lines 96-112).

Their ``__getitem__`` overwrites ``is_metric_scale`` / ``is_synthetic`` from the dataset class's attributes
(lines 492-493), so a subclass sets ``self.is_metric_scale = views.is_metric_scale`` and
``self.is_synthetic = views.is_synthetic`` in its ``__init__``; the views carry the same values for
readers that use them directly. 4D extras as in :mod:`loaders.interop.dust3r`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .common import InteropError, check_zoom, choose_frames, non_ambiguous_mask
from .dust3r import clip_views
from .index import ClipIndex

#: Rendered / simulated datasets (True) and captured ones (False), by shard dataset name, one per registered
#: converter (a test keeps it complete). BlendedMVS counts as real, as MapAnything's own BlendedMVS class says
#: (``wai/blendedmvs.py`` line 57); its TartanAirV2 and MVS-Synth classes set ``self.is_synthetic = True`` in
#: their ``__init__`` (``wai/tav2_wb.py``, ``wai/mvs_synth.py``). Spring (Blender), SAIL-VOS 3D and MVS-Synth
#: (GTA V), Parallel Domain (its simulator), BEDLAM (Unreal) and OmniWorld-Game (game engines) are rendered;
#: Stereo4D and DynPose-100K are internet videos.
SYNTHETIC = {
    "synthetic": True,
    "pointodyssey": True,
    "dynamicreplica": True,
    "kubric": True,
    "kubric_gcd": True,
    "kubric_cotracker3": True,
    "vkitti2": True,
    "sintel": True,
    "lsfodyssey": True,
    "blendedmvs": False,
    "megadepth": False,
    "scannetpp": False,
    "bonn": False,
    "kitti_depth": False,
    "waymo_drivetrack": False,
    "tapvid3d": False,
    "paralleldomain4d": True,
    "sailvos3d": True,
    "tartanair": True,
    "spring": True,
    "mvssynth": True,
    "bedlam": True,
    "omniworld_game": True,
    "stereo4d": False,
    "dynpose100k": False,
}
PRIORS = ("depth",)


class MapAnythingViews:
    """Map-style over the clips of one converted dataset: ``get_views(idx, num_views, resolution, rng)``.

    ``is_synthetic``: None = look the dataset up in :data:`SYNTHETIC` (an unknown name fails); ``priors``:
    prior inputs to add (``"depth"`` -> ``prior_depth_z``); ``aug_crop``: theirs (module docstring)."""

    def __init__(
        self,
        dataset_dir: str | Path,
        extras=(),
        priors=(),
        is_synthetic: bool | None = None,
        allow_upscale: bool = False,
        aug_crop: int = 0,
    ):
        check_zoom(aug_crop, 0.0)
        self.index = ClipIndex(dataset_dir)
        self.extras, self.allow_upscale, self.aug_crop = tuple(extras), allow_upscale, int(aug_crop)
        unknown = [p for p in priors if p not in PRIORS]
        if unknown:
            raise InteropError(f"unknown priors {unknown}; known: {list(PRIORS)}")
        self.priors = tuple(priors)
        name = self.index.dataset
        if is_synthetic is None:
            if name not in SYNTHETIC:
                raise InteropError(
                    f"{self.index.root}: dataset {name!r} is not in loaders.interop.mapanything.SYNTHETIC; "
                    "pass is_synthetic=True/False"
                )
            is_synthetic = SYNTHETIC[name]
        self.is_synthetic = bool(is_synthetic)
        cov = self.index.info["coverage"]["depth"]
        if cov["kind"] == "absent":
            raise InteropError(f"{self.index.root}: dataset {name!r} has no depth: MapAnything views need a depthmap")
        self.is_metric_scale = bool(cov["metric"])

    def __len__(self) -> int:
        return len(self.index)

    def get_views(self, idx: int, num_views: int, resolution, rng: np.random.Generator, frames=None) -> list[dict]:
        clip = self.index.clip(idx)
        chosen = choose_frames(clip, num_views, rng, frames)
        views, raw = clip_views(
            clip, chosen, resolution, rng, self.extras, self.allow_upscale, "as_asked", aug_crop=self.aug_crop
        )
        for v, g in zip(views, raw):
            v["non_ambiguous_mask"] = non_ambiguous_mask(g["mask"])
            v["is_metric_scale"] = self.is_metric_scale
            v["is_synthetic"] = self.is_synthetic
            if "depth" in self.priors:
                v["prior_depth_z"] = v["depthmap"].copy()
        return views
