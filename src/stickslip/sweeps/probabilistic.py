"""Probabilistic stability maps (docs/model.md §15).

``run_map(..., uncertainty=U, samples=N, seed=S, sampling="mc"|"sobol"|"lhs")`` draws N
models from the ``[uncertainty]`` table U around the nominal parameters (one seeded draw for
the whole map, :meth:`stickslip.models.uncertainty.Uncertainty.sample`), runs every model at every
grid point as one sample-major batch (:mod:`stickslip.sweeps.ensembles`) and reduces the samples of
each point to

* the probability of stick-slip P(SSS >= stable_tol) with its 95 % Clopper-Pearson interval
  (:func:`stickslip.models.uncertainty.stick_slip_probability`), and
* the mean and the 5 / 50 / 95 % quantiles of SSS (:func:`stickslip.models.uncertainty.sss_quantiles`).

A stalled sample (the bit stuck over the window) counts as stick-slip, as it counts as not
stable in the nominal map (:func:`stickslip.core.metrics.is_stable`); a diverged or infeasible
sample has no SSS and is left out of the count (``samples_counted``).

A tuned strategy (a controlled strategy without fixed gains) is tuned on the nominal model
at every point, exactly as the tuned map does (:func:`stickslip.sweeps.tuning.tune_grid`); every
sample then runs with that point's gains. Checkpoints hold the tuned points (indices
``0..n_points-1``, tuned maps only) and then every finished case, so an interrupted map
resumes where it stopped and equals the uninterrupted one bit for bit.

The result is a :class:`ProbMapResult`, an ``xarray.Dataset`` with dims ``("wob", "rpm")``
(kN, RPM) and, with ``keep_samples=True``, the per-sample SSS and status over
``("sample", "wob", "rpm")`` and the sampled parameter values over ``("sample",)``.
"""
from __future__ import annotations

import json
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr

from .. import validation as v
from .checkpoint import Checkpoint, fingerprint
from ..control.controllers import get_strategy
from .maps import GridResult
from ..core.metrics import STATUSES
from ..core.simulation import threads as _threads
from ..progress import ProgressBar, wants_bar
from ..models.uncertainty import (
    SAMPLERS, Uncertainty, apply_rows, check_samples, parameter_keys, sss_quantiles,
    stick_slip_probability)

#: the confidence of the probability's interval
CONFIDENCE = 0.95
#: the reduced variables over (wob, rpm): (units, long name)
REDUCED_VARS = {
    "probability": ("1", "probability of stick-slip P(SSS >= stable_tol) over the counted "
                         "samples (a stalled bit counts as stick-slip)"),
    "probability_low": ("1", "lower end of the 95 % Clopper-Pearson interval of probability"),
    "probability_high": ("1", "upper end of the 95 % Clopper-Pearson interval of probability"),
    "sss_mean": ("1", "mean stick-slip severity over the counted samples"),
    "sss_q05": ("1", "5 % quantile of the stick-slip severity over the counted samples"),
    "sss_q50": ("1", "median stick-slip severity over the counted samples"),
    "sss_q95": ("1", "95 % quantile of the stick-slip severity over the counted samples"),
}
#: memory per (sample, point) case, for budget.check_memory: measured peak (tracemalloc,
#: 10 x 10 x 100 and x 200 samples with the checkpoint and the kept samples) 1190-1480 B
BYTES_PER_CASE = 1500
JSON_KEYS = ("rpm", "wob", "samples", "probability", "probability_ci", "sss_mean", "sss_q05",
             "sss_q50", "sss_q95")


@dataclass(frozen=True)
class Sampling:
    """A checked sampling request of a probabilistic map."""

    uncertainty: Uncertainty
    samples: int
    seed: int
    method: str
    keep_samples: bool

    def identity(self) -> dict:
        """What of the sampling determines the results (``keep_samples`` does not: every
        case is computed and checkpointed either way)."""
        return {"uncertainty": self.uncertainty.to_dict(), "samples": self.samples,
                "seed": self.seed, "sampling": self.method}


def check_sampling(uncertainty, samples, seed, sampling, keep_samples, method,
                   params) -> Sampling | None:
    """The probabilistic part of a ``run_map`` call (None: a nominal map)."""
    if samples is None:
        for name, given in (("uncertainty", uncertainty is not None),
                            ("sampling", sampling is not None),
                            ("keep_samples", keep_samples is not False)):
            if given:
                raise v.InputError(f"{name} applies to probabilistic maps only (give samples)")
        return None
    n = check_samples(samples)
    if not isinstance(uncertainty, Uncertainty):
        raise v.InputError("samples need an uncertainty (an [uncertainty] table: "
                           "stickslip.models.uncertainty.from_toml), got "
                           f"{type(uncertainty).__name__}")
    known = parameter_keys(params)
    for name in uncertainty.names:
        if name not in known:
            raise v.InputError(f"uncertainty: unknown parameter {name!r} for these parameters")
    method_ = v.choice("sampling", "mc" if sampling is None else sampling, SAMPLERS)
    if not isinstance(keep_samples, bool):
        raise v.InputError(f"keep_samples must be true or false, got {keep_samples!r}")
    if method == "linear":
        raise v.InputError("samples need method nonlinear: a probabilistic map is of the "
                           "simulated SSS (a linear map per sample is not supported)")
    return Sampling(uncertainty, n, v.integer("seed", seed, minimum=0), method_, keep_samples)


# --- the result ---------------------------------------------------------------------------------
@dataclass(eq=False)
class ProbMapResult(GridResult):
    """A probabilistic stability map: ``dataset`` with dims ``("wob", "rpm")`` (and
    ``sample`` for the kept samples)."""

    dataset: xr.Dataset

    @property
    def tuned(self) -> bool:
        return bool(self.dataset.attrs["tuned"])

    @property
    def samples(self) -> int:
        return int(self.dataset.attrs["samples"])

    @property
    def kept_samples(self) -> bool:
        return "sample" in self.dataset.dims

    @property
    def stable_tol(self) -> float:
        return float(self.dataset.attrs["stable_tol"])

    @property
    def probability(self) -> np.ndarray:
        return self["probability"]

    @property
    def probability_ci(self) -> np.ndarray:
        """(wob, rpm, 2): the interval's low and high ends."""
        return np.stack([self["probability_low"], self["probability_high"]], axis=-1)

    def identical(self, other) -> bool:
        return isinstance(other, ProbMapResult) and self.dataset.identical(other.dataset)

    def __eq__(self, other):
        return self.identical(other)

    def __repr__(self):
        return (f"<ProbMapResult {self.strategy} {self.samples} samples "
                f"{self.shape[0]} wob x {self.shape[1]} rpm>")

    def to_json_dict(self) -> dict:
        """``{"rpm", "wob", "samples", "probability", "probability_ci", "sss_mean",
        "sss_q05", "sss_q50", "sss_q95"}``, each ``[i][j]`` at ``wob[i]``, ``rpm[j]``
        (``probability_ci[i][j] = [low, high]``). NaN -> None."""
        from .maps import _json_list

        d = {"rpm": _json_list(self.rpm), "wob": _json_list(self.wob), "samples": self.samples,
             "probability": _json_list(self.probability),
             "probability_ci": _json_list(self.probability_ci)}
        for name in ("sss_mean", "sss_q05", "sss_q50", "sss_q95"):
            d[name] = _json_list(self[name])
        return d

    def __getitem__(self, name) -> np.ndarray:
        var = self.dataset[name]
        if "flag_meanings" in var.attrs:   # a store's status codes
            from .store import decode_status
            return decode_status(var.values)
        return var.values

    @classmethod
    def load(cls, path) -> "ProbMapResult":
        """A map from its NetCDF file or its Zarr store (a streamed map's samples stay on
        disk until read)."""
        from . import store
        if store.is_sample_store(path):
            return cls(store.load(path))
        return cls(cls._read(path, lambda ds: ds.attrs.get("stickslip_probabilistic_map") == 1,
                             "stickslip probabilistic map file"))

    def plot(self, path=None, **kw):
        """The probability of stick-slip at every point; the figure (matplotlib), also
        written to ``path`` (PNG, PDF or SVG by its extension) if given."""
        from ..plotting import figures as plotting
        return plotting.plot_probability_map(self, path=path, **kw)


# --- running ------------------------------------------------------------------------------------
def _case_validator(req, offset):
    """Checker of a checkpointed record: a tuned point (index < offset, the tuned map's
    layout) or one case ``{"sss", "status"}``."""
    from .maps import _is_float, _record_validator

    tuned_check = _record_validator(req) if offset else None

    def check(k, rec):
        if k < offset:
            return tuned_check(k, rec)
        if set(rec) != {"sss", "status"}:
            raise ValueError("a case record has exactly sss and status")
        status, sss = rec["status"], rec["sss"]
        if not isinstance(status, str) or status not in STATUSES:
            raise ValueError(f"status must be one of {', '.join(STATUSES)}")
        if not _is_float(sss) or not (math.isnan(sss) or (math.isfinite(sss) and sss >= 0)):
            raise ValueError("sss must be a float >= 0 or NaN")
        if math.isnan(sss) != (status in ("diverged", "infeasible")):
            raise ValueError("sss is NaN exactly when the run diverged or was infeasible")

    return check


def run(req, smp: Sampling, *, ckpt_path, restart, progress, workers, executor, chunk_size,
        on_chunk, out, attrs) -> ProbMapResult:
    """The probabilistic map of the checked request ``req`` (maps._Request) and ``smp``
    (called by :func:`stickslip.sweeps.maps.run_map`, which documents the arguments)."""
    from ..core import budget
    from .ensembles import prepare_samples, run_samples
    from .maps import MapInterrupted, _finish, _run_tuned

    n, S = req.n, smp.samples
    total = n * S
    budget.check_memory("samples", f"a probabilistic map of {S} samples x {n} points", total,
                        BYTES_PER_CASE, remedy="stream it to a Zarr store (--out STORE.zarr, "
                                               "out='STORE.zarr'), which holds no case in memory")
    values = smp.uncertainty.sample(S, smp.seed, smp.method)
    models = apply_rows(req.params, smp.uncertainty.names, values, smp.seed)
    offset = n if req.tuned else 0  # checkpoint indices: tuned points, then the cases
    ck = (Checkpoint(ckpt_path, fingerprint({**req.identity(), "probabilistic": smp.identity()}),
                     offset + total, restart=bool(restart), validate=_case_validator(req, offset))
          if ckpt_path is not None else None)
    records = ck.records if ck is not None else {}
    tuner = {k: r for k, r in records.items() if k < offset}
    sss = np.full(total, np.nan)
    status = np.full(total, "", dtype=object)
    done = np.zeros(total, dtype=bool)
    for k, r in records.items():
        if k >= offset:
            sss[k - offset], status[k - offset], done[k - offset] = r["sss"], r["status"], True
    show = wants_bar(progress)
    try:
        try:
            if req.tuned:
                bar = ProgressBar(n, f"map {req.strategy}: tuning the nominal model",
                                  enabled=show, initial=len(tuner))
                try:
                    _run_tuned(req, tuner, ck, bar, on_chunk, workers, executor)
                finally:
                    bar.close()
            _run_cases(req, smp, models, tuner, ck, sss, status, done, offset, show,
                       workers, executor, chunk_size, on_chunk, prepare_samples, run_samples)
        except KeyboardInterrupt as e:
            raise MapInterrupted(len(records), offset + total,
                                 ckpt_path if ck is not None else None,
                                 unit="tuned points and cases" if offset else "cases") from e
        result = ProbMapResult(_dataset(req, smp, values, sss, status, tuner))
        return _finish(result, attrs, out, ck, offset + total, "cases")
    finally:
        if ck is not None:
            ck.close()


def _laws(req, tuner):
    """The control laws per point: the fixed law, or each point's tuned gains."""
    if not req.tuned:
        return dict(control=req.control)
    s = get_strategy(req.strategy)
    return dict(controls=[s.law(tuner[k]["gains"], wob_limit_mode=req.wob_limit_mode)
                          for k in range(req.n)])


def _run_cases(req, smp, models, tuner, ck, sss, status, done, offset, show, workers,
               executor, chunk_size, on_chunk, prepare_samples, run_samples):
    """Every unfinished (sample, point) case, sample-major, ``chunk_size`` cases at a time;
    each chunk goes to the checkpoint before the next starts."""
    total = sss.size
    todo = np.flatnonzero(~done)
    if todo.size == 0:
        return
    rpm, wob = req.points()
    batch = prepare_samples(rpm, wob, models, init=req.init, settings=req.settings,
                            **_laws(req, tuner))
    if chunk_size is None:
        # ~20 checkpoints per map, but chunks big enough to keep every thread busy
        threads = _threads(workers)
        chunk_size = max(4 * threads, math.ceil(total / 20))
    count = [int(done.sum())]
    bar = ProgressBar(total, f"map {req.strategy}: {smp.samples} samples", enabled=show,
                      initial=count[0], unit="runs")

    def save(idx, m):
        sss[idx], status[idx] = m["sss"], m["status"].astype(object)
        if ck is not None:
            for c in idx:
                ck.add(offset + int(c), {"sss": float(sss[c]), "status": str(status[c])})
            ck.save()
        count[0] += idx.size
        bar.update(idx.size)
        if on_chunk is not None:
            on_chunk(count[0], total)

    try:
        run_samples(batch, req.settings, todo=todo, chunk_size=chunk_size, on_chunk=save,
                    workers=workers, executor=executor)
    finally:
        bar.close()


# --- streamed to a Zarr store -------------------------------------------------------------
class _ChunkTask:
    """One chunk of whole samples (a picklable task for an executor's worker): its models
    from the drawn rows, their cases and runs; returns ``(sss, status)`` per case,
    sample-major."""

    def __init__(self, req, smp, laws, workers=1):
        self.params, self.names, self.seed = req.params, smp.uncertainty.names, smp.seed
        self.rpm, self.wob = req.points()
        self.init, self.settings, self.laws, self.workers = req.init, req.settings, laws, workers

    def __call__(self, rows, first):
        from .ensembles import prepare_samples, run_samples
        models = apply_rows(self.params, self.names, rows, self.seed, start=first)
        batch = prepare_samples(self.rpm, self.wob, models, init=self.init,
                                settings=self.settings, **self.laws)
        _, status, metrics = run_samples(batch, self.settings, workers=self.workers)
        return metrics["sss"], status


def run_streamed(req, smp: Sampling, path, *, restart, progress, workers, executor, on_chunk,
                 attrs) -> ProbMapResult:
    """The probabilistic map of ``req`` and ``smp`` streamed to the Zarr store ``path``
    (:mod:`stickslip.sweeps.store`): chunk by chunk of whole samples, at most a window of
    chunks in flight, each written as it arrives; a store of the same request resumes.
    The client holds no array over the runs: its memory does not grow with them."""
    from dataclasses import replace
    from . import store as zs
    from .maps import MapInterrupted

    smp = replace(smp, keep_samples=True)   # the store holds every sample: it is the checkpoint
    n, S = req.n, smp.samples
    q = zs.chunk_samples(n)
    values = smp.uncertainty.sample(S, smp.seed, smp.method)
    for s0 in range(0, S, q):   # every sample a valid model before anything runs
        apply_rows(req.params, smp.uncertainty.names, values[s0:s0 + q], smp.seed, start=s0)
    fp = fingerprint({**req.identity(), "probabilistic": smp.identity(),
                      "store": {"format": zs.FORMAT_VERSION, "chunk_samples": q}})
    template = _sampled_vars(req, smp, values).assign_coords(_grid_coords(req))
    template.attrs.update(_attrs(req, smp))
    show = wants_bar(progress)
    with zs.SampleStore(path, fp, template, q, restart=bool(restart)) as st:
        done, damaged = st.done()
        if damaged:
            sys.stderr.write(f"store {path}: {damaged} chunk(s) on disk do not read back "
                             "(truncated or edited files); they are run again\n")
        tuner = _store_tuning(req, st, bool(restart), show, on_chunk, workers, executor)
        runs_done = n * sum(b - a for a, b in map(st.samples_of, np.flatnonzero(done)))
        try:
            bar = ProgressBar(S * n, f"map {req.strategy}: {S} samples", enabled=show,
                              initial=runs_done, unit="runs", chunks=st.n_chunks,
                              chunks_done=int(done.sum()))
            try:
                for j, (sss, status) in _stream(req, smp, values, st, done, tuner, workers,
                                                executor):
                    st.write(j, sss, status)
                    runs_done += sss.size
                    bar.update(sss.size, chunks=1)
                    if on_chunk is not None:
                        on_chunk(runs_done, S * n)
            finally:
                bar.close()
            _finish_store(req, smp, st, tuner, attrs)
        except KeyboardInterrupt as e:
            raise MapInterrupted(runs_done, S * n, path, unit="runs") from e
    return ProbMapResult(zs.load(path))


def _stream(req, smp, values, st, done, tuner, workers, executor):
    """Yield ``(chunk, (sss, status))`` for every chunk not on disk: in this process one
    after another (the engine's threads), or on ``executor`` with at most
    :data:`WINDOW_PER_SLOT` chunks a slot in flight, in the order they finish."""
    todo = np.flatnonzero(~done)
    laws = _laws(req, tuner)
    jobs = ((values[slice(*st.samples_of(j))], st.samples_of(j)[0]) for j in todo)
    if executor is None:
        task = _ChunkTask(req, smp, laws, workers=workers)
        for j, args in zip(todo, jobs):
            yield int(j), task(*args)
        return
    from ..core.cluster import as_finished, slots
    task = _ChunkTask(req, smp, laws)
    for k, result in as_finished(executor, task, jobs, window=WINDOW_PER_SLOT * slots(executor)):
        yield int(todo[k]), result


#: chunks in flight per executor slot (one running, one queued: no slot waits for the client)
WINDOW_PER_SLOT = 2


def _store_tuning(req, st, restart, show, on_chunk, workers, executor) -> dict:
    """A tuned map's per-point gains: from the store, or tuned (its points checkpointed in a
    JSON file beside the store until they are in it; ``restart`` discards that file)."""
    if not req.tuned:
        return {}
    tuner = _stored_tuning(req, st)
    if tuner is not None:
        return tuner
    from .maps import MapInterrupted, _record_validator, _run_tuned
    path = Path(str(st.path) + ".tuning.ckpt")
    with Checkpoint(path, st.fingerprint, req.n, restart=restart,
                    validate=_record_validator(req)) as ck:
        tuner = dict(ck.records)
        bar = ProgressBar(req.n, f"map {req.strategy}: tuning the nominal model", enabled=show,
                          initial=len(tuner))
        try:
            _run_tuned(req, tuner, ck, bar, on_chunk, workers, executor)
        except KeyboardInterrupt as e:
            raise MapInterrupted(ck.saved, req.n, path, unit="tuned points") from e
        finally:
            bar.close()
        st.add_vars(xr.Dataset(_tuned_vars(req, tuner), coords=_grid_coords(req)))
        ck.remove()
    return tuner


def _stored_tuning(req, st) -> dict | None:
    """The tuned points in the store: every one of its cost and gains there and finite
    (else None: tuned again, a kill between two variables leaves some out)."""
    names = ["cost", *(f"gain_{g}" for g in get_strategy(req.strategy).gains)]
    try:
        arrays = {k: np.asarray(st.group[k][...], dtype=float).ravel() for k in names}
    except Exception:   # a variable missing or unreadable
        return None
    if any(a.size != req.n or not np.all(np.isfinite(a)) for a in arrays.values()):
        return None
    cost = arrays.pop("cost")
    return {k: {"cost": float(cost[k]), "gains": {g[5:]: float(a[k]) for g, a in arrays.items()}}
            for k in range(req.n)}


def _finish_store(req, smp, st, tuner, attrs):
    """The reductions, block by block of points (every sample of a point at once), then
    the map's attributes."""
    red = {k: np.full(req.n, np.nan) for k in REDUCED_VARS}
    red["samples_counted"] = np.zeros(req.n, dtype=np.int64)
    for cols, sss, status in st.point_blocks():
        for k, a in reduce(sss, status, req.settings.stable_tol).items():
            red[k][cols] = a
    extra = (attrs() if callable(attrs) else attrs) if attrs else {}
    st.finish(xr.Dataset(_point_vars(req, red, tuner), coords=_grid_coords(req)),
              {**_attrs(req, smp), **extra})


# --- reductions and the dataset --------------------------------------------------------------
def reduce(sss, status, stable_tol):
    """Per point (axis 1 of the (samples, points) arrays): the reduced variables of
    :data:`REDUCED_VARS` and ``samples_counted``. A stalled sample counts as stick-slip
    whatever its SSS; NaN SSS (diverged, infeasible) is left out."""
    sss = np.asarray(sss, float)
    # (the largest float, not inf: the count leaves out every non-finite SSS)
    stalled = (np.asarray(status) == "stalled") & np.isfinite(sss)
    counted = np.where(stalled, np.finfo(float).max, sss)
    p, low, high = stick_slip_probability(counted, stable_tol, CONFIDENCE, axis=0)
    mean, q = sss_quantiles(sss, (0.05, 0.5, 0.95), axis=0)
    return {"probability": p, "probability_low": low, "probability_high": high,
            "sss_mean": mean, "sss_q05": q[0], "sss_q50": q[1], "sss_q95": q[2],
            "samples_counted": np.isfinite(sss).sum(axis=0).astype(np.int64)}


def variable_name(key: str) -> str:
    """A NetCDF variable name for a sampled parameter: ``"string.section[1].od"`` ->
    ``"sampled_string_section_1_od"`` (the key itself is the variable's ``parameter``)."""
    return "sampled_" + re.sub(r"_+", "_", re.sub(r"[^0-9A-Za-z]", "_", key)).strip("_")


def _dataset(req, smp, values, sss, status, tuner) -> xr.Dataset:
    shape = (req.wob.size, req.rpm.size)
    grid_sss = sss.reshape(smp.samples, req.n)
    grid_status = status.reshape(smp.samples, req.n)
    red = reduce(grid_sss, grid_status, req.settings.stable_tol)
    data = _point_vars(req, red, tuner)
    coords = _grid_coords(req)
    if smp.keep_samples:
        sdims = ("sample", "wob", "rpm")
        data["sss"] = (sdims, grid_sss.reshape(smp.samples, *shape),
                       {"units": "1", "long_name": "stick-slip severity of each sample"})
        data["status"] = (sdims, grid_status.reshape(smp.samples, *shape),
                          {"long_name": "how each sample's run ended (as a map's status)"})
        sampled = _sampled_vars(req, smp, values)
        data.update(sampled.data_vars)
        coords["sample"] = sampled["sample"]
    return xr.Dataset(data, coords=coords, attrs=_attrs(req, smp))


def _grid_coords(req) -> dict:
    return {"wob": ("wob", req.wob.copy(), {"units": "kN", "long_name": "weight-on-bit"}),
            "rpm": ("rpm", req.rpm.copy(), {"units": "RPM", "long_name": "top-drive speed"})}


def _point_vars(req, red, tuner) -> dict:
    """The per-point variables over (wob, rpm): the reductions ``red`` (:func:`reduce`, flat
    over the points) and a tuned map's cost and gains."""
    shape = (req.wob.size, req.rpm.size)
    dims = ("wob", "rpm")
    data = {}
    for name, (units, long_name) in REDUCED_VARS.items():
        data[name] = (dims, red[name].reshape(shape), {"units": units, "long_name": long_name})
    data["samples_counted"] = (dims, red["samples_counted"].reshape(shape),
                               {"long_name": "samples with an SSS (not diverged, not "
                                             "infeasible): the count of the probability"})
    if req.tuned:
        data.update(_tuned_vars(req, tuner))
    return data


def _tuned_vars(req, tuner) -> dict:
    """A tuned map's per-point cost and gains over (wob, rpm)."""
    shape, dims = (req.wob.size, req.rpm.size), ("wob", "rpm")
    s = get_strategy(req.strategy)
    data = {"cost": (dims, np.array([tuner[k]["cost"] for k in range(req.n)]).reshape(shape),
                     {"units": "rad/s", "long_name": f"tuning cost ({s.cost}) of the nominal "
                                                     "model at the tuned gains"})}
    for g in s.gains:
        data[f"gain_{g}"] = (dims, np.array([tuner[k]["gains"][g] for k in range(req.n)])
                             .reshape(shape), {"units": s.param(g).unit, "long_name":
                             f"gain {g} tuned on the nominal model, used by every sample"})
    return data


def _sampled_vars(req, smp, values) -> xr.Dataset:
    """The sample coordinate and the sampled parameter values over it."""
    units = parameter_keys(req.params)
    data = {}
    for j, key in enumerate(smp.uncertainty.names):
        data[variable_name(key)] = (("sample",), values[:, j].copy(),
                                    {"units": units[key] or "1", "parameter": key,
                                     "long_name": f"sampled value of {key}"})
    coords = {"sample": ("sample", np.arange(smp.samples, dtype=np.int64),
                         {"long_name": "sample index (row of the seeded draw)"})}
    return xr.Dataset(data, coords=coords)


def _attrs(req, smp) -> dict:
    from .maps import request_attrs
    return {
        "stickslip_probabilistic_map": 1,
        "title": f"stickslip probabilistic stability map: {req.strategy}, {smp.samples} "
                 f"samples ({smp.method}, seed {smp.seed}), init {req.init}",
        **request_attrs(req),
        "samples": int(smp.samples), "seed": int(smp.seed), "sampling": smp.method,
        "uncertainty": json.dumps(smp.uncertainty.to_dict()),
        "confidence": CONFIDENCE, "kept_samples": int(smp.keep_samples),
    }
