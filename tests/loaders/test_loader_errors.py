"""Error policy: a corrupt member raises naming shard and key; ``skip`` counts, reports, resumes exactly
and fails past the configured rate."""

import io
import shutil
import tarfile

import pytest
from loader_testlib import batch_digest, small_config

from datagen.format import FormatError
from loaders import LoaderError, SkipRateExceeded, build_loader
from loaders.streams import resolve_shards


def corrupt_copy(src_root, dst_root, n_bad, mode="member"):
    """Copy the synthetic dataset; damage the first n_bad shards (member: truncate every depth.exr;
    tar: cut the file in half)."""
    shutil.copytree(src_root / "synthetic", dst_root / "synthetic")
    cfg = small_config(dst_root)
    urls = sorted(resolve_shards(cfg.datasets[0], dst_root))
    for url in urls[:n_bad]:
        if mode == "tar":
            data = open(url, "rb").read()
            open(url, "wb").write(data[: len(data) // 2 + 100])
            continue
        with tarfile.open(url) as tf:
            members = [(i.name, tf.extractfile(i).read()) for i in tf]
        with tarfile.open(url, "w") as tf:
            for name, data in members:
                if name.endswith("depth.exr"):
                    data = data[: len(data) // 3]
                info = tarfile.TarInfo(name)
                info.size = len(data)
                tf.addfile(info, io.BytesIO(data))
    return urls


def test_corrupt_member_raises_naming_shard_and_key(data_root, tmp_path):
    urls = corrupt_copy(data_root, tmp_path, 1)
    cfg = small_config(tmp_path, datasets=[{"name": "bad", "shards": [urls[0]], "weight": 1.0}])
    with pytest.raises(FormatError) as e:
        list(build_loader(cfg))
    msg = str(e.value)
    assert urls[0] in msg and "synthetic/synth" in msg and "_f0000" in msg and "depth.exr" in msg


def test_unreadable_tar_raises_naming_the_shard(data_root, tmp_path):
    urls = corrupt_copy(data_root, tmp_path, 1, mode="tar")
    cfg = small_config(tmp_path, datasets=[{"name": "bad", "shards": [urls[0]], "weight": 1.0}])
    with pytest.raises((LoaderError, FormatError), match=urls[0]):
        list(build_loader(cfg))


def test_skip_policy_counts_reports_and_resumes_exactly(data_root, tmp_path):
    corrupt_copy(data_root, tmp_path, 2)
    # member-level decode failures: with streams.verify on, the rewritten shards would be rejected whole by their
    # sha256 before any decode (that path: test_loader_verify.py)
    cfg = small_config(
        tmp_path,
        batches_per_epoch=8,
        errors={"policy": "skip", "max_skip_rate": 0.5, "min_attempts": 5},
        streams={"verify": "none"},
    )
    loader = build_loader(cfg)
    full = [batch_digest(b) for b in loader]
    stats = loader.stats()
    assert len(full) == 8 and stats["skips"] > 0 and stats["attempts"] > stats["skips"]
    last = stats["workers"][0]["last"]
    assert "depth.exr" in last and ".tar" in last and "synthetic/synth" in last
    state = loader.state_dict()
    assert state["workers"][0]["failures"], "decode failures are recorded for the fast-forward"
    for k in (1, 4):
        first = build_loader(cfg)
        for i, b in enumerate(first):
            if i + 1 == k:
                break
        resumed = build_loader(cfg)
        resumed.load_state_dict(first.state_dict())
        assert [batch_digest(b) for b in resumed] == full[k:]
        assert resumed.stats()["skips"] == stats["skips"]


@pytest.mark.parametrize("mode", ["member", "tar"])
def test_skip_policy_fails_past_the_rate(data_root, tmp_path, mode):
    corrupt_copy(data_root, tmp_path, 8, mode)
    cfg = small_config(tmp_path, errors={"policy": "skip", "max_skip_rate": 0.2, "min_attempts": 5})
    with pytest.raises((SkipRateExceeded, LoaderError), match="skip|no readable clip"):
        list(build_loader(cfg))
