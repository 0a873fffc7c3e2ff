"""A batch of one composition, prepared and run on all cores.

:func:`prepare` turns a :class:`~stickslip.engine.system.System` at many operating points
into a :class:`Prepared` batch (the parts' records, each case's step from its stepper's
rule, the settle test's numbers from the linearisation); :func:`run` integrates cases of it
on threads (the kernel releases the GIL; cases end early at different times, so they are
handed out in small chunks) and returns their outputs by name. A case whose deferred settle
test came due stops ``pending``; :func:`run` arms its test (:meth:`Prepared.resolve`) and
runs it again, so its results are those of a case prepared with the test armed.
"""
from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace

import numpy as np

from ..parts.base import batch_record
from . import kernel as K
from .layout import (Case, case_values, loop_batch, settle_armable, settle_numbers,
                     state_scales)
from .linearize import Linear


@dataclass
class Prepared:
    """A batch ready to run (its layout is the engine's own)."""

    system: object
    lin: Linear
    stepper: object
    case: dict              # the Case fields, one row per case
    z0: np.ndarray          # initial states (cases, m)
    lazy: bool = False
    _loop: object = field(default=None, repr=False)

    @property
    def cases(self) -> int:
        return self.z0.shape[0]

    @property
    def dt(self) -> np.ndarray:
        """Each case's step [s]."""
        return self.case["dt"]

    @property
    def w_ref(self) -> np.ndarray:
        return self.case["w_ref"]

    @property
    def wob(self) -> np.ndarray:
        """Reference weight-on-bit [kN]."""
        return self.case["wob_ref"] / 1e3

    @property
    def zeq(self) -> np.ndarray:
        return self.case["zeq"]

    def loop(self):
        """The kernel's input (built once per change of the case values)."""
        if self._loop is None:
            stepper = batch_record(self.stepper.Record, self.cases,
                                   self.stepper.values(self.cases, lin=self.lin))
            self._loop = loop_batch(self.lin.records, stepper,
                                    batch_record(Case, self.cases, self.case))
        return self._loop

    def with_case(self, **changes) -> "Prepared":
        """A copy with some Case fields replaced (arrays, one row per case)."""
        case = dict(self.case)
        case.update(changes)
        return replace(self, case=case, _loop=None)

    def with_cutoff(self, cost, bit_weight) -> "Prepared":
        """The tuner's cost cutoff: a case stops (``exceeded``) once ``sqrt(e2 / T) +
        bit_weight (bit-speed range so far)`` passes ``cost`` (one per case; inf: none)."""
        c = np.broadcast_to(np.asarray(cost, float), (self.cases,))
        return self.with_case(cut=np.isfinite(c).astype(np.int64),
                              jcut=np.where(np.isfinite(c), c, 0.0),
                              jbit=np.full(self.cases, float(bit_weight)))

    def recording(self, duration, sample_interval):
        """``(prepared, t)``: a copy whose steps divide a common sample grid, recording
        every ``rec_every``-th step, and that grid."""
        ns = max(1, int(np.ceil(duration / sample_interval - 1e-9)))
        dt_sample = duration / ns
        m = np.maximum(1, np.ceil(dt_sample / self.dt - 1e-9)).astype(np.int64)
        return (self.with_case(dt=dt_sample / m, rec_every=m),
                np.linspace(0.0, duration, ns + 1))

    def resolve(self, which):
        """Arm the deferred settle tests of the cases ``which`` (in place)."""
        sub = self.lin.subset(which)
        _, kappa, settle = settle_numbers(sub, self.case["wn"][0], lazy=False)
        case = dict(self.case)
        case["kappa"] = case["kappa"].copy()
        case["settle"] = case["settle"].copy()
        case["kappa"][which] = kappa
        case["settle"][which] = settle
        self.case = case
        self._loop = None

    def subset(self, idx) -> "Prepared":
        """The cases ``idx`` alone (an executor's chunk)."""
        idx = np.asarray(idx, dtype=np.int64)
        return Prepared(self.system, self.lin.subset(idx), self.stepper,
                        {k: np.ascontiguousarray(a[idx]) for k, a in self.case.items()},
                        np.ascontiguousarray(self.z0[idx]), self.lazy)

    def width(self) -> int:
        """Recorded channels: CHANNELS, every node's speed and angle, the states."""
        return K.NCH + self.z0.shape[1]


def prepare(system, w_ref, wob, settings, *, wn, init="rest", lazy=False) -> Prepared:
    """The batch of ``system`` at ``w_ref`` [rad/s] and ``wob`` [kN] (one per case); ``wn``
    the settle norm's angle scale [rad/s]; ``init`` "rest" (every state 0, node 0 at
    w_ref under imposed speed) or "steady" (the equilibrium, the bit's speed raised by
    ``settings.perturbation``); ``lazy``: a long chain's settle test may be deferred
    (:func:`run` resolves it)."""
    from ..validation import NoEquilibriumError
    w_ref = np.asarray(w_ref, dtype=float)
    wob = np.asarray(wob, dtype=float)
    lin = Linear(system, w_ref, wob)
    stepper = system.stepper
    dt = np.asarray(stepper.step_sizes(lin, settings), dtype=float)
    # the equilibrium serves a steady start and the settle test; a test that cannot be
    # armed (above MAX_SETTLE_STATES) needs none (it was a quarter of an observed chain's
    # tuning)
    zeq = (lin.equilibrium() if init == "steady" or settle_armable(lin)
           else np.full((lin.cases, lin.lay["m"]), np.nan))
    n = system.nodes
    if init == "steady":
        if not np.all(np.isfinite(zeq)):
            raise NoEquilibriumError(system.top.steady_requirement())
        z0 = zeq.copy()
        z0[:, 2 * n - 1] *= 1.0 + settings.perturbation
    else:
        z0 = np.zeros_like(zeq)
        if system.held():
            z0[:, n] = w_ref
    zq, kappa, settle = settle_numbers(lin, wn, lazy, zeq)
    scale = state_scales(system, wn)
    case = case_values(settings, w_ref, wob, dt, wn, zq, kappa, settle, scale)
    return Prepared(system, lin, stepper, case, np.ascontiguousarray(z0), lazy)


def run(prep: Prepared, tol, idx=None, *, n_record=0, workers=1):
    """Run the cases ``idx`` (default all) of ``prep``: ``(outputs, status, rec)`` with
    ``outputs`` a dict of kernel.OUT arrays, ``status`` the kernel's codes, ``rec``
    (len(idx), n_record, width) or None. Cases that stop pending are resolved and rerun."""
    idx = np.arange(prep.cases) if idx is None else np.asarray(idx, dtype=np.int64)
    out, status, rec = _run(prep, tol, idx, n_record, workers)
    pend = np.nonzero(status == K.ST_PENDING)[0]
    if pend.size:
        prep.resolve(idx[pend])
        o2, s2, _ = _run(prep, tol, idx[pend], 0, workers)
        out[pend], status[pend] = o2, s2
    outputs = {name: out[:, j] for j, name in enumerate(K.OUT)}
    return outputs, status, (rec if n_record else None)


def _run(prep, tol, idx, n_record, workers):
    k = idx.size
    out = np.full((k, len(K.OUT)), np.nan)
    status = np.zeros(k, dtype=np.int64)
    rec = np.full((k, max(n_record, 1), prep.width()), np.nan)
    if k == 0:
        return out, status, rec
    loop = prep.loop()
    tol = tuple(float(x) for x in tol)
    threads = max(1, min(int(workers), k))
    m = prep.z0.shape[1]

    stop = np.zeros(1, dtype=np.int64)

    def chunk(lo, hi):
        buf = np.zeros((7, m))
        K.run_cases(loop, prep.z0, tol, out, status, rec, idx, lo, hi, buf,
                    prep.stepper.workspace(m, prep.system.nodes), stop)

    # (an adaptive stepper's run time is not known before it runs: always watched)
    if threads == 1 and not prep.stepper.adaptive and _seconds(prep, idx) < WATCH_SECONDS:
        chunk(0, k)
        return out, status, rec
    size = max(1, min(64, k // (threads * 8)))
    chunks = iter(range(0, k, size))
    lock = threading.Lock()

    def worker():
        while True:
            with lock:
                lo = next(chunks, None)
            if lo is None:
                return
            chunk(lo, min(k, lo + size))

    _watched([worker] * threads, stop)
    return out, status, rec


#: a call estimated to run longer than this [s] runs in worker threads while this one
#: waits, so that Ctrl-C (or SIGTERM, taken as it) stops the kernel within a fraction of a
#: second; a shorter one runs here (a thread costs ~0.1 ms, a tuner makes thousands of calls)
WATCH_SECONDS = 0.5


def _seconds(prep, idx) -> float:
    """A rough run time of cases ``idx`` (no early exit; core.budget's cost a step)."""
    from ..core.budget import run_seconds
    t_end = np.asarray(prep.case["t_end"], dtype=float)
    dt = np.asarray(prep.case["dt"], dtype=float)
    steps = float(np.sum(np.broadcast_to(t_end / dt, (prep.cases,))[idx]))
    return run_seconds(1, steps, 1, prep.z0.shape[1])


def _watched(tasks, stop):
    """Run ``tasks`` in threads; on an interrupt here set ``stop`` (the kernels end within
    STOP_EVERY steps), wait for them and raise it on."""
    with ThreadPoolExecutor(len(tasks)) as ex:
        futures = [ex.submit(t) for t in tasks]
        try:
            for f in futures:
                while True:
                    try:
                        f.result(timeout=0.1)
                        break
                    except TimeoutError:
                        continue
        except BaseException:
            stop[0] = 1
            raise
