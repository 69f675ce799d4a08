"""Files the user names: read inputs with a size limit, write outputs only as regular files.

Inputs (:func:`read_limited`) are opened without blocking (a FIFO with no writer does not
hang), must be regular files, and are read up to a limit (``/dev/zero`` is refused, not read
for ever). Outputs (:func:`check_output`, :func:`open_output`) are refused when they are a
device, a FIFO, a socket, a folder or one of the inputs, or when they exist and ``force`` is
not given; :func:`open_output` checks again on the open descriptor, so a path that turns into
something else between the check and the open is still refused.

Every refusal is a :class:`FileRefused` (an ``OSError`` whose text is one line naming the
file and the problem), so the CLI prints it as ``error: ...`` with exit status 2.
"""

from __future__ import annotations

import os
import re
import stat
from collections.abc import Iterable
from pathlib import Path

from app.limits import NAME_MAX_CHARS


class FileRefused(OSError):
    """A file the command will not read or write (one line)."""

    def __str__(self) -> str:
        return " ".join(str(self.args[0] if self.args else "").split())


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def read_limited(file: str | os.PathLike, limit: int, what: str = "") -> bytes:
    """The bytes of the regular file ``file``, at most ``limit`` of them (else refused)."""
    name = f"{what}: {os.fspath(file)}" if what else os.fspath(file)
    try:
        fd = os.open(file, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise FileRefused(f"{name}: file not found") from None
    except IsADirectoryError:
        raise FileRefused(f"{name}: is a directory, not a file") from None
    except OSError as exc:
        raise FileRefused(f"{name}: cannot read ({exc.strerror or exc})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise FileRefused(f"{name}: is {_kind(st.st_mode)}, not a regular file")
        if st.st_size > limit:
            raise FileRefused(f"{name}: file is too large ({st.st_size} bytes, limit {limit})")
        chunks, total = [], 0
        while True:
            chunk = os.read(fd, min(1 << 20, limit + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
            if total > limit:
                raise FileRefused(f"{name}: file is too large (limit {limit} bytes)")
        return b"".join(chunks)
    except FileRefused:
        raise
    except OSError as exc:
        raise FileRefused(f"{name}: cannot read ({exc.strerror or exc})") from None
    finally:
        os.close(fd)


def check_input(file: str | os.PathLike, limit: int, what: str = "") -> Path:
    """Refuse ``file`` unless it is a regular file of at most ``limit`` bytes (no read)."""
    name = f"{what}: {os.fspath(file)}" if what else os.fspath(file)
    try:
        st = os.stat(file)
    except FileNotFoundError:
        raise FileRefused(f"{name}: file not found") from None
    except OSError as exc:
        raise FileRefused(f"{name}: cannot read ({exc.strerror or exc})") from None
    if not stat.S_ISREG(st.st_mode):
        raise FileRefused(f"{name}: is {_kind(st.st_mode)}, not a regular file")
    if st.st_size > limit:
        raise FileRefused(f"{name}: file is too large ({st.st_size} bytes, limit {limit})")
    return Path(file)


def _same(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.abspath(a) == os.path.abspath(b)


def check_output(file: str | os.PathLike, *, inputs: Iterable[str | os.PathLike] = (),
                 force: bool = False, what: str = "--out") -> Path:
    """Refuse to write ``file`` unless it is (or will be) a regular file in an existing
    folder, none of ``inputs``, and new (or ``force``). Creates nothing."""
    out = Path(file)
    name = f"{what}: {out}" if what else str(out)
    if not out.name or out.name in (".", ".."):
        raise FileRefused(f"{name}: not a file name")
    parent = out.parent
    if not parent.is_dir():
        raise FileRefused(f"{name}: folder {parent} does not exist")
    for other in inputs:
        if other is not None and _same(out, other):
            raise FileRefused(f"{name}: is the input file {other}; choose another output")
    try:
        st = os.stat(out)
    except FileNotFoundError:
        if out.is_symlink():
            raise FileRefused(f"{name}: is a dangling symbolic link") from None
        return out
    except OSError as exc:
        raise FileRefused(f"{name}: cannot write ({exc.strerror or exc})") from None
    if not stat.S_ISREG(st.st_mode):
        raise FileRefused(f"{name}: is {_kind(st.st_mode)}; only regular files are written")
    if not force:
        raise FileRefused(f"{name}: exists already (--force overwrites it)")
    return out


def open_output(file: str | os.PathLike, *, force: bool = False, what: str = "--out") -> int:
    """A descriptor open for writing on the regular file ``file`` (created, or truncated
    with ``force``), checked on the open descriptor itself."""
    name = f"{what}: {os.fspath(file)}" if what else os.fspath(file)
    flags = os.O_WRONLY | os.O_CREAT | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0)
    if not force:
        flags |= os.O_EXCL
    try:
        fd = os.open(file, flags, 0o644)
    except FileExistsError:
        raise FileRefused(f"{name}: exists already (--force overwrites it)") from None
    except OSError as exc:  # a FIFO without a reader: ENXIO, a folder: EISDIR
        raise FileRefused(f"{name}: cannot write ({exc.strerror or exc})") from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        raise FileRefused(f"{name}: is {_kind(st.st_mode)}; only regular files are written")
    os.set_blocking(fd, True)
    os.ftruncate(fd, 0)
    return fd


_UNSAFE_NAME = re.compile(r"[^A-Za-z0-9._ -]+")


def safe_filename(name: object, default: str = "upload.csv",
                  limit: int = NAME_MAX_CHARS) -> str:
    """A file name a client sent, reduced to a harmless one: the last path component, only
    letters, digits, ``. _ -`` and spaces (everything else becomes ``_``), no leading dot
    or dash, at most ``limit`` characters (the suffix kept)."""
    text = str(name or "").replace("\\", "/").rsplit("/", 1)[-1]
    text = _UNSAFE_NAME.sub("_", text)
    text = re.sub(r"_+", "_", " ".join(text.split())).lstrip(".-_ ")
    if len(text) > limit:
        stem, dot, suffix = text.rpartition(".")
        suffix = suffix[:10] if dot else ""
        keep = limit - len(suffix) - (1 if suffix else 0)
        text = (stem if dot else text)[:keep].rstrip(". ") + ("." + suffix if suffix else "")
    return text or default


__all__ = ["FileRefused", "check_input", "check_output", "open_output", "read_limited",
           "safe_filename"]
