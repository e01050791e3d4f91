"""The project's own error types, under one base class.

The command line turns a `ManirepError` into a one-line message and exit code 2; anything else is a
bug and keeps its traceback. Each type also derives from the built-in type it refines, so code that
catches `ValueError`, `KeyError` or `FileExistsError` keeps working.
"""

from __future__ import annotations


class ManirepError(Exception):
    """An expected failure: bad input, a missing or damaged store, weights that cannot be found."""


class ConfigError(ManirepError, ValueError):
    """A params file or section that does not match its dataclass."""


class InputError(ManirepError, ValueError):
    """An argument or option value outside what is allowed; the message says what is."""


class UnknownNameError(ManirepError, KeyError):
    """A name that is not registered or not present; the message lists the known ones."""

    def __str__(self) -> str:  # KeyError quotes its message; show it plainly
        return str(self.args[0])


class MissingInputError(ManirepError, FileNotFoundError):
    """A file or folder a stage reads is not there; the message says which stage makes it."""


class OutputExistsError(ManirepError, FileExistsError):
    """An output is already there and would be overwritten; the message says how to replace it."""


class StoreError(ManirepError, RuntimeError):
    """A store that is missing, half-written, of another schema, or not what the reader expects."""


class StoreIntegrityError(StoreError):
    """Stored bytes whose checksum does not match: a damaged or truncated chunk or shard."""


class WeightsNotFound(ManirepError, FileNotFoundError):
    """No weights file could be found or fetched; the message says how to fetch it."""


class RunFailed(ManirepError, RuntimeError):
    """A run that cannot go on (a non-finite loss, features that differ from the stored ones)."""


class BackendError(ManirepError, RuntimeError):
    """A scale-out engine (Ray, torchrun) not installed, not answering, or that lost a worker."""
