"""docs/interop.md's snippets run: each Python block is executed against the PointOdyssey fixture, with
the peers' base classes replaced by stand-ins that hold only what the snippets use (written from their
code: DUSt3R's ``BaseStereoViewDataset.__init__`` sets ``num_views = 2``; MapAnything's ``BaseDataset``
keeps ``self._rng``; VGGT's ``BaseDataset.get_target_shape`` returns [img_size * aspect_ratio rounded
down to the patch size, img_size] (``training/data/base_dataset.py``, facebookresearch/vggt e701e5e);
CoTracker3's ``CoTrackerData`` dataclass fields ``video, trajectory, visibility, valid, segmentation,
seq_name``)."""

import dataclasses
import re
import runpy
import sys
import types
from pathlib import Path

import numpy as np
import pytest

DOC = Path(__file__).resolve().parents[3] / "docs" / "interop.md"


def stub_modules(monkeypatch):
    def module(name, **attrs):
        m = types.ModuleType(name)
        m.__dict__.update(attrs)
        monkeypatch.setitem(sys.modules, name, m)

    class BaseStereoViewDataset:
        def __init__(self, *, split=None, resolution=None, **_):
            self.num_views, self.split, self._resolutions = 2, split, [resolution]

    class MapAnythingBase:
        def __init__(self, *args, **kwargs):
            self._rng = np.random.default_rng(0)

    class VGGTBase:
        def __init__(self, common_conf):
            self.img_size, self.patch_size = common_conf.img_size, common_conf.patch_size

        def __len__(self):
            return self.len_train

        def get_target_shape(self, aspect_ratio):
            short = int(self.img_size * aspect_ratio) // self.patch_size * self.patch_size
            return np.array([short, self.img_size])

    @dataclasses.dataclass(eq=False)
    class CoTrackerData:
        video: object
        trajectory: object
        visibility: object
        valid: object = None
        segmentation: object = None
        seq_name: str | None = None

    for name in (
        "dust3r",
        "dust3r.datasets",
        "dust3r.datasets.base",
        "mapanything",
        "mapanything.datasets",
        "mapanything.datasets.base",
        "data",
        "cotracker",
        "cotracker.datasets",
    ):
        module(name)
    module("dust3r.datasets.base.base_stereo_view_dataset", BaseStereoViewDataset=BaseStereoViewDataset)
    module("mapanything.datasets.base.base_dataset", BaseDataset=MapAnythingBase)
    module("data.base_dataset", BaseDataset=VGGTBase)
    module("cotracker.datasets.utils", CoTrackerData=CoTrackerData)


def test_doc_snippets_run(native_root, monkeypatch, capsys, tmp_path):
    stub_modules(monkeypatch)
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), re.DOTALL)
    assert len(blocks) == 5  # try-it, DUSt3R, MapAnything, VGGT, trackers
    root = str(native_root / "pointodyssey")
    spaces = []
    for k, code in enumerate(blocks):
        path = tmp_path / f"interop_snippet_{k}.py"
        path.write_text(code.replace("data/pointodyssey", root).replace("(512, 384)", "(48, 36)"))
        spaces.append(runpy.run_path(str(path)))
    assert capsys.readouterr().out.startswith("2 [")  # the try-it block: 2 clips of the fixture
    rng = np.random.default_rng(0)
    views = spaces[1]["Any4DShards"](split="train", ROOT=root, resolution=(48, 36))._get_views(0, (48, 36), rng)
    assert len(views) == 2 and views[0]["img"].size == (48, 36)
    ma = spaces[2]["Any4DShards"](ROOT=root)
    assert ma.num_of_scenes == 2 and ma.is_synthetic is True
    assert len(ma._get_views(1, 3, (36, 48))) == 3
    conf = types.SimpleNamespace(img_size=42, patch_size=14)
    vg = spaces[3]["Any4DShards"](conf, ROOT=root)
    b = vg.get_data(seq_index=1, img_per_seq=2, aspect_ratio=0.7)
    assert len(vg) == 2 and b["images"].shape == (2, 28, 42, 3) and b["tracks"].shape[0] == 2
    s = spaces[4]["Any4DTracks"](root, seq_len=3, traj_per_sample=5)[0]
    assert tuple(s.video.shape) == (3, 3, 48, 64) and tuple(s.trajectory.shape) == (3, 5, 2)
    with pytest.raises(Exception, match="views asked"):
        spaces[1]["Any4DShards"](split="train", ROOT=root, resolution=(48, 36)).views.get_views(0, (48, 36), 9, rng)
