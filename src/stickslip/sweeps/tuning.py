"""Gain tuning by optimisation (docs/model.md §8).

For an operating point ``(w_ref, W_ref)`` the free gains of a strategy minimise

* S1, S2:  ``J = RMS(w_ref - th0')`` over the whole horizon,
* S3, S4:  ``J = RMS(w_ref - th0') + (w_bit_max - w_bit_min)``, the RMS over the whole
  horizon, the bit-speed extremes over the steady-state window,

every term in rad/s, within the gain bounds of docs/model.md §7 (or the caller's ``bounds``,
:func:`stickslip.control.controllers.check_bounds`). The engine measures both terms on
the fly (``rms_top_error`` and ``bit_range`` of :func:`stickslip.core.metrics.summarize`). A run
that diverges costs :data:`PENALTY`, a finite number above any cost a finite run can have;
so does a ``stalled`` run (the bit's mean speed below the stick threshold: not drilling, yet
its J can be low, having no bit-speed range), and with ``init="steady"`` a candidate
without a proportional gain (no equilibrium). With ``wob_limit_mode="constrain"`` (the
weight-on-bit limit read as a constraint, docs/model.md §7) so does a candidate whose
weight-on-bit leaves ``(1 +- f) W_ref`` at any time of the run (engine status
``infeasible``): its run stops as soon as that is seen, which is exact, since no later
part of the run can undo it.

Robust tuning (``tune(..., samples=N, uncertainty=..., objective="mean" | "cvar:A")``) runs the
same search on a cost over sampled models, :class:`stickslip.sweeps.robust.RobustCost`
(docs/model.md §8.1).

Method: batched lockstep multi-start pattern search
---------------------------------------------------
The gains are scaled to the unit cube (linearly between the study's bounds). Each start runs a
compass search: poll ``x ± h e_i`` (clipped to the cube, so faces and corners, where the
optimum often lies, are reached exactly), move to the best poll if it lowers the cost (and
double ``h``), else halve ``h``; stop when ``h < xtol``. All starts of all points being tuned
advance in lockstep, so each round is ONE engine call holding every start's polls (the engine
runs them in parallel and ends settled or periodic runs early). Evaluations are cached, so
polls that land on visited points (after a move, or clipped onto a face) are free. A poll
matters only if it beats its start's cost ``f``, and both terms of J only grow with time, so
its run stops once the running lower bound ``sqrt(e2(t) / T) + bit range so far`` exceeds
``f`` (the engine's ``exceeded`` status; ``options={"cutoff": False}`` runs every case to
its end): no decision of the search changes, so neither does the result, and S1-S4 tune
1.2-2.1x faster. Starts: an initial guess -- the study's ``(kP, kD) = (1e4, 100)`` with the
other gains zero (for S4 ``kP1, kD1``), or a given ``x0`` such as the neighbour's optimum of
a warm-started map -- and Latin-hypercube points drawn from ``seed``. Every third round the
worse half of a point's running starts is dropped (successive halving), and starts that
have met are merged.
Deterministic: the same seed gives the same result for any worker count or executor, and
a point tuned inside :func:`tune_grid` gets exactly the result of :func:`tune`.

Why this method: ``benchmarks/bench_tuning.py`` ran seven candidates on the same cost and
starts (the study's horizon 200 s, from rest) at (60 RPM, 245 kN), (100, 245) and (140, 150):
``pattern`` (this module, 8 starts), ``pattern-4`` (4 starts), ``pattern-nocut`` (8 starts,
the cost cutoff off), ``de`` (scipy differential_evolution, vectorized=True, polish off,
popsize 10, maxiter 30), ``nelder-mead`` (scipy, bounded, from each of the 8 starts in turn,
one simulation per call), ``lbfgsb-fd`` (L-BFGS-B from each start, gradient by forward
differences evaluated with the cost in one batch of n + 1) and ``direct``
(scipy.optimize.direct, locally biased, maxfun 400, one simulation per call). Means over
the points of the gap to the best J any method found, of the simulations run, and of the
wall time (median of 3 repeats, 2 cores; simulation counts and costs are exact and
reproducible, times vary by ~10 % between runs)::

    strategy  method          gap %   sims  wall s
    s1        pattern         0.00     82    0.05
              pattern-4       0.00     72    0.04
              pattern-nocut   0.00     82    0.07
              de              0.01    469    0.28
              nelder-mead     0.00    209    0.45
              lbfgsb-fd       0.00    123    0.29
              direct          0.00    408    0.82
    s2        pattern         0.01    154    0.08
              pattern-4       3.82     98    0.06   (11 % worse at 60 RPM)
              pattern-nocut   0.01    154    0.16
              de              0.04    868    0.83
              nelder-mead     0.00    561    1.49
              lbfgsb-fd       0.00    636    1.14
              direct          0.52    412    1.20   (1.5 % worse at 60 RPM)
    s3        pattern         0.00    160    0.18
              pattern-4       0.00    133    0.15
              pattern-nocut   0.00    160    0.25
              de              0.02    709    0.96
              nelder-mead     0.00    640    2.16
              lbfgsb-fd       0.00    353    1.22
              direct          0.01    408    1.45
    s4        pattern         0.00    400    0.35
              pattern-4       0.00    309    0.28
              pattern-nocut   0.00    400    0.58
              de              0.04   1550    2.14
              nelder-mead     0.17    976    3.57   (0.4 % worse at 60 RPM)
              lbfgsb-fd       0.01   1713    4.59
              direct          0.39    406    1.47   (1.1 % worse at 140 RPM)

The lockstep pattern search won: it reached the best cost (within 0.03 %) at every point of
every strategy with the fewest simulations of the methods that did, 1.5x (S1) to 4x (S2,
S4) fewer than L-BFGS-B with finite differences, the only other method that accurate,
which runs its starts one after another; and each round is one batch that keeps both
cores busy, so it was also the fastest, 2-8x even without the cost cutoff
(``pattern-nocut``), which makes it another 1.4-2x faster with the same result. DE
converges slowly (4-6x the simulations for a slightly worse J); DIRECT and Nelder-Mead are
sequential (one simulation per call) and miss basins. The S2 point at 60 RPM, where the
stiffest gains stick-slip but kP ~ 4e4 rotates steadily, shows why several starts and a
gentle pruning matter: in a study over 8 points across the map, 4 starts, or halving the
starts every round or every second round instead of every third, lost that basin (11-12 %
worse J) while giving the same optima for S1, S3 and S4 with 10-25 % fewer simulations.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core import budget
from .. import validation as v
from ..control.controllers import WOB_LIMIT_MODES, Strategy, bounds_dict, get_strategy
from ..core.metrics import WINDOW_SCORES
from ..models.parameters import Parameters
from ..core.simulation import Cutoff, SimSettings, run_batch

#: cost of a diverged run [rad/s]. A run that has not diverged keeps every speed below the
#: engine's divergence limit (1e9 rad/s), so its RMS and bit range are below 2e9 + w_ref.
PENALTY = 1e10

#: points a cold :func:`tune_grid` searches at once (more join as they finish). Results do
#: not depend on it; it bounds the time of one engine call, hence how soon Ctrl-C is seen,
#: and sets how often finished points reach a map's checkpoint (measured, docs/choices.md)
POINTS_AT_ONCE = 8

#: more starts than this is a mistake (each costs a full local search per point)
MAX_STARTS = 1000

DEFAULT_OPTIONS = {
    "step": 0.25,        # initial poll step of a cold start (unit-cube coordinates)
    "warm_step": 0.0625,  # initial step of a warm start / user x0 (expected near an optimum)
    "xtol": 1.0 / 512,   # stop a start when its step is below this (~0.2 % of each range)
    "expand": 2.0,       # step factor after a successful poll
    "prune_every": 3,    # rounds between successive halvings of a point's starts
    "max_evals": 2000,   # simulations per point (a guard; the searches stop on xtol first)
    "cutoff": True,      # stop a poll's run once its cost provably exceeds its start's
}


@dataclass
class TuneResult:
    """The outcome of tuning one operating point (rpm [RPM], wob [kN])."""

    strategy: str
    rpm: float
    wob: float
    gains: dict
    cost: float           # J [rad/s] (PENALTY for a diverged or stalled run)
    sss: float
    status: str           # engine status of the best run: ok, settled, periodic, diverged,
    #                       stalled
    evaluations: int      # simulations run (cache hits not counted)
    stick_fraction: float = float("nan")
    period_s: float = float("nan")
    rms_top_error: float = float("nan")  # rad/s
    bit_range: float = float("nan")      # rad/s, over the steady-state window
    wob_excursion: float = float("nan")  # max |W - W_ref| / W_ref over the run
    # the scoreboard's window numbers of the best run (metrics.WINDOW_SCORES)
    peak_top_torque_knm: float = float("nan")
    rms_top_torque_knm: float = float("nan")
    mean_wob_kn: float = float("nan")
    rms_speed_error_rpm: float = float("nan")
    init: str = "rest"
    seed: int = 0
    starts: int = 0
    history: list = field(default_factory=list, repr=False)  # best cost after each round
    bounds: dict | None = None           # {gain: [lo, hi]} searched; None: the study's
    wob_limit_mode: str = "saturate"
    # robust tuning (stickslip.sweeps.robust): ``cost`` is then the objective over the samples,
    # and the run's numbers above (sss, status, ...) are the nominal model's with these gains
    objective: str = "nominal"           # nominal, mean or cvar:alpha
    samples: int = 0                     # sampled models (drawn from ``seed``)
    sampling: str = ""                   # mc, sobol or lhs
    nominal_cost: float = float("nan")   # J of these gains on the nominal model [rad/s]
    sample_costs: list = field(default_factory=list, repr=False)  # J of each sample

    def to_dict(self) -> dict:
        f = lambda x: None if not np.isfinite(x) else float(x)  # noqa: E731
        return {"strategy": self.strategy, "rpm": self.rpm, "wob_kN": self.wob,
                "gains": {k: float(x) for k, x in self.gains.items()},
                "cost": f(self.cost), "sss": f(self.sss), "status": self.status,
                "evaluations": int(self.evaluations),
                "stick_fraction": f(self.stick_fraction), "period_s": f(self.period_s),
                "rms_top_error": f(self.rms_top_error), "bit_range": f(self.bit_range),
                "wob_excursion": f(self.wob_excursion),
                **{k: f(getattr(self, k)) for k in WINDOW_SCORES},
                "init": self.init, "seed": self.seed, "starts": self.starts,
                "bounds": self.bounds, "wob_limit_mode": self.wob_limit_mode,
                **(self._robust_dict() if self.objective != "nominal" else {})}

    def _robust_dict(self) -> dict:
        f = lambda x: None if not np.isfinite(x) else float(x)  # noqa: E731
        return {"objective": self.objective, "samples": self.samples,
                "sampling": self.sampling, "nominal_cost": f(self.nominal_cost),
                "sample_costs": [f(x) for x in self.sample_costs]}


# --- the cost --------------------------------------------------------------------------------

_RECORD = ("cost", "sss", "stick_fraction", "period_s", "rms_top_error", "bit_range",
           "wob_excursion", *WINDOW_SCORES)


class CostFunction:
    """The tuning cost of one strategy at a set of operating points, evaluated in batches.

    ``cost(points, U, cutoff)`` takes point indices (m,) and unit-cube gains U (m, n) and runs
    all uncached cases in one engine call. Every evaluation is cached with its metrics.
    The unit cube spans ``bounds`` (validated, :func:`stickslip.control.controllers.check_bounds`;
    default the study's); ``wob_limit_mode`` is how the weight-on-bit limit is read.
    """

    def __init__(self, strategy: Strategy, rpm, wob, *, params: Parameters, settings: SimSettings,
                 init: str, workers=None, executor=None, bounds=None,
                 wob_limit_mode: str = "saturate"):
        self.strategy = strategy
        self.rpm = np.atleast_1d(np.asarray(rpm, float))
        self.wob = np.atleast_1d(np.asarray(wob, float))
        self.params, self.settings, self.init = params, settings, init
        self.workers, self.executor = workers, executor
        b = np.array(strategy.bounds(bounds), dtype=float)
        self.lo, self.span = b[:, 0], b[:, 1] - b[:, 0]
        self.wob_limit_mode = v.choice("wob_limit_mode", wob_limit_mode, WOB_LIMIT_MODES)
        self.with_bit = strategy.cost_has_bit_range
        self.bounds = bounds
        self.cache: dict = {}
        self.evaluations = np.zeros(self.rpm.size, dtype=np.int64)
        self.calls = 0

    def gains(self, U) -> np.ndarray:
        """Physical gains (m, n) of unit-cube points; exactly the bounds at 0 and 1."""
        U = np.clip(np.asarray(U, float), 0.0, 1.0)
        return np.where(U >= 1.0, self.lo + self.span, self.lo + U * self.span)

    def unit(self, gains) -> np.ndarray:
        # a gain whose bounds meet (lo == hi) is fixed: every unit coordinate maps to it
        span = np.where(self.span > 0, self.span, 1.0)
        return np.clip((np.asarray(gains, float) - self.lo) / span, 0.0, 1.0)

    def __call__(self, points, U, cutoff=None) -> np.ndarray:
        """Costs of the cases; with ``cutoff`` (m,), case i only needs its cost when that is
        below ``cutoff[i]``: its run may stop as soon as the cost provably exceeds the cutoff,
        and then a lower bound above the cutoff is returned instead (never accepted by a
        search comparing against the same cutoff). Exact costs are cached as such, bounds
        as bounds, which answer later requests whose cutoff they exceed."""
        points = np.asarray(points, dtype=np.int64)
        U = np.clip(np.asarray(U, float), 0.0, 1.0)
        cut = (np.full(len(points), np.inf) if cutoff is None
               else np.asarray(cutoff, float).reshape(len(points)))
        keys = [(int(p), u.tobytes()) for p, u in zip(points, U)]
        todo: dict = {}  # key -> (first index, the largest cutoff asked for)
        for i, k in enumerate(keys):
            c = self.cache.get(k)
            if c is not None and (c["exact"] or c["cost"] > cut[i]):
                continue
            j, cmax = todo.get(k, (i, -np.inf))
            todo[k] = (j, max(cmax, cut[i]))
        if todo:
            first = [j for j, _ in todo.values()]
            self._run(points[first], U[first], list(todo), np.array([c for _, c in todo.values()]))
        return np.array([self.cache[k]["cost"] for k in keys])

    def record(self, point, u) -> dict:
        return self.cache[(int(point), np.clip(np.asarray(u, float), 0.0, 1.0).tobytes())]

    def case_costs(self, cutoff, out, st, s) -> np.ndarray:
        """J of each run of a batch (its cutoffs, named outputs ``out``, status names
        ``st``, metrics ``s``): PENALTY for a failed run, and for a run stopped by its cutoff
        (``exceeded``) the lower bound it stopped on."""
        j = s["rms_top_error"] + (s["bit_range"] if self.with_bit else 0.0)
        # a stalled bit (it hardly turns) is a failure like a diverged run, though its
        # J can be low (no bit-speed range): it costs the penalty, never an optimum.
        # With a cutoff it may stop 'exceeded' first; both are above any finite cutoff,
        # so the search decides the same either way
        j = np.where(np.isfinite(j) & (st != "stalled"), j, PENALTY)
        stopped = st == "exceeded"
        if stopped.any():
            # the bound the engine stopped on, computed the same way; at least above the
            # cutoff whatever the rounding, and the other metrics are of a partial run
            rng = np.where(out["wmax"] >= out["wmin"], out["wmax"] - out["wmin"], 0.0)
            lb = s["rms_top_error"] + (rng if self.with_bit else 0.0)
            lb = np.maximum(lb, np.nextafter(np.broadcast_to(cutoff, j.shape), np.inf))
            j = np.where(stopped, lb, j)
        return j

    def _run(self, points, U, keys, cutoff):
        G = self.gains(U)
        laws = self.strategy.law_batch(G, wob_limit_mode=self.wob_limit_mode)
        m = len(keys)
        rec = {k: np.full(m, np.nan) for k in _RECORD}
        rec["cost"][:] = PENALTY
        status = np.array(["no_equilibrium"] * m, dtype=object)
        ok = np.ones(m, dtype=bool)
        if self.init == "steady":
            ok = laws.proportional > 0  # no steady state to start from: infeasible
        idx = np.nonzero(ok)[0]
        extra = {}
        if idx.size:
            sub = laws if idx.size == m else laws.subset(idx)
            j, metrics, more = self._evaluate(points[idx], sub, cutoff[idx])
            for k in _RECORD[1:]:
                rec[k][idx] = metrics[k]
            rec["cost"][idx] = j
            status[idx] = metrics["status"]
            for k, x in more.items():  # per-case extras (the robust cost's per-sample J)
                extra[k] = np.full((m,) + x.shape[1:], np.nan)
                extra[k][idx] = x
            self.calls += 1
        np.add.at(self.evaluations, points, 1)
        for i, k in enumerate(keys):
            r = {name: float(rec[name][i]) for name in _RECORD}
            r["status"] = str(status[i])
            r["exact"] = r["status"] != "exceeded"
            r.update({name: x[i] for name, x in extra.items()})
            self.cache[k] = r

    def _evaluate(self, points, laws, cutoff):
        """Run the cases (point indices, their laws, cutoffs): ``(J, metrics, extras)``,
        the metrics of :data:`_RECORD` (NaN for runs stopped by the cutoff) and ``status``."""
        b = run_batch(self.rpm[points], self.wob[points], controls=laws,
                      params=self.params, init=self.init, settings=self.settings,
                      cutoff=Cutoff(cutoff, self.bit_weight),
                      workers=self.workers, executor=self.executor)
        j = self.case_costs(cutoff, b.out, b.status, b.metrics)
        stopped = b.status == "exceeded"
        metrics = {k: np.where(stopped, np.nan, b.metrics[k]) for k in _RECORD[1:]}
        metrics["status"] = b.metrics["status"]
        return j, metrics, {}

    @property
    def bit_weight(self) -> float:
        return 1.0 if self.with_bit else 0.0


# --- starts --------------------------------------------------------------------------------

def initial_guess(strategy: Strategy) -> dict:
    """The strategy's declared guess (``Param.initial``): the
    study's (kP, kD) = (1e4, 100), S4's torque gains kP1, kD1 the same, every other gain 0."""
    return strategy.initial_guess()


def seeded_starts(n_dim: int, count: int, seed: int) -> np.ndarray:
    """``count`` Latin-hypercube points of the unit cube, reproducible from ``seed``."""
    if count <= 0:
        return np.zeros((0, n_dim))
    from scipy.stats import qmc
    return qmc.LatinHypercube(d=n_dim, seed=np.random.default_rng(seed)).random(count)


def start_points(cost: CostFunction, starts: int, seed: int, x0=None):
    """``starts`` unit-cube starting points (K, n) and which of them is warm (K,): the
    initial guess first (``x0`` {gain: value} if given, e.g. a neighbour's optimum, else the
    study's guess), then ``starts - 1`` seeded points."""
    s = cost.strategy
    guess = initial_guess(s) if x0 is None else x0
    X = np.vstack([cost.unit([[guess[g] for g in s.gains]]),
                   seeded_starts(len(s.gains), starts - 1, seed)])
    warm = np.zeros(len(X), dtype=bool)
    warm[0] = x0 is not None
    return X, warm


# --- the search ----------------------------------------------------------------------------

def _check_options(options) -> dict:
    opts = dict(DEFAULT_OPTIONS)
    if options is None:
        return opts
    if not isinstance(options, dict):
        raise v.InputError(f"options must be a mapping, got {type(options).__name__}")
    unknown = set(options) - set(DEFAULT_OPTIONS)
    if unknown:
        raise v.InputError(f"unknown tuning option {sorted(unknown, key=str)[0]!r}; allowed: "
                           f"{', '.join(DEFAULT_OPTIONS)}")
    for k, x in options.items():
        if k == "cutoff":
            if not isinstance(x, (bool, np.bool_)):
                raise v.InputError(f"cutoff must be True or False, got {x!r}")
            opts[k] = bool(x)
        elif k in ("prune_every", "max_evals"):
            opts[k] = v.integer(k, x, minimum=1)
        elif k == "expand":
            opts[k] = v.in_range(k, x, 1.0, 4.0)
        else:
            opts[k] = v.in_range(k, x, 1e-9, 1.0)
    return opts


class _Search:
    """One compass search (a start) of one point."""

    __slots__ = ("point", "x", "f", "h", "active")

    def __init__(self, point, x, f, h):
        self.point, self.x, self.f, self.h, self.active = point, x, f, h, True


def _pattern_search(cost: CostFunction, groups, opts, on_done=None, window=None):
    """Lockstep compass searches. ``groups``: {point: (X0 (K, n), h0 (K,))}.

    At most ``window`` points (default all) are searched at once, in the order of
    ``groups``: as one finishes, the next joins, its starts evaluated in the same engine call
    as the others' polls. Each point's search depends only on its own evaluations (its own
    cache entries, round count and evaluation budget), so its result does not depend on
    ``window`` nor on which points share its engine calls; a small window bounds the time of
    one call (an interrupt is seen between calls) and lets points finish, and be
    checkpointed, one after another. Returns {point: (best u, best cost, history)}; calls
    ``on_done(point, best)`` as each point's searches have all stopped.
    """
    n = cost.span.size
    queue = list(groups)
    window = len(queue) if window is None else max(1, int(window))
    searches: dict[int, list[_Search]] = {}
    rounds: dict[int, int] = {}
    history: dict[int, list] = {}
    out = {}

    def finish(p):
        ss = searches.pop(p)
        for s in ss:
            s.active = False
        s = min(ss, key=lambda s: s.f)  # first of equals: deterministic
        out[p] = (s.x, s.f, history[p])
        if on_done is not None:
            on_done(p, out[p])

    while queue or searches:
        joining = queue[:max(0, window - len(searches))]
        del queue[:len(joining)]
        polls_p, polls_u, owners = [], [], []
        for p, ss in searches.items():
            for s in ss:
                if not s.active:
                    continue
                for d in range(n):
                    for sign in (1.0, -1.0):
                        y = s.x.copy()
                        y[d] = min(max(y[d] + sign * s.h, 0.0), 1.0)
                        if y[d] != s.x[d]:
                            polls_p.append(p)
                            polls_u.append(y)
                            owners.append(s)
        # a poll matters only if it beats its start's cost: runs may stop once they cannot;
        # the starts of joining points are evaluated in full
        cut = [o.f for o in owners] if opts["cutoff"] else [np.inf] * len(owners)
        for p in joining:
            X = groups[p][0]
            polls_p.extend([p] * len(X))
            polls_u.extend(X)
            cut.extend([np.inf] * len(X))
        fy = (cost(np.array(polls_p), np.array(polls_u), np.array(cut)) if polls_u
              else np.zeros(0))
        best: dict[int, tuple] = {}
        for s, y, f in zip(owners, polls_u, fy):
            b = best.get(id(s))
            if b is None or f < b[1]:
                best[id(s)] = (y, f)
        for p in list(searches):
            ss = searches[p]
            rounds[p] += 1
            for s in ss:
                if not s.active:
                    continue
                b = best.get(id(s))
                if b is not None and b[1] < s.f:
                    s.x, s.f = b[0], b[1]
                    s.h = min(s.h * opts["expand"], 0.5)
                else:
                    s.h *= 0.5
                if s.h < opts["xtol"]:
                    s.active = False
            _merge(ss)
            if rounds[p] % opts["prune_every"] == 0:
                _halve(ss)
            history[p].append(float(min(s.f for s in ss)))
            if not any(s.active for s in ss) or cost.evaluations[p] >= opts["max_evals"]:
                finish(p)
        f0 = fy[len(owners):]
        i = 0
        for p in joining:
            X, h0 = groups[p]
            searches[p] = [_Search(p, X[k].copy(), f0[i + k], h0[k]) for k in range(len(X))]
            i += len(X)
            rounds[p] = 0
            history[p] = [float(min(s.f for s in searches[p]))]
    return out


def _merge(ss):
    """Stop a start that has met a better (or earlier equal) one within its poll step."""
    act = [s for s in ss if s.active]
    for i, a in enumerate(act):
        for b in act[:i]:
            if b.active and np.max(np.abs(a.x - b.x)) <= max(a.h, b.h) and a.f >= b.f:
                a.active = False
                break


def _halve(ss):
    """Successive halving: keep the better half (rounded up) of a point's running starts.
    Stopped starts keep their results; only running ones are pruned."""
    act = sorted((s for s in ss if s.active), key=lambda s: s.f)
    for s in act[(len(act) + 1) // 2:]:
        s.active = False


# --- public API ----------------------------------------------------------------------------

def _common(strategy, params, settings, init, starts, seed, workers):
    s = get_strategy(strategy) if not isinstance(strategy, Strategy) else strategy
    if not s.params:  # softtorque, ztorque: set by their tuning rules (docs/choices.md)
        raise v.InputError(f"strategy {s.name} is set by its tuning rule (no free gains to "
                           "tune); simulate or map it, its numbers overridable with --gains")
    if not s.tuned:  # pi: by its rule; its gains are searched as pi-tuned
        raise v.InputError(f"strategy {s.name} runs by its rule; tune {s.name}-tuned to "
                           f"search its gains ({', '.join(s.gains)})")
    params = Parameters() if params is None else params
    settings = SimSettings() if settings is None else settings
    if not isinstance(params, Parameters):
        raise v.InputError(f"params must be a Parameters, got {type(params).__name__}")
    if not isinstance(settings, SimSettings):
        raise v.InputError(f"settings must be a SimSettings, got {type(settings).__name__}")
    v.choice("init", init, ("rest", "steady"))
    starts = v.integer("starts", starts, minimum=1)
    if starts > MAX_STARTS:
        raise v.InputError(f"starts must be an integer in [1, {MAX_STARTS}], got {starts}")
    seed = v.integer("seed", seed, minimum=0)
    import numba
    workers = v.workers(workers, numba.config.NUMBA_NUM_THREADS)
    return s, params, settings, starts, seed, workers


def _result(cost: CostFunction, point, u, f, hist, *, init, seed, starts) -> TuneResult:
    r = cost.record(point, u)
    g = cost.gains(u[None])[0]
    return TuneResult(strategy=cost.strategy.name, rpm=float(cost.rpm[point]),
                      wob=float(cost.wob[point]),
                      gains={k: float(x) for k, x in zip(cost.strategy.gains, g)},
                      cost=float(f), sss=r["sss"], status=r["status"],
                      evaluations=int(cost.evaluations[point]),
                      stick_fraction=r["stick_fraction"], period_s=r["period_s"],
                      rms_top_error=r["rms_top_error"], bit_range=r["bit_range"],
                      wob_excursion=r["wob_excursion"],
                      **{k: r[k] for k in WINDOW_SCORES}, init=init, seed=seed, starts=starts,
                      history=list(hist), bounds=bounds_dict(cost.strategy, cost.bounds),
                      wob_limit_mode=cost.wob_limit_mode)


def _groups_for(cost, points, starts, seed, opts, x0s):
    groups = {}
    for p in points:
        X, warm = start_points(cost, starts, seed, x0s.get(p))
        groups[p] = (X, np.where(warm, opts["warm_step"], opts["step"]))
    return groups


def tune(strategy, rpm, wob, *, params: Parameters | None = None,
         settings: SimSettings | None = None, init: str = "rest", starts: int = 8,
         seed: int = 0, options: dict | None = None, x0: dict | None = None, workers=None,
         executor=None, bounds: dict | None = None,
         wob_limit_mode: str = "saturate", samples: int | None = None,
         uncertainty=None, objective: str | None = None,
         sampling: str | None = None) -> TuneResult:
    """Tune ``strategy`` (s1..s4) at ``rpm`` [RPM], ``wob`` [kN]; see the module docstring.

    ``starts``: starting points in all, the initial guess and ``starts - 1`` seeded others;
    ``x0``: the initial guess {gain: value} (default: the study's, :func:`initial_guess`;
    clipped into ``bounds``); ``options``: see ``DEFAULT_OPTIONS``;
    ``bounds``: ``{gain: (lo, hi)}`` replacing the study's bounds of those gains (units as
    the gains'; :func:`stickslip.control.controllers.check_bounds`); ``wob_limit_mode``:
    ``"saturate"`` (default) or ``"constrain"`` (docs/model.md §7).

    Robust tuning (:mod:`stickslip.sweeps.robust`, docs/model.md §8.1): ``samples`` models drawn
    from ``uncertainty`` (an :class:`stickslip.models.uncertainty.Uncertainty`, e.g.
    ``uncertainty.from_toml(config)``) around ``params`` by ``sampling`` (mc, the default,
    sobol or lhs) from the same ``seed`` as the starts; ``objective`` ``"mean"`` (default)
    or ``"cvar:A"`` over them. The result's ``cost`` is then the objective, ``sample_costs``
    the per-sample J, ``nominal_cost`` and the run numbers (sss, status, ...) those of the
    gains on the nominal model, ``evaluations`` every simulation run (candidates x samples,
    plus the nominal run); ``options["max_evals"]`` counts candidates.
    """
    from . import robust
    s, params, settings, starts, seed, workers = _common(strategy, params, settings, init,
                                                         starts, seed, workers)
    rpm = v.positive("rpm", rpm, unit="RPM")
    wob = v.positive("wob", wob, unit="kN", allow_zero=True)
    samples, obj, sampling = robust.check_request(samples, uncertainty, objective, sampling)
    opts = _check_options(options)
    x0 = s.check_gains(x0, bounds) if x0 is not None else None
    kw = dict(params=params, settings=settings, init=init, workers=workers,
              executor=executor, bounds=bounds, wob_limit_mode=wob_limit_mode)
    if samples is None:
        cost = CostFunction(s, [rpm], [wob], **kw)
    else:
        # before drawing: a round holds up to starts x 2 x n_gains candidates on every
        # sample (rows of a batch), and the cache keeps two numbers per sample and candidate
        per_sample = (starts * 2 * len(s.gains) * budget.BYTES_PER_POINT["batch"]
                      + opts["max_evals"] * 16)
        budget.check_memory("samples", f"robust tuning of {s.name}", samples, per_sample)
        models = robust.draw_models(params, uncertainty, samples, seed, sampling)
        cost = robust.RobustCost(s, [rpm], [wob], models=models, objective=obj, **kw)
    groups = _groups_for(cost, [0], starts, seed, opts, {0: x0} if x0 else {})
    u, f, hist = _pattern_search(cost, groups, opts)[0]
    r = _result(cost, 0, u, f, hist, init=init, seed=seed, starts=starts)
    if samples is None:
        return r
    # the nominal model's run of the robust gains: its cost and numbers
    nominal = CostFunction(s, [rpm], [wob], **kw)
    r_nom = _result(nominal, 0, u, nominal([0], u[None])[0], hist, init=init, seed=seed,
                    starts=starts)
    rec = cost.record(0, u)
    r_nom.cost, r_nom.nominal_cost = r.cost, r_nom.cost
    r_nom.evaluations = int(cost.evaluations[0]) * samples + 1
    r_nom.objective, r_nom.samples, r_nom.sampling = str(obj), samples, sampling
    r_nom.sample_costs = [float(x) for x in rec.get("sample_costs", np.full(samples, PENALTY))]
    return r_nom


def serpentine_order(rpm, wob) -> np.ndarray:
    """Visiting order of points on a (wob, rpm) grid: rows of increasing weight-on-bit,
    speed increasing along even rows and decreasing along odd ones, so each point follows a
    grid neighbour. Points need not fill the grid."""
    rpm, wob = np.asarray(rpm, float), np.asarray(wob, float)
    rows = np.searchsorted(np.unique(wob), wob)
    cols = np.searchsorted(np.unique(rpm), rpm)
    cols = np.where(rows % 2 == 0, cols, -cols)
    return np.lexsort((np.arange(rpm.size), cols, rows))


def tune_grid(strategy, rpm_points, wob_points, *, params: Parameters | None = None,
              settings: SimSettings | None = None, init: str = "rest",
              options: dict | None = None, warm_start: bool = False, starts: int = 8,
              seed: int = 0, workers=None, executor=None, on_point=None,
              done: dict | None = None, bounds: dict | None = None,
              wob_limit_mode: str = "saturate") -> dict:
    """Tune every point (flat arrays rpm [RPM], wob [kN], one entry per point).

    Returns {"gains": {name: array}, "cost", "sss", "status", "stick_fraction", "period_s",
    "evaluations"} in the given order. ``warm_start=False``: each point is tuned exactly as
    :func:`tune` would, all points' searches sharing engine calls. ``warm_start=True``: the
    points are swept in :func:`serpentine_order`, each point's initial guess being the
    previous point's optimum (docs/model.md §8; the first point uses the study's guess), the other
    ``starts - 1`` starts seeded as usual. ``on_point(index, record)`` is called as each point
    finishes, with ``record`` = :meth:`TuneResult.to_dict` (for checkpointing).
    ``done`` = {index: record} (records as given to ``on_point``; None for a non-finite
    number) are points already tuned, e.g. restored from a checkpoint: they are not tuned
    again nor reported, their records are returned as given, and in a warm-start sweep
    their gains seed the next point exactly as in an uninterrupted sweep. ``bounds`` and
    ``wob_limit_mode`` as in :func:`tune`.
    """
    s, params, settings, starts, seed, workers = _common(strategy, params, settings, init,
                                                         starts, seed, workers)
    if not isinstance(warm_start, (bool, np.bool_)):
        raise v.InputError(f"warm_start must be True or False, got {warm_start!r}")
    r = np.atleast_1d(np.asarray(rpm_points, dtype=float)).ravel()
    w = np.atleast_1d(np.asarray(wob_points, dtype=float)).ravel()
    if r.size != w.size:
        raise v.InputError(f"rpm and wob points must have one entry per point, got {r.size} "
                           f"and {w.size}")
    opts = _check_options(options)
    # before anything per point: the cost cache keeps every simulation of every point until
    # the sweep ends, up to max_evals of them
    budget.check_memory("rpm, wob", f"tuning {s.name}", r.size,
                        opts["max_evals"] * budget.BYTES_PER_EVALUATION,
                        work=lambda: f"up to {r.size * opts['max_evals']:.3g} simulations")
    for x in r:
        v.positive("rpm", x, unit="RPM")
    for x in w:
        v.positive("wob", x, unit="kN", allow_zero=True)
    cost = CostFunction(s, r, w, params=params, settings=settings, init=init,
                        workers=workers, executor=executor, bounds=bounds,
                        wob_limit_mode=wob_limit_mode)
    results: list[TuneResult | None] = [None] * r.size
    kw = dict(init=init, seed=seed, starts=starts)
    for p, rec in _check_done(done, s, r, w, bounds).items():
        results[p] = _from_record(s, r[p], w[p], rec, **kw)
        results[p].bounds = bounds_dict(s, bounds)
        results[p].wob_limit_mode = cost.wob_limit_mode

    def report(p, found):
        u, f, hist = found
        results[p] = _result(cost, p, u, f, hist, **kw)
        if on_point is not None:
            on_point(int(p), results[p].to_dict())

    if warm_start:
        prev = None
        for p in serpentine_order(r, w):
            p = int(p)
            if results[p] is not None:  # done before
                prev = results[p]
                continue
            x0 = None if prev is None else prev.gains
            groups = _groups_for(cost, [p], starts, seed, opts, {p: x0} if x0 else {})
            report(p, _pattern_search(cost, groups, opts)[p])
            prev = results[p]
    else:
        todo = [p for p in range(r.size) if results[p] is None]
        if todo:
            groups = _groups_for(cost, todo, starts, seed, opts, {})
            _pattern_search(cost, groups, opts, on_done=report, window=POINTS_AT_ONCE)
    return _grid_arrays(s, results)


def _check_done(done, s: Strategy, r, w, bounds=None) -> dict:
    if done is None:
        return {}
    if not isinstance(done, dict):
        raise v.InputError(f"done must be a mapping index -> record, got {type(done).__name__}")
    out = {}
    for k, rec in done.items():
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k < r.size:
            raise v.InputError(f"done: index {k!r} is not a point index in [0, {r.size})")
        if not isinstance(rec, dict) or "gains" not in rec or "cost" not in rec:
            raise v.InputError(f"done[{k}] must be a record with 'gains' and 'cost'")
        s.check_gains(rec["gains"], bounds)
        out[int(k)] = rec
    return out


def _from_record(s: Strategy, rpm, wob, rec, *, init, seed, starts) -> TuneResult:
    num = lambda x: float("nan") if x is None else float(x)  # noqa: E731
    return TuneResult(strategy=s.name, rpm=float(rpm), wob=float(wob),
                      gains={g: float(rec["gains"][g]) for g in s.gains},
                      cost=num(rec.get("cost")), sss=num(rec.get("sss")),
                      status=str(rec.get("status", "")),
                      evaluations=int(rec.get("evaluations") or 0),
                      stick_fraction=num(rec.get("stick_fraction")),
                      period_s=num(rec.get("period_s")),
                      rms_top_error=num(rec.get("rms_top_error")),
                      bit_range=num(rec.get("bit_range")),
                      wob_excursion=num(rec.get("wob_excursion")),
                      **{k: num(rec.get(k)) for k in WINDOW_SCORES}, init=init, seed=seed,
                      starts=starts)


def _grid_arrays(s: Strategy, results) -> dict:
    out = {"gains": {g: np.array([r.gains[g] for r in results]) for g in s.gains}}
    for k in ("cost", "sss", "stick_fraction", "period_s"):
        out[k] = np.array([getattr(r, k) for r in results], dtype=float)
    out["status"] = np.array([r.status for r in results])
    out["evaluations"] = np.array([r.evaluations for r in results], dtype=np.int64)
    return out
