"""Exports of converted datasets into other projects' layouts: ``python -m datagen.export FORMAT SHARDS_DIR OUT_DIR``.

Formats (registry :data:`EXPORTERS`, name -> module with ``add_arguments(parser)`` and ``run(args) -> int``):

- ``tapvid3d``: one TAPVid-3D ``.npz`` per clip, in tapnet's layout (:mod:`datagen.export.tapvid3d`).
"""

from __future__ import annotations

from . import tapvid3d

EXPORTERS = {"tapvid3d": tapvid3d}

__all__ = ["EXPORTERS"]
