"""Views for the DUSt3R family (DUSt3R, MASt3R, MonST3R, CUT3R, St4RTrack) from our shards.

Their datasets subclass ``BaseStereoViewDataset`` and implement ``_get_views(idx, resolution, rng)``
returning a list of view dicts (naver/dust3r 971df0a, ``dust3r/datasets/base/base_stereo_view_dataset.py``
line 60; an example, ``dust3r/datasets/co3d.py`` lines 129-137)::

    class OurShards(BaseStereoViewDataset):
        def __init__(self, *args, ROOT, **kwargs):
            super().__init__(*args, **kwargs)
            self.views = ClipViews(ROOT)
        def __len__(self):
            return len(self.views)
        def _get_views(self, idx, resolution, rng):
            return self.views.get_views(idx, resolution=resolution, num_views=self.num_views, rng=rng)

A view dict holds exactly what their base class reads (its ``__getitem__``, lines 83-114):

=====================  ==========================================================================
``img``                PIL RGB image, ``resolution`` (or its transpose for a portrait window)
``depthmap``           (H, W) float32 planar z in the shards' units, 0 = invalid (no NaN: line 100)
``camera_pose``        (4, 4) float32 camera-to-world, OpenCV axes (x right, y down, z forward)
``camera_intrinsics``  (3, 3) float32 pixels at the returned size, OpenCV pixel centres (their
                       ``depthmap_to_camera_coordinates``, ``dust3r/utils/geometry.py`` 165-197, puts
                       pixel (u, v) at ``(u - cx) z / fx``: integer centres, as the shards)
``dataset``            dataset name (str); ``label`` the scene (str); ``instance`` the frame's shard key
                       (``__key__`` of its frame sample, str)
=====================  ==========================================================================

and none of what the base class computes (``pts3d``, ``valid_mask``: asserted absent, lines 85, 98-99;
``true_shape``, ``idx``, ``rng``). Every array's dtype passes their ``is_good_type`` (line 184-190).
The crop and resize follow their ``_crop_resize_if_necessary`` (``loaders.interop.common``).

4D extras, only when asked (``extras=``), each failing when the dataset lacks the quantity:

=======================  ========================================================================
``dynamic_mask``         (H, W) bool, moving surface (mask bit 2); MonST3R's key (its
                         ``dust3r/datasets/sintel.py`` line 215, Junyi42/monst3r 574cc77)
``scene_flow``           ``scene_flow_to_ref`` (H, W, 3) float32 world, X(t_ref) - X(t_view) of the
                         point at each pixel (ref = view 0), ``scene_flow_valid`` (H, W) bool
                         (``Clip.scene_flow``; unknown flow is False, never 0)
``tracks``               ``track_uv`` (N, 2) float32 output pixels, ``track_xyz`` (N, 3) float32 world,
                         ``track_visible`` (N,) bool (also inside the output), ``track_valid`` (N,)
                         bool; row n is the same point in every view of the clip
=======================  ========================================================================
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .common import (
    check_extras,
    choose_frames,
    dynamic_mask,
    geometry_view,
    principal_point_box,
    scene_flow_to,
    tracks_view,
)
from .index import ClipIndex


def clip_views(
    clip,
    frames: list[int],
    resolution,
    rng: np.random.Generator | None,
    extras=(),
    allow_upscale: bool = False,
    orient: bool = True,
) -> tuple[list[dict], list[dict]]:
    """The DUSt3R view dicts of ``frames`` (view 0 = reference) of one clip, plus per view the geometry in
    float64 (``K_pix``, ``world_from_cam``, ``mask``) that MapAnything's and VGGT's adapters also use.
    ``orient``: the DUSt3R family's W >= H rule and portrait swap (MapAnything has neither)."""
    extras = check_extras(clip, extras)
    views, raw = [], []
    for i in frames:
        box = principal_point_box(clip, i, resolution, rng, orient=orient, allow_upscale=allow_upscale)
        g = geometry_view(clip, i, box)
        v = {
            "img": g["rgb"],
            "depthmap": g["depth_z"],
            "camera_pose": g["world_from_cam"].astype(np.float32),
            "camera_intrinsics": g["K_pix"].astype(np.float32),
            "dataset": clip.dataset,
            "label": clip.scene,
            "instance": clip.keys[i],
        }
        if "dynamic_mask" in extras:
            v["dynamic_mask"] = dynamic_mask(g["mask"])
        if "scene_flow" in extras:
            v["scene_flow_to_ref"], v["scene_flow_valid"] = scene_flow_to(clip, i, frames[0], box)
        if "tracks" in extras:
            v.update(tracks_view(clip, i, box))
        views.append(v)
        raw.append({"box": box, **g})
    return views, raw


class ClipViews:
    """Map-style over the clips of one converted dataset folder (``index.json`` beside ``shards/``).

    ``len(ds)`` clips; ``ds.get_views(idx, resolution=(W, H), num_views=N, rng=generator)`` the N view
    dicts of clip ``idx`` (module docstring). ``extras`` (per call, or the default given here): any of
    ``dynamic_mask``, ``scene_flow``, ``tracks``. ``allow_upscale``: enlarge when the clip's frames are
    smaller than the resolution (refused by default)."""

    def __init__(self, dataset_dir: str | Path, extras=(), allow_upscale: bool = False):
        self.index = ClipIndex(dataset_dir)
        self.extras = tuple(extras)
        self.allow_upscale = allow_upscale

    def __len__(self) -> int:
        return len(self.index)

    def clip(self, idx: int):
        return self.index.clip(idx)

    def get_views(
        self, idx: int, resolution, num_views: int = 2, rng: np.random.Generator | None = None, frames=None, extras=None
    ) -> list[dict]:
        """Views of ``num_views`` distinct frames of clip ``idx`` drawn with ``rng`` (in clip order; or the
        clip positions ``frames``), cropped and resized to ``resolution`` (W, H), W >= H."""
        clip = self.index.clip(idx)
        chosen = choose_frames(clip, num_views, rng, frames)
        return clip_views(clip, chosen, resolution, rng, self.extras if extras is None else extras, self.allow_upscale)[
            0
        ]
