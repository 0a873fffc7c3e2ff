"""The implicit stepper's error-controlled steps (docs/model.md §13.7): a step count set by
the loop's dynamics, not by the chain's length; its ladder of step lengths; the longest
step with and without ``resolve_waves``; a recorded run's samples on its grid; the
accuracy against scipy Radau on the same chain at stick-slip."""
import dataclasses
import math

import numpy as np
import pytest
from numba import njit

import reference_chain as rc
from stickslip.core.simulation import SimSettings, prepare, simulate, simulate_batch
from stickslip.engine.steppers import rodas3

from long_string import string  # the benchmark's 3,337 m string


@pytest.fixture(scope="module")
def radau_60s(tmp_path_factory):
    """Radau at rtol 1e-9 on the 100-element string, imposed 60 RPM, 245 kN, 60 s from
    rest (one solve for the tests below; ``over(T)`` its first T seconds)."""
    p = string(100, tmp_path_factory.mktemp("radau"))
    sol = rc.solve(rc.model_from(p), 60.0, 245.0, duration=60.0, method="Radau", rtol=1e-9,
                   atol=1e-12)
    return p, lambda duration: dataclasses.replace(sol, duration=duration)


@njit
def _level(h, cap):
    return rodas3.level(h, cap)


@pytest.mark.parametrize("h", [0.02, 0.019, 0.0101, 0.01, 1e-4, 3.3e-7])
def test_the_ladder_takes_the_longest_length_not_above_the_step(h):
    cap = 0.02
    got = _level(h, cap)
    assert got <= h * (1 + 1e-12) and got > h / 2 ** 0.25 * (1 - 1e-12)
    k = math.log2(cap / got) * rodas3.LEVELS
    assert k == pytest.approx(round(k), abs=1e-9)   # on the ladder cap 2^(-k/4)
    assert _level(1.0, cap) == cap


def test_the_step_count_does_not_grow_with_the_string(tmp_path):
    """60 s of stick-slip from rest on the 3,337 m string: 101 and 335 elements take
    within 2 % the same steps (measured 14,314 and 14,335 over 200 s), where the step from
    the highest mode took 3.5 times as many at 335."""
    st = SimSettings(duration=60.0, early_exit=False)
    runs = [simulate_batch([60.0], [245.0], params=string(n, tmp_path), settings=st,
                           workers=1) for n in (100, 334)]
    steps = [int(r.steps[0]) for r in runs]
    assert runs[0].metrics["sss"][0] > 1.0   # stick-slip
    assert abs(steps[1] / steps[0] - 1.0) < 0.02, steps
    assert steps[0] < 60.0 / 0.02 * 2.5   # tens of milliseconds on average


def test_resolve_waves_caps_the_step_at_the_highest_mode(tmp_path):
    p = string(100, tmp_path)
    from stickslip.models.modes import frequencies_by_index
    chain = p.chain()
    n = chain.inertia.size - 1
    w_max = float(frequencies_by_index(chain, "fixed", n - 1, n - 1)[0])
    for waves, want in ((False, 0.02), (True, rodas3.IMPLICIT_COURANT / w_max)):
        st = SimSettings(duration=10.0, resolve_waves=waves)
        cases = prepare([60.0], [245.0], params=p, settings=st)
        assert cases.groups[0][1].dt[0] == pytest.approx(want, rel=1e-12)
    st = SimSettings(duration=10.0, early_exit=False, resolve_waves=True)
    r = simulate_batch([60.0], [245.0], params=p, settings=st, workers=1)
    assert r.steps[0] >= 10.0 / (rodas3.IMPLICIT_COURANT / w_max) - 1


def test_a_recorded_run_samples_its_grid_and_its_metrics_stay(radau_60s):
    """Recorded at 50 ms (longer than most steps) and at 5 ms (shorter): the samples are
    the states at the grid's times (equal to the reference's there), and the metrics agree
    with the unrecorded run's to the error control's tolerance."""
    p, over = radau_60s
    st = SimSettings(duration=30.0, early_exit=False)
    free = simulate(60.0, 245.0, params=p, settings=st, record=False)
    ref = over(30.0)
    for si in (0.05, 0.005):
        run = simulate(60.0, 245.0, params=p, settings=st, record=True, sample_interval=si)
        assert run.t[1] - run.t[0] == pytest.approx(si)
        assert np.all(np.isfinite(run.series["bit_speed"]))
        want = ref.bit_speed(run.t)
        err = np.abs(run.series["bit_speed"] - want).max() / np.ptp(want)
        assert err < 2e-3, (si, err)
        assert run.sss == pytest.approx(free.sss, abs=5e-5)


@pytest.mark.slow
def test_stick_slip_on_the_long_string_matches_radau(radau_60s):
    """The 100-element 3,337 m string, imposed 60 RPM, 245 kN, 60 s from rest: SSS,
    period and stick fraction against Radau at rtol 1e-9 on the same chain (measured over
    200 s: SSS -1.5e-5, period -6e-5 s, stick fraction 7e-5; over 60 s: stick fraction
    -3.3e-4, the breakaways' timing, ~3 ms each, over a 30 s window)."""
    p, over = radau_60s
    ref = over(60.0)
    run = simulate(60.0, 245.0, params=p, settings=SimSettings(duration=60.0,
                                                                early_exit=False),
                   record=False)
    want = ref.sss(step=2e-4)
    assert want > 1.0
    assert abs(run.sss - want) < 5e-5, (run.sss, want)
    assert abs(run.metrics["stick_fraction"] - ref.stick_fraction(step=2e-4)) < 1e-3


def test_the_window_starts_at_its_start(radau_60s):
    """A window of the last 0.1 s: the step ending where it starts gives it its end point
    alone, so the extremes are the bit's over the window (Radau's, within the error
    control's tolerance), not over the 20 ms before it."""
    p, over = radau_60s
    st = SimSettings(duration=30.0, window_start=29.9, early_exit=False)
    run = simulate(60.0, 245.0, params=p, settings=st, record=False)
    ref = over(30.0)
    want = ref.sss(window_start=29.9, step=1e-5)
    assert abs(run.sss - want) < 1e-3 * want, (run.sss, want)


@pytest.mark.parametrize("duration,ok", [(1e-6, True), (1e-9, False)])
def test_a_horizon_shorter_than_the_smallest_step_is_refused(tmp_path, duration, ok):
    from stickslip.validation import InputError
    p = string(100, tmp_path)
    st = SimSettings(duration=duration)
    if ok:
        run = simulate(60.0, 245.0, params=p, settings=st, record=True, sample_interval=1.0)
        assert np.isfinite(run.sss) and run.t[-1] == pytest.approx(duration)
    else:
        with pytest.raises(InputError, match="duration .* must be at least one integration step"):
            simulate(60.0, 245.0, params=p, settings=st, record=False)


@pytest.mark.slow
def test_the_reduced_string_matches_radau_on_the_full_chain(radau_60s):
    """The same 100-element string reduced (SimSettings.reduce: 42 interior modes below
    100 ω_1, 44 nodes for 101): SSS against Radau on the full chain (measured over 200 s:
    +1.8e-6; the reduction's own error, +5.8e-5 at 334 elements, in test_reduction.py)."""
    p, over = radau_60s
    ref = over(60.0)
    run = simulate(60.0, 245.0, params=p, settings=SimSettings(duration=60.0,
                                                                early_exit=False,
                                                                reduce=True),
                   record=False)
    want = ref.sss(step=2e-4)
    assert abs(run.sss - want) < 5e-5, (run.sss, want)
    assert abs(run.metrics["stick_fraction"] - ref.stick_fraction(step=2e-4)) < 1e-3
