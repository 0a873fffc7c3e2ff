"""Safe output files: everything is written to a temporary file beside the target and then
renamed over it, so an interrupted run never leaves a truncated file that looks finished.

The rename is atomic on one filesystem (the temporary file lives in the target's folder), so
two runs writing the same path leave one complete file (the last writer's), never a mix.
The data are flushed to disk before the rename, so a crash cannot leave a renamed file whose
contents never reached the disk. An interrupted write leaves at most a hidden
``.NAME.*.tmp*`` file beside the target, never a file under the target's name.

Atomic replacement is for regular files only. What the path names decides the rest:

* a character device or a FIFO (``/dev/null``, a named pipe) is written through, never
  replaced; so are the process's own descriptors (``/dev/stdout``, ``/dev/fd/N``) and ``-``
  (standard output) where the caller allows it;
* a symbolic link is followed: its target is replaced (a link to nothing is refused);
* an existing file keeps its permission bits and (where the OS lets us) its owner;
* block devices, sockets and folders are refused.

Inputs (config, checkpoint) are read by :func:`read_regular`: regular files only, with a
size cap, and never blocking on a FIFO.
"""
from __future__ import annotations

import contextlib
import errno
import os
import re
import stat
import sys
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from .validation import InputError

#: ``-`` names standard output where a writer allows it (``allow_stdout=True``)
STDOUT = "-"
#: figure formats, chosen by the file's extension
FIGURE_FORMATS = ("png", "pdf", "svg")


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

_OWN_FD = r"/dev/(?:(stdout)|(stderr)|fd/(\d+))|/proc/self/fd/(\d+)"


@dataclass(frozen=True)
class _Target:
    """Where a write goes: ``kind`` is ``file`` (atomic replacement of ``path``, a regular
    file or a new one; ``st`` its current status if it exists), ``stream`` (a character
    device or FIFO at ``path``, written through) or ``fd`` (an open descriptor)."""

    kind: str
    path: Path | None = None
    st: os.stat_result | None = None
    fd: int | None = None


def _name_max(folder) -> int:
    try:
        return os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError, AttributeError):
        return 255


def _own_fd(text: str):
    """The descriptor a path names if it is one of the process's own (``/dev/stdout``...)."""
    m = re.fullmatch(_OWN_FD, os.path.abspath(text))
    if m is None:
        return None
    return 1 if m[1] else 2 if m[2] else int(m[3] or m[4])


def _kind_name(mode) -> str:
    return ("a block device" if stat.S_ISBLK(mode) else "a socket" if stat.S_ISSOCK(mode)
            else "not a regular file")


def _target(path, name, allow_stdout=False) -> _Target:
    """Classify an output path (see the module docstring), or raise :class:`InputError`."""
    if not isinstance(path, (str, os.PathLike)) or os.fspath(path) in ("", b""):
        raise InputError(f"{name} must be a file path, got {path!r}")
    text = os.fspath(path)
    if text == STDOUT:
        if not allow_stdout:
            raise InputError(f"{name}: '-' (standard output) is not supported here; give a "
                             f"file path")
        return _Target("fd", fd=1)
    fd = _own_fd(text)
    if fd is not None:
        try:
            os.fstat(fd)
        except OSError:
            raise InputError(f"{name}: {text} is not open in this process") from None
        return _Target("fd", fd=fd)
    p = Path(text)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        if p.is_symlink():
            raise InputError(f"{name}: {p} is a symbolic link to a missing file "
                             f"({os.readlink(p)}); point it at a file or give another "
                             f"path") from None
        st = None
    except OSError as e:
        if e.errno == errno.ENAMETOOLONG:
            _check_name_length(p, name)
            raise InputError(f"{name}: path too long ({len(os.fsencode(text))} bytes): "
                             f"{text[:60]}...") from None
        if e.errno in (errno.ENOTDIR, errno.ELOOP):
            raise InputError(f"{name}: {p}: {e.strerror}") from None
        raise InputError(f"{name}: cannot reach {p} ({e.strerror or e})") from None
    if st is not None:
        if stat.S_ISDIR(st.st_mode):
            raise InputError(f"{name}: {p} is a directory, expected a file path")
        if stat.S_ISCHR(st.st_mode) or stat.S_ISFIFO(st.st_mode):
            if not os.access(p, os.W_OK):
                raise InputError(f"{name}: {p} is not writable")
            return _Target("stream", path=p)
        if not stat.S_ISREG(st.st_mode):
            raise InputError(f"{name}: {p} is {_kind_name(st.st_mode)}; expected a file, "
                             f"a character device or a FIFO")
        if p.is_symlink():  # replace the link's target, keep the link
            p = Path(os.path.realpath(p))
    return _Target("file", path=p, st=st)


def _folder(p: Path) -> Path:
    return p.parent if str(p.parent) else Path(".")


def _temp_affixes(p: Path, max_len: int) -> tuple[str, str]:
    """Prefix and suffix of a temporary file beside ``p`` that fit in a file name
    (``.NAME.XXXXXXXX.tmp.SUFFIX``, the name cut short if need be)."""
    suffix = ".tmp" + (p.suffix if len(p.suffix) <= 10 else "")
    room = max_len - len(os.fsencode(suffix)) - 8 - 2  # mkstemp adds 8 random characters
    name = p.name
    while len(os.fsencode(name)) > room:
        name = name[:-1]
    return f".{name}.", suffix


def _check_name_length(p: Path, name) -> int:
    """The folder's limit on a file name; raise if ``p``'s name is longer."""
    parent = _folder(p)
    limit = _name_max(parent if parent.is_dir() else ".")
    size = len(os.fsencode(p.name))
    if size > limit:
        raise InputError(f"{name}: file name too long ({size} bytes; at most {limit} here): "
                         f"{p.name[:40]}...")
    return limit


def _check_file_target(t: _Target, name):
    parent = _folder(t.path)
    if not parent.is_dir():
        raise InputError(f"{name}: folder {parent} does not exist")
    limit = _check_name_length(t.path, name)
    # writability is probed by creating (and removing) a temporary file there, which also
    # catches read-only filesystems and works for root
    prefix, _ = _temp_affixes(t.path, limit)
    try:
        fd, probe = tempfile.mkstemp(prefix=prefix, suffix=".probe", dir=parent)
    except OSError as e:
        if e.errno == errno.ENAMETOOLONG:
            raise InputError(f"{name}: path too long: {t.path}") from None
        raise InputError(f"{name}: folder {parent} is not writable ({e.strerror or e})") from None
    os.close(fd)
    os.unlink(probe)


def check_writable(path, name="output", *, allow_stdout=False) -> Path:
    """Fail early (before a long run) if ``path`` cannot be written: a folder, a missing or
    unwritable folder, a too-long name, a link to nothing, a block device or socket. ``-``
    (standard output) only with ``allow_stdout``."""
    t = _target(path, name, allow_stdout)
    if t.kind == "file":
        _check_file_target(t, name)
    return Path(os.fspath(path))


def is_stdout(path) -> bool:
    """True if ``path`` names this process's standard output: ``-``, ``/dev/stdout``,
    ``/dev/fd/1`` or ``/proc/self/fd/1`` (so a check for "both to standard output" cannot be
    dodged by spelling it differently)."""
    if path is None:
        return False
    text = os.fspath(path)
    return text == STDOUT or (isinstance(text, str) and _own_fd(text) == 1)


def is_regular_target(path) -> bool:
    """True if ``path`` is (or will be) a regular file, not a device, FIFO or descriptor."""
    try:
        return _target(path, "output").kind == "file"
    except InputError:
        return True  # reported by check_writable with its reason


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


def _keep_mode_and_owner(tmp, st):
    """A replaced file keeps its permission bits and owner; a new one gets 0666 & ~umask.
    Only root may give a file away, so another user's owner is kept where allowed."""
    if st is None:
        os.chmod(tmp, _FILE_MODE)
        return
    os.chmod(tmp, stat.S_IMODE(st.st_mode))
    mine = os.stat(tmp)
    if (mine.st_uid, mine.st_gid) != (st.st_uid, st.st_gid):
        try:
            os.chown(tmp, st.st_uid, st.st_gid)
        except PermissionError:
            pass
        os.chmod(tmp, stat.S_IMODE(st.st_mode))  # chown clears set-id bits


def _write_all(fd: int, data):
    view = memoryview(data).cast("B")
    while view:
        n = os.write(fd, view)
        view = view[n:]


def _write_through(t: _Target, data):
    """Write ``data`` to a stream target (a device, a FIFO or an own descriptor)."""
    if t.kind == "fd":
        for f in (sys.stdout, sys.stderr):
            try:
                f.flush()  # keep the order with what was printed before
            except (OSError, ValueError):
                pass
        _write_all(t.fd, data)
        return
    fd = os.open(t.path, os.O_WRONLY | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0))
    try:
        _write_all(fd, data)
    finally:
        os.close(fd)


@contextmanager
def atomic_path(path, name="output", *, allow_stdout=False):
    """Yield a temporary path in the same folder; on success flush it to disk and rename it
    to ``path``. On any error (or interrupt) the temporary file is removed and ``path`` is
    left as it was. Raises :class:`InputError` if ``path`` cannot be written. A device, FIFO
    or descriptor target gets the finished temporary file's bytes written through."""
    check_writable(path, name, allow_stdout=allow_stdout)
    t = _target(path, name, allow_stdout)
    if t.kind != "file":
        fd, tmp = tempfile.mkstemp(prefix=".stickslip.", suffix=".tmp")
        os.close(fd)
        try:
            yield Path(tmp)
            _write_through(t, Path(tmp).read_bytes())
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        return
    folder = _folder(t.path)
    prefix, suffix = _temp_affixes(t.path, _name_max(folder))
    fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=suffix, dir=folder)
    os.close(fd)
    try:
        yield Path(tmp)
        _keep_mode_and_owner(tmp, t.st)
        _fsync(tmp)
        os.replace(tmp, t.path)
        _fsync_dir(folder)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def atomic_write_bytes(path, data, name="output", *, allow_stdout=False):
    """Write ``data`` (bytes-like) to ``path``: atomically for a file, through for a stream.
    A failed write (e.g. a full disk) raises ``OSError`` naming ``path``."""
    t = _target(path, name, allow_stdout)
    try:
        if t.kind != "file":
            _write_through(t, data)
            return
        with atomic_path(path, name) as tmp:
            fd = os.open(tmp, os.O_WRONLY | os.O_TRUNC)
            try:
                _write_all(fd, data)
            finally:
                os.close(fd)
    except OSError as e:
        if e.filename is None and e.errno is not None:  # os.write names no file
            raise OSError(e.errno, e.strerror, os.fspath(path)) from None
        raise


def atomic_write_text(path, text: str, name="output", *, allow_stdout=False):
    atomic_write_bytes(path, text.encode("utf-8"), name, allow_stdout=allow_stdout)


def figure_format(path, name="--plot") -> str:
    """The figure format a file's extension asks for (png, pdf, svg); anything else is refused
    rather than written as PNG bytes under another name."""
    ext = Path(os.fspath(path)).suffix.lower().lstrip(".")
    if ext not in FIGURE_FORMATS:
        raise InputError(f"{name}: the extension chooses the figure format: .png, .pdf or .svg; "
                         f"got {Path(os.fspath(path)).name!r}")
    return ext


def same_file(a, b) -> bool:
    """True if two paths name one file (existing: same inode; else the same real path)."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.realpath(a) == os.path.realpath(b)


class NotReadable(Exception):
    """An input path that :func:`read_regular` refuses; the message says why (no path)."""


def read_regular(path, limit: int) -> bytes:
    """The bytes of the regular file ``path``, at most ``limit`` of them.

    A FIFO, a device or a folder is refused (a FIFO would block forever, ``/dev/zero`` would
    never end), as is a larger file. Opened non-blocking so a FIFO cannot hang the open.
    Raises :class:`NotReadable` with the reason, or ``FileNotFoundError``.
    """
    if not isinstance(path, (str, os.PathLike)) or os.fspath(path) in ("", b""):
        raise NotReadable("is an empty path; give a file")
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0)
                     | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NOCTTY", 0))
    except FileNotFoundError:
        raise
    except OSError as e:
        if e.errno == errno.ENAMETOOLONG:
            raise NotReadable("has too long a name") from None
        raise NotReadable(f"cannot be read ({e.strerror or e.__class__.__name__})") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise NotReadable("is a directory, not a file")
        if not stat.S_ISREG(st.st_mode):
            what = ("a FIFO" if stat.S_ISFIFO(st.st_mode) else "a device"
                    if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) else "a socket")
            raise NotReadable(f"is {what}, not a regular file")
        if st.st_size > limit:
            raise NotReadable(f"is too large ({st.st_size} bytes; at most {limit})")
        chunks, size = [], 0
        while size <= limit:  # the file may grow while it is read
            try:
                chunk = os.read(fd, min(1 << 20, limit + 1 - size))
            except OSError as e:
                raise NotReadable(f"cannot be read ({e.strerror or e})") from None
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
        if size > limit:
            raise NotReadable(f"is too large (more than {limit} bytes)")
        return b"".join(chunks)
    finally:
        os.close(fd)


def write_netcdf(ds, path, name="output"):
    """Write an xarray dataset as NetCDF (h5netcdf) to ``path``, atomically.

    The file is built in memory and then written like any other bytes: HDF5 writing into a
    file on a full disk fails inside the library (a RuntimeError, or a segfault while it
    closes the half-written file), whereas a plain write fails with a clean ``OSError``
    (ENOSPC) that leaves nothing behind. Map datasets are small (kilobytes to megabytes).
    """
    check_writable(path, name)
    with _local_dask():
        data = ds.to_netcdf(engine="h5netcdf")
    atomic_write_bytes(path, data, name)


def _local_dask():
    """A dask.distributed Client set as dask's default scheduler (a map run on a cluster)
    makes xarray take a cluster-wide lock named after the target of a write, which an
    in-memory write has not (it fails); the datasets are numpy arrays: no dask at all."""
    if "dask" not in sys.modules:
        return contextlib.nullcontext()
    import dask
    return dask.config.set(scheduler="synchronous")
