"""A probabilistic map streamed to a Zarr store: its output and its checkpoint in one.

A sweep of 10⁵–10⁸ runs cannot hold its cases in memory. With ``out`` a ``.zarr`` path
the map writes every finished chunk of samples into its region of the store as it arrives,
and a rerun of the same request resumes from the chunks on disk.

Layout (Zarr v3; ``xarray.open_zarr`` reads it, :func:`load` gives the map):

* coordinates ``wob`` [kN], ``rpm`` [RPM], ``sample``; the sampled parameter values over
  ``sample`` (as a NetCDF map with kept samples has them);
* ``sss`` (sample, wob, rpm) float64 and ``status`` (sample, wob, rpm) int8, the index of
  the run's status in ``flag_meanings`` (-1: not run yet), in chunks of
  ``store_chunk_samples`` whole samples;
* once complete, the per-point reductions over (wob, rpm) (and a tuned map's gains and
  costs) and the group attribute ``store_complete = 1``.

A chunk is on disk once its ``status`` chunk file is: the SSS is written first, and zarr's
local store replaces every chunk file atomically, so a kill leaves each chunk complete or
absent. The group attribute ``store_fingerprint`` (a hash of everything that determines the
results, as a map checkpoint's ``fingerprint``) keeps another map's store from
being mixed in; a lock file beside the store keeps two runs from writing it at once.
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path

from typing import TYPE_CHECKING

import numpy as np

from .. import validation as v
from ..core.metrics import STATUSES
from ..validation import CheckpointError

if TYPE_CHECKING:   # (xarray is imported where a store is read or written: the CLI's checks
    import xarray as xr  # of an output path stay light)

SUFFIX = ".zarr"
FORMAT = "stickslip.sample-store"
FORMAT_VERSION = 1
#: the store's own attributes (not the map's: :func:`load` drops them)
STORE_ATTRS = ("store_format", "store_format_version", "store_fingerprint",
               "store_chunk_samples", "store_complete")
#: runs per chunk of whole samples, at most (one sample a chunk if a sample has more)
CHUNK_RUNS = 1000
#: bytes of SSS and status the reduction reads at once (the client's memory bound)
REDUCE_BYTES = 64 << 20
NOT_RUN = -1


def is_store(path) -> bool:
    """Whether ``path`` names a Zarr store (by its ``.zarr`` suffix)."""
    return path is not None and Path(os.fspath(path)).name.lower().endswith(SUFFIX)


def chunk_samples(n_points: int) -> int:
    """Samples per chunk of a map of ``n_points`` points: whole samples, at most
    :data:`CHUNK_RUNS` runs (a function of the grid only, so that the layout of a store
    does not depend on the machine that resumes it)."""
    return max(1, CHUNK_RUNS // max(1, n_points))


def check_target(path, name="--out") -> Path:
    """Refuse, before anything runs, a store path that cannot be written: a missing or
    unwritable folder, a symbolic link, or something there that is not a folder."""
    p = Path(os.fspath(path))
    if p.is_symlink():
        raise v.InputError(f"{name}: {p} is a symbolic link; give the store's own path")
    if p.exists() and not p.is_dir():
        raise v.InputError(f"{name}: {p} exists and is not a Zarr store (a folder)")
    if p.is_dir() and not os.access(p, os.W_OK | os.X_OK):
        raise v.InputError(f"{name}: store {p} is not writable")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise v.InputError(f"{name}: folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise v.InputError(f"{name}: folder {parent} is not writable")
    return p


def encode_status(names) -> np.ndarray:
    """Status names -> int8 codes (index in STATUSES)."""
    codes = {s: i for i, s in enumerate(STATUSES)}
    return np.array([codes[s] for s in np.ravel(names)], dtype=np.int8).reshape(np.shape(names))


def decode_status(codes) -> np.ndarray:
    """int8 codes -> status names (object array; "" where not run)."""
    names = np.array(("",) + STATUSES, dtype=object)
    return names[np.asarray(codes, dtype=np.int64) + 1]


def _group_attrs(path: Path) -> dict | None:
    """The group attributes of the Zarr store at ``path`` (None: no store there)."""
    import zarr
    try:
        return dict(zarr.open_group(str(path), mode="r").attrs)
    except Exception:  # any reader failure: not a store
        return None


def _ours(path: Path) -> dict | None:
    """The store's group attributes if ``path`` is a stickslip sample store, else None."""
    attrs = _group_attrs(path)
    return attrs if attrs is not None and attrs.get("store_format") == FORMAT else None


def is_sample_store(path) -> bool:
    """Whether ``path`` is a streamed map's store (complete or not)."""
    p = Path(os.fspath(path))
    return is_store(p) and p.is_dir() and _ours(p) is not None


def save(ds: xr.Dataset, path):
    """Write a (small) map's dataset as a Zarr store at ``path``, atomically: built in a
    folder beside it, then renamed into place. An existing store there is replaced only if
    it is a map's (a stickslip dataset); any other folder is refused."""
    from filelock import FileLock, Timeout
    p = check_target(path, "map output")
    if p.exists() and _ours(p) is not None:
        raise v.InputError(f"map output: {p} is a streamed map's store (its checkpoint); "
                           "remove it or choose another output")
    if p.exists() and not any(k in (_group_attrs(p) or {}) for k in (
            "stickslip_map", "stickslip_probabilistic_map")):
        raise v.InputError(f"map output: {p} exists and is not a stickslip map store; remove "
                           "it or choose another output")
    lock = FileLock(str(p) + ".lock")
    try:
        lock.acquire(timeout=0)
    except Timeout:
        raise v.InputError(f"map output: {p} is in use by another running map") from None
    tmp = _temp_beside(p)
    try:
        ds.to_zarr(str(tmp), mode="w-", zarr_format=3, consolidated=False)
        if p.exists():
            shutil.rmtree(p)
        os.rename(tmp, p)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
        lock.release()
        _unlink(lock.lock_file)


def _temp_beside(p: Path) -> Path:
    """A new folder's name beside ``p``, hidden (``.NAME.XXXXXXXX.tmp``)."""
    import uuid
    return p.with_name(f".{p.name}.{uuid.uuid4().hex[:8]}.tmp")


def _stale_temps(p: Path):
    """Folders a killed run left half-built beside ``p`` (:func:`_temp_beside`'s names)."""
    import re
    pattern = re.escape(f".{p.name}.") + r"[0-9a-f]{8}\.tmp"
    parent = p.parent if str(p.parent) else Path(".")
    return [q for q in parent.iterdir() if re.fullmatch(pattern, q.name) and q.is_dir()]


def _unlink(path):
    try:
        os.unlink(path)
    except OSError:
        pass


class SampleStore:
    """The store of one probabilistic map at ``path``: created from ``template`` (coords,
    the sampled values and the map's attributes) or, with the same ``fingerprint``,
    resumed. ``restart`` replaces an existing store of ours; another folder is never
    removed. Use as a context manager to hold the lock while the map runs."""

    def __init__(self, path, fingerprint: str, template: xr.Dataset, q: int, *,
                 restart: bool = False):
        from filelock import FileLock, Timeout
        self.path = check_target(path)
        self.fingerprint = fingerprint
        self.q = int(q)
        self.n_samples = template.sizes["sample"]
        self.shape = (template.sizes["wob"], template.sizes["rpm"])
        self.n_chunks = -(-self.n_samples // self.q)
        self._lock = FileLock(str(self.path) + ".lock")
        try:
            self._lock.acquire(timeout=0)
        except Timeout:
            raise CheckpointError(f"store {self.path} is in use by another running map; wait "
                                  "for it to finish or choose another output") from None
        try:
            self._open(template, restart)
        except BaseException:
            self.close()
            raise

    def _open(self, template, restart):
        import zarr
        if self.path.exists():
            attrs = _ours(self.path)
            if attrs is None:
                raise CheckpointError(f"{self.path} exists and is not a stickslip map store; "
                                      "remove it or choose another output")
            if restart:
                shutil.rmtree(self.path)
            elif attrs.get("store_fingerprint") != self.fingerprint:
                raise CheckpointError(
                    f"store {self.path} belongs to a different map (other grid, strategy, "
                    "samples, parameters, settings or version); rerun with the original "
                    "options to resume it, or pass --restart / restart=True to start over")
        for stale in _stale_temps(self.path):   # a creation killed half-way (we hold the lock)
            shutil.rmtree(stale, ignore_errors=True)
        if not self.path.exists():
            self._create(template)
        self.group = zarr.open_group(str(self.path), mode="r+")
        self.sss, self.status = self.group["sss"], self.group["status"]

    def _create(self, template):
        """The empty store, built in a folder beside it and renamed into place (a kill
        leaves no half-made store): the big arrays by zarr (nothing materialised: unwritten
        chunks are the fill value), then the coordinates and sampled values by xarray."""
        tmp = _temp_beside(self.path)
        try:
            self._build(tmp, template)
            os.rename(tmp, self.path)
        finally:
            if tmp.exists():
                shutil.rmtree(tmp)

    def _build(self, path, template):
        import zarr
        group = zarr.open_group(str(path), mode="w-", zarr_format=3)
        dims = ("sample", "wob", "rpm")
        shape, chunks = (self.n_samples, *self.shape), (self.q, *self.shape)
        group.create_array("sss", shape=shape, chunks=chunks, dtype="float64",
                           fill_value=np.nan, dimension_names=dims, attributes={
                               "units": "1",
                               "long_name": "stick-slip severity of each sample"})
        group.create_array("status", shape=shape, chunks=chunks, dtype="int8",
                           fill_value=NOT_RUN, dimension_names=dims, attributes={
                               "long_name": "how each sample's run ended (as a map's status)",
                               "flag_values": list(range(len(STATUSES))),
                               "flag_meanings": " ".join(STATUSES)})
        template.to_zarr(str(path), mode="a", consolidated=False)
        group.attrs.update({"store_format": FORMAT, "store_format_version": FORMAT_VERSION,
                            "store_fingerprint": self.fingerprint,
                            "store_chunk_samples": self.q, "store_complete": 0})

    # --- chunks --------------------------------------------------------------------------
    def samples_of(self, j: int) -> tuple[int, int]:
        """The samples ``[first, end)`` of chunk ``j``."""
        return j * self.q, min(self.n_samples, (j + 1) * self.q)

    def done(self) -> tuple[np.ndarray, int]:
        """``(done, damaged)``: (n_chunks,) bool, the chunks on disk (their status chunk
        file is) whose data verify (:meth:`verify`), and how many chunk files were there
        but did not verify (they count as not done: run again, they are overwritten)."""
        claimed = np.zeros(self.n_chunks, dtype=bool)
        folder = self.path / "status" / "c"
        if folder.is_dir():
            for entry in os.scandir(folder):
                if entry.name.isdigit() and int(entry.name) < self.n_chunks and \
                        (Path(entry.path) / "0" / "0").is_file():
                    claimed[int(entry.name)] = True
        done = claimed.copy()
        for j in np.flatnonzero(claimed):
            done[j] = self.verify(j)
        return done, int(claimed.sum() - done.sum())

    def verify(self, j: int) -> bool:
        """Whether chunk ``j`` reads back as a run chunk: every status a known code, the SSS
        NaN exactly where the run diverged or was infeasible and finite >= 0 elsewhere (a
        truncated, edited or missing chunk file fails)."""
        s0, s1 = self.samples_of(j)
        try:
            codes = np.asarray(self.status[s0:s1])
            sss = np.asarray(self.sss[s0:s1])
        except Exception:   # a chunk file that does not decode
            return False
        if codes.min() < 0 or codes.max() >= len(STATUSES):
            return False
        failed = np.isin(codes, [STATUSES.index("diverged"), STATUSES.index("infeasible")])
        with np.errstate(invalid="ignore"):
            good = np.where(failed, np.isnan(sss), np.isfinite(sss) & (sss >= 0))
        return bool(good.all())

    def write(self, j: int, sss, status_names):
        """Chunk ``j``'s results (its samples x the grid, sample-major): the SSS, then the
        status that marks it done."""
        s0, s1 = self.samples_of(j)
        shape = (s1 - s0, *self.shape)
        self.sss[s0:s1] = np.asarray(sss, dtype=float).reshape(shape)
        self.status[s0:s1] = encode_status(np.asarray(status_names)).reshape(shape)

    def point_blocks(self):
        """Yield ``(cols, sss, status)``: every sample at a block of points (flat indices
        ``cols`` of the grid), the status as names, at most :data:`REDUCE_BYTES` of SSS and
        status a block (whole rows of the grid, or part of one)."""
        nw, nr = self.shape
        fit = max(1, REDUCE_BYTES // (9 * self.n_samples))   # points a block
        rows, cols = (max(1, fit // nr), nr) if fit >= nr else (1, fit)
        for i0 in range(0, nw, rows):
            i1 = min(nw, i0 + rows)
            for j0 in range(0, nr, cols):
                j1 = min(nr, j0 + cols)
                sss = self.sss[:, i0:i1, j0:j1].reshape(self.n_samples, -1)
                codes = self.status[:, i0:i1, j0:j1].reshape(self.n_samples, -1)
                flat = (np.arange(i0, i1)[:, None] * nr + np.arange(j0, j1)[None, :]).ravel()
                yield flat, sss, decode_status(codes)

    def add_vars(self, ds: xr.Dataset):
        """Write (or replace) the variables of ``ds`` (a tuned map's gains, the reductions),
        keeping the store's attributes (xarray's append replaces a group's attributes with
        the dataset's)."""
        ds = ds.assign_attrs(dict(self.group.attrs))
        ds.to_zarr(str(self.path), mode="a", consolidated=False)

    def finish(self, point_vars: xr.Dataset, attrs: dict):
        """Write the reductions and the map's attributes, then mark the store complete."""
        self.add_vars(point_vars)
        self.group.attrs.update({**attrs, "store_complete": 1})

    def close(self):
        """Release the lock and remove its file (the store stays)."""
        if self._lock.is_locked:
            self._lock.release()
            _unlink(self._lock.lock_file)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def load(path) -> xr.Dataset:
    """The map of a complete store: its per-point variables in memory, the per-sample
    ``sss`` and ``status`` (codes, :func:`decode_status`) left on disk until read, the
    store's own attributes dropped."""
    p = Path(os.fspath(path))
    attrs = _ours(p) if p.is_dir() else None
    if attrs is None:
        raise v.InputError(f"{p} is not a stickslip map store")
    if not attrs.get("store_complete"):
        raise v.InputError(f"store {p} is not complete; rerun the map's command to finish it")
    import xarray as xr
    ds = xr.open_zarr(str(p), chunks=None, consolidated=False)
    for name, var in ds.data_vars.items():
        if "sample" not in var.dims:
            ds[name] = var.load()
    for k in STORE_ATTRS:
        ds.attrs.pop(k, None)
    return ds
