"""Where the compiled kernels live, and when they are stale.

numba's own cache keys a function by its bytecode and its file, not by the functions it
calls from other files: after an edit of a part, a cached kernel would keep running the
old part. The engine's entry points (:func:`entry`) are therefore cached in a folder named
by a hash of the source of every module that can go into a kernel (the packages
:mod:`stickslip.parts` and :mod:`stickslip.engine`): an edit anywhere there gives a new
folder, so nothing stale is ever loaded. The inner functions are not cached on their own;
their code is part of each entry point's.

The folder is ``$STICKSLIP_CACHE_DIR`` if set, else ``$NUMBA_CACHE_DIR/stickslip``, else
``$XDG_CACHE_HOME/stickslip`` (default ``~/.cache/stickslip``), then ``<version>-<hash>``.
Processes compiling at once (``stickslip warmup``) take a lock on the folder while they
write an index.
"""
from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

from filelock import FileLock
from numba import njit
from numba.core.caching import CompileResultCacheImpl, FunctionCache, _CacheLocator

_PACKAGE = Path(__file__).resolve().parents[1]
#: the subpackages whose sources go into the kernels
KERNEL_SOURCES = ("parts", "engine")


@functools.cache
def source_hash() -> str:
    """sha256 of the package's import name and every kernel source file (path and
    content), hex. The name is in it because a kernel's index pickles references to the
    modules it was compiled from: the same sources imported under another name (a copy
    of the package beside this one) must not read this one's index."""
    h = hashlib.sha256(__name__.partition(".")[0].encode() + b"\0")
    for sub in KERNEL_SOURCES:
        for path in sorted((_PACKAGE / sub).rglob("*.py")):
            h.update(str(path.relative_to(_PACKAGE)).encode())
            h.update(b"\0")
            h.update(path.read_bytes())
            h.update(b"\0")
    return h.hexdigest()


def cache_root() -> Path:
    """The folder under which the kernels' folders are (module docstring)."""
    if os.environ.get("STICKSLIP_CACHE_DIR"):
        return Path(os.environ["STICKSLIP_CACHE_DIR"])
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"]) / "stickslip"
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "stickslip"


def cache_dir() -> Path:
    """This source tree's kernel folder."""
    from .. import __version__
    return cache_root() / f"{__version__}-{source_hash()[:16]}"


class _Locator(_CacheLocator):
    def __init__(self, py_func, py_file):
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno

    def get_cache_path(self):
        return str(cache_dir())

    def get_source_stamp(self):
        return source_hash()

    def get_disambiguator(self):
        return str(self._lineno)

    @classmethod
    def from_function(cls, py_func, py_file):
        self = cls(py_func, py_file)
        try:
            self.ensure_cache_path()
        except OSError:  # not writable: compile every time rather than fail
            return None
        return self


class _Impl(CompileResultCacheImpl):
    _locator_classes = [_Locator]


class _Cache(FunctionCache):
    """numba's function cache, shared by processes, and never a reason to fail: an index
    that cannot be read (truncated, or written by an incompatible numba) is a miss, and
    is replaced when the kernel is saved."""
    _impl_class = _Impl

    def load_overload(self, sig, target_context):
        try:
            return super().load_overload(sig, target_context)
        except Exception:  # noqa: BLE001 - any unreadable entry means: compile
            return None

    def save_overload(self, sig, data):
        with FileLock(Path(self._cache_path) / ".lock"):  # processes share the index
            try:
                super().save_overload(sig, data)
            except Exception:  # noqa: BLE001 - an unreadable index: start it again
                Path(self._cache_file._index_path).unlink(missing_ok=True)
                super().save_overload(sig, data)


def entry(**options):
    """``numba.njit(**options)`` for an entry point of the engine (called from Python),
    cached in :func:`cache_dir`."""
    def wrap(fn):
        disp = njit(**options)(fn)
        try:
            disp._cache = _Cache(disp.py_func)
        except RuntimeError:  # no locator: no cache
            pass
        return disp
    return wrap
