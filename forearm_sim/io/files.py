"""Opening the files a user names: regular files only, read within a stated byte limit.

Every input file goes through :func:`check_file` before it is opened, so that a FIFO
(which blocks the open until a writer comes), a device (``/dev/zero`` never ends) or a
folder is refused by name instead of hanging or filling memory, and through
:func:`read_text` or :func:`open_text`, which stop reading at the limit of that kind of
file and say so.

The limits are generous for real recordings and small for hand-written files:

* a table (trial, EMG, stroke or stimulation file): :data:`MAX_TABLE_BYTES`;
* a session's ``trials.csv``: :data:`MAX_INDEX_BYTES`;
* a muscle file or a sweep spec: :data:`MAX_SMALL_BYTES`.
"""

from __future__ import annotations

import io
import os
import stat
from pathlib import Path

from forearm_sim.errors import InputFileError

# 20 minutes at 10 kHz of ten columns written with ten digits is about 1.3 GB; a trial of
# the protocols (a few seconds at 2 kHz) is well under 1 MB.
MAX_TABLE_BYTES = 1 << 30
MAX_INDEX_BYTES = 8 << 20
MAX_SMALL_BYTES = 1 << 20


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a named pipe (FIFO)"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def _refusal(path, mode: int) -> InputFileError:
    return InputFileError(
        path,
        f"is {_kind(mode)}, not a file: give a regular file"
        + (" inside it" if stat.S_ISDIR(mode) else " (a copy of the data saved to disk)"),
    )


def check_file(path) -> Path:
    """``path`` if it names a regular file (a link to one is fine).

    Raises:
        InputFileError: It does not exist, cannot be looked at, or is a folder, a FIFO,
            a device or a socket; the message names it and what it is.
    """
    path = Path(path)
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        if path.is_symlink():
            target = os.readlink(path)
            raise InputFileError(
                path, f"is a symbolic link to {target}, which does not exist"
            ) from None
        raise InputFileError(path, "does not exist") from None
    except OSError as exc:
        raise InputFileError(path, f"cannot read: {exc.strerror or exc}") from None
    if not stat.S_ISREG(mode):
        raise _refusal(path, mode)
    return path


class _Capped(io.RawIOBase):
    """A file's bytes, refused past ``limit`` (the file may grow while it is read)."""

    def __init__(self, f, path, limit: int, what: str):
        self._f, self._path, self._left, self._limit, self._what = f, path, limit, limit, what

    def readable(self) -> bool:
        return True

    def readinto(self, b) -> int:
        try:
            n = self._f.readinto(b)
        except OSError as exc:  # EIO of a failing disk or network filesystem, ...
            raise InputFileError(self._path, f"cannot read: {exc.strerror or exc}") from None
        self._left -= n
        if self._left < 0:
            raise too_large(self._path, self._limit, self._what)
        return n

    def close(self) -> None:
        self._f.close()
        super().close()


def too_large(path, limit: int, what: str) -> InputFileError:
    return InputFileError(
        path, f"is larger than {_size(limit)}, the limit for {what}: is it the right file?"
    )


def _size(n: int) -> str:
    for unit, scale in (("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= scale:
            return f"{n / scale:g} {unit}"
    return f"{n} bytes"


def open_binary(path, *, limit: int, what: str):
    """``path`` opened for reading bytes, refused past ``limit`` bytes.

    Args:
        limit: The most bytes read; more raise an InputFileError naming the limit.
        what: The kind of file, for the message (``"a muscle file"``).
    """
    path = check_file(path)
    try:
        # O_NONBLOCK: should the file have become a FIFO since the check, the open does
        # not wait for a writer; fstat below refuses it.
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as exc:
        raise InputFileError(path, f"cannot read: {exc.strerror or exc}") from None
    f = os.fdopen(fd, "rb", buffering=0)
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        f.close()
        raise _refusal(path, st.st_mode)
    if st.st_size > limit:
        f.close()
        raise too_large(path, limit, what)
    os.set_blocking(fd, True)
    return io.BufferedReader(_Capped(f, path, limit, what))


def open_text(path, *, limit: int, what: str):
    """``path`` as UTF-8 text (a byte-order mark dropped, CRLF kept for the reader to
    strip), refused past ``limit`` bytes; see :func:`open_binary`."""
    return io.TextIOWrapper(
        open_binary(path, limit=limit, what=what), encoding="utf-8-sig", newline=""
    )


def read_text(path, *, limit: int, what: str) -> str:
    """The whole of ``path`` as text (UTF-8, a byte-order mark dropped).

    Raises:
        InputFileError: As :func:`check_file`; larger than ``limit``; not UTF-8 (the
            message names the line of the first bad byte).
    """
    with open_binary(path, limit=limit, what=what) as f:
        data = f.read()
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise InputFileError(path, "not UTF-8 text", line=line) from None
