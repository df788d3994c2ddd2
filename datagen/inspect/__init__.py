"""Look at a shard: ``python -m datagen.inspect PATH [--out sheet.png] [--glb cloud.glb] [--video tracks.mp4]
[--clip N] [--pair S T] [--max-frames 8]`` (at least one of --out, --glb, --video).

PATH is a shard ``.tar`` or a converted dataset folder (then the first shard of its ``index.json``), or the
object-store URL of either (``s3://...``, read through ``datagen.format.storage``);
``--clip`` picks the N-th clip of that shard, ``--pair`` the scene-flow frame pair within the clip
(default: first and last frame).

* The contact sheet (:mod:`.sheet`, at most 1,600 px wide) has one row per frame (up to ``--max-frames``,
  evenly spaced, the flow source always included), labelled on the left (dataset, scene and clip, frame,
  the flow pair's source / target), and the columns rgb (+ visible track dots), depth, mask bits, instance
  ids (one colour per object of the clip, the objects drawn counted), scene-flow magnitude (every row: its
  frame to the pair's target, the target's row back to the source; one scale), Doppler v_r (v_r < 0
  approaching, blue), with a colour bar (range and units) under each colour-mapped column; "no value" is a
  grey hatch; a header names dataset/scene/clip, size, coverage, every field and the colour legends (mask
  bits, Doppler sign, the hatch). Fields the dataset lacks give labelled blank tiles. No text is cut.
* ``--glb`` (:mod:`.cloud`) writes the clip's coloured world point cloud (GL_POINTS) and the pair's
  scene-flow vectors as line segments (GL_LINES) with trimesh.

* ``--video`` (:mod:`.video`) writes the clip's frames with its tracks drawn on them (a dot per visible
  track in the track's colour, fading trails over ``--trail`` frames) as an H.264 MP4 (imageio-ffmpeg,
  the optional extra ``viz``).

It prints what it wrote; bad input (options, missing path, empty shard, clip or frame index out of range,
format violations, nothing to export) is one line ``python -m datagen.inspect: error: ...`` naming the
path on stderr and exit status 2. For a 3D view over time, see ``python -m datagen.view``.
"""

from .cli import InspectError, load_clip, main, resolve_shard
from .cloud import clip_points, flow_vectors, write_glb
from .sheet import COLUMNS, Layout, TextBox, draw_colorbar, draw_legend, fit_text, put_text, render_sheet, tile_size

__all__ = [
    "COLUMNS",
    "InspectError",
    "Layout",
    "TextBox",
    "clip_points",
    "draw_colorbar",
    "draw_legend",
    "fit_text",
    "flow_vectors",
    "load_clip",
    "main",
    "put_text",
    "render_sheet",
    "resolve_shard",
    "tile_size",
    "write_glb",
]
