"""Safe output files: everything is written to a temporary file beside the target and then
renamed over it, so an interrupted run never leaves a truncated file that looks finished."""
from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

from .validation import InputError


def check_writable(path, name="output") -> Path:
    """Fail early (before a long run) if ``path``'s folder is missing or not writable."""
    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    if p.exists() and p.is_dir():
        raise InputError(f"{name}: {p} is a directory, expected a file path")
    if not parent.is_dir():
        raise InputError(f"{name}: folder {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise InputError(f"{name}: folder {parent} is not writable")
    return p


@contextmanager
def atomic_path(path):
    """Yield a temporary path in the same folder; rename it to ``path`` on success."""
    p = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp" + p.suffix, dir=p.parent or ".")
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, p)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def atomic_write_text(path, text: str):
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def atomic_write_bytes(path, data: bytes):
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
