"""Safe output files: everything is written to a temporary file beside the target and then
renamed over it, so an interrupted run never leaves a truncated file that looks finished.

The rename is atomic on one filesystem (the temporary file lives in the target's folder), so
two runs writing the same path leave one complete file (the last writer's), never a mix.
The data are flushed to disk before the rename, so a crash cannot leave a renamed file whose
contents never reached the disk. An interrupted write leaves at most a hidden
``.NAME.*.tmp*`` file beside the target, never a file under the target's name.
"""
from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

from .validation import InputError


def _umask() -> int:
    """The process umask, read without changing it where the OS allows (Linux), since
    setting and restoring it is racy with other threads creating files."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


# mkstemp creates files readable by the owner only; outputs get the usual 0666 & ~umask
_FILE_MODE = 0o666 & ~_umask()


def check_writable(path, name="output") -> Path:
    """Fail early (before a long run) if ``path`` is a folder, or its folder is missing or
    not writable. Writability is probed by creating (and removing) a temporary file there,
    which also catches read-only filesystems and works for root."""
    if not isinstance(path, (str, os.PathLike)) or str(path) == "":
        raise InputError(f"{name} must be a file path, got {path!r}")
    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    if p.is_dir():
        raise InputError(f"{name}: {p} is a directory, expected a file path")
    if not parent.is_dir():
        raise InputError(f"{name}: folder {parent} does not exist")
    try:
        fd, probe = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".probe", dir=parent)
    except OSError as e:
        raise InputError(f"{name}: folder {parent} is not writable ({e.strerror or e})") from None
    os.close(fd)
    os.unlink(probe)
    return p


def _fsync(path):
    with open(path, "rb") as f:
        os.fsync(f.fileno())


def _fsync_dir(folder):
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # not every platform opens folders
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextmanager
def atomic_path(path, name="output"):
    """Yield a temporary path in the same folder; on success flush it to disk and rename it
    to ``path``. On any error (or interrupt) the temporary file is removed and ``path`` is
    left as it was. Raises :class:`InputError` if ``path`` cannot be written."""
    p = check_writable(path, name)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp" + p.suffix,
                               dir=p.parent if str(p.parent) else ".")
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, _FILE_MODE)
        _fsync(tmp)
        os.replace(tmp, p)
        _fsync_dir(p.parent if str(p.parent) else ".")
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def atomic_write_text(path, text: str, name="output"):
    with atomic_path(path, name) as tmp:
        tmp.write_text(text, encoding="utf-8")


def atomic_write_bytes(path, data: bytes, name="output"):
    with atomic_path(path, name) as tmp:
        tmp.write_bytes(data)
