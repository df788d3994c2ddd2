"""Zero-copy reading of local tar shards: the file is memory-mapped and each member is a memoryview.

``tarfile`` copies every member through small Python-level reads (~1 GB/s here, ~10 ms for an 8-frame
clip of 518x392 frames, whether or not its frames are decoded). Here the headers are parsed directly
from a read-only ``mmap`` and a member's bytes are a ``memoryview`` slice of it: nothing is copied, and
only the pages of members that are actually decoded are ever read from disk or page cache. The mapping
lives as long as any member view does (Python keeps the exporter alive), so clips can outlive the scan.

Supported: what ``tarfile`` writes in ustar, GNU and PAX formats -- regular files (type ``0`` or NUL),
directories and other non-file entries (skipped), ustar name prefixes, GNU long names (``L``), PAX
``path`` and ``size`` records (``x``; global ``g`` headers are ignored), octal and base-256 sizes. Every
header's checksum is verified; a bad checksum, a member running past the end of the file, or a file
ending without the two zero end blocks raises :class:`TarScanError` (a ``tarfile.ReadError``) naming the shard and the offset.
"""

from __future__ import annotations

import mmap
import os
import tarfile
from pathlib import Path
from typing import Iterator

BLOCK = 512


class TarScanError(tarfile.ReadError):
    """A local tar file is malformed or truncated (a ``tarfile.ReadError``, as tarfile would raise)."""


def _octal(field: bytes, where: str) -> int:
    if field and field[0] & 0x80:  # GNU base-256 (big numbers)
        v = int.from_bytes(field[1:], "big")
        return -v if field[0] & 0x40 else v
    s = field.split(b"\0", 1)[0].strip(b" ")
    if not s:
        return 0
    try:
        return int(s, 8)
    except ValueError:
        raise TarScanError(f"{where}: bad number field {field!r}") from None


def _checksum_ok(h: bytes) -> bool:
    stored = h[148:156].split(b"\0", 1)[0].strip(b" ")
    if not stored:
        return False
    try:
        want = int(stored, 8)
    except ValueError:
        return False
    unsigned = sum(h) - sum(h[148:156]) + 8 * 32
    return want == unsigned


def _pax_records(data: bytes, where: str) -> dict[str, str]:
    out, pos = {}, 0
    while pos < len(data):
        sp = data.find(b" ", pos)
        if sp < 0:
            raise TarScanError(f"{where}: malformed PAX header")
        try:
            n = int(data[pos:sp])
        except ValueError:
            raise TarScanError(f"{where}: malformed PAX record length") from None
        if n <= sp - pos + 1 or pos + n > len(data) or data[pos + n - 1 : pos + n] != b"\n":
            raise TarScanError(f"{where}: malformed PAX record (length {n})")
        rec = data[sp + 1 : pos + n - 1]  # without the trailing newline
        k, eq, v = rec.partition(b"=")
        if not eq:
            raise TarScanError(f"{where}: malformed PAX record (no '=')")
        try:
            out[k.decode("utf-8")] = v.decode("utf-8", "surrogateescape")
        except UnicodeDecodeError:
            raise TarScanError(f"{where}: PAX record key is not UTF-8") from None
        pos += n
    return out


def iter_local_members(path: str | Path) -> Iterator[tuple[str, memoryview]]:
    """(member name, bytes as a memoryview) of the regular files of a local tar, in order."""
    where = str(path)
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        if size == 0:
            raise TarScanError(f"{where}: empty file, not a tar")
        mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        buf = memoryview(mm)
        yield from _scan(f.fileno(), size, buf, where)


class _Span:
    """Where a member's bytes lie in the file (``offset``, ``size``); ``bytes()`` reads them (PAX and GNU long-name
    headers only: :func:`iter_member_spans` never reads a regular member)."""

    __slots__ = ("fd", "offset", "size")

    def __init__(self, fd: int, offset: int, size: int):
        self.fd, self.offset, self.size = fd, offset, size

    def __bytes__(self) -> bytes:
        return os.pread(self.fd, self.size, self.offset)


class _SpanBuffer:
    """Stands in for the mapped file in :func:`_scan`: a slice is a :class:`_Span`, not the bytes."""

    def __init__(self, fd: int):
        self.fd = fd

    def __getitem__(self, s: slice) -> _Span:
        return _Span(self.fd, s.start, s.stop - s.start)


def iter_member_spans(path: str | Path, where: str | None = None) -> Iterator[tuple[str, int, int]]:
    """(member name, data offset, size) of the regular files of a local tar, in order, reading headers only
    (the same parsing and checks as :func:`iter_local_members`): an index for random access to members.
    ``where``: the name errors give the tar (default ``path``; e.g. the URL of a downloaded object)."""
    where = str(path) if where is None else where
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        if size == 0:
            raise TarScanError(f"{where}: empty file, not a tar")
        for name, span in _scan(f.fileno(), size, _SpanBuffer(f.fileno()), where):
            yield name, span.offset, span.size


def _scan(fd: int, size: int, buf: memoryview, where: str) -> Iterator[tuple[str, memoryview]]:
    # headers are read with pread (a page fault per header through the mapping costs ~10x more)
    pos = 0
    long_name: str | None = None
    pax: dict[str, str] = {}
    while True:
        if pos + BLOCK > size:
            raise TarScanError(f"{where}: truncated tar (no end-of-archive blocks after offset {pos})")
        h = os.pread(fd, BLOCK, pos)
        if h.count(0) == BLOCK:  # end of archive (tarfile writes two zero blocks; one is enough to stop)
            return
        if not _checksum_ok(h):
            raise TarScanError(f"{where}: bad tar header checksum at offset {pos}")
        n = _octal(h[124:136], where)
        kind = h[156:157]
        data_start = pos + BLOCK
        if "size" in pax:
            try:
                n = int(pax["size"])
            except ValueError:
                raise TarScanError(
                    f"{where}: PAX size {pax['size']!r} of the member at offset {pos} is not a number"
                ) from None
        if n < 0:
            raise TarScanError(f"{where}: negative member size {n} at offset {pos}")
        end = data_start + n
        if end > size:
            raise TarScanError(f"{where}: truncated tar: member at offset {pos} needs {n} bytes, file ends at {size}")
        pos = data_start + (n + BLOCK - 1) // BLOCK * BLOCK
        if kind == b"L":  # GNU long name of the next member
            long_name = bytes(buf[data_start:end]).split(b"\0", 1)[0].decode("utf-8", "surrogateescape")
            continue
        if kind == b"x":  # PAX extended header of the next member
            pax = _pax_records(bytes(buf[data_start:end]), f"{where}: offset {data_start}")
            continue
        if kind == b"g":  # PAX global header: nothing the format uses
            continue
        if long_name is not None:
            name = long_name
        elif "path" in pax:
            name = pax["path"]
        else:
            name = h[0:100].split(b"\0", 1)[0].decode("utf-8", "surrogateescape")
            if h[257:262] == b"ustar":
                prefix = h[345:500].split(b"\0", 1)[0].decode("utf-8", "surrogateescape")
                if prefix:
                    name = f"{prefix}/{name}"
        long_name, pax = None, {}
        if kind in (b"0", b"\0", b"7"):  # regular (7: contiguous, a regular file everywhere)
            yield name, buf[data_start:end]


class _HashingBuffer:
    """Stands in for the mapped file in :func:`_scan`: every slice first feeds the hash with the file's
    bytes up to its end (the scan slices in file order, so each byte is hashed once, in order, when the
    scan reaches it), and remembers where the last slice started (the member's data offset)."""

    def __init__(self, buf: memoryview, hasher):
        self.buf, self.hasher, self.upto, self.last_start = buf, hasher, 0, 0

    def __getitem__(self, s: slice) -> memoryview:
        if s.stop > self.upto:
            self.hasher.update(self.buf[self.upto : s.stop])
            self.upto = s.stop
        self.last_start = s.start
        return self.buf[s]

    def finish(self) -> None:
        if self.upto < len(self.buf):
            self.hasher.update(self.buf[self.upto :])
            self.upto = len(self.buf)


class HashingScan:
    """One pass over a local tar: its members (name, data offset, zero-copy view) and the hash of every
    byte of the file, read once (``datagen.validate``: no second read of a shard to hash it).

    ``with HashingScan(path, hashlib.sha256()) as scan: for name, offset, view in scan.members(): ...``
    then ``scan.hexdigest()`` hashes what the scan did not reach (the end blocks, or everything after a
    malformed header) and returns the digest."""

    def __init__(self, path: str | Path, hasher):
        self.where = str(path)
        self._f = open(path, "rb")
        self.size = os.fstat(self._f.fileno()).st_size
        self._mm = mmap.mmap(self._f.fileno(), 0, access=mmap.ACCESS_READ) if self.size else None
        self._buf = _HashingBuffer(memoryview(self._mm) if self._mm is not None else memoryview(b""), hasher)

    def members(self) -> Iterator[tuple[str, int, memoryview]]:
        if self.size == 0:
            raise TarScanError(f"{self.where}: empty file, not a tar")
        for name, view in _scan(self._f.fileno(), self.size, self._buf, self.where):
            yield name, self._buf.last_start, view

    def hexdigest(self) -> str:
        self._buf.finish()
        return self._buf.hasher.hexdigest()

    def close(self) -> None:
        self._f.close()  # the mapping lives on while member views of it do

    def __enter__(self) -> "HashingScan":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
