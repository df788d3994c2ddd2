"""Benchmark of shard format v2: frames/s to write and to read (decode every field), bytes per frame.

    python bench/format.py [--width 518 --height 392 --frames 16 --repeats 3]

Pinned to one core (sched_setaffinity + single-threaded OpenCV/OpenEXR). The frames come from a
synthetic 4D scene (rendered once, outside the timings), so the byte sizes reflect textured content.
Write = validate + encode + tar; read = tar scan + decode rgb, depth, mask, inst, tracks, doppler.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--width", type=int, default=518)
    p.add_argument("--height", type=int, default=392)
    p.add_argument("--frames", type=int, default=16)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--exr-compression", default="zip", choices=["zip", "zstd"])
    args = p.parse_args()

    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    import cv2
    import OpenEXR

    cv2.setNumThreads(1)
    OpenEXR.set_global_thread_count(1) if hasattr(OpenEXR, "set_global_thread_count") else None

    from datagen.converters import get_converter
    from datagen.format import SceneWriter, iter_clips

    conv_cls = get_converter("synthetic")
    opts = conv_cls.Options(
        num_scenes=1, width=args.width, height=args.height, num_frames=args.frames, clip_length=args.frames, max_side=0
    )
    conv = conv_cls(None, opts)

    # Capture the clip the converter builds (rendering + ground truth are not part of the timing).
    class Capture:
        clips = []

        def add_clip(self, clip):
            self.clips.append(clip)

    t0 = time.perf_counter()
    conv.convert_scene("synth0000", Capture())
    t_gen = time.perf_counter() - t0
    clips = Capture.clips
    n = sum(len(c.frames) for c in clips)

    write_s, read_s = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeats):
            out = Path(tmp) / f"r{r}"
            t0 = time.perf_counter()
            with SceneWriter(
                out,
                "synthetic",
                "synth0000",
                conv.fields(),
                conv.coverage(),
                extra_meta=conv.extra_meta(),
                exr_compression=args.exr_compression,
            ) as w:
                for c in clips:
                    w.add_clip(c)
            write_s.append(time.perf_counter() - t0)
            shard = out / w.shards[0].path
            t0 = time.perf_counter()
            for clip in iter_clips(shard):
                for i in range(len(clip)):
                    clip.frame(i, ["rgb", "depth", "mask", "inst", "tracks", "doppler"])
            read_s.append(time.perf_counter() - t0)
        sizes: dict[str, int] = {}
        for clip in iter_clips(shard):
            for raw in clip.raw:
                for k, v in raw.items():
                    sizes[k] = sizes.get(k, 0) + len(v)
        shard_bytes = shard.stat().st_size

    print(f"machine: {platform.machine()} {platform.processor() or ''} python {platform.python_version()}, 1 core")
    print(
        f"{n} frames at {args.width}x{args.height}, EXR {args.exr_compression} (scene generation {t_gen:.1f} s, not timed below)"
    )
    print(f"write: {n / min(write_s):7.1f} frames/s (best of {args.repeats}; median {n / np.median(write_s):.1f})")
    print(
        f"read : {n / min(read_s):7.1f} frames/s decoding every field (best of {args.repeats}; median {n / np.median(read_s):.1f})"
    )
    print("bytes per frame by field:")
    for k in sorted(sizes):
        print(f"  {k:12s} {sizes[k] / n:10.0f}")
    print(f"  {'total (tar)':12s} {shard_bytes / n:10.0f}")


if __name__ == "__main__":
    main()
