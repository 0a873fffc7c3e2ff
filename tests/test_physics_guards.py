"""Physics checks that can fail (issue 16): controlled runs that stick-slip against the
independent scipy reference (SSS, time series, period, stick fraction with the documented
threshold), a real divergence, the settle bound's eigenvector condition number, and
invariances of the model under time and parameter scaling, worker count and batch
composition.

Errors measured on the development machine are quoted beside each tolerance; each
tolerance is 3-5x the largest measured error it guards.
"""
import functools

import numpy as np
import pytest

import reference as ref
from stickslip.sweeps import tuning as T
from stickslip.models.bitrock import TanhRationalLaw
from stickslip.control.controllers import ControlLaw, get_strategy
from stickslip.models.parameters import DrillString, Parameters
from stickslip.core.simulation import SimSettings, simulate, simulate_batch

PARAMS = Parameters()
RPM = np.pi / 30.0

#: the documented stick threshold (README, SimSettings): |thb'| < 5 % of w_ref
STICK_THRESHOLD = 0.05

# gains soft enough to leave stick-slip (reference SSS 1.9, 1.4, 1.3), all from rest at
# 60 RPM / 245 kN; S3b's weight-on-bit feedback saturates every cycle
S3A = ControlLaw(kP1=1e3, kD1=10.0, kW=1.0, wob_source="bit")
S3B = ControlLaw(kP1=300.0, kD1=10.0, kW=30.0, wob_source="bit")
S4A = ControlLaw(kP1=300.0, kP2=100.0, kD1=1.0, kD2=1.0, kW=30.0, wob_source="bit")
STICK_SLIP = [(S3A, 60.0, 245.0, "rest"), (S3B, 60.0, 245.0, "rest"),
              (S4A, 60.0, 245.0, "rest"), (None, 60.0, 245.0, "rest"),
              (None, 40.0, 100.0, "rest"), (None, 80.0, 300.0, "steady")]
IDS = ["s3a", "s3b", "s4a", "imposed-60", "imposed-40", "imposed-80-steady"]

#: SSS of a stick-slip run (default settings, early exit on) vs the reference; measured
#: imposed <= 1.9e-5 (60 RPM), controlled <= 4e-6
SSS_TOL = {"imposed": 6e-5, "controlled": 1.5e-5}
#: mean period over the window [s]; measured <= 2.3e-6 s (imposed; controlled <= 1.2e-6 s)
PERIOD_TOL = 1e-5
#: stick fraction; the engine counts the stick time in whole steps. Measured <= 4.5e-4;
#: a threshold of 8 % instead of 5 % moves it by >= 0.04
STICK_TOL = 1.5e-3
#: recorded series, max error relative to the channel's largest magnitude, measured on
#: the controlled cases: speeds <= 3.5e-6, twist <= 4.3e-7, top torque <= 4.7e-7,
#: weight-on-bit <= 3.2e-7, bit torque <= 2.8e-4 (its stick-phase slope magnifies speed
#: errors ~5e4 N·m·s/rad)
SERIES_TOL = {"top_speed": 1.5e-5, "bit_speed": 1.5e-5, "twist": 2e-6, "top_torque": 2e-6,
              "wob": 1.5e-6, "bit_torque": 1e-3}


@functools.cache
def reference(law, rpm, wob, init):
    return ref.solve(ref.model_from(PARAMS, law), rpm, wob, init=init)


def reference_window(sol, step=1e-3):
    t = np.arange(sol.duration / 2.0, sol.duration + 0.5 * step, step)
    return t, sol.state(t)[3]


def reference_period(sol):
    t, w = reference_window(sol)
    i = np.nonzero((w[:-1] < sol.w_ref) & (w[1:] >= sol.w_ref))[0]
    tc = t[i] + (sol.w_ref - w[i]) / (w[i + 1] - w[i]) * (t[i + 1] - t[i])
    return float(np.mean(np.diff(tc)))


def reference_stick_fraction(sol, threshold):
    _, w = reference_window(sol)
    return float(np.mean(np.abs(w) < threshold * sol.w_ref))


@pytest.mark.parametrize("law, rpm, wob, init", STICK_SLIP, ids=IDS)
@pytest.mark.slow
def test_stick_slip_sss_period_and_stick_fraction_match_reference(law, rpm, wob, init):
    run = simulate(rpm, wob, control=law, init=init, record=False)
    sol = reference(law, rpm, wob, init)
    want = sol.sss()
    assert want > 0.5  # stick-slip, not a settled point
    tol = SSS_TOL["imposed" if law is None else "controlled"]
    assert abs(run.sss - want) < tol, (run.sss, want)
    assert abs(run.period_s - reference_period(sol)) < PERIOD_TOL
    stick = reference_stick_fraction(sol, STICK_THRESHOLD)
    assert stick > 0.1
    assert abs(run.stick_fraction - stick) < STICK_TOL, (run.stick_fraction, stick)


@pytest.mark.parametrize("law, rpm, wob, init", STICK_SLIP[:3], ids=IDS[:3])
def test_stick_slip_time_series_match_reference(law, rpm, wob, init):
    run = simulate(rpm, wob, control=law, init=init)
    want = reference(law, rpm, wob, init).series(run.t)
    for ch, tol in SERIES_TOL.items():
        scale = np.abs(want[ch]).max()
        err = np.abs(run.series[ch] - want[ch]).max()
        assert err <= tol * scale, (ch, err / scale)


# --- a real divergence ------------------------------------------------------------------

#: feedback of the bit angle alone (S4's kP2 at its bound, nothing else): the closed loop is
#: linearly unstable and the bit-rock torque is bounded, so the oscillation grows without end
UNSTABLE = ControlLaw(kP2=1e5)


def test_a_blow_up_is_reported_as_diverged():
    sol = ref.solve(ref.model_from(PARAMS, UNSTABLE), 100.0, 245.0, duration=20.0, rtol=1e-8,
                    atol=1e-8)
    speed = np.abs(sol.state(np.linspace(0.0, 20.0, 2001))[3])
    assert speed[-1] > 1e4 * 100 * RPM  # the reference grows without bound too
    run = simulate(100.0, 245.0, control=UNSTABLE, record=False)
    assert run.status == "diverged" and np.isnan(run.sss) and np.isnan(run.stick_fraction)
    # a diverged case does not spoil its batch
    b = simulate_batch([100.0, 100.0], [245.0, 245.0], controls=[UNSTABLE, S3A])
    assert b.metrics["status"][0] == "diverged" and b.metrics["status"][1] != "diverged"
    assert b.metrics["sss"][1] == simulate(100.0, 245.0, control=S3A, record=False).sss


def test_a_chain_blow_up_is_reported_as_diverged():
    """The same unstable loop on an 8-element string from geometry (the implicit kernel and
    the long state's divergence test, engine._chain_finite_long): diverged, in a batch
    whose other case is not."""
    import reference_chain as rc
    params = Parameters(string=rc.short_string(8))
    b = simulate_batch([100.0, 100.0], [245.0, 245.0], controls=[UNSTABLE, S3A], params=params,
                       settings=SimSettings(duration=40.0))
    assert list(b.metrics["status"][:1]) == ["diverged"] and b.metrics["status"][1] != "diverged"
    assert np.isnan(b.metrics["sss"][0]) and np.isfinite(b.metrics["sss"][1])


def test_tuning_cost_of_a_real_divergence_is_the_penalty():
    c = T.CostFunction(get_strategy("s4"), [100.0], [245.0], params=PARAMS,
                       settings=SimSettings(duration=40.0), init="rest")
    u = np.array([[0.0, 1.0, 0.0, 0.0, 0.0], [0.1, 0.0, 0.1, 0.0, 0.1]])  # kP2 = 1e5 alone
    j = c([0, 0], u)
    assert j[0] == T.PENALTY and np.isfinite(j[1]) and j[1] < 10
    assert c.record(0, u[0])["status"] == "diverged"


# --- the settle bound ---------------------------------------------------------------------

def test_settled_exit_bounds_the_full_runs_sss_from_above():
    """A settled exit widens the window's extremes by kappa |d|, an upper bound on the rest of
    the run for the linearization: the early-exit SSS is never below the full run's. Here
    kappa reaches 640 (stiff S4 gains); measured (early - full) >= -2e-11 (round-off);
    without kappa in the bound: -8e-7."""
    import itertools
    laws = [ControlLaw(kP1=a, kP2=b, kD1=c, kD2=d, kW=e, wob_source="bit")
            for a, b, c, d, e in itertools.product([1e4, 1e5], [0.0, 1e3, 1e5], [100.0, 1e3],
                                                   [0.0, 1e3], [0.0, 1e3])]
    n = len(laws)
    for init in ("steady", "rest"):
        kw = dict(controls=laws, init=init)
        fast = simulate_batch([100.0] * n, [200.0] * n, **kw)
        full = simulate_batch([100.0] * n, [200.0] * n, settings=SimSettings(early_exit=False),
                              **kw)
        settled = fast.metrics["status"] == "settled"
        assert settled.sum() >= 8
        d = (fast.metrics["sss"] - full.metrics["sss"])[settled]
        assert d.min() >= -1e-10, d.min()
        assert d.max() <= 2 * SimSettings().settle_tol  # and the widening is that small


#: the laws of the transient-bound check: imposed speed, S1-like, S3-like, stiff S4
KAPPA_LAWS = [None, ControlLaw(kP1=1e4, kD1=10.0), ControlLaw(kP1=1e4, kD1=100.0, kW=100.0,
                                                             wob_source="bit"),
              ControlLaw(kP1=1e5, kP2=1e5, kD1=100.0, kD2=100.0, kW=100.0, wob_source="bit")]


@pytest.mark.parametrize("lam", [1.0, 10.0, 0.1])
def test_transient_bound_bounds_the_linear_growth_in_scaled_coordinates(lam):
    """kappa (linear.transient_bound) bounds |d(t)| / |d(0)| for the linearization in the
    engine's coordinates (wn * angles, speeds): max over t of ||D exp(J t) D^-1||_2 <= kappa,
    computed here by scipy's expm on the unscaled Jacobian. Measured growth 1-149, kappa
    1.1-208, at most 1.9x the growth (a looser kappa would only delay settled exits). The
    time-scaled strings (wn 0.085 and 8.5 rad/s) make the scaling matter: at wn = 0.085 the
    condition number of the unscaled eigenvectors of the controlled laws (12-15) is below
    their growth (27-149), at 8.5 it is 8.6-16x the growth."""
    from scipy.linalg import expm

    from stickslip.models import linear as L
    p, _ = scaled_time(lam)
    wn = p.string.natural_frequency
    w_ref, wob = np.array([100.0 * RPM / lam]), np.array([200.0])
    for law in KAPPA_LAWS:
        if law is not None:  # derivative gains x lam where that stays within their bounds
            law = ControlLaw(kP1=law.kP1, kP2=law.kP2, kD1=law.kD1 * min(lam, 1.0),
                             kD2=law.kD2 * min(lam, 1.0), kW=law.kW * min(lam, 1.0),
                             wob_source=law.wob_source)
        J = L.jacobian_rows(p, law, w_ref, wob)[0]
        assert np.linalg.eigvals(J).real.max() < 0  # a stable equilibrium
        D = np.diag([wn, 1.0] if len(J) == 2 else [wn, wn, 1.0, 1.0])
        slowest = -np.linalg.eigvals(J).real.max()
        ts = np.geomspace(1e-4 * lam, 20.0 / slowest, 300)
        growth = max(np.linalg.norm(D @ expm(J * t) @ np.linalg.inv(D), 2) for t in ts)
        kappa = L.transient_bound(p, law, w_ref, wob)[0]
        assert growth <= kappa * (1 + 1e-9), (law, growth, kappa)
        assert kappa <= 2.5 * growth, (law, growth, kappa)


# --- invariances --------------------------------------------------------------------------

def scaled_time(lam):
    """The same physical system with time stretched by ``lam``: speeds / lam, so inertias
    x lam², damping x lam, the bit law's speed coefficients b1, b2 x lam and b3 x lam²,
    derivative gains x lam (kD in N·m·s/rad, kW in kN·s/rad), horizon and step x lam."""
    s, b = PARAMS.string, PARAMS.bit_rock
    p = Parameters(DrillString(inertia_bit=s.inertia_bit * lam ** 2,
                               inertia_top=s.inertia_top * lam ** 2, stiffness=s.stiffness,
                               damping=s.damping * lam),
                   TanhRationalLaw(b0=b.b0, b1=b.b1 * lam, b2=b.b2 * lam, b3=b.b3 * lam ** 2,
                                   wob_calibration=b.wob_calibration))
    d = SimSettings()
    return p, SimSettings(duration=d.duration * lam, dt_max=d.dt_max * lam)


def scaled_torque(mu):
    """Every torque x mu: inertias, stiffness, damping, b0 and the torque gains x mu; the
    motion is unchanged."""
    s, b = PARAMS.string, PARAMS.bit_rock
    return Parameters(DrillString(inertia_bit=s.inertia_bit * mu, inertia_top=s.inertia_top * mu,
                                  stiffness=s.stiffness * mu, damping=s.damping * mu),
                      TanhRationalLaw(b0=b.b0 * mu, b1=b.b1, b2=b.b2, b3=b.b3,
                                      wob_calibration=b.wob_calibration))


#: relative agreement of the scaled runs; measured <= 1.3e-12 (round-off only: the scaled
#: system takes the same RK4 steps in scaled time)
SCALE_TOL = 5e-12


@pytest.mark.parametrize("law", [None, S3B, S4A], ids=["imposed", "s3b", "s4a"])
def test_time_scaling_leaves_sss_and_stick_fraction_and_stretches_the_period(law):
    lam = 3.0
    base = simulate(60.0, 245.0, control=law, record=False)
    p, settings = scaled_time(lam)
    slow = None
    if law is not None:
        slow = ControlLaw(kP1=law.kP1, kP2=law.kP2, kD1=law.kD1 * lam, kD2=law.kD2 * lam,
                          kW=law.kW * lam, wob_source=law.wob_source, wob_limit=law.wob_limit)
    run = simulate(60.0 / lam, 245.0, control=slow, params=p, settings=settings, record=False)
    assert base.sss > 0.5
    assert run.sss == pytest.approx(base.sss, rel=SCALE_TOL)
    assert run.stick_fraction == pytest.approx(base.stick_fraction, rel=SCALE_TOL)
    assert run.period_s == pytest.approx(lam * base.period_s, rel=SCALE_TOL)


@pytest.mark.parametrize("law", [None, S3B, S4A], ids=["imposed", "s3b", "s4a"])
def test_torque_scaling_leaves_the_motion_unchanged(law):
    mu = 7.0
    base = simulate(60.0, 245.0, control=law, record=False)
    big = None
    if law is not None:
        big = ControlLaw(kP1=law.kP1 * mu, kP2=law.kP2 * mu, kD1=law.kD1 * mu, kD2=law.kD2 * mu,
                         kW=law.kW, wob_source=law.wob_source, wob_limit=law.wob_limit)
    run = simulate(60.0, 245.0, control=big, params=scaled_torque(mu), record=False)
    for k in ("sss", "stick_fraction", "period_s", "rms_top_error"):
        assert run.metrics[k] == pytest.approx(base.metrics[k], rel=SCALE_TOL), k


def test_sss_does_not_depend_on_workers_or_batch_composition():
    rpm = np.array([40.0, 60.0, 100.0, 140.0, 60.0, 80.0])
    wob = np.array([100.0, 245.0, 300.0, 150.0, 245.0, 280.0])
    laws = [None, S3B, S4A, None, S3A, ControlLaw(kP1=1e4, kD1=100.0)]
    one = simulate_batch(rpm, wob, controls=laws, workers=1).metrics
    two = simulate_batch(rpm, wob, controls=laws, workers=2).metrics
    perm = np.array([3, 5, 0, 2, 4, 1])
    # shuffled, and each case surrounded by other cases (a diverging one among them)
    extra_r, extra_w = [100.0, 120.0], [245.0, 200.0]
    mixed = simulate_batch(np.r_[rpm[perm], extra_r], np.r_[wob[perm], extra_w],
                           controls=[laws[i] for i in perm] + [UNSTABLE, None], workers=2).metrics
    alone = [simulate(r, w, control=law, record=False).metrics for r, w, law in zip(rpm, wob, laws)]
    for k in ("sss", "stick_fraction", "period_s", "rms_top_error"):
        np.testing.assert_array_equal(one[k], two[k])
        np.testing.assert_array_equal(mixed[k][:6], one[k][perm])
        np.testing.assert_array_equal([a[k] for a in alone], one[k])
    assert (one["sss"] > 0.5).sum() >= 4
