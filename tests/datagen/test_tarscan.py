"""tarscan.iter_local_members against tarfile-written ground truth: formats, names, non-file entries, errors."""

import gc
import io
import os
import tarfile

import numpy as np
import pytest

from datagen.format.reader import iter_members
from datagen.format.tarscan import TarScanError, iter_local_members

RNG_SEED = 0
LONG_NAME = "a" * 60 + "/" + "b" * 70 + ".depth.exr"  # > 100 chars: GNU 'L' header / PAX 'path' record
USTAR_LONG_NAME = "d" * 120 + "/" + "e" * 80 + ".depth.exr"  # needs the ustar prefix field (dir < 155, base < 100)
UTF8_NAME = "clip/é漢字_ü-ß.rgb.jpg"


def _payload(rng, n):
    return rng.integers(0, 256, n, dtype=np.uint8).tobytes()


def _entries(fmt):
    """(kind, name, data-or-linkname) in archive order; kind 'f' file, 'd' directory, 'l' symlink."""
    rng = np.random.default_rng(RNG_SEED)
    long_name = USTAR_LONG_NAME if fmt == tarfile.USTAR_FORMAT else LONG_NAME
    e = [
        ("d", "scene", None),
        ("f", "scene/f00000.frame.json", b'{"k": 1}'),
        ("f", "scene/f00000.rgb.jpg", _payload(rng, 1000)),
        ("f", long_name, _payload(rng, 777)),
        ("f", "scene/empty.bin", b""),
        ("f", "scene/block.bin", _payload(rng, 3 * 512)),  # exact multiple of the block size
        ("l", "scene/link.rgb.jpg", "f00000.rgb.jpg"),
        # non-file entries with long names: their GNU 'L' / PAX 'path' must not leak into the next file
        ("d", "c" * 130 if fmt != tarfile.USTAR_FORMAT else "c" * 130 + "/" + "x" * 20, None),
        ("f", "scene/after_long_dir.bin", _payload(rng, 513)),
        (
            "l",
            "s" * 70 + "/" + "t" * 70 if fmt != tarfile.USTAR_FORMAT else "s" * 120 + "/" + "t" * 20,
            "l" * 150 if fmt != tarfile.USTAR_FORMAT else "target",
        ),
        ("f", "x", _payload(rng, 1)),
        ("f", "scene/last.bin", _payload(rng, 4096 + 17)),
    ]
    if fmt != tarfile.USTAR_FORMAT:
        e.insert(4, ("f", UTF8_NAME, _payload(rng, 300)))
    return e


def _write_tar(path, entries, fmt, **kw):
    with tarfile.open(path, "w", format=fmt, encoding="utf-8", **kw) as tf:
        for kind, name, data in entries:
            ti = tarfile.TarInfo(name)
            ti.mtime = 1_700_000_000
            if kind == "f":
                ti.size = len(data)
                tf.addfile(ti, io.BytesIO(data))
            elif kind == "d":
                ti.type = tarfile.DIRTYPE
                ti.mode = 0o755
                tf.addfile(ti)
            else:
                ti.type = tarfile.SYMTYPE
                ti.linkname = data
                tf.addfile(ti)
    return path


def _files(entries):
    return [(name, data) for kind, name, data in entries if kind == "f"]


def _tarfile_files(path):
    with tarfile.open(path, "r", encoding="utf-8") as tf:
        return [(m.name, tf.extractfile(m).read()) for m in tf.getmembers() if m.isfile()]


FORMATS = pytest.mark.parametrize(
    "fmt", [tarfile.USTAR_FORMAT, tarfile.GNU_FORMAT, tarfile.PAX_FORMAT], ids=["ustar", "gnu", "pax"]
)


# -- round trip ------------------------------------------------------------------------------------------


@FORMATS
def test_round_trip_matches_written_data(tmp_path, fmt):
    entries = _entries(fmt)
    p = _write_tar(tmp_path / "shard.tar", entries, fmt)
    want = _files(entries)
    # the ground truth is what we wrote; tarfile agreeing guards the fixture itself
    assert _tarfile_files(p) == want
    got = list(iter_local_members(p))
    assert all(isinstance(v, memoryview) for _, v in got)
    assert [(n, bytes(v)) for n, v in got] == want
    assert [len(v) for _, v in got] == [len(d) for _, d in want]


def test_ustar_long_name_uses_prefix_field(tmp_path):
    p = _write_tar(tmp_path / "u.tar", [("f", USTAR_LONG_NAME, b"xyz")], tarfile.USTAR_FORMAT)
    raw = p.read_bytes()
    # the fixture really exercises the prefix: the name field holds only the base, the prefix the dir
    assert raw[0:100].rstrip(b"\0") == USTAR_LONG_NAME.rsplit("/", 1)[1].encode()
    assert raw[345:500].rstrip(b"\0") == USTAR_LONG_NAME.rsplit("/", 1)[0].encode()
    assert [(n, bytes(v)) for n, v in iter_local_members(p)] == [(USTAR_LONG_NAME, b"xyz")]


def test_gnu_long_name_header(tmp_path):
    p = _write_tar(tmp_path / "g.tar", [("f", LONG_NAME, b"abc"), ("f", "short", b"d")], tarfile.GNU_FORMAT)
    raw = p.read_bytes()
    assert raw[156:157] == b"L"  # fixture: the first header is a GNU long-name header
    assert [(n, bytes(v)) for n, v in iter_local_members(p)] == [(LONG_NAME, b"abc"), ("short", b"d")]


def test_pax_path_record_and_global_header(tmp_path):
    rng = np.random.default_rng(RNG_SEED)
    entries = [
        ("f", LONG_NAME, _payload(rng, 900)),
        ("f", UTF8_NAME, _payload(rng, 10)),
        ("f", "plain.bin", _payload(rng, 512)),
    ]
    p = _write_tar(tmp_path / "p.tar", entries, tarfile.PAX_FORMAT, pax_headers={"comment": "x"})
    raw = p.read_bytes()
    assert raw[156:157] == b"g"  # fixture: a global header comes first
    assert raw[1024 + 156 : 1024 + 157] == b"x"  # then the extended header of the long name
    assert b"path=" + LONG_NAME.encode() in raw
    assert b"path=" + UTF8_NAME.encode("utf-8") in raw
    # the ustar name field of the long member is a truncated stand-in, so only the record gives the name
    assert raw[1536:1636].rstrip(b"\0").decode() != LONG_NAME
    assert [(n, bytes(v)) for n, v in iter_local_members(p)] == _files(entries)


def test_pax_size_record_overrides_header_size(tmp_path):
    data = np.random.default_rng(RNG_SEED).integers(0, 256, 1300, dtype=np.uint8).tobytes()
    ti = tarfile.TarInfo("sized.bin")
    ti.size = len(data)
    ti.pax_headers = {"size": str(len(data))}
    p = tmp_path / "s.tar"
    with tarfile.open(p, "w", format=tarfile.PAX_FORMAT) as tf:
        tf.addfile(ti, io.BytesIO(data))
        ti2 = tarfile.TarInfo("next.bin")
        ti2.size = 3
        tf.addfile(ti2, io.BytesIO(b"nxt"))
    raw = bytearray(p.read_bytes())
    assert raw[156:157] == b"x" and b"size=1300" in raw
    # zero the ustar size field of the real header (as for a member > 8 GiB) and fix its checksum
    h = 1024
    assert raw[h + 156 : h + 157] == b"0"
    raw[h + 124 : h + 136] = b"00000000000\0"
    raw[h + 148 : h + 156] = b" " * 8
    raw[h + 148 : h + 156] = b"%06o\0 " % sum(raw[h : h + 512])
    p.write_bytes(bytes(raw))
    assert _tarfile_files(p) == [("sized.bin", data), ("next.bin", b"nxt")]
    assert [(n, bytes(v)) for n, v in iter_local_members(p)] == [("sized.bin", data), ("next.bin", b"nxt")]


# -- errors ----------------------------------------------------------------------------------------------


def _shard(tmp_path, fmt=tarfile.PAX_FORMAT):
    rng = np.random.default_rng(RNG_SEED)
    entries = [("f", f"m{i}.bin", _payload(rng, 2000 + 100 * i)) for i in range(4)]
    p = _write_tar(tmp_path / "shard.tar", entries, fmt)
    with tarfile.open(p) as tf:
        members = tf.getmembers()
    return p, _files(entries), members


def _collect(path):
    got = []
    with pytest.raises(TarScanError) as ei:
        for n, v in iter_local_members(path):
            got.append((n, bytes(v)))
    msg = str(ei.value)
    assert str(path) in msg  # names the shard
    # the rest of the message, without the path (tmp_path embeds the test's name, e.g. "truncated")
    return got, msg.replace(str(path), "<path>")


def test_error_is_a_tarfile_read_error():
    assert issubclass(TarScanError, tarfile.ReadError)


def test_truncated_in_member_data(tmp_path):
    p, files, members = _shard(tmp_path)
    m = members[2]
    cut = m.offset_data + m.size // 2
    p.write_bytes(p.read_bytes()[:cut])
    with pytest.raises(tarfile.ReadError):  # catchable as tarfile would raise
        list(iter_local_members(p))
    got, msg = _collect(p)
    assert got == files[:2]
    assert "truncated" in msg and f"offset {m.offset}" in msg


def test_truncated_at_header_boundary(tmp_path):
    p, files, members = _shard(tmp_path)
    m = members[2]
    p.write_bytes(p.read_bytes()[: m.offset])  # right before member 2's header
    got, msg = _collect(p)
    assert got == files[:2]
    assert "truncated" in msg


def test_truncated_missing_end_blocks(tmp_path):
    p, files, members = _shard(tmp_path)
    last = members[-1]
    end = last.offset_data + (last.size + 511) // 512 * 512
    raw = p.read_bytes()
    assert raw[end:].count(0) == len(raw) - end  # fixture: only zero end blocks follow
    p.write_bytes(raw[:end])
    got, msg = _collect(p)
    assert got == files
    assert "truncated" in msg


@pytest.mark.parametrize("fmt", [tarfile.USTAR_FORMAT, tarfile.PAX_FORMAT], ids=["ustar", "pax"])
def test_flipped_name_byte_fails_checksum(tmp_path, fmt):
    p, files, members = _shard(tmp_path, fmt)
    raw = bytearray(p.read_bytes())
    off = members[1].offset
    raw[off + 1] ^= 0x01  # second character of member 1's name
    p.write_bytes(bytes(raw))
    with pytest.raises(tarfile.HeaderError, match="checksum"):  # fixture: tarfile's header parser rejects it too
        tarfile.TarInfo.frombuf(bytes(raw[off : off + 512]), "utf-8", "surrogateescape")
    got, msg = _collect(p)
    assert got == files[:1]
    assert "checksum" in msg and f"offset {off}" in msg


def test_empty_file(tmp_path):
    p = tmp_path / "empty.tar"
    p.write_bytes(b"")
    got, msg = _collect(p)
    assert got == [] and "<path>" in msg


def test_short_garbage_file(tmp_path):
    p = tmp_path / "short.tar"
    p.write_bytes(b"not a tar")
    got, msg = _collect(p)
    assert got == [] and "truncated" in msg


# -- lifetime --------------------------------------------------------------------------------------------


def test_views_survive_exhaustion_and_deletion(tmp_path):
    entries = _entries(tarfile.PAX_FORMAT)
    p = _write_tar(tmp_path / "shard.tar", entries, tarfile.PAX_FORMAT)
    gen = iter_local_members(p)
    got = list(gen)
    with pytest.raises(StopIteration):
        next(gen)
    del gen
    os.remove(p)
    gc.collect()
    assert not p.exists()
    assert [(n, bytes(v)) for n, v in got] == _files(entries)
    # slicing and numpy views of the memoryviews still read the mapped data
    big = next(v for n, v in got if n == "scene/last.bin")
    want = dict(_files(entries))["scene/last.bin"]
    assert bytes(big[100:200]) == want[100:200]
    assert np.array_equal(np.frombuffer(big, np.uint8), np.frombuffer(want, np.uint8))


# -- through the reader ----------------------------------------------------------------------------------


def test_reader_iter_members_local_path(tmp_path):
    entries = _entries(tarfile.PAX_FORMAT)
    p = _write_tar(tmp_path / "shard.tar", entries, tarfile.PAX_FORMAT)
    want = _tarfile_files(p)
    assert want == _files(entries)
    for url in (str(p), p):
        assert [(n, bytes(v)) for n, v in iter_members(url)] == want


def _pax_tar(tmp_path, pax_headers):
    ti = tarfile.TarInfo("m.bin")
    ti.size = 4
    ti.pax_headers = pax_headers
    p = tmp_path / "p.tar"
    with tarfile.open(p, "w", format=tarfile.PAX_FORMAT) as tf:
        tf.addfile(ti, io.BytesIO(b"abcd"))
    return p


@pytest.mark.parametrize(
    "size, msg", [("-1536", "negative member size"), ("-512", "negative member size"), ("abc", "not a number")]
)
def test_bad_pax_sizes_raise_instead_of_looping(tmp_path, size, msg):
    p = _pax_tar(tmp_path, {"size": size})
    with pytest.raises(TarScanError, match=msg):
        list(iter_local_members(p))


def test_zero_length_pax_record_raises(tmp_path):
    p = _pax_tar(tmp_path, {"comment": "hello"})
    raw = bytearray(p.read_bytes())
    i = raw.index(b" comment=hello\n")
    raw[i - 2 : i] = b"00"  # the record's length digits ("17") zeroed
    p.write_bytes(bytes(raw))
    with pytest.raises(TarScanError, match="malformed PAX record"):
        list(iter_local_members(p))
