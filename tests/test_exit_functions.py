"""The small exit criteria and output functionals the kernel is built from
(stickslip.engine.kernel), each on hand-computed cases: a change to one of them changes every
run, so each is pinned here, compiled as the kernel runs them."""
import math

import pytest

from numba import njit

from stickslip.engine import kernel as K

_WRAPPERS = {}


def call(name, *args):
    """``K.<name>(*args)`` compiled (the kernel's functions have no Python wrapper: a
    compiled caller of their arity)."""
    key = (name, len(args))
    if key not in _WRAPPERS:
        params = ", ".join(f"a{i}" for i in range(len(args)))
        scope = {"f": getattr(K, name)}
        exec(f"def w({params}):\n    return f({params})\n", scope)
        _WRAPPERS[key] = njit(scope["w"])
    return _WRAPPERS[key](*args)


def test_in_window_counts_a_step_ending_on_the_window_start():
    assert call("in_window", 100.0, 100.0, 0.01)
    assert call("in_window", 100.0 - 1e-12, 100.0, 0.01)       # round-off below the start
    assert not call("in_window", 99.99, 100.0, 0.01)


def test_mean_period_needs_two_crossings():
    assert math.isnan(call("mean_period", 3.0, 3.0, 1))
    assert call("mean_period", 3.0, 27.0, 4) == 8.0               # 3 intervals over 24 s


@pytest.mark.parametrize("diff,period,prev,expected", [
    (1e-6, 8.0, 8.0, 3),           # same state, same period: one more agreeing return
    (2e-5, 8.0, 8.0, 0),           # state off by more than cycle_tol of the range
    (1e-6, 8.0, 8.001, 0),         # period off by 1.25e-4 relative
    (1e-6, 8.0, -1.0, 0),          # no previous period yet
])
def test_cycles_agree(diff, period, prev, expected):
    assert call("cycles_agree", 2, diff, period, prev, 1e-5) == expected


def test_whole_periods_never_pass_the_limit():
    assert call("whole_periods", 200.0, 101.0, 8.0) == 12          # 99 s hold 12 periods of 8 s
    assert call("whole_periods", 200.0, 195.0, 8.0) == 0


def test_skip_periods_inside_the_window_adds_each_skipped_cycle():
    # a cycle of 8 s with 4 (rad/s)² s of e2 and 2 s stuck; 12 whole periods to the end
    e2, window, stick, t_last, n_cross, t_new, jump = call("skip_periods", 
        120.0, 100.0, 200.0, 101.0, 8.0, 4.0, 2.0, 8.0, 10.0, 1.0, 0.5, 120.0, 3)
    assert jump == 96.0 and t_new == 197.0
    assert e2 == 10.0 + 48.0 and window == 97.0 and stick == 0.5 + 24.0
    assert t_last == 216.0 and n_cross == 15               # the skipped crossings counted


def test_skip_periods_before_the_window_stops_at_its_start_and_adds_only_the_cost():
    e2, window, stick, t_last, n_cross, t_new, jump = call("skip_periods", 
        40.0, 100.0, 200.0, 41.0, 8.0, 4.0, 2.0, 8.0, 10.0, 0.0, 0.0, 0.0, 0)
    assert jump == 56.0 and t_new == 97.0                  # 7 periods, still before 100 s
    assert e2 == 10.0 + 28.0 and (window, stick, t_last, n_cross) == (0.0, 0.0, 0.0, 0)


def test_skip_periods_when_no_whole_period_fits():
    out = call("skip_periods", 190.0, 100.0, 200.0, 195.0, 8.0, 4.0, 2.0, 8.0, 10.0, 1.0, 0.5,
                          190.0, 3)
    assert out == (10.0, 1.0, 0.5, 190.0, 3, 195.0, 0.0)


def test_settled_extremes_widen_only_an_empty_or_future_window():
    assert call("settled_extremes", 50.0, 100.0, math.inf, -math.inf, 10.0, 1e-6) == \
        (10.0 - 1e-5, 10.0 + 1e-5)
    assert call("settled_extremes", 150.0, 100.0, 9.0, 11.0, 10.0, 1e-6) == (9.0, 11.0)


def test_exceeds_cutoff_is_the_running_lower_bound():
    # sqrt(400 / 100) = 2, plus the bit range 1 weighted by 1: bound 3
    assert call("exceeds_cutoff", 400.0, 100.0, 9.5, 10.5, 1.0, 2.9)
    assert not call("exceeds_cutoff", 400.0, 100.0, 9.5, 10.5, 1.0, 3.1)
    assert not call("exceeds_cutoff", 400.0, 100.0, 9.5, 10.5, 0.0, 2.1)   # S1/S2: no bit term
    assert not call("exceeds_cutoff", 0.0, 100.0, math.inf, -math.inf, 1.0, 0.0)  # nothing yet


def test_skip_window_sums_add_one_cycles_integrals_per_skipped_period():
    # 12 periods of 8 s skipped inside the window: 12 x each cycle's integral
    assert call("skip_window_sums", True, 96.0, 8.0, 4.0, 800.0, 2e6, 1.0, 10.0, 3e5) == \
        (1.0 + 48.0, 10.0 + 9600.0, 3e5 + 2.4e7)
    # before the window (the clock stops at its start) or no skip: nothing added
    assert call("skip_window_sums", False, 56.0, 8.0, 4.0, 800.0, 2e6, 0.0, 0.0, 0.0) == (0, 0, 0)
    assert call("skip_window_sums", True, 0.0, 8.0, 4.0, 800.0, 2e6, 1.0, 2.0, 3.0) == (1, 2, 3)


def _cubic(c, t):
    return c[0] + c[1] * t + c[2] * t * t + c[3] * t ** 3


def _dcubic(c, t):
    return c[1] + 2 * c[2] * t + 3 * c[3] * t * t


@pytest.mark.parametrize("c", [
    (1.0, 4.0, -30.0, 20.0),     # a maximum and a minimum inside the step
    (0.0, 2.0, -1.0, 0.0),       # a parabola: one maximum inside (the derivative linear)
    (1.0, 1.0, 0.5, 0.1),        # monotone: the ends
    (2.0, -8.0, 5.0, 0.0),       # a minimum inside
])
def test_hermite_extremes_of_a_cubic_are_its_own(c):
    """A cubic is its own Hermite interpolant: the extremes over the step are the cubic's
    (dense sampling, to its resolution)."""
    import numpy as np
    h = 0.8
    got = call("hermite_extremes", _cubic(c, 0.0), _dcubic(c, 0.0), _cubic(c, h),
               _dcubic(c, h), h)
    v = _cubic(c, np.linspace(0.0, h, 200001))
    assert got[0] == pytest.approx(v.min(), abs=1e-10)
    assert got[1] == pytest.approx(v.max(), abs=1e-10)


def test_step_range_of_a_fixed_step_is_its_end_point():
    assert call("step_range", False, 0.0, 50.0, 2.0, -5.0, 0.1, 0.3) == (2.0, 2.0, 0.0)
    assert call("step_range", False, 3.0, 0.0, 0.2, 0.0, 0.1, 0.3) == (0.2, 0.2, 0.1)


def test_step_range_of_an_adaptive_step_times_the_stick_band_crossing():
    """A bit leaving the stick band (|w| < 0.3) inside the step: stuck until the cubic's
    own crossing (brentq), and its overshoot inside the step is its maximum."""
    from scipy.optimize import brentq
    c, h, thr = (0.1, 2.0, 20.0, -40.0), 0.4, 0.3
    y0, f0, y1, f1 = _cubic(c, 0.0), _dcubic(c, 0.0), _cubic(c, h), _dcubic(c, h)
    lo, hi, stuck = call("step_range", True, y0, f0, y1, f1, h, thr)
    assert stuck == pytest.approx(brentq(lambda t: _cubic(c, t) - thr, 0.0, h), abs=1e-12)
    ts = [h * k / 100000 for k in range(100001)]
    assert hi == pytest.approx(max(_cubic(c, t) for t in ts), abs=1e-9) and hi > max(y0, y1)
    # entering the band (time reversed): stuck from the crossing to the step's end
    lo2, hi2, stuck2 = call("step_range", True, y1, -f1, y0, -f0, h, thr)
    assert stuck2 == pytest.approx(stuck, abs=1e-12)
    assert (lo2, hi2) == pytest.approx((lo, hi), abs=1e-14)
