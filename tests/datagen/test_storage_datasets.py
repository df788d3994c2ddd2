"""Datasets in an object store (a real S3 server on 127.0.0.1, moto): ``datagen.validate s3://...`` gives the
local copy's verdict and counts, and names the object of a changed shard; ``datagen.convert --out s3://...``
writes the bytes of a local conversion (shards, member tables, index.json) and resumes from the records there."""

import json
import shutil
from pathlib import Path

import pytest
from s3_testlib import object_bytes, put_object, upload_tree

from datagen import validate
from datagen.convert import run
from datagen.format import FormatError, storage

TINY = ["--dataset", "synthetic", "--no-progress", "--max-shard-mb", "0.03", "--num-scenes", "2"]
TINY += ["--width", "32", "--height", "24", "--num-frames", "8", "--clip-length", "4"]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    """A local conversion of two tiny synthetic scenes (several shards each)."""
    out = tmp_path_factory.mktemp("tiny") / "synthetic"
    assert run([*TINY, "--out", str(out)]) == 0
    return out


def _files(local: Path) -> dict[str, bytes]:
    return {p.relative_to(local).as_posix(): p.read_bytes() for p in sorted(local.rglob("*")) if p.is_file()}


def test_validate_reads_an_s3_dataset(tiny, s3_bucket, capsys):
    url = f"{s3_bucket}/root/synthetic"
    upload_tree(tiny, url)
    local = validate.validate_dataset(tiny, pairs_per_clip=1)
    remote = validate.validate_dataset(url, pairs_per_clip=1)
    idx = json.loads((tiny / "index.json").read_text())
    assert local.ok and remote.ok, remote.errors
    assert (remote.shards, remote.shards_full, remote.clips, remote.frames) == (
        idx["num_shards"],
        idx["num_shards"],
        idx["num_clips"],
        idx["num_frames"],
    )
    assert remote.pairs_checked == local.pairs_checked > 0 and remote.tables_missing == 0
    at_index = validate.validate_dataset(url, sample=0)
    assert at_index.ok and at_index.shards_index_level == idx["num_shards"] and at_index.frames == idx["num_frames"]
    assert validate.main([url, "--pairs-per-clip", "1"]) == 0
    assert "OK" in capsys.readouterr().out
    with pytest.raises(SystemExit) as e:
        validate.main([f"{s3_bucket}/root/nothing"])
    assert e.value.code == 2

    entry = sorted(idx["shards"], key=lambda s: s["path"])[1]
    shard = f"{url}/{entry['path']}"
    data = bytearray(object_bytes(shard))
    data[-700] ^= 0xFF  # in the tar's end blocks: only the digest can tell
    put_object(shard, bytes(data))
    bad = validate.validate_dataset(url, pairs_per_clip=0)
    assert bad.errors == [f"{shard}: sha256 differs from index.json"]
    put_object(shard, bytes(data[:-1024]))
    assert (
        f"{shard}: size {entry['bytes'] - 1024} != index {entry['bytes']}"
        in validate.validate_dataset(url, sample=0).errors
    )


def _remote_files(url: str) -> dict[str, bytes]:
    fs, base = storage.filesystem(url)
    return {p[len(base) + 1 :]: object_bytes(f"s3://{p}") for p in sorted(fs.find(base))}


def _without_timings(raw: bytes) -> dict:
    rec = json.loads(raw)
    rec.pop("seconds", None)
    return rec


def test_convert_out_s3_writes_a_local_conversions_bytes_and_resumes(tiny, s3_bucket, capsys):
    url = f"{s3_bucket}/data/synthetic"
    for part in ("0/2", "1/2"):  # two --part runs compose into one dataset in the store
        assert run([*TINY, "--out", url, "--part", part]) == 0
    local, remote = _files(tiny), _remote_files(url)
    data = [k for k in local if k.startswith(("shards/", "members/")) or k == "index.json"]
    assert len([k for k in data if k.startswith("shards/")]) >= 4
    assert {k: remote.get(k) for k in data} == {k: local[k] for k in data}  # byte for byte
    records = sorted(k for k in local if k.startswith("scenes/"))
    assert sorted(k for k in remote if k.startswith("scenes/")) == records
    assert all(_without_timings(remote[k]) == _without_timings(local[k]) for k in records)
    assert {k for k in remote if k.startswith("report")} == {"report-part0of2.json", "report-part1of2.json"}
    assert not any(k.endswith(".tmp") for k in remote)

    capsys.readouterr()
    assert run([*TINY, "--out", url, "--resume"]) == 0  # reads the records and the sizes in the store
    assert "0 converted (0 frames), 2 skipped" in capsys.readouterr().out
    after = _remote_files(url)
    assert {k: after[k] for k in data} == {k: local[k] for k in data}
    assert json.loads(after["report.json"])["skipped"] == [
        {"scene": s, "reason": "already complete (--resume)"} for s in ("synth0000", "synth0001")
    ]

    shard = sorted(k for k in data if k.startswith("shards/"))[0]
    put_object(f"{url}/{shard}", local[shard][:-512])  # a shard cut short: its scene is converted again
    assert run([*TINY, "--out", url, "--resume"]) == 0
    assert "1 converted" in capsys.readouterr().out
    assert {k: _remote_files(url)[k] for k in data} == {k: local[k] for k in data}
    assert validate.validate_dataset(url, pairs_per_clip=0).ok


def test_reindex_writes_member_tables_in_the_store(tiny, s3_bucket, tmp_path, capsys):
    """A dataset uploaded without member tables (an older conversion): ClipIndex refuses its remote shards;
    ``datagen.reindex s3://...`` writes the tables there (the bytes the writer wrote locally), names them in
    the scene records and index.json (as the local conversion does), and ClipIndex then serves the clips;
    a table that disagrees with its shard is an error naming both objects."""
    from datagen import reindex
    from loaders.interop import ClipIndex

    old = tmp_path / "old"
    shutil.copytree(tiny, old)
    shutil.rmtree(old / "members")
    for p in [old / "index.json", *sorted((old / "scenes").glob("*.json"))]:
        doc = json.loads(p.read_text())
        for e in doc["shards"]:
            e.pop("members")
        p.write_text(json.dumps(doc))
    url = f"{s3_bucket}/old/synthetic"
    upload_tree(old, url)
    with pytest.raises(FormatError, match="no member table in the store"):
        ClipIndex(url).clip(0)
    assert reindex.main([url]) == 0
    n = json.loads((tiny / "index.json").read_text())["num_shards"]
    assert f"{n} member tables written, 0 checked" in capsys.readouterr().out
    local, remote = _files(tiny), _remote_files(url)
    tables = sorted(k for k in local if k.startswith("members/"))
    assert len(tables) == n and {k: remote.get(k) for k in tables} == {k: local[k] for k in tables}
    assert json.loads(remote["index.json"]) == json.loads(local["index.json"])
    for k in (k for k in local if k.startswith("scenes/")):
        assert [s["members"] for s in json.loads(remote[k])["shards"]] == [
            s["members"] for s in json.loads(local[k])["shards"]
        ]
    index, ref = ClipIndex(url), ClipIndex(tiny)
    assert len(index) == len(ref) and index.clip(1).raw == ref.clip(1).raw
    assert reindex.main([url, "--workers", "2"]) == 0
    assert f"0 member tables written, {n} checked" in capsys.readouterr().out

    table = f"{url}/{tables[0]}"
    doc = json.loads(remote[tables[0]])
    doc["size"][0] += 1
    put_object(table, json.dumps(doc).encode())
    assert reindex.main([url]) == 1
    shard = f"{url}/{doc['shard']}"
    assert f"ERROR {table} disagrees with its shard {shard}" in capsys.readouterr().out
    # a shard whose first tar header is damaged (same size): the scan's error names the object, not the
    # temporary file it was downloaded to
    data = bytearray(local[doc["shard"]])
    data[100] ^= 0xFF  # the header's mode field: its checksum no longer holds
    put_object(shard, bytes(data))
    assert reindex.main([url, "--rebuild"]) == 1
    out = capsys.readouterr().out
    assert f"ERROR {shard}" in out and "any4d-reindex-" not in out
