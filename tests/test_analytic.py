"""Analytic checks: with no bit torque (or a linear viscous one) both models are linear damped
oscillators with closed-form solutions; the steady state's pipe twist; the ``steady``
initial state exactly as docs/model.md §6 defines it; no equilibrium without a proportional gain."""
import math

import numpy as np
import pytest

from stickslip.models.bitrock import NoTorqueLaw, ViscousLaw
from stickslip.control.controllers import ControlLaw
from stickslip.models.systems import RPM, ImposedSpeed, TwoDOF, initial_state
from stickslip.models.parameters import Parameters
from stickslip.core.simulation import SimSettings, simulate
from stickslip.validation import NoEquilibriumError

NO_TORQUE = Parameters(bit_rock=NoTorqueLaw())
VISCOUS = Parameters(bit_rock=ViscousLaw(cb=500.0))
SHORT = SimSettings(duration=30.0)


# --- 1-DOF: I x'' + c_eff x' + k x = 0 with x = thb - w_ref t - x_eq -----------------------
def oscillator(t, I, c, k, x0, v0):
    """Closed-form solution (position, velocity) of I x'' + c x' + k x = 0, underdamped."""
    wn = math.sqrt(k / I)
    z = c / (2 * math.sqrt(k * I))
    assert z < 1
    wd = wn * math.sqrt(1 - z * z)
    a, b = x0, (v0 + z * wn * x0) / wd
    e = np.exp(-z * wn * t)
    x = e * (a * np.cos(wd * t) + b * np.sin(wd * t))
    v = e * ((b * wd - z * wn * a) * np.cos(wd * t) - (a * wd + z * wn * b) * np.sin(wd * t))
    return x, v


@pytest.mark.parametrize("params, cv_per_kn", [(NO_TORQUE, 0.0), (VISCOUS, 500.0 / 245.0)],
                         ids=["no_torque", "viscous"])
@pytest.mark.parametrize("init", ["rest", "steady"])
@pytest.mark.slow
def test_imposed_linear_oscillator(params, cv_per_kn, init):
    rpm, wob = 80.0, 200.0
    w = rpm * RPM
    s = params.string
    cv = cv_per_kn * wob                        # bit damping of the viscous law, N·m·s/rad
    x_eq = -cv * w / s.stiffness                # k (thb - w t) = -cv w at steady rotation
    # x = thb - w t - x_eq, x' = thb' - w
    if init == "rest":
        x0, v0 = -x_eq, -w
    else:
        x0, v0 = 0.0, 0.05 * w                  # the equilibrium, bit speed +5 %
    run = simulate(rpm, wob, params=params, init=init, settings=SHORT)
    x, v = oscillator(run.t, s.inertia_bit, s.damping + cv, s.stiffness, x0, v0)
    # measured over the four cases: bit speed <= 6.5e-11 w, twist <= 6.3e-10 rad, top
    # torque <= 1.8e-7 N·m (from rest, no bit torque)
    np.testing.assert_allclose(run.series["bit_speed"], w + v, rtol=0, atol=3e-10 * w)
    np.testing.assert_allclose(run.series["twist"], -(x + x_eq), rtol=0, atol=3e-9)
    np.testing.assert_allclose(run.series["top_speed"], w, rtol=1e-15)
    # the motor torque that holds w_ref is the spring-damper torque
    spring = s.stiffness * -(x + x_eq) + s.damping * (-v)
    np.testing.assert_allclose(run.series["top_torque"], spring, rtol=0, atol=8e-7)


# --- 2-DOF: xi' = A xi with xi = (th0 - w t, thb - w t, th0' - w, thb' - w) - xi_eq --------
def closed_loop_matrix(params, law: ControlLaw, cv=0.0):
    """System matrix from docs/model.md §2's matrix form with the control gains and bit damping cv."""
    s = params.string
    M = np.diag([s.inertia_top, s.inertia_bit])
    K = s.stiffness * np.array([[1.0, -1.0], [-1.0, 1.0]]) + np.array([[law.kP1, law.kP2], [0, 0]])
    C = s.damping * np.array([[1.0, -1.0], [-1.0, 1.0]]) + np.array([[law.kD1, law.kD2], [0, cv]])
    Mi = np.linalg.inv(M)
    return np.block([[np.zeros((2, 2)), np.eye(2)], [-Mi @ K, -Mi @ C]])


def modal_solution(A, xi0, t):
    """xi(t) = V exp(L t) V^-1 xi0: the sum of the modes."""
    lam, V = np.linalg.eig(A)
    c = np.linalg.solve(V, xi0.astype(complex))
    return (V @ (c[:, None] * np.exp(np.outer(lam, t)))).real


LAWS = [ControlLaw(kP1=1e4, kD1=100.0), ControlLaw(kP1=300.0, kD1=20.0),
        ControlLaw(kP1=2e4, kP2=3e3, kD1=150.0, kD2=40.0), ControlLaw(kP1=1e5, kD1=1e3)]


@pytest.mark.parametrize("law", LAWS, ids=["s1", "s1_soft", "s4", "s1_max"])
@pytest.mark.parametrize("params, cv_per_kn", [(NO_TORQUE, 0.0), (VISCOUS, 500.0 / 245.0)],
                         ids=["no_torque", "viscous"])
@pytest.mark.slow
def test_two_dof_linear_oscillator_from_rest(law, params, cv_per_kn):
    """The engine's recorded series against the modal solution.

    The step is chosen for stability (|lambda h| <= courant = 1.5 for the fastest mode), so
    the top-drive's start-up transient at high gains (tens of ms, |lambda| ~ 100 /s at
    kP = 1e5) is resolved only to ~1 % of w_ref; once it has decayed (t >= 1 s) the series
    is exact to ~1e-9 relative. Halving the step four times over shrinks the transient error
    like h^4 (RK4). Measured over the eight cases: early <= 1.04e-2 (kP = 1e5), late <=
    3.5e-9; at the 4x smaller step late <= 1.2e-11 and early 272-368x smaller.
    """
    rpm, wob = 100.0, 245.0
    w = rpm * RPM
    s = params.string
    cv = cv_per_kn * wob
    A = closed_loop_matrix(params, law, cv)
    b = np.array([0.0, 0.0, 0.0, -cv * w / s.inertia_bit])   # the bit torque's constant part
    xi_eq = -np.linalg.solve(A, b)
    xi0 = np.array([0.0, 0.0, -w, -w]) - xi_eq                 # rest: all zero

    def errors(sample_interval):
        run = simulate(rpm, wob, control=law, params=params, settings=SHORT,
                       sample_interval=sample_interval)
        xi = modal_solution(A, xi0, run.t) + xi_eq[:, None]
        ttop = -law.kP1 * xi[0] - law.kP2 * xi[1] - law.kD1 * xi[2] - law.kD2 * xi[3]
        tscale = np.abs(ttop).max()
        # every channel's error in units of w_ref (torques through their own scale)
        e = np.vstack([np.abs(run.series["top_speed"] - (w + xi[2])) / w,
                       np.abs(run.series["bit_speed"] - (w + xi[3])) / w,
                       np.abs(run.series["twist"] - (xi[0] - xi[1])),
                       np.abs(run.series["top_torque"] - ttop) / tscale,
                       np.abs(run.series["bit_torque"] + cv * (w + xi[3])) / max(cv * w, 1.0)])
        late = run.t >= 1.0
        return e[:, ~late].max(), e[:, late].max()

    early, late = errors(0.01)
    assert late < 1.5e-8
    assert early < 2e-2
    early_fine, late_fine = errors(0.0025)
    assert late_fine < 5e-11
    assert early_fine < max(early / 100.0, 1e-9)   # 4x smaller step: ~256x smaller error


# --- the steady state and the `steady` initial state (docs/model.md §6) ------------------------------
def spec_bit_torque(w, wob):
    return -5671.0 * (wob / 245.0) * (math.tanh(0.4775 * w) + 8.7854 * w / (1 + 4.5595 * w * w))


@pytest.mark.parametrize("control, rpm, wob", [(None, 140.0, 245.0), (None, 160.0, 100.0),
                                               (ControlLaw(kP1=1e4, kD1=100.0, kW=100.0,
                                                           wob_source="bit"), 100.0, 200.0)])
def test_steady_state_twist_balances_the_bit_torque(control, rpm, wob):
    """From rest, a stable point settles with k * twist = -T_bit(w_ref) (docs/model.md §6)."""
    run = simulate(rpm, wob, control=control)
    w = rpm * RPM
    k = Parameters().string.stiffness
    assert run.sss < 1e-4
    assert run.series["twist"][-1] == pytest.approx(-spec_bit_torque(w, wob) / k, rel=1e-6)
    assert run.series["bit_speed"][-1] == pytest.approx(w, rel=1e-6)


def test_steady_initial_state_imposed_is_the_spec_definition():
    params = Parameters()
    w, wob, p = 100 * RPM, 245.0, 0.05
    z = initial_state(ImposedSpeed(), params, w, wob, "steady", p)
    k = params.string.stiffness
    # both bodies turn at w_ref; the pipe is pre-twisted so that k * twist = -T_bit(w_ref);
    # then the bit speed is raised by p * w_ref
    assert z[0] == 0.0 and z[2] == w
    assert (z[0] - z[1]) * k == pytest.approx(-spec_bit_torque(w, wob), rel=1e-14)
    assert z[3] == pytest.approx(w * (1 + p), rel=1e-15)
    assert (z[0] - z[1]) > 1.0  # a real pre-twist (~20 rad), not an untwisted pipe


@pytest.mark.parametrize("law", [ControlLaw(kP1=1e4, kD1=100.0),
                                 ControlLaw(kP1=2e4, kP2=3e3, kD1=150.0, kD2=40.0,
                                            kW=50.0, wob_source="bit"),
                                 ControlLaw(kP2=5e3, kD1=10.0)])
def test_steady_initial_state_controlled_balances_both_bodies(law):
    params = Parameters()
    s = params.string
    w, wob = 80 * RPM, 200.0
    z = initial_state(TwoDOF(law), params, w, wob, "steady", 0.0)
    phi0, phib = z[0], z[1]
    tb = spec_bit_torque(w, wob)
    # bit: k (thb - th0) = T_bit;  top: k (th0 - thb) = T_top = -kP1 phi0 - kP2 phib
    assert s.stiffness * (phib - phi0) == pytest.approx(tb, rel=1e-12)
    assert s.stiffness * (phi0 - phib) == pytest.approx(-law.kP1 * phi0 - law.kP2 * phib, rel=1e-12)
    assert z[2] == w and z[3] == w


@pytest.mark.parametrize("control, rpm, wob", [(None, 140.0, 245.0),
                                               (ControlLaw(kP1=1e4, kD1=100.0), 100.0, 200.0),
                                               (ControlLaw(kP1=1e4, kD1=100.0, kW=100.0,
                                                           wob_source="bit"), 60.0, 245.0)])
def test_steady_without_perturbation_stays_put(control, rpm, wob):
    w = rpm * RPM
    run = simulate(rpm, wob, control=control, init="steady",
                   settings=SimSettings(perturbation=0.0))
    for ch in ("bit_speed", "top_speed"):
        assert np.abs(run.series[ch] - w).max() < 1e-9 * w
    tw = run.series["twist"]
    assert np.abs(tw - tw[0]).max() < 1e-9 * abs(tw[0])
    assert run.sss < 1e-9
    # and the perturbation is exactly +5 % of w_ref on the bit speed at t = 0
    kicked = simulate(rpm, wob, control=control, init="steady", settings=SimSettings(duration=1.0))
    assert kicked.series["bit_speed"][0] == pytest.approx(1.05 * w, rel=1e-15)
    assert kicked.series["twist"][0] == pytest.approx(tw[0], rel=1e-15)


@pytest.mark.parametrize("law", [ControlLaw(kD1=100.0), ControlLaw(kD1=100.0, kW=10.0, wob_source="top"),
                                 ControlLaw(kD1=50.0, kD2=20.0, kW=10.0, wob_source="bit"),
                                 ControlLaw()])
def test_no_proportional_gain_has_no_steady_state(law):
    with pytest.raises(NoEquilibriumError, match="proportional"):
        simulate(100.0, 245.0, control=law, init="steady")
    # from rest it runs: the top-drive just drifts behind w_ref t
    assert simulate(100.0, 245.0, control=law, settings=SimSettings(duration=5.0)).status != "diverged"


def test_untwisted_start_stalls_like_rest():
    """The trap docs/model.md §6 names: the bit at w_ref with an untwisted pipe stalls within a second
    (which is why `steady` pre-twists the pipe)."""
    from stickslip.core.simulation import prepare, run_cases
    settings = SimSettings(duration=1.0, window_start=0.0)
    cases = prepare(100.0, 245.0, settings=settings)
    w = 100 * RPM
    (_, prep), = cases.groups
    prep.z0[:] = [0.0, 0.0, w, w]                 # bit at w_ref, no twist
    out, _, _ = run_cases(cases, settings)
    assert out["wmin"][0] < 0.05 * w              # stuck: below the stick threshold
    out2, _, _ = run_cases(prepare(100.0, 245.0, settings=settings, init="steady"), settings)
    assert out2["wmin"][0] > 0.9 * w              # the pre-twisted start keeps turning            # the pre-twisted start keeps turning
