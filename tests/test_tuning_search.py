"""The tuner's search, checked for what it finds rather than how (issue 16).

* optimality: tuned costs against a differential-evolution optimum (S1, S2, S3) or a
  brute-force scan of every gain through the tuned point (S4), computed here on the same
  cost function; the gains near the optimum's;
* the search's mechanics on synthetic costs with known minima: the final step (``xtol``),
  step expansion after a success, successive halving of the starts;
* warm start: a warm-started map is at least as good as a cold one where the sweep carries
  a better basin from point to point, and strictly better somewhere.

Horizons: S1 and S2 at 40 s, where the tuner and DE agree; S3 and S4 at the study's 200 s.
At 40 s the S3/S4 optimum (kW ~ 20 kN·s/rad) lies in a narrow basin the default 8-start
search misses (J 2.5-3 % above DE's; measured at 60 RPM/245 kN and 140/150, reported in
issue 16), while at 200 s it finds DE's optimum (kW ~ 55) to 5e-5.
"""
import numpy as np
import pytest
from scipy.optimize import differential_evolution

from stickslip.sweeps import tuning as T
from stickslip.control.controllers import get_strategy
from stickslip.models.parameters import Parameters
from stickslip.core.simulation import SimSettings

SHORT = SimSettings(duration=40.0)
SPEC = SimSettings()

#: tuned J may exceed the reference optimum by this fraction. Measured gaps: S1, S2 at 40 s
#: <= 4e-7; S3 at 200 s 3e-7; S4 scans 0 (the scan found nothing lower).
OPT_MARGIN = 2e-6
#: unit-cube distance of the tuned gains from DE's (measured <= 1.2e-3, kP at 140/150 RPM,
#: where J is flat along kP to 4e-7)
GAIN_TOL = 5e-3


def cost_function(strategy, rpm, wob, settings):
    return T.CostFunction(get_strategy(strategy), [rpm], [wob], params=Parameters(),
                          settings=settings, init="rest")


def de_optimum(c, popsize, maxiter):
    n = c.span.size
    res = differential_evolution(lambda U: c(np.zeros(U.shape[1], int), U.T), [(0, 1)] * n,
                                 vectorized=True, updating="deferred", seed=1,
                                 popsize=popsize, maxiter=maxiter, tol=1e-8, polish=False)
    return res.x, res.fun


@pytest.mark.parametrize("strategy, rpm, wob, settings, popsize, maxiter", [
    ("s1", 60.0, 245.0, SHORT, 10, 60), ("s1", 140.0, 150.0, SHORT, 10, 60),
    ("s2", 60.0, 245.0, SHORT, 8, 60), ("s3", 60.0, 245.0, SPEC, 8, 50)],
    ids=["s1-60", "s1-140", "s2-60", "s3-60"])
@pytest.mark.slow
def test_tuned_cost_reaches_the_differential_evolution_optimum(strategy, rpm, wob, settings,
                                                                popsize, maxiter):
    r = T.tune(strategy, rpm, wob, settings=settings)
    c = cost_function(strategy, rpm, wob, settings)
    x, j_de = de_optimum(c, popsize, maxiter)
    assert r.cost <= j_de * (1 + OPT_MARGIN), (r.cost, j_de, r.gains, c.gains(x[None])[0])
    u = c.unit([[r.gains[g] for g in c.strategy.gains]])[0]
    assert np.abs(u - x).max() <= GAIN_TOL, (r.gains, c.gains(x[None])[0])


def test_s4_tuned_point_beats_a_scan_of_every_gain():
    """Brute force along each of S4's five gains through the tuned point (65 values from
    bound to bound, the others held): nothing is lower than the tuned cost. A search that
    cannot move a gain down (or up) fails here."""
    rpm, wob = 60.0, 245.0
    r = T.tune("s4", rpm, wob, settings=SPEC)
    c = cost_function("s4", rpm, wob, SPEC)
    u = c.unit([[r.gains[g] for g in c.strategy.gains]])[0]
    U = []
    for d in range(u.size):
        for s in np.linspace(0.0, 1.0, 65):
            y = u.copy()
            y[d] = s
            U.append(y)
    j = c(np.zeros(len(U), int), np.array(U))
    assert j.min() >= r.cost * (1 - OPT_MARGIN), (np.array(U)[np.argmin(j)], j.min(), r.cost)
    assert r.gains["kW"] < 200.0  # the low-kW basin, not the upper face


# --- mechanics on synthetic costs ---------------------------------------------------------

class SyntheticCost:
    """Stands in for :class:`stickslip.sweeps.tuning.CostFunction` in ``_pattern_search``: a
    function of the unit-cube point, with every call's polls recorded."""

    def __init__(self, f, n):
        self.f, self.span = f, np.ones(n)
        self.evaluations = np.zeros(1, dtype=np.int64)
        self.calls = []

    def __call__(self, points, U, cutoff=None):
        U = np.asarray(U, float)
        self.calls.append(len(U))
        self.evaluations[0] += len(U)
        return np.array([self.f(u) for u in U])


def search(cost, X0, h0, options=None):
    opts = T._check_options(options)
    X0 = np.atleast_2d(np.asarray(X0, float))
    u, f, hist = T._pattern_search(cost, {0: (X0, np.full(len(X0), h0))}, opts)[0]
    return u, f, hist


def test_search_converges_to_within_xtol_of_an_interior_minimum():
    target = np.array([0.3137, 0.7071, 0.1234])
    cost = SyntheticCost(lambda u: float(np.sum((u - target) ** 2 * [1.0, 3.0, 0.5])), 3)
    u, f, _ = search(cost, [[0.5, 0.5, 0.5]], T.DEFAULT_OPTIONS["step"])
    # the compass search ends with a failed poll at step < xtol around u: |u - u*| < xtol
    assert np.abs(u - target).max() < T.DEFAULT_OPTIONS["xtol"]
    assert T.DEFAULT_OPTIONS["xtol"] <= 1 / 256  # ~0.2-0.4 % of each gain's range


def test_search_expands_its_step_after_a_success():
    """From 0 with the warm step 1/16 to a minimum at the far face: doubling the step after
    each success gets there in a handful of rounds (without it: 15 moves)."""
    cost = SyntheticCost(lambda u: float((u[0] - 1.0) ** 2), 1)
    u, f, hist = search(cost, [[0.0]], T.DEFAULT_OPTIONS["warm_step"])
    assert u[0] == 1.0 and f == 0.0
    moves = int(np.sum(np.diff(hist) < 0))
    assert moves <= 5, hist   # 1/16 + 1/8 + 1/4 + 1/2 (clipped at 1): 4 moves


def test_search_halves_its_starts_every_prune_every_rounds():
    """Eight starts, each at a strict local minimum of a rippled cost (no poll ever
    succeeds): every round polls 4 points per running start, and every third round the worse
    half of the running starts is dropped: 8, 8, 8, 4, 4, 4, 2, 2 starts."""
    # minima at 0.1, 0.3, ..., 0.9 along each axis; the faces 0 and 1 are maxima
    ripple = lambda u: float(np.sum(1 - np.cos(10 * np.pi * (u - 0.1))) + 0.01 * np.sum(u))  # noqa: E731
    X0 = [[0.3, 0.3], [0.3, 0.7], [0.5, 0.5], [0.5, 0.9], [0.7, 0.3], [0.7, 0.7], [0.9, 0.5],
          [0.1, 0.9]]
    cost = SyntheticCost(ripple, 2)
    u, f, hist = search(cost, X0, 0.25)
    assert T.DEFAULT_OPTIONS["prune_every"] == 3
    assert cost.calls == [8] + [4 * k for k in (8, 8, 8, 4, 4, 4, 2, 2)]
    np.testing.assert_array_equal(u, [0.3, 0.3])  # the best start (smallest tilt) is kept


# --- warm start ---------------------------------------------------------------------------

def test_warm_started_map_seeds_each_point_with_its_predecessors_optimum():
    """S2 at 40 s, one start per point, on 3 x 2 points: every point of the warm sweep is
    exactly ``tune`` from the previous point's optimum, and the warm map differs from the
    cold one (here the carried basin is 0.7 % worse at 100 and 140 RPM / 150 kN than the
    cold search's, measured: warm start is a continuation, not a guarantee)."""
    r, w = np.meshgrid([60.0, 100.0, 140.0], [150.0, 245.0])
    r, w = r.ravel(), w.ravel()
    kw = dict(settings=SHORT, starts=1, seed=0)
    cold = T.tune_grid("s2", r, w, **kw)
    warm = T.tune_grid("s2", r, w, warm_start=True, **kw)
    order = [int(p) for p in T.serpentine_order(r, w)]
    assert warm["cost"][order[0]] == cold["cost"][order[0]]  # the first starts from the guess
    for prev, p in zip(order, order[1:]):
        x0 = {g: warm["gains"][g][prev] for g in warm["gains"]}
        t = T.tune("s2", r[p], w[p], x0=x0, **kw)
        assert warm["cost"][p] == t.cost and warm["sss"][p] == t.sss
    assert np.abs(warm["cost"] / cold["cost"] - 1).max() > 1e-3


def test_warm_start_never_loses_to_its_start_and_carries_a_basin_the_cold_search_misses():
    """S3 at 40 s, one start per point, along 100-140 RPM at 150 kN. At 40 s the low-kW basin
    (kW ~ 16-22 kN·s/rad) is narrow: the cold search from the study's guess ends on the upper
    face kW = 1e3, 2.3-2.8 % worse (measured). The sweep resumes after its first point, which
    was tuned from a start in that basin (``done``, as after an interrupt); from there:

    * the warm sweep's cost at each point is <= the cost there of the gains it started from
      (the previous point's optimum): the search only accepts improvements;
    * ``tune`` started from the cold optimum never ends above the cold cost;
    * the warm sweep carries the basin on: strictly below the cold map at both points."""
    r, w = np.array([100.0, 120.0, 140.0]), np.full(3, 150.0)
    kw = dict(settings=SHORT, starts=1, seed=0)
    first = T.tune("s3", r[0], w[0], x0={"kP": 1e5, "kD": 1e3, "kW": 20.0}, **kw)
    cold = T.tune_grid("s3", r, w, **kw)
    assert first.cost < cold["cost"][0] and first.gains["kW"] < 100.0
    warm = T.tune_grid("s3", r, w, warm_start=True, done={0: first.to_dict()}, **kw)
    c = T.CostFunction(get_strategy("s3"), r, w, params=Parameters(), settings=SHORT,
                       init="rest")
    names = c.strategy.gains
    for p in (1, 2):
        start = c.unit([[warm["gains"][g][p - 1] for g in names]])
        assert warm["cost"][p] <= c([p], start)[0]
        again = T.tune("s3", r[p], w[p], x0={g: cold["gains"][g][p] for g in names}, **kw)
        assert again.cost <= cold["cost"][p]
        assert warm["cost"][p] < cold["cost"][p] * (1 - 0.01), (warm["cost"][p], cold["cost"][p])
        assert warm["gains"]["kW"][p] < 100.0
