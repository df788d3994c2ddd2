"""Error policy for corrupt shard members: an explicit, named choice whose default re-raises.

``raise``: a corrupt member stops the run with an error naming shard and key (the reader's
:class:`~datagen.format.FormatError` already does; an unreadable tar is wrapped in
:class:`LoaderError` naming the shard). ``skip``: the failing clip visit (or the rest of an unreadable
shard) is skipped; skips are counted per worker, logged with shard, key and error, and the run fails
with :class:`SkipRateExceeded` once skips exceed ``max_skip_rate`` of the sample attempts (after
``min_attempts``).

A shard whose bytes do not hash to the sha256 of index.json (``streams.verify``) raises
:class:`ShardDigestError`, a corrupt-shard error: under ``skip`` the shard (or, streamed, the rest of it)
is skipped and counted once, like an unreadable tar.
"""

from __future__ import annotations

import logging
import tarfile

from datagen.format import FormatError

from .config import ErrorConfig

log = logging.getLogger("loaders")

#: Exceptions that mean "this frame's members are corrupt" (a FormatError names shard, key and field; a
#: KeyError is a frame.json lacking an entry). Anything else is a bug and always raises.
CORRUPT_MEMBER_ERRORS = (FormatError, KeyError)


class LoaderError(RuntimeError):
    """A shard could not be read (names the shard)."""


class ShardDigestError(LoaderError):
    """A shard's bytes do not hash to the sha256 index.json records (names shard, expected and actual digest)."""


#: Exceptions that mean "this shard cannot be read on" (broken tar structure, I/O, a digest mismatch).
CORRUPT_SHARD_ERRORS = (FormatError, tarfile.TarError, EOFError, OSError, ShardDigestError)


class SkipRateExceeded(LoaderError):
    """More members were skipped than the configured rate allows."""


class SkipCounter:
    """Counts sample attempts and skips of one worker and enforces the policy."""

    def __init__(self, cfg: ErrorConfig, where: str):
        self.cfg = cfg
        self.where = where
        self.attempts = 0
        self.skips = 0
        self.last: str | None = None
        self.replaying = False  # fast-forward re-counts earlier skips without logging them again
        self.bad_shards: list[str] = []  # shards skipped whole (corrupt or unreadable), each once

    @property
    def skipping(self) -> bool:
        return self.cfg.policy == "skip"

    def attempt(self) -> None:
        self.attempts += 1

    def skip(self, what: str, err: BaseException) -> None:
        """Record a skip (``what`` names shard and key) or re-raise under the ``raise`` policy."""
        if not self.skipping:
            raise err
        self.skips += 1
        self.last = f"{what}: {type(err).__name__}: {err}"
        if not self.replaying:
            log.warning("%s: skipped (%d of %d attempts): %s", self.where, self.skips, self.attempts, self.last)
        self.check()

    def skip_shard(self, url: str, err: BaseException) -> None:
        """:meth:`skip` of the rest of shard ``url``, which is also listed in ``bad_shards``."""
        if self.skipping and url not in self.bad_shards:
            self.bad_shards.append(url)
        self.skip(url, err)

    def check(self) -> None:
        c = self.cfg
        if self.attempts >= c.min_attempts and self.skips > c.max_skip_rate * self.attempts:
            raise SkipRateExceeded(
                f"{self.where}: {self.skips} skips in {self.attempts} sample attempts exceed the configured "
                f"rate {c.max_skip_rate} (last: {self.last})"
            )

    def stats(self) -> dict:
        return {"attempts": self.attempts, "skips": self.skips, "last": self.last, "bad_shards": list(self.bad_shards)}
