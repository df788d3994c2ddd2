"""Errors of the evaluation: each is one line on stderr and exit code 2 in the CLI."""


class ManifestError(ValueError):
    """An invalid benchmark manifest."""


class MissingDataError(FileNotFoundError):
    """A benchmark's converted dataset folder is missing (exit code 2)."""


class NoWindowError(ValueError):
    """A sequence has no window of --views frames within one clip (exit code 2)."""


class NoSequenceError(ValueError):
    """A benchmark's rule selects no sequence of its dataset (exit code 2)."""
