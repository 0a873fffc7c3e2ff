"""Stability maps: severity over a grid of top-drive speed x weight-on-bit (docs/model.md §6, §9).

``run_map(strategy, rpm, wob, ...)`` returns a :class:`MapResult`, a labelled
``xarray.Dataset`` with dims ``("wob", "rpm")`` (kN, RPM). Three kinds of map:

* ``method="nonlinear"``, imposed speed, a controlled strategy with fixed ``gains`` or a
  field controller by its rule: the whole grid is one batch through the compiled engine,
  run in chunks; after each chunk the finished points go to a checkpoint, so an
  interrupted map resumes where it stopped.
* ``method="nonlinear"``, a tuned strategy (s1..s4, pi-tuned) without ``gains``: every
  point is tuned (:func:`stickslip.sweeps.tuning.tune_grid`) and the gains and cost are
  stored per point.
* ``method="linear"``: the largest real part of the eigenvalues of the Jacobian about the
  steady rotation (imposed speed, or a controlled strategy with fixed gains).

Every case is integrated independently and deterministically, so the result does not depend
on the number of workers, the chunking, or on whether the map was interrupted and resumed.
Interface units: RPM and kN; stored variables carry a ``units`` attribute.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr

from .. import __version__
from .. import validation as v
from .checkpoint import Checkpoint, fingerprint
from ..control.controllers import (
    STRATEGIES, WOB_LIMIT_MODES, FieldStrategy, bounds_dict, check_bounds, get_strategy)
from ..models.linear import max_real_eigenvalue
from ..core.metrics import STATUSES, WINDOW_SCORES, is_stable
from ..engine.kernel import DIVERGED_SPEED
from ..models.systems import RPM
from ..models.parameters import Parameters
from ..progress import ProgressBar, wants_bar
from ..signals import deferred_interrupts
from ..core.simulation import SimSettings, prepare, run_batch, threads

#: the study's default grid (§9): 10 x 10, both ends included
DEFAULT_RPM = np.linspace(40.0, 160.0, 10)
DEFAULT_WOB = np.linspace(100.0, 300.0, 10)
STRATEGY_NAMES = ("imposed", *STRATEGIES)
METHODS = ("nonlinear", "linear")

#: per-point variables of a nonlinear map: (units, long name)
POINT_VARS = {
    "sss": ("1", "stick-slip severity (w_bit,max - w_bit,min) / (2 w_ref) over the window"),
    "status": ("", "how the run ended: ok, settled, periodic (early exit), diverged, "
                   "stalled (the bit's mean speed over the window below the stick threshold), "
                   "or infeasible (wob_limit_mode constrain: the weight-on-bit left its band)"),
    "stick_fraction": ("1", "share of the window with the bit nearly stopped"),
    "period_s": ("s", "stick-slip period (limit cycles only)"),
    "wob_excursion": ("1", "largest |W - W_ref| / W_ref over the run"),
    # the compare scoreboard's numbers, over the steady-state window (metrics.window_scores)
    "peak_top_torque_knm": ("kN m", "largest |top-drive torque| over the window (a settled "
                                    "run: an upper bound)"),
    "rms_top_torque_knm": ("kN m", "RMS top-drive torque over the window"),
    "mean_wob_kn": ("kN", "mean weight-on-bit over the window"),
    "rms_speed_error_rpm": ("RPM", "RMS top-drive speed error w_ref - w_top over the window"),
}
FLOAT_VARS = ("sss", "stick_fraction", "period_s", "wob_excursion", *WINDOW_SCORES)


class MapInterrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM from the CLI) during a map. ``done`` of ``total`` points are kept
    in ``checkpoint`` (or lost if there is none); running the same map again resumes from
    there. An interrupt while the complete map is being written is held back until the
    file is in place and the checkpoint removed; it then comes with ``done == total`` and
    ``written``, the map's file (None without ``out``)."""

    def __init__(self, done: int, total: int, checkpoint, written=None, unit="points"):
        self.done, self.total = done, total
        self.checkpoint = None if checkpoint is None else Path(checkpoint)
        self.written = None if written is None else Path(written)
        if done == total and checkpoint is None:  # the map was complete (and durable)
            where = f"; it is written to {self.written}" if written is not None else ""
            msg = f"stopped after the map was complete ({total} {unit}){where}"
        elif self.checkpoint is None:
            msg = f"interrupted after {done} of {total} {unit}; no checkpoint, nothing kept"
        else:
            msg = (f"interrupted: {done} of {total} {unit} kept in {self.checkpoint}; "
                   f"rerun the same command to resume")
        super().__init__(msg)


# --- the result ---------------------------------------------------------------------------------
class GridResult:
    """A result on the (wob, rpm) grid held as ``self.dataset`` (dims ``("wob", "rpm")``):
    its axes and arrays by name (MapResult and probabilistic.ProbMapResult)."""

    @property
    def strategy(self) -> str:
        return self.dataset.attrs["strategy"]

    @property
    def rpm(self) -> np.ndarray:
        return self.dataset["rpm"].values

    @property
    def wob(self) -> np.ndarray:
        return self.dataset["wob"].values

    @property
    def shape(self) -> tuple[int, int]:
        return (self.wob.size, self.rpm.size)

    def __getitem__(self, name) -> np.ndarray:
        return self.dataset[name].values

    def save(self, path):
        """Write NetCDF (h5netcdf), or a Zarr store for a ``.zarr`` path, atomically: the
        file or store is complete or absent."""
        from ..files import write_netcdf
        from . import store

        if store.is_store(path):
            store.save(self.dataset, path)
        else:
            write_netcdf(self.dataset, path, "map output")
        return Path(path)

    @staticmethod
    def _read(path, is_ours, what: str) -> xr.Dataset:
        """The dataset of a map file or store; ``is_ours(ds)`` tells whether it is ``what``."""
        from . import store
        p = Path(path)
        zarr = store.is_store(p)
        if not (p.is_dir() if zarr else p.is_file()):
            raise v.InputError(f"map {'store' if zarr else 'file'} not found: {p}")
        try:
            ds = (xr.open_zarr(p, chunks=None, consolidated=False).load() if zarr
                  else xr.load_dataset(p, engine="h5netcdf"))
        except Exception as e:  # any reader failure means: not a readable map file
            raise v.InputError(f"cannot read map file {p}: {e.__class__.__name__}") from None
        if not is_ours(ds):
            raise v.InputError(f"{p} is not a {what}")
        for name, var in ds.data_vars.items():
            if var.dtype.kind in "SUO":  # strings: object arrays of str, as when computed
                ds[name] = var.astype(object)
        return ds


@dataclass(eq=False)
class MapResult(GridResult):
    """A stability map: ``dataset`` with dims ``("wob", "rpm")`` and its metadata."""

    dataset: xr.Dataset

    # metadata
    @property
    def init(self) -> str:
        return self.dataset.attrs["init"]

    @property
    def method(self) -> str:
        return self.dataset.attrs["method"]

    @property
    def tuned(self) -> bool:
        return "cost" in self.dataset

    @property
    def params(self) -> Parameters:
        return Parameters.from_dict(json.loads(self.dataset.attrs["parameters"]), source="map")

    @property
    def settings(self) -> SimSettings:
        return SimSettings(**json.loads(self.dataset.attrs["settings"]))

    @property
    def stable_tol(self) -> float:
        return float(self.settings.stable_tol)

    @property
    def sss(self) -> np.ndarray:
        return self["sss"]

    @property
    def status(self) -> np.ndarray:
        return self["status"]

    @property
    def max_real_eig(self) -> np.ndarray:
        return self["max_real_eig"]

    @property
    def gains(self) -> dict[str, np.ndarray]:
        """Tuned gains per point, ``{name: array (wob, rpm)}`` (empty unless tuned)."""
        return {k[5:]: self.dataset[k].values for k in self.dataset.data_vars
                if k.startswith("gain_")}

    def stable(self, tol: float | None = None) -> np.ndarray:
        """Boolean (wob, rpm): SSS < tol (default the settings' stable_tol) with the bit
        turning, or for a linear map max_real_eig < 0. Diverged (NaN) and stalled points
        count as not stable (:func:`stickslip.core.metrics.is_stable`)."""
        if self.method == "linear":
            return np.asarray(self.max_real_eig < 0)
        tol = self.stable_tol if tol is None else v.positive("tol", tol)
        return is_stable(self.sss, self.status, tol)

    def stable_fraction(self, tol: float | None = None) -> float:
        return float(np.mean(self.stable(tol)))

    # comparison and output
    def identical(self, other: "MapResult") -> bool:
        return isinstance(other, MapResult) and self.dataset.identical(other.dataset)

    def __eq__(self, other):
        return self.identical(other)

    def __repr__(self):
        kind = "tuned " if self.tuned else ""
        return (f"<MapResult {kind}{self.method} {self.strategy} init={self.init} "
                f"{self.shape[0]} wob x {self.shape[1]} rpm>")

    def to_json_dict(self) -> dict:
        """``{"rpm": [...], "wob": [...], "sss": [[...]], "status": [[...]]}``, ``sss[i][j]``
        and ``status[i][j]`` at ``wob[i]``, ``rpm[j]`` (linear: ``max_real_eig``; tuned: also
        ``cost`` and ``gains``). NaN -> None."""
        d = {"rpm": _json_list(self.rpm), "wob": _json_list(self.wob)}
        if self.method == "linear":
            d["max_real_eig"] = _json_list(self.max_real_eig)
            return d
        d["sss"] = _json_list(self.sss)
        d["status"] = _json_list(np.asarray(self.status, dtype=str))
        if self.tuned:
            d["cost"] = _json_list(self["cost"])
            d["gains"] = {k: _json_list(a) for k, a in self.gains.items()}
        return d

    @classmethod
    def load(cls, path) -> "MapResult":
        return cls(cls._read(path, lambda ds: ds.attrs.get("stickslip_map") == 1
                             and set(ds.dims) == {"wob", "rpm"}, "stickslip map file"))

    def plot(self, path=None, **kw):
        """SSS over weight-on-bit [kN] x top-drive speed [RPM]; the figure (matplotlib),
        also written to ``path`` (PNG, PDF or SVG by its extension) if given."""
        from ..plotting import figures as plotting
        return plotting.plot_map(self, path=path, **kw)


def _json_list(a):
    a = np.asarray(a)
    if a.ndim == 0:
        x = a.item()
        return None if isinstance(x, float) and not math.isfinite(x) else x
    return [_json_list(x) for x in a]


# --- validation of a map request ---------------------------------------------------------------
@dataclass(frozen=True)
class _Request:
    strategy: str
    rpm: np.ndarray
    wob: np.ndarray
    init: str
    method: str
    params: Parameters
    settings: SimSettings
    gains: dict | None
    tune_options: dict | None
    warm_start: bool
    seed: int
    bounds: dict | None = None          # {gain: [lo, hi]} of a tuned map; None: the study's
    wob_limit_mode: str = "saturate"

    @property
    def tuned(self) -> bool:
        return (self.strategy != "imposed" and self.method == "nonlinear" and self.gains is None
                and get_strategy(self.strategy).tuned)

    @property
    def control(self):
        if self.strategy == "imposed":
            return None
        s = get_strategy(self.strategy)
        if self.gains is None and isinstance(s, FieldStrategy):  # its tuning rule's
            return s.law({}, wob_limit_mode=self.wob_limit_mode)
        return s.law(self.gains, wob_limit_mode=self.wob_limit_mode)

    @property
    def n(self) -> int:
        return self.rpm.size * self.wob.size

    def points(self):
        """All points, flattened row-major over (wob, rpm): k = i * n_rpm + j."""
        R, W = np.meshgrid(self.rpm, self.wob)
        return R.ravel(), W.ravel()

    def identity(self) -> dict:
        """Everything that determines the results (and nothing that does not, e.g.
        workers)."""
        return {"strategy": self.strategy, "rpm": self.rpm, "wob": self.wob, "init": self.init,
                "method": self.method, "parameters": self.params.to_dict(),
                "settings": self.settings.to_dict(), "gains": self.gains,
                "tune_options": self.tune_options if self.tuned else None,
                "warm_start": self.warm_start, "seed": self.seed if self.tuned else None,
                "bounds": self.bounds, "wob_limit_mode": self.wob_limit_mode,
                "version": __version__}


def _request(strategy, rpm, wob, init, method, params, settings, gains, tune_options,
             warm_start, seed, bounds=None, wob_limit_mode="saturate") -> _Request:
    strategy = v.choice("strategy", strategy, STRATEGY_NAMES)
    method = v.choice("method", method, METHODS)
    init = v.choice("init", init, ("rest", "steady"))
    rpm = v.axis_values("rpm", DEFAULT_RPM if rpm is None else rpm, unit="RPM",
                        strictly_positive=True)
    wob = v.axis_values("wob", DEFAULT_WOB if wob is None else wob, unit="kN")
    params = Parameters() if params is None else params
    if not isinstance(params, Parameters):
        raise v.InputError(f"params must be a Parameters object, got {type(params).__name__}")
    settings = SimSettings() if settings is None else settings
    if not isinstance(settings, SimSettings):
        raise v.InputError(f"settings must be a SimSettings object, got {type(settings).__name__}")
    if not isinstance(warm_start, bool):
        raise v.InputError(f"warm_start must be true or false, got {warm_start!r}")
    seed = v.integer("seed", seed, minimum=0)
    if gains is not None and not isinstance(gains, dict):
        raise v.InputError("gains must be a mapping {name: value}")
    if strategy == "imposed":
        if gains:
            raise v.InputError("gains are not allowed with strategy imposed (it has no controller)")
        gains = None
    elif gains is not None:
        gains = get_strategy(strategy).check_gains(gains)
    elif method == "linear" and not isinstance(get_strategy(strategy), FieldStrategy):
        names = get_strategy(strategy).gains
        raise v.InputError(f"a linear map of {strategy} needs gains "
                           f"({', '.join(names)}): the eigenvalues are those of fixed gains")
    tuned = (strategy != "imposed" and method == "nonlinear" and gains is None
             and get_strategy(strategy).tuned)
    if warm_start and not tuned:
        raise v.InputError("warm_start applies to tuned maps only (a controlled strategy, "
                           "method nonlinear, no fixed gains)")
    if tune_options is not None:
        if not tuned:
            raise v.InputError("tune_options apply to tuned maps only")
        if not isinstance(tune_options, dict):
            raise v.InputError("tune_options must be a mapping")
        tune_options = dict(tune_options)
    wob_limit_mode = v.choice("wob_limit_mode", wob_limit_mode, WOB_LIMIT_MODES)
    if bounds is not None:
        if not tuned:
            raise v.InputError("bounds apply to tuned maps only (a controlled strategy, method "
                               "nonlinear, no fixed gains)")
        bounds = bounds_dict(get_strategy(strategy), bounds)
    req = _Request(strategy, rpm, wob, init, method, params, settings, gains, tune_options,
                   warm_start, seed, bounds, wob_limit_mode)
    _check_budget(req)
    return req


def _check_budget(req: _Request) -> None:
    """Refuse a grid that cannot fit in memory before anything is allocated (see budget.py;
    a tuned map's tuner checks its own, larger share in ``tune_grid``)."""
    from ..core import budget

    def work():
        seconds, t = _computing_seconds(req, req.n, None)
        return f"roughly {budget.fmt_seconds(seconds)} of computing on {t} thread(s)"

    kind = "linear" if req.method == "linear" else "map"
    budget.check_memory("rpm x wob", f"a {req.method} map of {req.wob.size} wob x "
                        f"{req.rpm.size} rpm", req.n, budget.BYTES_PER_POINT[kind],
                        work=None if req.method == "linear" or req.tuned else work)
    if req.method == "linear":
        # the Jacobians are made in chunks, but one case's set-up is O(m²) doubles: on a
        # fine string that alone is gigabytes (5000 elements ran out of memory after 77 s)
        m = 2 * req.params.chain().inertia.size
        need, avail = budget.LINEAR_BYTES_PER_STATE2 * m * m, budget.available_memory()
        if avail is not None and need > budget.MEMORY_SHARE * avail:
            raise v.InputError(f"--method linear: the linearisation of this {m}-state loop "
                               f"needs about {budget.fmt_bytes(need)} of memory, but "
                               f"{budget.fmt_bytes(avail)} is available and a sweep may use "
                               f"{100 * budget.MEMORY_SHARE:.0f}% of it; use a coarser string "
                               "(max_element_length) or the nonlinear map")


# --- running ------------------------------------------------------------------------------------
def run_map(strategy="imposed", rpm=None, wob=None, *, init="rest", method="nonlinear",
            params: Parameters | None = None, settings: SimSettings | None = None,
            gains: dict | None = None, checkpoint=None, out=None, restart=False,
            progress=None, workers=None, executor=None, tune_options: dict | None = None,
            warm_start=False, seed=0, chunk_size=None, on_chunk=None,
            attrs=None, bounds: dict | None = None,
            wob_limit_mode: str = "saturate", uncertainty=None, samples=None,
            sampling=None, keep_samples=False):
    """A stability map over ``rpm`` [RPM] x ``wob`` [kN] (default: the study's 10 x 10 grid).

    strategy      ``imposed`` or a strategy's name; a nonlinear map of a tuned strategy
                  (s1..s4, pi-tuned) without ``gains`` tunes every point (``tune_options``,
                  ``warm_start``, ``seed`` go to tuning); a field controller's
                  (pi, softtorque, ztorque) runs by its rule
    method        ``nonlinear`` (simulate; SSS) or ``linear`` (largest real eigenvalue part)
    gains         fixed gains ``{name: value}`` of a controlled strategy (checked by
                  ``Strategy.check_gains``); required for a linear controlled map
    out           write the NetCDF here (atomically) when the map is complete
    checkpoint    path of the checkpoint; ``None``: ``out + ".ckpt"`` if ``out`` is given,
                  else none; ``False``: none. It is resumed if present, written after every
                  chunk and deleted once the map is complete (and ``out`` written).
    restart       discard an existing checkpoint instead of resuming it
    progress      ``None``: a bar on stderr only if it is a terminal; ``True``/``False``
    workers       threads of the engine (default all cores); ``executor``: a
                  ``concurrent.futures`` executor or a dask.distributed Client receiving
                  the chunks instead, all at once, each checkpointed as it finishes
    chunk_size    points per checkpointed chunk (results never depend on it)
    on_chunk      ``callback(done, total)`` after each saved chunk (monitoring, tests)
    attrs         extra global attributes of the dataset (a mapping, or a function returning
                  one, called once the map is complete), written with it to ``out``:
                  provenance that does not change the results (e.g. ``reproduce``'s stage
                  fingerprint); not part of the checkpoint's fingerprint
    bounds        tuned maps: ``{gain: (lo, hi)}`` replacing the study's bounds of those gains
                  (:func:`stickslip.control.controllers.check_bounds`)
    wob_limit_mode  ``"saturate"`` (default) or ``"constrain"``: how the weight-on-bit limit
                  is read (docs/model.md §7)
    uncertainty, samples, sampling, keep_samples
                  a probabilistic map (:mod:`stickslip.sweeps.probabilistic`, docs/model.md §15):
                  ``samples`` models drawn from ``uncertainty`` (an
                  :class:`stickslip.models.uncertainty.Uncertainty`) by ``sampling`` (``"mc"``
                  (default), ``"sobol"`` or ``"lhs"``) from ``seed`` (which also seeds a tuned
                  map's tuning, done on the nominal model), every model run at every point;
                  returns a :class:`stickslip.sweeps.probabilistic.ProbMapResult` (the per-sample SSS
                  kept in it only with ``keep_samples``). ``on_chunk(done, total)`` then
                  counts cases (after the tuned points, for a tuned strategy). Method
                  nonlinear only.

    Returns a :class:`MapResult` (a :class:`~stickslip.sweeps.probabilistic.ProbMapResult` with
    ``samples``).
    Raises :class:`~stickslip.validation.InputError` on bad input,
    :class:`~stickslip.validation.CheckpointError` for a corrupt or foreign checkpoint and
    :class:`MapInterrupted` (a KeyboardInterrupt) on Ctrl-C.
    """
    from ..files import check_writable

    from . import probabilistic, store

    req = _request(strategy, rpm, wob, init, method, params, settings, gains, tune_options,
                   warm_start, seed, bounds, wob_limit_mode)
    sampled = probabilistic.check_sampling(uncertainty, samples, req.seed, sampling,
                                           keep_samples, req.method, req.params)
    if workers is not None:
        import numba
        workers = v.workers(workers, numba.config.NUMBA_NUM_THREADS)
    if not isinstance(restart, bool):
        raise v.InputError(f"restart must be true or false, got {restart!r}")
    if not (checkpoint is None or isinstance(checkpoint, (bool, str, Path))):
        raise v.InputError(f"checkpoint must be a path, True, False or None, got {checkpoint!r}")
    if chunk_size is not None:
        chunk_size = v.integer("chunk_size", chunk_size, minimum=1)
    if progress not in (None, True, False):
        raise v.InputError(f"progress must be true, false or None, got {progress!r}")
    streamed = store.is_store(out)
    if streamed:
        store.check_target(out, "out")
        if checkpoint not in (None, True):
            raise v.InputError("checkpoint: a Zarr store (out=*.zarr) of a probabilistic map "
                               "is its own checkpoint; give no checkpoint")
    elif out is not None:
        check_writable(out, "map output")

    if req.method == "linear":  # milliseconds: nothing to checkpoint
        result = MapResult(_dataset(req, _linear_records(req)))
        if attrs:
            result.dataset.attrs.update(attrs() if callable(attrs) else attrs)
        if out is not None:
            result.save(out)
        return result

    if sampled is not None and streamed:
        return probabilistic.run_streamed(req, sampled, out, restart=restart, progress=progress,
                                          workers=workers, executor=executor,
                                          on_chunk=on_chunk, attrs=attrs)
    ckpt_path = _checkpoint_path(checkpoint, out)
    if sampled is not None:
        return probabilistic.run(req, sampled, ckpt_path=ckpt_path, restart=restart,
                                 progress=progress, workers=workers, executor=executor,
                                 chunk_size=chunk_size, on_chunk=on_chunk, out=out, attrs=attrs)
    # (before the checkpoint: a set-up that fails leaves no file)
    per_point = None if req.tuned else _computing_seconds(req, 1, workers)
    ck = (Checkpoint(ckpt_path, fingerprint(req.identity()), req.n, restart=bool(restart),
                     validate=_record_validator(req))
          if ckpt_path is not None else None)
    records = ck.records if ck is not None else {}
    if per_point is not None and progress is not False:   # a line, also in a log file
        _say_estimate(req, req.n - len(records), per_point, ck is not None)
    bar = ProgressBar(req.n, f"map {req.strategy}", enabled=wants_bar(progress),
                      initial=len(records))
    try:
        try:
            if req.tuned:
                _run_tuned(req, records, ck, bar, on_chunk, workers, executor)
            else:
                _run_batch(req, records, ck, bar, on_chunk, workers, executor,
                           chunk_size or _chunk_size(req, workers, executor, per_point))
        except KeyboardInterrupt as e:
            # the points on disk: one may be saved before it is in records, or the other
            # way round, when the interrupt lands between the two
            done = ck.saved if ck is not None else len(records)
            raise MapInterrupted(done, req.n, ckpt_path if ck is not None else None) from e
        finally:
            bar.close()
        return _finish(MapResult(_dataset(req, records)), attrs, out, ck, req.n)
    finally:
        if ck is not None:
            ck.close()


#: a map estimated to compute longer than this [s] says so on stderr before it starts
SAY_ESTIMATE_SECONDS = 60.0


def _computing_seconds(req: _Request, points: int, workers) -> tuple[float, int]:
    """``(seconds, threads)``: the rough computing time of ``points`` points from the steps
    of the grid's corners, with no early exit (an upper estimate)."""
    from ..core import budget
    r, w = req.rpm[[0, -1, 0, -1]], req.wob[[0, 0, -1, -1]]
    cases = prepare(r, w, control=req.control, params=req.params, init=req.init,
                    settings=req.settings)
    per_dt = np.where(cases.adaptive, budget.ADAPTIVE_STEPS, 1.0)
    steps = float(np.mean(req.settings.duration / cases.dt * per_dt))
    t = threads(workers)
    return budget.run_seconds(points, steps, t, 2 * req.params.chain().inertia.size), t


def _say_estimate(req: _Request, todo: int, per_point, kept: bool):
    """The computing time of ``todo`` points (``per_point``: :func:`_computing_seconds`
    of one) on stderr, when long enough to matter."""
    import sys
    from ..core import budget
    seconds, t = per_point[0] * todo, per_point[1]
    if seconds >= SAY_ESTIMATE_SECONDS:
        sys.stderr.write(f"map {req.strategy}: {todo} points, at most about "
                         f"{budget.fmt_seconds(seconds)} of computing on {t} thread(s) "
                         "(early exits shorten it); "
                         + ("Ctrl-C keeps the finished points in the checkpoint\n" if kept
                            else "no checkpoint: give --out to keep finished points\n"))


#: a checkpointed chunk of a map is estimated to compute at most this long [s] (at least
#: one point per thread): an interrupt or a kill loses at most the chunk it lands in
CHUNK_SECONDS = 30.0


def _chunk_size(req: _Request, workers, executor, per_point):
    """Points per checkpointed chunk: ~20 checkpoints per map, each chunk big enough to
    keep every thread busy and, on a long string, small enough to compute within
    CHUNK_SECONDS; None with an executor (its chunks are run_cases's own, checkpointed as
    each finishes)."""
    if executor is not None:
        return None
    t = threads(workers)
    size = max(4 * t, math.ceil(req.n / 20))
    if per_point is not None and per_point[0] > 0:
        size = min(size, max(t, int(CHUNK_SECONDS / per_point[0])))
    return size


def _finish(result, attrs, out, ck, total, unit="points"):
    """A complete map: its extra attributes, then the file, then the checkpoint goes."""
    if attrs:
        result.dataset.attrs.update(attrs() if callable(attrs) else attrs)
    try:
        # the file first (atomic, on disk), then the checkpoint goes: a kill between the
        # two leaves both, and the rerun only rewrites the file from the checkpoint
        with deferred_interrupts():
            if out is not None:
                result.save(out)
            if ck is not None:
                ck.remove()
    except KeyboardInterrupt as e:
        raise MapInterrupted(total, total, None, written=out, unit=unit) from e
    return result


def _checkpoint_path(checkpoint, out):
    if checkpoint is False:
        return None
    if checkpoint is None or checkpoint is True:
        if out is None:
            if checkpoint is True:
                raise v.InputError("checkpoint=True needs out (the checkpoint goes beside it)")
            return None
        from ..files import is_regular_target
        from .store import is_store
        if not is_store(out) and not is_regular_target(out):
            # a device, FIFO or stdout has no folder to keep a checkpoint in
            if checkpoint is True:
                raise v.InputError(f"checkpoint=True needs out to be a file; {out} is not")
            return None
        return Path(str(out) + ".ckpt")
    return Path(checkpoint)


def _is_float(x) -> bool:
    return isinstance(x, float)  # JSON floats only: not bool, not int, not str


def _record_validator(req: _Request):
    """A checker of one checkpointed record of this map (the layout ``_run_batch`` and
    ``_tuner_record`` write), by schema: exactly the expected keys, each of its type and
    range. The checksum only detects accidental damage (anyone can recompute it), so this
    is what keeps an impossible value out of a resumed map."""
    tuned = req.tuned
    keys = {*FLOAT_VARS, "status"} | ({"cost", "gains"} if tuned else set())
    gain_names = set(get_strategy(req.strategy).gains) if tuned else set()
    searched = _bounds_record(req) or {}  # the tuner keeps every gain inside its bounds
    rpm, _ = req.points()

    def finite_or_nan(rec, key, lo=0.0, hi=math.inf, *, open_lo=False):
        x = rec[key]
        if not _is_float(x):
            raise ValueError(f"{key} must be a float, got {type(x).__name__}")
        if math.isnan(x):
            return x
        if not (math.isfinite(x) and (lo < x if open_lo else lo <= x) and x <= hi):
            raise ValueError(f"{key} = {x!r} is out of range")
        return x

    def check(k, rec):
        have = set(rec)
        optional = {"evaluations"} if tuned else set()
        if not keys <= have or have - keys - optional:
            missing, extra = sorted(keys - have), sorted(have - keys - optional)
            raise ValueError("missing " + ", ".join(missing) if missing
                             else "unexpected " + ", ".join(extra))
        status = rec["status"]
        if not isinstance(status, str) or status not in STATUSES:
            raise ValueError(f"status must be one of {', '.join(STATUSES)}, got "
                             f"{v._show(status)}")
        # a run's bit speed stays within the divergence bound: SSS <= DIVERGED_SPEED / w_ref
        sss = finite_or_nan(rec, "sss", 0.0, DIVERGED_SPEED / (rpm[k] * math.pi / 30.0))
        if math.isnan(sss) != (status in ("diverged", "infeasible")):
            raise ValueError("sss is NaN exactly when the run diverged or was infeasible")
        finite_or_nan(rec, "stick_fraction", 0.0, 1.0)
        finite_or_nan(rec, "period_s", open_lo=True)
        finite_or_nan(rec, "wob_excursion")
        for name in WINDOW_SCORES:
            finite_or_nan(rec, name)
        if not tuned:
            return
        finite_or_nan(rec, "cost")
        gains = rec["gains"]
        if not isinstance(gains, dict) or set(gains) != gain_names:
            raise ValueError(f"gains must have exactly {', '.join(sorted(gain_names))}")
        for g, x in gains.items():
            lo, hi = searched[g]
            if not (_is_float(x) and lo <= x <= hi):
                raise ValueError(f"gain {g} must be a finite float in [{lo:g}, {hi:g}], got "
                                 f"{v._show(x)}")
        n = rec.get("evaluations", 1)
        # stored as int64 in the dataset
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n < 2 ** 63:
            raise ValueError("evaluations must be a positive 64-bit integer")

    return check


def _saved(ck, records, bar, on_chunk, n_new, total):
    if ck is not None:
        ck.save()
    bar.update(n_new)
    if on_chunk is not None:
        on_chunk(len(records), total)


def _run_batch(req: _Request, records, ck, bar, on_chunk, workers, executor, chunk_size):
    """Simulate every unfinished point: one prepared batch, run chunk by chunk."""
    rpm, wob = req.points()
    s = req.settings
    todo = np.array([k for k in range(req.n) if k not in records], dtype=np.int64)
    if todo.size == 0:
        return
    def save(idx, m):
        for pos, k in enumerate(idx):
            rec = {name: m[name][pos].item() for name in FLOAT_VARS}
            rec["status"] = str(m["status"][pos])
            if ck is not None:
                ck.add(int(k), rec)
            records[int(k)] = ck.records[int(k)] if ck is not None else rec
        _saved(ck, records, bar, on_chunk, idx.size, req.n)

    run_batch(rpm, wob, control=req.control, params=req.params, init=req.init, settings=s,
              workers=workers, executor=executor, todo=todo, chunk_size=chunk_size,
              on_chunk=save)


def _num(x) -> float:
    """A tuner's number (None means not finite, as in TuneResult.to_dict) as a float."""
    return float("nan") if x is None else float(x)


def _tuner_record(record, names) -> dict:
    """One point's record from the tuner, in the checkpoint's (and dataset's) layout."""
    rec = {name: _num(record[name]) for name in ("cost", *FLOAT_VARS)}
    rec["status"] = str(record["status"])
    rec["gains"] = {g: float(record["gains"][g]) for g in names}
    if record.get("evaluations") is not None:
        rec["evaluations"] = int(record["evaluations"])
    return rec


def _run_tuned(req: _Request, records, ck, bar, on_chunk, workers, executor):
    """Tune every unfinished point through :func:`stickslip.sweeps.tuning.tune_grid`, the points
    flattened row-major over (wob, rpm). Each point is checkpointed as soon as the tuner
    reports it finished (``on_point``); on resume the finished points go in as ``done``,
    so they are not tuned again and, with the warm start, seed the sweep exactly as in an
    uninterrupted run."""
    from .tuning import tune_grid

    names = get_strategy(req.strategy).gains
    if len(records) == req.n:
        return
    rpm, wob = req.points()
    done_before = {k: records[k] for k in sorted(records)}

    def on_point(k, record):
        rec = _tuner_record(record, names)
        if ck is not None:
            ck.add(k, rec)
        records[k] = ck.records[k] if ck is not None else rec
        _saved(ck, records, bar, on_chunk, 1, req.n)

    options = dict(req.tune_options or {})
    # "starts" is a parameter of tune_grid itself; the other keys are its options
    direct = {"starts": options.pop("starts")} if "starts" in options else {}
    tune_grid(req.strategy, rpm, wob, params=req.params, settings=req.settings,
              init=req.init, options=options or None, warm_start=req.warm_start,
              seed=req.seed, workers=workers, executor=executor,
              on_point=on_point, done=done_before or None, bounds=req.bounds,
              wob_limit_mode=req.wob_limit_mode, **direct)


def _linear_records(req: _Request) -> dict:
    rpm, wob = req.points()
    # the same set-up checks as a simulation (finite torques at every point), without running
    prepare(rpm, wob, control=req.control, params=req.params, settings=req.settings)
    eig = max_real_eigenvalue(req.params, req.control, rpm * RPM, wob)
    return {k: {"max_real_eig": float(eig[k]), "status": "stable" if eig[k] < 0 else "unstable"}
            for k in range(req.n)}


# --- the dataset ----------------------------------------------------------------------------------
def _versions() -> dict:
    import numba
    import scipy
    return {"stickslip": __version__, "numpy": np.__version__, "scipy": scipy.__version__,
            "numba": numba.__version__, "xarray": xr.__version__}


def _bounds_record(req: _Request):
    """The gain bounds a tuned map searched, ``{gain: [lo, hi]}`` (the study's when not
    given), for its metadata; None for an untuned map."""
    if not req.tuned:
        return None
    b = check_bounds(get_strategy(req.strategy), req.bounds)
    return {g: [float(lo), float(hi)] for g, (lo, hi) in b.items()}


def _dataset(req: _Request, records: dict) -> xr.Dataset:
    shape = (req.wob.size, req.rpm.size)
    dims = ("wob", "rpm")

    def grid(get, dtype=float):
        a = np.empty(req.n, dtype=dtype)
        for k in range(req.n):
            a[k] = get(records[k])
        return a.reshape(shape)

    data = {}
    if req.method == "linear":
        data["max_real_eig"] = (dims, grid(lambda r: r["max_real_eig"]),
                                {"units": "1/s", "long_name": "largest real part of the "
                                 "eigenvalues about the steady rotation (> 0: unstable)"})
        data["status"] = (dims, grid(lambda r: r["status"], object),
                          {"long_name": "linear stability of the steady rotation"})
    else:
        for name, (units, long_name) in POINT_VARS.items():
            arr = grid(lambda r, n=name: r.get(n, np.nan), object if name == "status" else float)
            attrs = {"long_name": long_name}
            if units:
                attrs["units"] = units
            data[name] = (dims, arr, attrs)
        if req.tuned:
            data["cost"] = (dims, grid(lambda r: r["cost"]),
                            {"units": "rad/s", "long_name": f"tuning cost "
                             f"({get_strategy(req.strategy).cost}) at the tuned gains"})
            if all("evaluations" in records[k] for k in range(req.n)):
                data["evaluations"] = (dims, grid(lambda r: r["evaluations"], np.int64),
                                       {"long_name": "simulations run while tuning the point"})
            for g in get_strategy(req.strategy).gains:
                data[f"gain_{g}"] = (dims, grid(lambda r, g=g: r["gains"][g]),
                                     {"units": get_strategy(req.strategy).param(g).unit,
                                      "long_name": f"tuned gain {g}"})
    coords = {"wob": ("wob", req.wob.copy(), {"units": "kN", "long_name": "weight-on-bit"}),
              "rpm": ("rpm", req.rpm.copy(), {"units": "RPM", "long_name": "top-drive speed"})}
    attrs = {
        "stickslip_map": 1,
        "title": f"stickslip stability map: {req.strategy}, {req.method}, init {req.init}",
        **request_attrs(req), "seed": int(req.seed),
    }
    return xr.Dataset(data, coords=coords, attrs=attrs)


def request_attrs(req: _Request) -> dict:
    """The global attributes a map file gives its request (a probabilistic map's too)."""
    return {
        "strategy": req.strategy, "init": req.init, "method": req.method,
        "tuned": int(req.tuned),
        "parameters": json.dumps(req.params.to_dict(), sort_keys=True),
        "settings": json.dumps(req.settings.to_dict(), sort_keys=True),
        "grid": json.dumps({"rpm": req.rpm.tolist(), "wob": req.wob.tolist(),
                            "units": {"rpm": "RPM", "wob": "kN"}}),
        "gains": json.dumps(req.gains, sort_keys=True),
        "tune_options": json.dumps(req.tune_options, sort_keys=True, default=repr),
        "warm_start": int(req.warm_start),
        "bounds": json.dumps(_bounds_record(req), sort_keys=True),
        "wob_limit_mode": req.wob_limit_mode,
        "stable_tol": float(req.settings.stable_tol),
        "units": "top-drive speed rpm [RPM], weight-on-bit wob [kN]",
        "versions": json.dumps(_versions(), sort_keys=True),
    }
