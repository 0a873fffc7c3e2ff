"""Simulating operating points: the Python API over the compiled engine.

``simulate(rpm, wob, ...)`` runs one case, ``simulate_batch(rpm=[...], wob=[...], ...)`` a
batch (all cores), both returning result objects from :mod:`stickslip.core.results`.
Interface units: top-drive speed in RPM, weight-on-bit in kN, time in s.
"""
from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass
from typing import NamedTuple

import numpy as np

from . import cases
from . import engine as E
from .. import validation as v
from .cases import Cutoff
from ..control.controllers import FieldLaw, LawBatch
from ..models.linear import is_chain
from ..models.systems import RPM, ImposedSpeed, TwoDOF, initial_states
from .integrators import INTEGRATORS
from ..models.parameters import Parameters


@dataclass(frozen=True)
class SimSettings:
    """How a run is integrated and measured (docs/model.md §6).

    duration        simulated horizon [s] (default 200)
    window_start    start of the steady-state window [s]; ``None`` = duration / 2
    stable_tol      SSS below this counts as stable (default 0.1)
    stick_threshold the bit counts as stuck while |thb'| < stick_threshold * w_ref. The
                    regularised bit-rock law never stops the bit exactly (it creeps at
                    ~0.1-0.25 rad/s while stuck), so "nearly stopped" is relative: 5 %.
    perturbation    bit-speed kick of the ``steady`` initial state, as a fraction of w_ref
    dt_max, courant the RK4 step is min(dt_max, courant / spectral radius) [s]
    integrator      the chain kernel's integrator: "rk4" (explicit, step from the spectral
                    radius), "implicit" (RODAS3, step from the highest natural frequency,
                    docs/model.md §13.7), "imex" (a field controller's stiff loop implicit,
                    §14.11) or "auto" (default): implicit for a string from geometry of more
                    than integrators.AUTO_MIN_NODES nodes, imex for a field controller whose
                    RK4 step is more than imex.STEP_COST times shorter, else rk4
    early_exit      end cases that have provably settled or become periodic (see engine)
    settle_tol, settle_hold, cycle_tol  the early-exit criteria (relative; s; relative)

    A case whose stable step would need more than ``MAX_STEPS`` steps over the horizon (an
    extreme weight-on-bit, inertia or gain) is refused with an error rather than left to run
    for hours; so is a recording larger than ``MAX_RECORD_BYTES``.
    """

    duration: float = 200.0
    window_start: float | None = None
    stable_tol: float = 0.1
    stick_threshold: float = 0.05
    perturbation: float = 0.05
    dt_max: float = 0.02
    courant: float = 1.5
    early_exit: bool = True
    settle_tol: float = 1e-6
    settle_hold: float = 0.0
    cycle_tol: float = 1e-5
    integrator: str = "auto"

    def __post_init__(self):
        d = v.positive("duration", self.duration, unit="s")
        if self.window_start is not None:
            ws = v.positive("window_start", self.window_start, unit="s", allow_zero=True)
            if ws >= d:
                raise v.InputError(f"window_start must be < duration ({d:g} s), got {ws:g} s")
        v.positive("stable_tol", self.stable_tol)
        v.fraction("stick_threshold", self.stick_threshold, open_low=True, open_high=True)
        v.positive("perturbation", self.perturbation, allow_zero=True)
        v.positive("dt_max", self.dt_max, unit="s")
        v.in_range("courant", self.courant, 1e-3, 2.5)
        if not isinstance(self.early_exit, bool):
            raise v.InputError(f"early_exit must be true or false, got {self.early_exit!r}")
        v.positive("settle_tol", self.settle_tol)
        v.positive("settle_hold", self.settle_hold, unit="s", allow_zero=True)
        v.positive("cycle_tol", self.cycle_tol)
        v.choice("integrator", self.integrator, INTEGRATORS)

    @property
    def window(self) -> float:
        return self.duration / 2.0 if self.window_start is None else float(self.window_start)

    def to_dict(self) -> dict:
        d = asdict(self)
        if d["integrator"] == "auto":  # the default: files and fingerprints as before it existed
            del d["integrator"]
        return d


MAX_STEPS = 10 ** 8            # RK4 steps per case (~25 s of one core at ~0.25 µs a step)
MAX_RECORD_BYTES = 2 * 10 ** 9  # recorded time series of one batch
#: top-drive speed limit [RPM], far above any drill (~1e2) but well below the engine's
#: divergence threshold of 1e9 rad/s, which a faster reference speed would trip at once
RPM_MAX = 1e6


def make_model(control=None):
    """``None`` -> the imposed-speed model; a ControlLaw -> the 2-DOF closed loop."""
    if control is None:
        return ImposedSpeed()
    if isinstance(control, (ImposedSpeed, TwoDOF)):
        return control
    return TwoDOF(control)


def _rpm(x) -> float:
    """A top-drive speed: finite, > 0 and at most RPM_MAX (see there)."""
    r = v.positive("rpm", x, unit="RPM")
    if r > RPM_MAX or not r * RPM > 0:
        raise v.InputError(f"rpm must be in (0, {RPM_MAX:g}] RPM (and representable in rad/s), "
                           f"got {x!r}")
    return r


def _check_points(rpm, wob):
    rpm = np.atleast_1d(np.asarray(rpm, dtype=object))
    wob = np.atleast_1d(np.asarray(wob, dtype=object))
    r = np.array([_rpm(x) for x in rpm.ravel()]).reshape(rpm.shape)
    w = np.array([v.positive("wob", x, unit="kN", allow_zero=True) for x in wob.ravel()]).reshape(wob.shape)
    try:
        r, w = np.broadcast_arrays(r, w)
    except ValueError:
        raise v.InputError(f"rpm and wob must have matching lengths, got {r.size} and {w.size}") from None
    return r.ravel().astype(float), w.ravel().astype(float)


def prepare(rpm, wob, *, control=None, params: Parameters | None = None, init="rest",
            settings: SimSettings | None = None, controls=None, lazy_settle=False):
    """Validated engine input for a batch: ``(fpar, ipar, z0)``; see :func:`_prepare`.
    ``lazy_settle``: a long chain's settle test may be left pending (cases._settle); such
    rows must run through :func:`run_rows` with ``resolve``.

    Values so extreme that setting up the case overflows (e.g. a coefficient of 1e300) are
    reported as an InputError instead of being carried into the run as inf or NaN.
    """
    if not isinstance(lazy_settle, (bool, np.bool_)):
        raise v.InputError(f"lazy_settle must be True or False, got {lazy_settle!r}")
    try:
        with np.errstate(over="raise", invalid="raise"):
            return _prepare(rpm, wob, control=control, params=params, init=init,
                            settings=settings, controls=controls, lazy=lazy_settle)
    except (FloatingPointError, np.linalg.LinAlgError) as e:
        raise v.InputError(f"the parameters, gains or operating points are too extreme for "
                           f"floating point (set-up gave {v.one_line(e)}); check their "
                           f"magnitudes") from None


def _prepare(rpm, wob, *, control=None, params: Parameters | None = None, init="rest",
             settings: SimSettings | None = None, controls=None, lazy=False):
    """Validated engine input for a batch: ``(fpar, ipar, z0)``, every case a chain (the
    lumped string's of n = 2 nodes): rows from :func:`stickslip.core.cases.rows`, z0 of 2n
    columns.

    ``controls`` (a sequence of ControlLaw, one per case, or a LawBatch) overrides ``control``
    for batches whose cases differ in gains, as in tuning.
    """
    params = _check_type("params", Parameters() if params is None else params, Parameters)
    settings = _check_type("settings", SimSettings() if settings is None else settings, SimSettings)
    v.choice("init", init, ("rest", "steady"))
    r, w = _check_points(rpm, wob)
    w_ref = r * RPM
    if controls is None:
        groups = [(np.arange(r.size), make_model(control).control)]
    else:
        if control is not None:
            raise v.InputError("give control or controls, not both")
        if isinstance(controls, (str, bytes)) or not hasattr(controls, "__len__"):
            raise v.InputError(f"controls must be a sequence of ControlLaw, got {type(controls).__name__}")
        if len(controls) != r.size:
            raise v.InputError(f"controls must have one law per case ({r.size}), got {len(controls)}")
        groups = _law_groups(controls)
    ns = {cases.n_states(laws, params) for _, laws in groups}
    if len(ns) > 1:
        raise v.InputError("a batch runs either every law on the measured bit speed or every "
                           "law on the observed one (bit_speed), not both")
    ns = ns.pop()
    nn = 2 * params.chain().inertia.size
    fp = np.zeros((r.size, cases.width(params, ns)))
    ip = np.zeros((r.size, E.NI), dtype=np.int64)
    z0 = np.zeros((r.size, nn + ns))
    # cases sharing a law family are filled in one vectorised pass (tuning builds hundreds)
    for idx, laws in groups:
        fp[idx], ip[idx] = cases.rows(laws, params, w_ref[idx], w[idx], settings, lazy)
        zi = initial_states(laws, params, w_ref[idx], w[idx], init, settings.perturbation)
        z0[idx, :zi.shape[-1]] = zi  # a field controller's states come with its nodes'
        if zi.shape[-1] == nn:
            z0[idx, nn:] = cases.controller_states(laws, params, w_ref[idx], w[idx], init)
    _check_steps(fp, settings)
    return fp, ip, z0


def _law_groups(controls):
    """``[(case indices, LawBatch or None for imposed speed), ...]`` of a controls sequence."""
    if isinstance(controls, (LawBatch, FieldLaw)):
        return [(np.arange(len(controls)), controls)]
    if any(isinstance(c, FieldLaw) for c in controls):
        return [(np.arange(len(controls)), FieldLaw.join(controls))]
    laws = [make_model(c).control for c in controls]
    groups: dict = {}
    for i, c in enumerate(laws):
        key = None if c is None else (c.wob_source, c.wob_limit, c.wob_limit_mode, c.bit_speed)
        groups.setdefault(key, []).append(i)
    return [(np.array(idx), None if key is None else LawBatch.from_laws([laws[i] for i in idx]))
            for key, idx in groups.items()]


def _check_type(name, value, cls):
    if not isinstance(value, cls):
        raise v.InputError(f"{name} must be a {cls.__name__}, got {type(value).__name__}")
    return value


def _check_steps(fp, settings):
    """Refuse cases whose stable step is so small that the run would take hours (or never
    end: a step below the clock's round-off does not advance time)."""
    steps = settings.duration / fp[:, E.F_DT]
    short = np.nonzero(steps < 1.0)[0]
    if short.size:  # no whole step: the window would hold no sample (SSS undefined)
        i = short[0]
        raise v.InputError(f"duration ({settings.duration:g} s) must be at least one integration "
                           f"step ({fp[i, E.F_DT]:.3g} s for case rpm={fp[i, E.F_WREF] / RPM:g}, "
                           f"wob={fp[i, E.F_WOB] / 1e3:g} kN)")
    bad = np.nonzero(~(steps <= MAX_STEPS))[0]
    if bad.size:
        i = bad[0]
        raise v.InputError(
            f"case rpm={fp[i, E.F_WREF] / RPM:g}, wob={fp[i, E.F_WOB] / 1e3:g} kN: the stable "
            f"step {fp[i, E.F_DT]:.3g} s needs {steps[i]:.3g} steps over duration "
            f"{settings.duration:g} s (at most {MAX_STEPS:.0e}); shorten duration or check the "
            "weight-on-bit, inertias and gains")


class Batch(NamedTuple):
    """A run batch: its rows, outputs and metrics (:func:`stickslip.core.metrics.summarize`);
    ``out``/``status``/``metrics`` entries of cases not run are NaN / -1 / NaN, "".
    ``t``, ``rec``: the recorded run's grid and series, or None."""

    fp: np.ndarray
    ip: np.ndarray
    z0: np.ndarray
    out: np.ndarray
    status: np.ndarray
    metrics: dict
    t: np.ndarray | None = None
    rec: np.ndarray | None = None


def run_batch(rpm, wob, *, control=None, controls=None, params: Parameters | None = None,
              init="rest", settings: SimSettings | None = None, cutoff: Cutoff | None = None,
              record=False, sample_interval=0.01, workers=None, executor=None, todo=None,
              chunk_size=None, on_chunk=None) -> Batch:
    """The one batch entry point: prepare -> run -> summarize (``simulate_batch``, maps and
    tuning call it).

    ``cutoff``: the tuner's cost cutoff (:class:`stickslip.core.cases.Cutoff`). ``todo``: the
    indices of the cases to run (default all; the rows are built for every case, so a case
    has the same rows whichever subset runs); they run ``chunk_size`` at a time (default all
    at once), and ``on_chunk(idx, metrics)`` is called after each chunk with that chunk's
    metrics (a map checkpoints there). ``record``: also a full-length recorded run on the
    sample grid; the metrics come from the run without recording (its step, its early
    exits), so keeping a time series never changes them (docs/choices.md, "Recorded runs").
    """
    settings = SimSettings() if settings is None else settings
    kw = dict(control=control, controls=controls, params=params, init=init, settings=settings)
    fp, ip, z0 = prepare(rpm, wob, lazy_settle=True, **kw)
    cases.set_cutoff(fp, ip, cutoff)

    @functools.cache  # the deferred settle tests, once: the batch's eigendecompositions
    def resolve():
        cases.resolve_pending(fp, ip, lambda: prepare(rpm, wob, **kw)[:2])
    run = dict(settle_tol=settings.settle_tol, settle_hold=settings.settle_hold,
               cycle_tol=settings.cycle_tol, workers=workers, executor=executor)
    t, rec = None, None
    if record:
        fp_rec, ip_rec, t = cases.recording(fp, ip, settings.duration, sample_interval)
        rec = _recorded(fp_rec, ip_rec, z0, t.size, run)
        if not is_chain(params) and rec.shape[2] == E.NCH + 4:
            rec = rec[:, :, :E.NCH]  # the lumped string's record: its NCH channels, as ever
        # (with controller states, they follow the node channels: results reads them)
    out, status, metrics = run_rows(fp, ip, z0, settings, todo=todo, chunk_size=chunk_size,
                                    on_chunk=on_chunk, workers=workers, executor=executor,
                                    resolve=resolve)
    return Batch(fp, ip, z0, out, status, metrics, t, rec)


def _recorded(fp, ip, z0, n_record, run):
    """The recordings of a batch: in this process, or chunk by chunk on ``run``'s executor
    as :func:`run_rows` sends them (``workers=1`` bound into the task: given to a dask
    Client's ``submit`` it would name the worker to run on)."""
    executor = run["executor"]
    if executor is None or fp.shape[0] == 0:
        return E.run_arrays(fp, ip, z0, n_record=n_record,
                            **{k: x for k, x in run.items() if k != "executor"})[2]
    from .cluster import as_finished, chunk_runs
    step = chunk_runs(fp.shape[0], executor)
    starts = range(0, fp.shape[0], step)
    task = functools.partial(E.run_arrays, settle_tol=run["settle_tol"],
                             settle_hold=run["settle_hold"], cycle_tol=run["cycle_tol"],
                             n_record=n_record, workers=1)
    jobs = ((fp[i:i + step], ip[i:i + step], z0[i:i + step]) for i in starts)
    parts = dict(as_finished(executor, task, jobs))
    return np.concatenate([parts[j][2] for j in range(len(starts))])


def run_rows(fp, ip, z0, settings: SimSettings, *, todo=None, chunk_size=None, on_chunk=None,
             workers=None, executor=None, resolve=None):
    """Run prepared rows (``todo``, default all, ``chunk_size`` at a time; ``on_chunk(idx,
    metrics)`` after each chunk): ``(out, status, metrics)``, the metrics None unless every
    case ran. The run loop of :func:`run_batch`, shared with the sampled studies.

    ``executor`` (a ``concurrent.futures.Executor`` or a dask.distributed ``Client``):
    every chunk (default :func:`stickslip.core.cluster.chunk_runs` runs) is submitted at once as
    ``engine.run_arrays(..., workers=1)`` and ``on_chunk`` is called as each one finishes,
    in any order, exactly once per chunk; the results are those of the local run.

    ``resolve()``: arms the rows' deferred settle tests (``prepare(..., lazy_settle=True)``);
    a case that stopped pending runs again here with its test armed, before its chunk's
    ``on_chunk``, so its results are those of rows built with the test armed."""
    from .metrics import summarize

    run = dict(settle_tol=settings.settle_tol, settle_hold=settings.settle_hold,
               cycle_tol=settings.cycle_tol, workers=workers)
    n = fp.shape[0]
    todo = np.arange(n) if todo is None else np.asarray(todo, dtype=np.int64)
    out = np.full((n, E.NO), np.nan)
    status = np.full(n, -1, dtype=np.int64)
    if executor is None:
        step = max(1, todo.size if chunk_size is None else int(chunk_size))
        for start in range(0, todo.size, step):
            idx = todo[start:start + step]
            out[idx], status[idx], _ = E.run_arrays(fp[idx], ip[idx], z0[idx], **run)
            _rerun_pending(fp, ip, z0, idx, out, status, resolve, run)
            if on_chunk is not None:
                on_chunk(idx, summarize(fp[idx], out[idx], status[idx], settings.stable_tol))
    else:
        # every chunk out at once, each taken as it finishes (in any order: the results go
        # by case index); one thread per task, the executor's slots are the parallelism
        from .cluster import as_finished, chunk_runs
        step = (chunk_runs(todo.size, executor) if chunk_size is None
                else max(1, int(chunk_size)))
        chunks = [todo[start:start + step] for start in range(0, todo.size, step)]
        task = functools.partial(E.run_arrays, settle_tol=settings.settle_tol,
                                 settle_hold=settings.settle_hold,
                                 cycle_tol=settings.cycle_tol, workers=1)
        jobs = ((fp[idx], ip[idx], z0[idx]) for idx in chunks)
        for j, (o, st, _) in as_finished(executor, task, jobs):
            idx = chunks[j]
            out[idx], status[idx] = o, st
            _rerun_pending(fp, ip, z0, idx, out, status, resolve, run)
            if on_chunk is not None:
                on_chunk(idx, summarize(fp[idx], out[idx], status[idx], settings.stable_tol))
    metrics = (summarize(fp, out, status, settings.stable_tol) if todo.size == n
               else None)
    return out, status, metrics


def _rerun_pending(fp, ip, z0, idx, out, status, resolve, run):
    """The cases of ``idx`` that stopped pending (engine.ST_PENDING) run again, in this
    process, once ``resolve()`` has armed their settle tests (run_rows)."""
    pend = idx[status[idx] == E.ST_PENDING]
    if pend.size == 0:
        return
    if resolve is None:
        raise RuntimeError("rows with a deferred settle test need run_rows(..., resolve=...)")
    resolve()
    out[pend], status[pend], _ = E.run_arrays(fp[pend], ip[pend], z0[pend], **run)


def simulate_batch(rpm, wob, *, control=None, controls=None, params: Parameters | None = None,
                   init="rest", settings: SimSettings | None = None, record=False,
                   sample_interval=0.01, workers=None, executor=None):
    """Simulate every (rpm, wob) pair (broadcast) in one batch; see :class:`BatchResult`."""
    from .results import BatchResult

    import numba

    params = Parameters() if params is None else params
    settings = SimSettings() if settings is None else settings
    workers = v.workers(workers, numba.config.NUMBA_NUM_THREADS)
    if not isinstance(record, (bool, np.bool_)):
        raise v.InputError(f"record must be True or False, got {record!r}")
    _check_budget(rpm, wob, settings, record, sample_interval, workers, params)
    b = run_batch(rpm, wob, control=control, controls=controls, params=params, init=init,
                  settings=settings, record=record, sample_interval=sample_interval,
                  workers=workers, executor=executor)
    # report the points exactly as given, not as converted back from rad/s and N
    points = _check_points(rpm, wob)
    return BatchResult.from_engine(b.fp, b.out, b.status, b.rec, b.t, params=params,
                                   settings=settings, init=init, controls=controls,
                                   control=control, points=points, metrics=b.metrics)


def _check_budget(rpm, wob, settings, record, sample_interval, workers, params):
    """Refuse a batch that cannot fit in memory before preparing it (see budget.py); a
    recording also has its own limit, MAX_RECORD_BYTES, for the channels the engine
    records (NCH, then every node's speed and angle)."""
    from . import budget

    try:
        n = int(np.prod(np.broadcast_shapes(np.shape(rpm), np.shape(wob))))
    except ValueError:  # ragged or mismatched: prepare() says what is wrong
        return
    if not isinstance(settings, SimSettings) or not isinstance(params, Parameters):  # likewise
        return
    channels = E.NCH + 2 * params.chain().inertia.size
    per_point = budget.BYTES_PER_POINT["batch"]
    if record:
        si = v.positive("sample_interval", sample_interval, unit="s")
        samples = math.ceil(settings.duration / si) + 1
        if samples * n * channels * 8 > MAX_RECORD_BYTES:
            raise v.InputError(
                f"sample_interval: recording {n} run(s) of {samples:.3g} samples needs "
                f"more than {MAX_RECORD_BYTES / 1e9:g} GB; use a larger sample_interval, a shorter "
                "duration or fewer runs")
        per_point += samples * channels * 8
    threads = E._resolve_workers(workers)
    steps = settings.duration / settings.dt_max  # the least a case can take
    budget.check_memory(
        "rpm, wob", "a recorded batch" if record else "a batch", n, per_point,
        work=lambda: (f"at least {budget.fmt_seconds(budget.run_seconds(n, steps, threads))} "
                      f"of computing on {threads} thread(s)"))


def simulate(rpm, wob, *, control=None, params: Parameters | None = None, init="rest",
             settings: SimSettings | None = None, record=True, sample_interval=0.01):
    """One run at ``rpm`` [RPM] and ``wob`` [kN]; returns a :class:`SimulationResult`."""
    for name, x in (("rpm", rpm), ("wob", wob)):
        if np.ndim(x) != 0:
            raise v.InputError(f"{name} must be a single number for simulate(); use simulate_batch")
    return simulate_batch(rpm, wob, control=control, params=params, init=init,
                          settings=settings, record=record, sample_interval=sample_interval)[0]
