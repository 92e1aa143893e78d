"""Files the toolkit writes and reads: atomic replacement, and ``.npz`` archives without pickles.

Every file is written to a temporary file in the destination's folder and renamed over the
destination (``os.replace``, atomic on POSIX and Windows) only once it is complete and flushed.
A write that fails part-way (disk full, file-size limit, Ctrl-C, an exception in the
writer) removes the temporary file and leaves the previous file as it was.
"""

from __future__ import annotations

import json
import os
import secrets
import zipfile
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO, Iterator

import numpy as np

from .errors import FileFormatError, InvalidSettingError


def as_path(path, what: str = "path") -> Path:
    """A Path from a str or os.PathLike (not None, not a number)."""
    if not isinstance(path, (str, os.PathLike)) or not str(path):
        raise InvalidSettingError(f"{what} must be a file name (str or Path), got {path!r}")
    return Path(path)


@contextmanager
def replacing(path, what: str = "path") -> Iterator[BinaryIO]:
    """An open binary file whose content replaces `path` when the block ends without error.

    Missing parent folders are created. On any error (including KeyboardInterrupt) the
    temporary file is removed and `path` is untouched. The new file gets the permissions of
    a plain ``open`` (umask applied), not the owner-only ones of ``tempfile``.
    """
    path = as_path(path, what)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.name}.{secrets.token_hex(4)}.part")
    fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())  # the data is on disk before the rename makes it the file
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


def write_bytes(path, data: bytes, what: str = "path") -> Path:
    """Write `data` to `path` atomically; returns the path."""
    with replacing(path, what) as f:
        f.write(data)
    return Path(path)


@contextmanager
def reading_npz(path, what: str) -> Iterator[np.lib.npyio.NpzFile]:
    """An ``.npz`` archive opened without pickles; every failure names the file and the problem.

    `what` says what the file should hold ("a Trajectory written by Trajectory.save").
    Raises FileNotFoundError for a missing file and FileFormatError otherwise: not a zip
    archive (damaged, truncated, another format), pickled Python objects (never loaded), a
    missing array. Errors raised inside the block on the archive's content are re-raised as
    FileFormatError with the file's name.
    """
    path = as_path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such file: {path}")
    with open(path, "rb") as f:
        magic = f.read(4)
    if magic != b"PK\x03\x04":  # every .npz is a zip archive
        kind = "a single .npy array" if magic == b"\x93NUM" else "empty" if not magic else f"it starts with {magic!r}"
        raise FileFormatError(f"{path} is not {what}: not an .npz (zip) archive ({kind})")
    try:
        archive = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise FileFormatError(f"{path} is not {what}: {_problem(exc)}") from exc
    with archive:
        try:
            yield archive
        except FileFormatError:
            raise
        except KeyError as exc:
            raise FileFormatError(f"{path} is not {what}: it has no entry {_missing(exc)}") from exc
        except (OSError, ValueError, EOFError, TypeError, zipfile.BadZipFile, json.JSONDecodeError) as exc:
            raise FileFormatError(f"{path} is not {what}: {_problem(exc)}") from exc


def _problem(exc: BaseException) -> str:
    text = str(exc)
    if "allow_pickle" in text:
        return "it holds pickled Python objects, which are never loaded (they can run code)"
    if isinstance(exc, zipfile.BadZipFile) or "zip" in text.lower():
        return f"not a valid .npz (zip) archive, damaged or truncated ({text})"
    return f"{type(exc).__name__}: {text}"


def _missing(exc: KeyError) -> str:
    text = str(exc.args[0]) if exc.args else ""
    return repr(text.split(" is not a file")[0]) if text else "expected"
