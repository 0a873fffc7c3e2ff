"""The scoreboard's window functionals of the engine (O_TPEAK, O_T2, O_WINT, O_E2W, through
metrics.window_scores) against the same quantities computed from a recorded run (recording
disables the early exits): stick-slip cycles skipped by the periodic exit, runs ended by the
settled exit, and imposed speed (T_top the torque holding w_ref)."""
import numpy as np
import pytest
from scipy.integrate import trapezoid

from stickslip.engine.linearize import loop_rates
from stickslip.models.parameters import Parameters
from stickslip.control.controllers import get_strategy
from stickslip.core.metrics import WINDOW_SCORES
from stickslip.models.systems import RPM
from stickslip.core.simulation import SimSettings, prepare, simulate, simulate_batch

FULL = SimSettings(early_exit=False)
S1 = ("s1", {"kP": 1e4, "kD": 100.0})
S2 = ("s2", {"kP": 1e4, "kD": 100.0, "kW": 20.0})
S3 = ("s3", {"kP": 1e4, "kD": 100.0, "kW": 50.0})


def _law(which):
    return None if which is None else get_strategy(which[0]).law(which[1])


def _recorded(rpm, wob, law):
    """The four numbers from a recorded run without early exits, sampled at every step
    (0.002 s is above the cases' stable steps' divisor): peak of |T_top| at the samples in
    the window, trapezoidal means of T_top^2, W and (w_ref - w_top)^2."""
    r = simulate(rpm, wob, control=law, settings=FULL, sample_interval=0.002)
    m = r.t >= r_window(r) - 1e-9
    t, s = r.t[m], {k: x[m] for k, x in r.series.items()}
    span = t[-1] - t[0]
    err = rpm * RPM - s["top_speed"]
    return r.metrics["status"], {
        "peak_top_torque_knm": np.max(np.abs(s["top_torque"])) / 1e3,
        "rms_top_torque_knm": np.sqrt(trapezoid(s["top_torque"] ** 2, t) / span) / 1e3,
        "mean_wob_kn": trapezoid(s["wob"], t) / span,
        "rms_speed_error_rpm": np.sqrt(trapezoid(err ** 2, t) / span) / RPM}


def r_window(run):
    return run.t[-1] / 2.0  # the default window: the horizon's second half


# measured (engine with its exits - recorded run), relative: periodic peak <= 5e-6, RMS
# torque <= 2.5e-5, mean W <= 5e-7, RMS speed error <= 2.4e-5 (40/300 S2)
@pytest.mark.parametrize("rpm, wob, which", [(60.0, 245.0, None), (60.0, 245.0, S1),
                                             (40.0, 300.0, S2)])
def test_periodic_exit_adds_the_skipped_cycles(rpm, wob, which):
    law = _law(which)
    b = simulate_batch(rpm, wob, control=law)[0]
    assert b.metrics["status"] == "periodic" and b.steps < 0.6 * simulate_batch(
        rpm, wob, control=law, settings=FULL)[0].steps          # cycles were skipped
    status, ref = _recorded(rpm, wob, law)
    assert status == "ok" and b.metrics["sss"] > 0.5            # stick-slip
    rel = {"peak_top_torque_knm": 2e-5, "rms_top_torque_knm": 1e-4, "mean_wob_kn": 2e-6,
           "rms_speed_error_rpm": 1e-4}
    for k in WINDOW_SCORES:
        assert b.metrics[k] == pytest.approx(ref[k], rel=rel[k], abs=1e-10), k
    if which is None:  # imposed speed: no speed error at all; W = W_ref without feedback
        assert b.metrics["rms_speed_error_rpm"] == 0.0
        assert b.metrics["mean_wob_kn"] == pytest.approx(wob, rel=1e-12)


# measured: the settled peak's bound lies above the recorded peak by <= 7.6e-5 relative
# (where the window's own peak wins, the runs' steps differ it by 1.3e-12);
# RMS torque within 7.3e-9 (140/245: the window holds the end of the decay), mean W 6.9e-11
# relative, speed error 8e-9 RPM
@pytest.mark.parametrize("rpm, wob, which", [(160.0, 100.0, None), (160.0, 100.0, S1),
                                             (80.0, 200.0, S3), (140.0, 245.0, None)])
def test_settled_exit_adds_the_rest_of_the_window_at_the_equilibrium(rpm, wob, which):
    law = _law(which)
    b = simulate_batch(rpm, wob, control=law)[0]
    assert b.metrics["status"] == "settled"
    _, ref = _recorded(rpm, wob, law)
    peak = b.metrics["peak_top_torque_knm"]
    # a bound (up to the two runs' different steps: measured 1.3e-12 relative, 140/245) ...
    assert ref["peak_top_torque_knm"] * (1 - 5e-12) <= peak
    assert peak <= ref["peak_top_torque_knm"] * (1 + 3e-4)             # ... and a tight one
    assert b.metrics["rms_top_torque_knm"] == pytest.approx(ref["rms_top_torque_knm"], rel=3e-8)
    assert b.metrics["mean_wob_kn"] == pytest.approx(ref["mean_wob_kn"], rel=3e-10)
    assert b.metrics["rms_speed_error_rpm"] == pytest.approx(ref["rms_speed_error_rpm"], abs=3e-8)


def test_the_settled_rest_of_the_window_is_at_the_equilibrium_torque():
    # the torque and weight-on-bit the settled exit adds for the rest of the window are the
    # loop's at its equilibrium: there its rates vanish, T_top is the torque the PD law's
    # lag delivers (kP1 times the lag), W is W_ref
    kp, kd = 2e4, 300.0
    law = get_strategy("s1").law({"kP": kp, "kD": kd})
    cases = prepare(100.0, 200.0, control=law)
    zq = cases.groups[0][1].zeq[0]
    dz, out = loop_rates(law, Parameters(), 100.0 * RPM, 200.0, zq)
    assert np.max(np.abs(dz)) < 1e-9 * abs(out[0, 0])
    assert out[0, 0] == pytest.approx(-kp * zq[0], rel=1e-12) and out[0, 1] == 200e3
