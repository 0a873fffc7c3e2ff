"""The engine against the independent scipy reference (tests/reference.py: DOP853, rtol 1e-10,
absolute coordinates), at the study's default horizon (200 s) and window (second half).

* imposed speed: points across the default 10 x 10 grid, stick-slip and stable, both inits;
* 2-DOF: S1..S4-style gains, mid-range and at their upper bounds (kP 1e5, kD 1e3, kW 1e3);
* recorded time series close to the reference;
* early exit (settled / periodic) against full-length runs.

The study's bar is SSS within 1e-3; the tolerances asserted here are tighter, each 3-5x the
largest error measured on the development machine for the cases it guards (quoted beside
it). The early-exit comparisons assert the bound stated once in tests/test_early_exit.py.
"""
import functools

import numpy as np
import pytest

import reference as ref
from test_early_exit import EARLY_EXIT_SSS_BOUND
from stickslip.control.controllers import ControlLaw
from stickslip.models.parameters import Parameters
from stickslip.core.simulation import SimSettings, simulate, simulate_batch

#: SSS vs the reference, imposed speed (stick-slip and stable points, both inits);
#: measured <= 1.4e-5 (40 RPM / 100 kN from rest)
SSS_TOL_IMPOSED = 5e-5
#: 2-DOF runs that stick-slip (reference SSS > 0.5); measured <= 6.4e-6 (S1, 60 RPM / 245 kN)
SSS_TOL_STICK_SLIP = 2.5e-5
#: 2-DOF runs that settle or decay (reference SSS < 1e-3); measured <= 9.4e-9 (S3 at its
#: bounds, a full-length run at 60 RPM / 245 kN)
SSS_TOL_STABLE = 3e-8
#: across weight-on-bit saturation switches (kW = 1e3); measured 3.1e-5
SSS_TOL_SWITCH = 1e-4
GRID_RPM = np.linspace(40.0, 160.0, 10)          # the study's default grid (§9)
GRID_WOB = np.linspace(100.0, 300.0, 10)
PARAMS = Parameters()


@functools.cache
def reference(control, rpm, wob, init):
    return ref.solve(ref.model_from(PARAMS, control), rpm, wob, init=init)


# (rpm index, wob index) on the default grid: stick-slip from both inits, bistable points
# (stick-slip from rest, a small or slowly decaying oscillation from steady), stable points
IMPOSED = [(GRID_RPM[i], GRID_WOB[j]) for i, j in
           [(0, 0), (0, 9), (2, 6), (3, 7), (7, 3), (8, 9), (9, 0)]]


@pytest.mark.parametrize("init", ["rest", "steady"])
@pytest.mark.slow
def test_imposed_sss_matches_reference(init):
    rpm = [p[0] for p in IMPOSED]
    wob = [p[1] for p in IMPOSED]
    got = simulate_batch(rpm, wob, init=init).metrics["sss"]
    want = np.array([reference(None, r, w, init).sss() for r, w in zip(rpm, wob)])
    err = np.abs(got - want)
    assert np.all(err < SSS_TOL_IMPOSED), list(zip(rpm, wob, got, want, err))
    # the selection really covers both regimes
    assert (want > 1.0).sum() >= 2 and (want < 0.1).sum() >= 2


S1 = ControlLaw(kP1=1e4, kD1=100.0)
S1_MAX = ControlLaw(kP1=1e5, kD1=1e3)
S1_SOFT = ControlLaw(kP1=100.0, kD1=10.0)
S2 = ControlLaw(kP1=1e4, kD1=100.0, kW=10.0, wob_source="top")
S2_MAX = ControlLaw(kP1=1e5, kD1=1e3, kW=1e3, wob_source="top")
S3 = ControlLaw(kP1=1e4, kD1=100.0, kW=100.0, wob_source="bit")
S3_MAX = ControlLaw(kP1=1e5, kD1=1e3, kW=1e3, wob_source="bit")
S4 = ControlLaw(kP1=1e4, kP2=1e3, kD1=100.0, kD2=50.0, kW=100.0, wob_source="bit")
S4_MAX = ControlLaw(kP1=1e5, kP2=1e5, kD1=1e3, kD2=1e3, kW=1e3, wob_source="bit")

CONTROLLED = [  # (law, rpm, wob, init)
    (S1, 60.0, 245.0, "rest"), (S1_MAX, 100.0, 200.0, "steady"), (S1_SOFT, 60.0, 245.0, "rest"),
    (S2, 60.0, 245.0, "rest"), (S2_MAX, 40.0, 300.0, "rest"),
    (S3, 100.0, 200.0, "steady"), (S3_MAX, 60.0, 245.0, "rest"),
    (S4, 120.0, 150.0, "rest"), (S4_MAX, 100.0, 200.0, "steady"),
]
IDS = ["s1", "s1_max", "s1_soft", "s2", "s2_max", "s3", "s3_max", "s4", "s4_max"]


@pytest.mark.parametrize("law, rpm, wob, init", CONTROLLED, ids=IDS)
@pytest.mark.slow
def test_two_dof_sss_matches_reference(law, rpm, wob, init):
    got = simulate(rpm, wob, control=law, init=init, record=False)
    assert got.status != "diverged"
    want = reference(law, rpm, wob, init).sss()
    tol = SSS_TOL_STICK_SLIP if want > 0.5 else SSS_TOL_STABLE
    assert want > 0.5 or want < 1e-3  # each case is clearly one or the other
    assert abs(got.sss - want) < tol, (got.sss, want)


@pytest.mark.slow
def test_weight_on_bit_saturation_switch_is_resolved():
    """The general law with top-drive-speed weight-on-bit feedback at kW = 1e3 and bit-angle
    feedback kP2 = 1e5: the top-drive swings by ~150 rad/s and crosses the unsaturated band
    (+-0.06 rad/s) in ~1e-4 s, far less than one step, so the saturation acts like a jump.
    A single RK4 step across it is first order (SSS error 1.3e-3 before the engine resolved
    such steps with substeps; 3.1e-5 after)."""
    law = ControlLaw(kP2=1e5, kD1=1e3, kW=1e3, wob_source="top")
    settings = SimSettings(duration=100.0)
    got = simulate(40.0, 300.0, control=law, settings=settings, record=False)
    want = ref.solve(ref.model_from(PARAMS, law), 40.0, 300.0, duration=100.0).sss()
    assert want > 1.0
    assert abs(got.sss - want) < SSS_TOL_SWITCH, (got.sss, want)


def assert_series_close(run, sol, channels):
    """Max error over the whole horizon, relative to each channel's largest magnitude.

    Measured over the cases below: top-drive speed <= 4.9e-4 (S4 at its bounds: its stiff
    loop turns the bit's small errors into top-drive ones), bit speed <= 5.1e-5 (imposed,
    67 RPM / 233 kN), twist <= 5.3e-6, top torque <= 6.2e-4, bit torque <= 3.5e-3 (in the
    stick phase its slope is ~5e4 N·m·s/rad, magnifying speed errors), weight-on-bit <=
    1.7e-3 (S2 at its bounds: a saturation switch a fraction of a step earlier or later).
    """
    want = sol.series(run.t)
    tol = {"top_speed": 1.5e-3, "bit_speed": 2e-4, "twist": 2e-5,
           "top_torque": 2.5e-3, "bit_torque": 1.5e-2, "wob": 6e-3}
    for ch in channels:
        scale = np.abs(want[ch]).max()
        err = np.abs(run.series[ch] - want[ch]).max()
        assert err <= tol[ch] * scale, (ch, err, scale)


@pytest.mark.parametrize("rpm, wob, init", [(GRID_RPM[0], GRID_WOB[0], "rest"),
                                            (GRID_RPM[2], GRID_WOB[6], "steady"),
                                            (GRID_RPM[8], GRID_WOB[9], "rest"),
                                            (GRID_RPM[7], GRID_WOB[3], "steady")])
def test_imposed_time_series_match_reference(rpm, wob, init):
    run = simulate(rpm, wob, init=init)
    assert run.series["top_speed"] == pytest.approx(rpm * np.pi / 30.0, rel=1e-15)
    assert_series_close(run, reference(None, rpm, wob, init),
                        ["bit_speed", "twist", "top_torque", "bit_torque"])


@pytest.mark.parametrize("law, rpm, wob, init", [CONTROLLED[i] for i in (0, 1, 4, 6, 8)],
                         ids=[IDS[i] for i in (0, 1, 4, 6, 8)])
@pytest.mark.slow
def test_two_dof_time_series_match_reference(law, rpm, wob, init):
    run = simulate(rpm, wob, control=law, init=init)
    assert_series_close(run, reference(law, rpm, wob, init),
                        ["top_speed", "bit_speed", "twist", "top_torque", "bit_torque", "wob"])


# --- early exit against full-length runs -------------------------------------------------------
FULL = SimSettings(early_exit=False)


@pytest.mark.parametrize("init", ["rest", "steady"])
def test_early_exit_matches_full_runs_on_the_default_grid(init):
    r, w = np.meshgrid(GRID_RPM, GRID_WOB)
    fast = simulate_batch(r, w, init=init)
    full = simulate_batch(r, w, init=init, settings=FULL)
    # measured <= 3.3e-5
    assert np.abs(fast.metrics["sss"] - full.metrics["sss"]).max() <= EARLY_EXIT_SSS_BOUND
    status = set(fast.metrics["status"])
    assert {"settled", "periodic"} <= status        # both exits were exercised
    assert set(full.metrics["status"]) == {"ok"}
    assert fast.steps.sum() < 0.7 * full.steps.sum()
    # the stick time is counted in whole steps: entering and leaving the stick phase each
    # quantise it by one step per cycle, i.e. ~2 h / period = 2e-3 (h ~ 0.01 s, period ~ 10 s;
    # measured <= 2.4e-3)
    stick = np.nan_to_num(fast.metrics["stick_fraction"] - full.metrics["stick_fraction"])
    assert np.abs(stick).max() < 5e-3
    period = fast.metrics["period_s"] - full.metrics["period_s"]
    assert np.nanmax(np.abs(period)) < 3e-7  # s; measured <= 8.6e-8
    assert np.array_equal(np.isnan(fast.metrics["period_s"]), np.isnan(full.metrics["period_s"]))


@pytest.mark.parametrize("law", [S1, S1_MAX, S2, S2_MAX, S3, S4], ids=["s1", "s1_max", "s2",
                                                                    "s2_max", "s3", "s4"])
def test_early_exit_matches_full_runs_two_dof(law):
    r, w = np.meshgrid(GRID_RPM[::2], GRID_WOB[::2])
    for init in ("rest", "steady"):
        fast = simulate_batch(r, w, control=law, init=init)
        full = simulate_batch(r, w, control=law, init=init, settings=FULL)
        # measured: SSS <= 2.4e-5, RMS error <= 2.6e-5 rad/s (S1 from rest)
        assert np.abs(fast.metrics["sss"] - full.metrics["sss"]).max() <= EARLY_EXIT_SSS_BOUND
        assert np.abs(fast.metrics["rms_top_error"] - full.metrics["rms_top_error"]).max() < 1e-4
        assert set(fast.metrics["status"]) - {"ok"}, "no early exit happened"
