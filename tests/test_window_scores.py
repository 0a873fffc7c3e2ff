"""The scoreboard's window functionals of the engine (O_TPEAK, O_T2, O_WINT, O_E2W, through
metrics.window_scores) against the same quantities computed from a recorded run (recording
disables the early exits): stick-slip cycles skipped by the periodic exit, runs ended by the
settled exit, and imposed speed (T_top the torque holding w_ref)."""
import numpy as np
import pytest
from scipy.integrate import trapezoid

from stickslip.core import engine as E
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


def test_settled_torque_gradient_is_the_pd_laws_in_scaled_coordinates():
    # T_top = -kP1 z0 - kP2 z1 + kD1 (w_ref - w0) + kD2 (w_ref - wb): in the settle test's
    # coordinates (angles times wn) the gradient's norm is sqrt((kP1/wn)^2 + kD1^2) for S1
    kp, kd = 2e4, 300.0
    fp, ip, _ = prepare(100.0, 200.0, control=get_strategy("s1").law({"kP": kp, "kD": kd}))
    fp, ip = fp[0], ip[0]
    n, wn, wr = 2, fp[E.F_WN], fp[E.F_WREF]
    zq = fp[E.NF:E.NF + 2 * n].copy()
    buf = [np.empty(2 * n) for _ in range(3)]
    t_eq, w_eq, g = E._settled_torque(fp, ip, fp[E.F_COEF:E.F_COEF + E.N_COEF], n, zq,
                                      buf[0], buf[1], buf[2], wn, wr)
    assert g == pytest.approx(np.hypot(kp / wn, kd), rel=1e-9)
    point = E.rhs_point(fp, ip, zq)
    assert t_eq == point[2 * n] and w_eq == point[2 * n + 1] == 200e3
    assert np.max(np.abs(point[:2 * n])) < 1e-6 * abs(t_eq)  # zq is the equilibrium
