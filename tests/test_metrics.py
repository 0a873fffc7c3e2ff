"""Severity metrics: the time-series functions on signals with known answers, and the
engine's online metrics against the same functions applied to the engine's own recording."""
import math

import numpy as np
import pytest
from scipy.integrate import simpson

from stickslip.engine.kernel import NCH
from stickslip.core import metrics as M
from stickslip.control.controllers import ControlLaw
from stickslip.models.systems import RPM
from stickslip.models.parameters import Parameters
from stickslip.core.results import BatchResult
from stickslip.core.simulation import SimSettings, prepare, record_cases


# --- synthetic signals ---------------------------------------------------------------------
def sine(w_ref=10.0, amp=3.0, period=2.0, t_end=40.0, dt=1e-3, transient=0.0):
    t = np.linspace(0.0, t_end, int(round(t_end / dt)) + 1)
    w = w_ref + amp * np.sin(2 * np.pi * t / period)
    w = w + transient * (t < t_end / 2)  # a big start-up transient before the window
    return t, w


def test_sss_of_a_sine_is_amplitude_over_w_ref():
    t, w = sine(w_ref=10.0, amp=3.0, period=2.0)  # extremes fall on samples
    assert M.sss(t, w, 10.0, 20.0) == pytest.approx(0.3, rel=1e-9)


def test_sss_only_looks_at_the_window():
    t, w = sine(transient=50.0)
    assert M.sss(t, w, 10.0, 20.0) == pytest.approx(0.3, rel=1e-9)
    assert M.sss(t, w, 10.0, 0.0) > 2.0     # the transient counts when the window starts at 0


def test_sss_of_a_constant_is_zero_and_window_after_end_raises():
    t = np.linspace(0, 10, 101)
    assert M.sss(t, np.full(t.size, 4.2), 4.2, 5.0) == 0.0
    with pytest.raises(ValueError):
        M.sss(t, np.full(t.size, 4.2), 4.2, 11.0)


def test_stick_fraction_of_a_stick_slip_square_wave():
    # each 10 s period: stuck (w = 0.01) for 3 s, then slipping at 2 w_ref for 7 s
    w_ref, dt = 5.0, 1e-3
    t = np.linspace(0, 100, 100001)
    phase = np.mod(t, 10.0)
    w = np.where(phase < 3.0, 0.01, 2 * w_ref)
    f = M.stick_fraction(t, w, 0.05 * w_ref, 50.0)
    assert f == pytest.approx(0.3, abs=2 * dt / 10.0)
    assert M.stick_fraction(t, w, 1e-3, 50.0) == 0.0  # threshold below the creep speed


def test_upward_crossings_of_a_ramp_are_exact():
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    w = np.array([0.0, 2.0, 0.0, 4.0, 0.0])
    np.testing.assert_allclose(M.upward_crossings(t, w, 1.0), [0.5, 2.25])


def test_period_of_a_sine():
    t, w = sine(period=2.7, t_end=100.0)
    assert M.oscillation_period(t, w, 10.0, 50.0) == pytest.approx(2.7, rel=1e-6)
    assert math.isnan(M.oscillation_period(t, np.full(t.size, 10.0), 10.0, 50.0))


# --- the engine's online metrics against its own recording ----------------------------------
def recorded(rpm, wob, control=None, settings=None):
    """The kernel's metrics of a recorded run at every RK4 step (sample interval = the
    case's step), with that run's own series. (``simulate`` reports the metrics of the
    unrecorded run instead, which recording must not change; see test_early_exit.)"""
    settings = settings or SimSettings()
    cases = prepare(rpm, wob, control=control, settings=settings)
    dt = cases.dt[0]
    cases, t = cases.recording(settings.duration, dt)
    out, status, metrics, rec = record_cases(cases, settings, t.size)
    r = BatchResult.from_engine(out, metrics, rec[:, :, :NCH], t, params=Parameters(),
                                settings=settings, init="rest", controls=None,
                                control=control, points=([rpm], [wob]))[0]
    assert r.t[1] - r.t[0] <= dt * (1 + 1e-12)
    return r, settings


CASES = [(60.0, 245.0, None), (100.0, 245.0, None), (140.0, 245.0, None),
         (80.0, 200.0, ControlLaw(kP1=1e4, kD1=100.0)),
         (60.0, 245.0, ControlLaw(kP1=1e4, kD1=100.0, kW=20.0, wob_source="top"))]


@pytest.mark.parametrize("rpm, wob, control", CASES)
def test_online_metrics_equal_the_recorded_series_metrics(rpm, wob, control):
    r, s = recorded(rpm, wob, control)
    w_ref = rpm * RPM
    t, wb = r.t, r.series["bit_speed"]
    win = s.window
    assert r.status == "ok"  # recording disables the early exits
    # SSS: the engine's extremes are over the same step endpoints
    assert r.sss == pytest.approx(M.sss(t, wb, w_ref, win), rel=1e-12, abs=1e-15)
    assert r.bit_rpm_max * RPM == pytest.approx(wb[t >= win].max(), rel=1e-12)
    # stick fraction: the two conventions differ by at most one step at the window's start
    dt = t[1] - t[0]
    frac = M.stick_fraction(t, wb, s.stick_threshold * w_ref, win)
    assert r.stick_fraction == pytest.approx(frac, abs=2 * dt / (s.duration - win))
    # period: Hermite (engine) vs linear (series) location of the upward crossings
    if r.sss >= s.stable_tol:
        assert r.period_s == pytest.approx(M.oscillation_period(t, wb, w_ref, win), rel=1e-5)
    else:
        assert math.isnan(r.period_s)
    # RMS of the top-drive speed error over the horizon (docs/model.md §8)
    e2 = simpson((w_ref - r.series["top_speed"]) ** 2, x=t)
    assert r.rms_top_error == pytest.approx(math.sqrt(e2 / s.duration), rel=1e-4, abs=1e-12)


def test_stick_slip_run_has_a_limit_cycle_and_a_stable_one_does_not():
    r, _ = recorded(60.0, 245.0)
    assert r.sss > 1.0 and 0.2 < r.stick_fraction < 0.7 and 5.0 < r.period_s < 20.0
    q, _ = recorded(140.0, 245.0)
    assert q.sss < 1e-3 and q.stick_fraction == 0.0 and math.isnan(q.period_s)


def test_custom_window_and_threshold_are_used():
    s = SimSettings(duration=120.0, window_start=30.0, stick_threshold=0.2)
    r, _ = recorded(60.0, 245.0, settings=s)
    w_ref = 60 * RPM
    assert r.sss == pytest.approx(M.sss(r.t, r.series["bit_speed"], w_ref, 30.0), rel=1e-12)
    frac = M.stick_fraction(r.t, r.series["bit_speed"], 0.2 * w_ref, 30.0)
    assert r.stick_fraction == pytest.approx(frac, abs=2 * (r.t[1] - r.t[0]) / 90.0)
