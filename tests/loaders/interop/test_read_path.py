"""Item 6 of issue 19: the shards read with numpy + webdataset and the format reader only, torch absent.

A subprocess makes ``import torch`` fail the way it does where torch is not installed
(``sys.modules["torch"] = None`` -> ModuleNotFoundError, which webdataset's own fallback catches:
``webdataset/pytorch.py`` lines 10-25, 1.0.2) and records every attempt to import it; it reads one shard
with ``datagen.format`` (the clip reader and the raw codecs) and with ``webdataset.WebDataset`` and
writes what it decoded to an .npz. The parent checks that the format reader never tried to import torch
and compares the decoded frames with the synthetic ground truth (depth is lossless EXR: exact)."""

import subprocess
import sys

import numpy as np

CHILD = """
import sys
import numpy as np

tried = []


class Record:
    def find_spec(self, name, path=None, target=None):
        if name == "torch" or name.startswith("torch."):
            tried.append(name)
        return None


sys.meta_path.insert(0, Record())
sys.modules["torch"] = None  # import torch -> ModuleNotFoundError, as where torch is not installed
from datagen.format import iter_clips
from datagen.format.codecs import decode_exr, decode_json
from datagen.format.index import read_index

root, out = sys.argv[1], sys.argv[2]
shard = root + "/" + read_index(root)["shards"][0]["path"]
clips = list(iter_clips(shard))
f = clips[0].frame(1, ("rgb", "depth", "mask", "tracks"))
by_reader = len(tried)
import webdataset as wds  # tries torch itself and falls back

samples = list(wds.WebDataset(shard, shardshuffle=False))
s = samples[1]
meta = decode_json(s["frame.json"], s["__key__"])
np.savez(out, reader_depth=f["depth"], reader_K=f["meta"]["K"], reader_xyz=f["tracks"]["xyz"],
         wds_depth=decode_exr(s["depth.exr"], s["__key__"]), wds_cam2world=np.asarray(meta["cam2world"]),
         scene=clips[0].scene, frame_index=f["meta"]["frame_index"], wds_frame_index=meta["frame_index"],
         keys=[x["__key__"] for x in samples], clip_keys=[k for c in clips for k in c.keys], by_reader=by_reader,
         torch_modules=[m for m in sys.modules if m.startswith("torch.")])
"""


def test_shards_read_without_torch(data_root, synth_scenes, tmp_path):
    out = tmp_path / "read.npz"
    res = subprocess.run(
        [sys.executable, "-c", CHILD, str(data_root / "synthetic"), str(out)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    r = np.load(out)
    assert int(r["by_reader"]) == 0, "datagen.format tried to import torch"
    assert len(r["torch_modules"]) == 0
    assert list(r["keys"]) == list(r["clip_keys"])  # webdataset groups the same samples, in the same order
    truth = synth_scenes[str(r["scene"])]
    t = int(r["frame_index"])
    assert int(r["wds_frame_index"]) == t
    np.testing.assert_array_equal(r["reader_depth"], truth.depth_z[t].astype(np.float32))
    np.testing.assert_array_equal(r["wds_depth"], truth.depth_z[t].astype(np.float32))
    np.testing.assert_allclose(r["reader_K"], truth.K_pix[t], rtol=1e-12)
    np.testing.assert_allclose(r["wds_cam2world"], truth.world_from_cam[t], rtol=0, atol=1e-12)
    assert r["reader_xyz"].shape[1] == 3
