"""Checkpoints of long maps: finished points survive Ctrl-C and a killed process.

A checkpoint is one JSON document (data only: never pickle), rewritten atomically (temporary
file, then rename) after every chunk of finished points, so it is always either the previous
or the next complete version. It holds

* a ``fingerprint``: a hash of everything that determines the results (strategy, grid,
  initial state, method, parameters, settings, gains, tuning options, seed, version), so a
  checkpoint of another map is never mixed in;
* the finished points, ``{index: record}``, with floats written exactly (``repr``
  round-trips a float64) so a resumed map equals an uninterrupted one bit for bit;
* a SHA-256 ``checksum`` of the rest, so a truncated, edited or corrupt file is detected.

Anything that does not verify raises :class:`~stickslip.validation.CheckpointError` with a
message saying what to do; nothing unverified is reused. A lock file beside the checkpoint
keeps two runs from writing the same checkpoint at once.
"""
from __future__ import annotations

import hashlib
import json
import os
import stat
from pathlib import Path

from ..files import NotReadable, atomic_write_text, check_writable, read_regular
from ..signals import deferred_interrupts
from ..validation import CheckpointError

FORMAT = "stickslip.map-checkpoint"
FORMAT_VERSION = 1
#: size cap of a checkpoint file: a point's record is ~200 bytes (tuned maps), so this leaves
#: ample room while refusing, e.g., /dev/zero-like growth before it exhausts memory
BASE_BYTES = 1 << 20
BYTES_PER_POINT = 4096


def _canonical(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True,
                      default=_jsonable)


def _jsonable(x):
    """Numpy scalars and arrays into plain JSON values (exact for floats)."""
    if hasattr(x, "tolist"):
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def fingerprint(spec: dict) -> str:
    """SHA-256 of a canonical JSON rendering of what determines a map's results.

    Floats are rendered with ``float.hex`` so that no two different grids can collide
    through rounding in their decimal form.
    """
    return hashlib.sha256(_canonical(_hex_floats(spec)).encode()).hexdigest()


def _hex_floats(obj):
    if isinstance(obj, dict):
        return {str(k): _hex_floats(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_hex_floats(v) for v in obj]
    if hasattr(obj, "tolist"):
        return _hex_floats(obj.tolist())
    if isinstance(obj, float):
        return float.hex(obj)
    return obj


def _checksum(body: dict) -> str:
    return hashlib.sha256(_canonical(body).encode()).hexdigest()


def _plain(value):
    """A record value as a JSON value: floats exact (NaN kept as a JSON extension)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if hasattr(value, "item"):
        value = value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(f"checkpoint record values must be numbers, strings or dicts, got "
                    f"{type(value).__name__}")


class Checkpoint:
    """Finished points of one map, persisted at ``path``.

    ``restart=True`` discards an existing checkpoint (of any kind) instead of resuming.
    ``validate(index, record)`` checks each stored record against the map's schema and
    raises ``ValueError`` saying what is wrong; a record that fails is never reused.
    Use as a context manager to hold the lock while the map runs.
    """

    def __init__(self, path, fingerprint: str, n_points: int, *, restart: bool = False,
                 validate=None):
        self.path = Path(path)
        self.fingerprint = fingerprint
        self.n_points = int(n_points)
        self.validate = validate
        self.records: dict[int, dict] = {}
        self._lock = None
        if self.path.is_symlink():  # our own file: a link here was planted, never follow it
            raise CheckpointError(f"checkpoint {self.path} is a symbolic link; remove it "
                                  f"(the checkpoint is always a plain file)")
        check_writable(self.path, "checkpoint")
        if self.path.exists() and not self.path.is_file():
            raise CheckpointError(f"checkpoint {self.path} is not a regular file; remove it "
                                  f"or choose another output")
        self._acquire_lock()
        try:
            if restart:
                self._unlink()
            elif self.path.exists():
                self.records = self._read()
            self.saved = len(self.records)   # the points on disk (an interrupt's count)
        except BaseException:  # refused (or interrupted): leave no lock file behind
            self._release_lock(delete=True)
            raise

    # --- reading --------------------------------------------------------------------------
    def _bad(self, why: str) -> CheckpointError:
        return CheckpointError(f"checkpoint {self.path} {why}; delete it (or pass --restart / "
                               f"restart=True) to start the map over")

    @property
    def size_limit(self) -> int:
        return BASE_BYTES + BYTES_PER_POINT * self.n_points

    def _read(self) -> dict[int, dict]:
        try:
            text = read_regular(self.path, self.size_limit).decode("utf-8")
        except NotReadable as e:
            raise self._bad(str(e)) from None
        except (OSError, UnicodeDecodeError) as e:
            raise self._bad(f"cannot be read ({e.__class__.__name__})") from None
        try:
            doc = json.loads(text)
        except json.JSONDecodeError:
            raise self._bad("is truncated or corrupt (not valid JSON)") from None
        except RecursionError:
            raise self._bad("is corrupt (nested too deeply)") from None
        except ValueError as e:  # e.g. an integer with more digits than Python converts
            raise self._bad(f"is corrupt ({e.__class__.__name__}: "
                            f"{str(e).split(':')[0]})") from None
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            raise self._bad("is not a stickslip map checkpoint")
        if doc.get("format_version") != FORMAT_VERSION:
            raise self._bad(f"has format version {doc.get('format_version')!r}, "
                            f"expected {FORMAT_VERSION}")
        checksum = doc.pop("checksum", None)
        try:
            expected = _checksum(doc)
        except (RecursionError, ValueError, TypeError):
            raise self._bad("is corrupt (nested too deeply)") from None
        if checksum != expected:
            raise self._bad("is corrupt (checksum mismatch)")
        if doc.get("fingerprint") != self.fingerprint:
            raise CheckpointError(
                f"checkpoint {self.path} belongs to a different map (other grid, strategy, "
                f"initial state, method, parameters, settings or version); rerun with the "
                f"original options to resume it, or delete it (or pass --restart / "
                f"restart=True) to start this map over")
        if doc.get("n_points") != self.n_points:
            raise self._bad("does not match the grid size")
        records = {}
        for item in doc.get("points", []):
            if (not isinstance(item, list) or len(item) != 2 or not isinstance(item[0], int)
                    or not 0 <= item[0] < self.n_points or not isinstance(item[1], dict)):
                raise self._bad("has a malformed point entry")
            if item[0] in records:
                raise self._bad(f"has point {item[0]} twice")
            if self.validate is not None:
                try:
                    self.validate(item[0], item[1])
                except (ValueError, TypeError, KeyError) as e:
                    raise self._bad(f"has an invalid record for point {item[0]} ({e})") from None
            records[item[0]] = item[1]
        return records

    # --- writing --------------------------------------------------------------------------
    def add(self, index: int, record: dict):
        self.records[int(index)] = {str(k): _plain(v) for k, v in record.items()}

    def save(self):
        body = {"format": FORMAT, "format_version": FORMAT_VERSION,
                "fingerprint": self.fingerprint, "n_points": self.n_points,
                "points": [[k, self.records[k]] for k in sorted(self.records)]}
        body["checksum"] = _checksum(body)
        with deferred_interrupts():  # the file and its count change together
            atomic_write_text(self.path, _canonical(body))
            self.saved = len(body["points"])

    @property
    def done(self) -> set[int]:
        return set(self.records)

    def remove(self):
        """Delete the checkpoint (the map is complete) and release the lock."""
        self._unlink()
        self._release_lock(delete=True)

    def _unlink(self):
        try:
            self.path.unlink()
        except FileNotFoundError:
            pass

    # --- one run per checkpoint -----------------------------------------------------------
    def _acquire_lock(self):
        try:
            import fcntl
        except ImportError:  # not POSIX: no lock, atomic writes still prevent corruption
            return
        lock_path = self.path.with_name(self.path.name + ".lock")
        f = _open_lock(lock_path)
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            raise CheckpointError(f"checkpoint {self.path} is in use by another running map; "
                                  f"wait for it to finish or choose another output") from None
        self._lock = (f, lock_path)

    def _release_lock(self, delete=False):
        if self._lock is None:
            return
        f, lock_path = self._lock
        self._lock = None
        if delete:
            try:
                os.unlink(lock_path)
            except FileNotFoundError:
                pass
        f.close()

    def close(self):
        """Release the lock and delete its file (it holds no data), keeping the checkpoint
        (the map did not finish), so an interrupted run leaves only the checkpoint."""
        self._release_lock(delete=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def _open_lock(lock_path: Path):
    """Open (creating) the lock file without ever following a symbolic link: a link planted
    at the lock's name would otherwise create or touch a file at its target. A FIFO or
    device there is refused too (O_NONBLOCK keeps the open from hanging on a FIFO)."""
    flags = (os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
             | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0))
    try:
        fd = os.open(lock_path, flags, 0o666)
    except OSError as e:
        if lock_path.is_symlink():
            raise CheckpointError(f"lock file {lock_path} is a symbolic link; remove it (a "
                                  f"lock file is always a plain file)") from None
        raise CheckpointError(f"cannot create the lock file {lock_path} "
                              f"({e.strerror or e})") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise CheckpointError(f"lock file {lock_path} is not a regular file; remove it")
    return os.fdopen(fd, "r+b", buffering=0)
