"""The field controllers (issue 12) and their parts: their tuning rules against the formulas
of docs/model.md §14, the top-drive impedance and reflection coefficient against closed
forms and against the controllers' own time-domain laws, the bit-speed observer's
convergence on a linear plant, the compiled parts (evaluated through the engine's own
right-hand side, engine.linearize.loop_rates) against numpy versions of the same formulas,
the closed-loop reference (tests/reference_field.py) against tests/reference.py where both
apply, and the steady states and Jacobians: the closed forms (tests/closed_forms.py,
formerly control.field.steady_states / loop_jacobian and observer.observed_pd_jacobian)
against the reference, the package's generic ones (models.systems.equilibrium,
models.linear.jacobian_rows) against the closed forms.

Measured (development machine): PI (no limit) vs the study's S1 with kP = Ki, kD = Kp,
bit speed within 2.5e-8 rad/s of a 23 rad/s range; stiff PI SSS − imposed SSS −0.0251
(Kp = 100 ζ) and −0.00277 (Kp = 1000 ζ) at 60 RPM, 245 kN; observer error against
expm((A − LC) t) e(0) 3e-11 (Luenberger), 3e-9 (Kalman) of its initial size; S3 with the
observed bit speed 1.9129 SSS against 1.9138 measured, RMS estimation error 0.29 rad/s;
the engine's RK4 at a fixed step from a wound-up pipe against Radau: the errors of the former
hand-coded RK4 loop over the compiled parts (softtorque 2.06e-8/8.42e-6, ztorque
1.19e-10/8.39e-7, pi 4.01e-8/2.43e-5, bit/top, relative to the range).
"""
import dataclasses
import functools
import math

import numpy as np
import pytest
import scipy.linalg

import closed_forms as cf
import reference as ref
import reference_field as rf
from stickslip.control import field as fc
from stickslip.control import observer as ob
from stickslip.control.controllers import FieldLaw, get_strategy
from stickslip.core.simulation import Cases, SimSettings, prepare, record_cases
from stickslip.engine.kernel import CHANNELS
from stickslip.engine.linearize import loop_rates
from stickslip.engine.system import system_for
from stickslip.models.linear import jacobian_rows
from stickslip.models.modes import continuum_frequencies, natural_frequencies
from stickslip.models.parameters import DrillString, Parameters
from stickslip.models.strings import Chain
from stickslip.models.systems import equilibrium
from stickslip.parts.controllers import field_part
from stickslip.parts.controllers.pi import DEFAULT_TORQUE_LIMIT, NORCE_STIFF_KP_FACTOR, StiffPI
from stickslip.parts.controllers.softtorque import SoftTorque, SoftTorqueController
from stickslip.parts.controllers.ztorque import NORCE_ZTORQUE, ZTorque
from stickslip.validation import ControllerError, InputError, NoEquilibriumError

PARAMS = Parameters()
S = PARAMS.string
IMP = fc.string_impedance(S)
LAND = Parameters.from_toml("examples/land_well_5km.toml")


# --- ζ, f_c and the rules -------------------------------------------------------------------
def test_lumped_impedance_is_sqrt_k_i_and_fc_the_fixed_top_mode():
    assert IMP.zeta == pytest.approx(math.sqrt(S.stiffness * S.inertia_bit), rel=1e-15)
    assert IMP.zeta == pytest.approx(383.0 * 0.85, rel=1e-14)  # I wn, the study's numbers
    assert IMP.f_c == pytest.approx(0.85 / (2 * math.pi), rel=1e-12)
    assert IMP.inertia_top == 9.58


def test_geometry_impedance_is_that_of_the_top_section():
    g = LAND.string
    top = g.sections[0]
    j = math.pi / 32 * (top.od ** 4 - top.id ** 4)
    zeta = j * math.sqrt(top.shear_modulus * top.density * top.tool_joint_factor)
    imp = fc.string_impedance(g)
    assert imp.zeta == pytest.approx(zeta, rel=1e-14)
    assert imp.inertia_top == g.top_drive_inertia
    w1 = natural_frequencies(g.chain(), top="fixed", count=1)[0]
    assert imp.f_c == pytest.approx(w1 / (2 * math.pi), rel=1e-14)
    # and within the discretisation's 0.1 % of the continuum's first mode (model.md §13.6)
    assert imp.f_c == pytest.approx(continuum_frequencies(g, count=1)[0] / (2 * math.pi),
                                    rel=1e-3)


def test_overrides_win():
    imp = fc.string_impedance(S, zeta=500.0, f_c=0.2)
    assert (imp.zeta, imp.f_c) == (500.0, 0.2)
    assert "given" in imp.source


def test_stiff_pi_rule():
    r = StiffPI.rule(IMP)
    assert (r.kp, r.ki) == (pytest.approx(100 * IMP.zeta), pytest.approx(5 * 9.58))
    assert r.torque_limit == DEFAULT_TORQUE_LIMIT == 50e3
    n = StiffPI.rule(IMP, kp_factor=NORCE_STIFF_KP_FACTOR)
    assert n.kp == pytest.approx(50 * IMP.zeta)


def test_softtorque_rule_cancels_the_reactance_at_fc():
    r = SoftTorque.rule(IMP)
    wc = 2 * math.pi * IMP.f_c
    assert r.kp == pytest.approx(4 * IMP.zeta, rel=1e-15)
    assert r.ki == pytest.approx(wc ** 2 * 9.58, rel=1e-15)
    c = SoftTorque.rule(IMP, compensation=0.3)
    assert c.inertia_comp == pytest.approx(0.3 * 9.58, rel=1e-15)
    assert c.ki == pytest.approx(wc ** 2 * (9.58 - 0.3 * 9.58), rel=1e-14)


def test_ztorque_rule_is_the_stiff_inner_loop_and_drillpyze_filters():
    z = ZTorque.rule(IMP)
    s = StiffPI.rule(IMP)
    assert (z.kp, z.ki, z.zeta) == (s.kp, s.ki, IMP.zeta)
    assert (z.high_pass, z.low_pass, z.speed_filter, z.impedance_factor) == (10.0, 1e-3, 1e-3, 1.0)
    n = ZTorque.rule(IMP, **NORCE_ZTORQUE)
    assert (n.high_pass, n.low_pass, n.impedance_factor) == (20.0, 5e-3, 0.25)


# --- reflection coefficient ---------------------------------------------------------------
def test_softtorque_reflects_exactly_0_6_at_fc():
    """At f_c, Ki/s + I s = j(I ω_c − Ki/ω_c) = 0 (Ki = ω_c² I), so Z = Kp = 4ζ and
    |R| = (4ζ − ζ)/(4ζ + ζ) = 3/5; with the compensation the inertia left is I − I_comp and
    Ki = ω_c² (I − I_comp): the same 3/5."""
    for k in (0.0, 0.4):
        r = SoftTorque.rule(IMP, compensation=k)
        assert fc.reflection(r, IMP.zeta, IMP.f_c) == pytest.approx(0.6, abs=1e-12)


@pytest.mark.parametrize("ratio", [0.1, 0.5, 2.0, 30.0])
def test_softtorque_reflection_closed_form_away_from_fc(ratio):
    """R² = ((Kp − ζ)² + X²)/((Kp + ζ)² + X²), X = I ω − Ki/ω = I ω_c (r − 1/r), r = f/f_c."""
    big = fc.string_impedance(S)  # a heavier top-drive makes the reactance matter
    big = fc.StringImpedance(big.zeta, big.f_c, 2900.0)
    r = SoftTorque.rule(big)
    x = 2900.0 * 2 * math.pi * big.f_c * (ratio - 1 / ratio)
    kp, z = 4 * big.zeta, big.zeta
    want = math.sqrt(((kp - z) ** 2 + x ** 2) / ((kp + z) ** 2 + x ** 2))
    assert fc.reflection(r, z, ratio * big.f_c) == pytest.approx(want, rel=1e-13)


def test_stiff_pi_reflects_99_over_101_where_its_reactance_cancels():
    r = StiffPI.rule(IMP)
    f0 = math.sqrt(r.ki / r.inertia_top) / (2 * math.pi)
    assert fc.reflection(r, IMP.zeta, f0) == pytest.approx(99 / 101, abs=1e-12)


def _top_drive_response(rule, f):
    """w0/T of the top-drive with its controller, from the controllers' time-domain laws
    (unsaturated, w_ref = 0), T the pipe's torque on it: Z = −T/w0."""
    i = rule.inertia_top
    if rule.kind == "ztorque":
        g = rule.impedance_factor / rule.zeta
        # x = (w0, q, wf, ylp, yhp); e = −wf − g (ylp − yhp)
        e = np.array([0, 0, -1, -g, g])
        a = np.zeros((5, 5))
        a[0] = (rule.kp * e + rule.ki * np.array([0, 1, 0, 0, 0])) / i
        a[1] = e
        a[2, 0], a[2, 2] = 1 / rule.speed_filter, -1 / rule.speed_filter
        a[3, 3] = -1 / rule.low_pass
        a[4, 3], a[4, 4] = 1 / rule.high_pass, -1 / rule.high_pass
        b = np.array([-1 / i, 0, 0, 1 / rule.low_pass, 0])
    else:
        ie = i - getattr(rule, "inertia_comp", 0.0)
        a = np.array([[-rule.kp / ie, rule.ki / ie], [-1.0, 0.0]])
        b = np.array([-1 / ie, 0.0])
    out = []
    for fi in np.atleast_1d(f):
        s = 2j * math.pi * fi
        out.append(np.linalg.solve(s * np.eye(a.shape[0]) - a, b)[0])
    return np.array(out)


@pytest.mark.parametrize("name,options", [("pi", {}), ("softtorque", {}),
                                          ("softtorque", {"compensation": 0.5}),
                                          ("ztorque", {}), ("ztorque", NORCE_ZTORQUE)])
def test_impedance_is_that_of_the_time_domain_law(name, options):
    rule = fc.make_rule(name, IMP, **options)
    f = np.array([1e-3, 0.03, IMP.f_c, 1.0, 50.0])
    z = -1.0 / _top_drive_response(rule, f)
    np.testing.assert_allclose(rule.impedance(f), z, rtol=1e-9)


def test_ztorque_matches_the_pipe_in_its_band():
    """With a stiff inner loop (C ≫ ζ), unit filters and factor 1, Z → C/(1 + C/ζ) ≈ ζ in the
    pass band: |R| ≈ ζ/(Kp) there, (1 − 1/101)/… small; at f ≪ 1/(2π T_hp) the torque
    feedback is filtered out and the top-drive reflects like the stiff PI."""
    z = ZTorque.rule(IMP)
    s = StiffPI.rule(IMP)
    mid = fc.reflection(z, IMP.zeta, 1.0)
    assert mid < 0.02
    assert fc.reflection(z, IMP.zeta, 1e-5) == pytest.approx(fc.reflection(s, IMP.zeta, 1e-5),
                                                              rel=1e-3)


# --- validation ---------------------------------------------------------------------------
@pytest.mark.parametrize("field", ["high_pass", "low_pass", "speed_filter"])
@pytest.mark.parametrize("value", [0.0, -1.0])
def test_filter_time_constants_must_be_positive(field, value):
    with pytest.raises(ControllerError, match=field) as e:
        ZTorque.rule(IMP, **{field: value})
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("value", [0.0, -5.0])
def test_torque_limit_must_be_positive(value):
    for name in fc.rules():
        with pytest.raises(ControllerError, match="torque_limit must be > 0"):
            fc.make_rule(name, IMP, torque_limit=value)


@pytest.mark.parametrize("f_c", [0.0, -0.1, 25.0, 30.0])
def test_tuning_frequency_inside_zero_nyquist(f_c):
    with pytest.raises(ControllerError, match=r"tuning_frequency must be in \(0, 25\) Hz"):
        fc.check_tuning_frequency(f_c, dt=0.02)
    with pytest.raises(ControllerError, match="tuning_frequency"):
        SoftTorque.rule(fc.StringImpedance(IMP.zeta, f_c, 9.58), dt=0.02)
    assert fc.check_tuning_frequency(24.9, dt=0.02) == 24.9


def test_other_refusals_are_input_errors():
    with pytest.raises(ControllerError, match="compensation"):
        SoftTorque.rule(IMP, compensation=1.0)
    with pytest.raises(InputError, match="controller must be one of"):
        fc.make_rule("zorque", IMP)
    with pytest.raises(ControllerError, match="pi: unknown option 'high_pass'; allowed: "
                                              "kp_factor, ki_per_inertia, torque_limit"):
        fc.make_rule("pi", IMP, high_pass=5.0)
    with pytest.raises(ControllerError, match="f must be"):
        fc.reflection(StiffPI.rule(IMP), IMP.zeta, [0.0, 1.0])
    with pytest.raises(ControllerError, match="observer_poles"):
        ob.design_luenberger(ob.string_model(Chain.from_lumped(S)), poles=[-1, -2, -3, 0.5])
    assert issubclass(ControllerError, ValueError)


# --- the observer ---------------------------------------------------------------------------
def test_observer_model_is_the_lumped_string():
    model = ob.string_model(Chain.from_lumped(S))
    a, b, c = rf.observer_matrices(ref.model_from(PARAMS))
    np.testing.assert_allclose(model.A, a, rtol=1e-15, atol=0)
    np.testing.assert_array_equal(model.B, b)
    np.testing.assert_array_equal(model.C, c)
    assert model.omega1 == pytest.approx(0.85, rel=1e-12)


def test_observer_model_of_a_chain_matches_its_rhs():
    """On the 5 km chain, A x + B u for x from a random chain state equals the twist and
    speed derivatives of M θ'' + C θ' + K θ = e0 u + eN d (Chain.matrices())."""
    chain = LAND.string.chain()
    model = ob.string_model(chain)
    rng = np.random.default_rng(3)
    n = chain.inertia.size
    th, w = rng.normal(size=n) * 1e-2, rng.normal(size=n)
    u, d = 1234.0, -567.0
    mm, kk, cc = chain.matrices()
    f = np.zeros(n)
    f[0], f[-1] = u, d
    acc = np.linalg.solve(mm, f - kk @ th - cc @ w)
    want = np.concatenate([w[:-1] - w[1:], acc, [0.0]])
    got = model.A @ model.from_chain_state(np.concatenate([th, w]), d) + model.B * u
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * np.max(np.abs(want)))
    assert np.all(ob.design_kalman(model).poles.real < 0)


def test_luenberger_places_the_documented_poles():
    o = ob.design_observer(Chain.from_lumped(S))
    want = -2 * 0.85 * np.array([1.0, 1.25, 1.5, 1.75])
    np.testing.assert_allclose(np.sort(o.poles.real), np.sort(want), rtol=1e-9)
    np.testing.assert_allclose(o.poles.imag, 0, atol=1e-9)
    assert o.rate == pytest.approx(1.7, rel=1e-9)


def test_kalman_gain_solves_the_filter_riccati_equation():
    model = ob.string_model(Chain.from_lumped(S))
    o = ob.design_kalman(model)
    r = np.diag([ob.SPEED_NOISE ** 2, ob.TORQUE_NOISE ** 2])
    # L = P Cᵀ R⁻¹ and A P + P Aᵀ − P Cᵀ R⁻¹ C P + Q = 0 with Q = G diag(qu, qd) Gᵀ
    p = o.L @ r @ np.linalg.pinv(model.C.T)
    g = np.zeros((4, 2))
    g[:, 0] = model.B
    g[3, 1] = 1.0
    q = g @ np.diag([ob.MOTOR_TORQUE_NOISE, ob.BIT_TORQUE_WALK]) @ g.T
    p = scipy.linalg.solve_continuous_are(model.A.T, model.C.T, q, r)
    np.testing.assert_allclose(o.L, p @ model.C.T @ np.linalg.inv(r), rtol=1e-12)
    res = model.A @ p + p @ model.A.T - p @ model.C.T @ np.linalg.inv(r) @ model.C @ p + q
    assert np.max(np.abs(res)) < 1e-6 * np.max(np.abs(q))
    assert np.all(o.poles.real < 0)


@pytest.mark.parametrize("method", ["luenberger", "kalman"])
def test_observer_converges_at_its_designed_rate(method):
    """Plant (the lumped string under a PD law, a constant bit torque: the observer's model is
    exact) and observer integrated together by solve_ivp from a wrong estimate. The error
    must follow expm((A − LC) t) e(0), and its component on the slowest pole's left
    eigenvector must decay exactly at the designed rate."""
    o = ob.design_observer(Chain.from_lumped(S), method)
    t0 = 3000.0
    m = ref.model_from(PARAMS)
    plant = ref.Model(m.I, m.I0, m.k, m.c, lambda w, wob: -t0)
    loop = rf.FieldLoop(plant, "pd-observed", control=ref.Control(kP1=100.0, kD1=10.0),
                        gain=o.L)
    y0 = np.zeros(8)
    y0[4:] = [0.01, 0.5, -1.0, 500.0]   # true: (0, 0, 0, −3000)
    sol = rf.solve(loop, 60.0, 245.0, duration=12.0, y0=y0, method="DOP853", rtol=1e-12,
                   atol=1e-12)
    t = np.linspace(0, 12, 121)
    y = sol.state(t)
    err = y[4:] - np.vstack([y[0] - y[1], y[2], y[3], np.full(t.size, -t0)])
    pred = np.array([scipy.linalg.expm(o.F * ti) @ err[:, 0] for ti in t]).T
    scale = np.array([[1e-2], [1.0], [1.0], [1e3]])
    assert np.max(np.abs(err - pred) / scale) < 1e-8 * np.max(np.abs(err[:, :1] / scale))
    lam, left = scipy.linalg.eig(o.F, left=True, right=False)
    j = np.argmax(lam.real)
    assert abs(lam[j].imag) < 1e-9 and -lam[j].real == pytest.approx(o.rate)
    c = np.abs(left[:, j].conj() @ err)
    slope = np.polyfit(t[10:], np.log(c[10:]), 1)[0]
    assert slope == pytest.approx(-o.rate, rel=2e-5)  # measured 4e-6 (Luenberger)
    assert np.linalg.norm(err[:, -1] / scale[:, 0]) < 1e-4 * np.linalg.norm(err[:, 0] / scale[:, 0])


def test_noisy_measurements_reach_the_estimate_through_the_observer_filter():
    """Sinusoidal measurement noise n(t) = n̂ sin(ω t) on (w0, T_pipe) of a linear plant: the
    error e = x̂ − x obeys e' = F e + L n, so once the start has decayed it is
    Im[(jω − F)⁻¹ L n̂ e^{jωt}] (closed form)."""
    o = ob.design_observer(Chain.from_lumped(S))
    m = ref.model_from(PARAMS)
    plant = ref.Model(m.I, m.I0, m.k, m.c, lambda w, wob: -3000.0)
    amp, om = np.array([0.05, 200.0]), 3.0
    loop = rf.FieldLoop(plant, "pd-observed", control=ref.Control(kP1=100.0, kD1=10.0),
                        gain=o.L, noise=lambda t: amp * math.sin(om * t))
    y0 = np.zeros(8)
    y0[7] = -3000.0
    sol = rf.solve(loop, 60.0, 245.0, duration=16.0, y0=y0, method="DOP853", rtol=1e-11,
                   atol=1e-11)
    t = np.linspace(12, 16, 41)
    y = sol.state(t)
    err = y[4:] - np.vstack([y[0] - y[1], y[2], y[3], np.full(t.size, -3000.0)])
    h = np.linalg.solve(1j * om * np.eye(4) - o.F, o.L @ amp)
    want = np.imag(h[:, None] * np.exp(1j * om * t))
    scale = np.abs(h)[:, None]
    # measured 1.4e-8: the start's remainder, e^{-1.7 * 12} of it, and the tolerances
    assert np.max(np.abs(err - want) / scale) < 5e-8
    assert abs(h[2]) > 0.01   # the bit-speed estimate does feel the noise


def test_s3_with_the_observed_bit_speed_at_stick_slip():
    """S3 (kP = 100, kD = 10, kW = 10 on the bit speed, 60 RPM, 245 kN: stick-slip) with the
    Luenberger estimate instead of the bit speed: the limit cycle is kept (SSS within 3e-3
    of the measured loop's; measured 9.2e-4) and the estimation error is small next to the
    cycle's range (RMS 0.29 rad/s of 24)."""
    o = ob.design_observer(Chain.from_lumped(S))
    ctl = ref.Control(kP1=100.0, kD1=10.0, kW=10.0, wob_source="bit")
    m = ref.model_from(PARAMS)
    meas = ref.solve(ref.Model(m.I, m.I0, m.k, m.c, m.torque, ctl), 60.0, 245.0,
                     duration=100.0)
    obs = rf.solve(rf.FieldLoop(m, "pd-observed", control=ctl, gain=o.L), 60.0, 245.0,
                   duration=100.0, method="DOP853", rtol=1e-10, atol=1e-10)
    s = obs.series(np.linspace(50, 100, 2001))
    rms = np.sqrt(np.mean((s["bit_speed_estimate"] - s["bit_speed"]) ** 2))
    assert obs.sss() > 1.5
    assert abs(obs.sss() - meas.sss()) < 3e-3
    assert rms < 1.0 and rms > 0.05   # not exact: the bit law is not a random walk


# --- compiled parts -------------------------------------------------------------------------
# The controllers' and the observer's compiled records are evaluated through the engine's own
# right-hand side (stickslip.engine.linearize.loop_rates: the loop's rates at given states,
# with the motor torque, weight-on-bit and bit torque of each row) and checked against numpy
# versions of the same formulas. State of the lumped loop: (th0, thb, w0, wb, controller
# states, estimator states), angles as deviations from w_ref t.
RNG = np.random.default_rng(12)


def _sat(t, tmax):
    return np.clip(t, -tmax, tmax)


def _lumped(i0):
    """The study's string with top-drive inertia ``i0``."""
    return Parameters(string=DrillString(inertia_top=float(i0)))


def _pipe(z):
    return S.stiffness * (z[:, 0] - z[:, 1]) + S.damping * (z[:, 2] - z[:, 3])


@pytest.mark.parametrize("tmax", [math.inf, 2000.0])
@pytest.mark.slow
def test_compiled_pi_and_softtorque(tmax):
    """PI: T = sat(Kp e + Ki q), q' = e, node 0 driven by T (20 random gains, one batch);
    SoftTorque: the motor gives P + I_comp w0' with I0 w0' = T − T_pipe, solved (numpy) for
    20 random rules (gains, compensation, top-drive inertia)."""
    k = 20
    kp, ki = RNG.uniform(1, 1e4, k), RNG.uniform(0, 1e3, k)
    wr = RNG.uniform(1, 20, k)
    z = RNG.normal(size=(k, 5)) * [1, 1, 10, 10, 1]
    law = FieldLaw("pi", {"torque_limit": tmax}, np.c_[kp, ki])
    dz, out = loop_rates(law, PARAMS, wr, 245.0, z)
    e = wr - z[:, 2]
    np.testing.assert_allclose(out[:, 0], _sat(kp * e + ki * z[:, 4], tmax), rtol=1e-14)
    np.testing.assert_array_equal(dz[:, 4], e)
    np.testing.assert_allclose(dz[:, 2], (out[:, 0] - _pipe(z)) / S.inertia_top, rtol=1e-12,
                               atol=1e-12 * np.abs(_pipe(z)).max() / S.inertia_top)
    if tmax < math.inf:
        assert np.any(np.abs(out[:, 0]) == tmax)            # the limit is exercised
        assert np.any(np.abs(out[:, 0]) < tmax)
    for _ in range(k):
        i0 = RNG.uniform(1, 100)
        opts = {"kp_factor": RNG.uniform(0.1, 30), "compensation": RNG.uniform(0, 0.9),
                "f_c": RNG.uniform(0.01, 1.0), "torque_limit": tmax}
        params = _lumped(i0)
        law = FieldLaw("softtorque", opts)
        r = law.rules(params)[0]
        assert r.inertia_top == i0 and r.inertia_comp == pytest.approx(opts["compensation"] * i0)
        z = RNG.normal(size=(1, 5)) * [1, 1, 10, 10, 1]
        wr = RNG.uniform(1, 20)
        dz, out = loop_rates(law, params, wr, 245.0, z)
        tp = _pipe(z)[0]
        p = r.kp * (wr - z[0, 2]) + r.ki * z[0, 4]
        sol = np.linalg.solve([[1.0, -r.inertia_comp], [-1.0, i0]], [p, -tp])   # (T, w0')
        assert out[0, 0] == pytest.approx(_sat(sol[0], tmax), rel=1e-12, abs=1e-9)
        assert dz[0, 4] == wr - z[0, 2]
        if abs(sol[0]) < tmax:   # unsaturated: the top-drive accelerates as solved
            assert dz[0, 2] == pytest.approx(sol[1], rel=1e-9, abs=1e-9 * abs(tp) / i0)


@pytest.mark.slow
def test_compiled_ztorque():
    """e = w_ref − w_f − (g/ζ)(y_lp − y_hp), q' = e, w_f' = (w0 − w_f)/T_w,
    y_lp' = (T_pipe − y_lp)/T_lp, y_hp' = (y_lp − y_hp)/T_hp, T = sat(Kp e + Ki q), for 20
    random rules (gains, ζ, filters, factor, with and without a limit) and states."""
    for _ in range(20):
        opts = {"kp_factor": RNG.uniform(0.01, 30), "ki_per_inertia": RNG.uniform(0, 100),
                "torque_limit": RNG.choice([math.inf, 3e3]), "zeta": RNG.uniform(10, 1e3),
                "impedance_factor": RNG.uniform(0.1, 3), "high_pass": RNG.uniform(1, 20),
                "low_pass": RNG.uniform(1e-3, 1e-2), "speed_filter": RNG.uniform(1e-3, 1e-2)}
        law = FieldLaw("ztorque", opts)
        r = law.rules(PARAMS)[0]
        assert (r.zeta, r.high_pass, r.impedance_factor) == (opts["zeta"], opts["high_pass"],
                                                             opts["impedance_factor"])
        z = np.zeros((1, 8))
        z[0, :4] = RNG.normal(size=4) * [1, 1, 10, 10]
        z[0, 4:] = RNG.normal(size=4) * [1, 10, 5e3, 5e3]
        wr = RNG.normal() * 10
        dz, out = loop_rates(law, PARAMS, wr, 245.0, z)
        x, tp = z[0, 4:], _pipe(z)[0]
        e = wr - x[1] - r.impedance_factor / r.zeta * (x[2] - x[3])
        np.testing.assert_allclose(dz[0, 4:], [e, (z[0, 2] - x[1]) / r.speed_filter,
                                               (tp - x[2]) / r.low_pass,
                                               (x[2] - x[3]) / r.high_pass], rtol=1e-12)
        assert out[0, 0] == pytest.approx(_sat(r.kp * e + r.ki * x[0], r.torque_limit),
                                          rel=1e-12)
    with pytest.raises(InputError, match="controller must be one of pi, softtorque, ztorque"):
        FieldLaw("zorque", {})


def test_pack_layouts():
    """The compiled records' numbers, by name, and the controllers' states in the loop's
    state (after the 2n node coordinates)."""
    z = ZTorque.rule(IMP, torque_limit=4e4)
    s = SoftTorque.rule(IMP, compensation=0.25)
    p = StiffPI.rule(IMP, torque_limit=None)
    laws = {"ztorque": FieldLaw("ztorque", {"torque_limit": 4e4}),
            "softtorque": FieldLaw("softtorque", {"compensation": 0.25}),
            "pi": FieldLaw("pi", {"torque_limit": None})}
    vals, states = {}, {}
    for name, law in laws.items():
        system = system_for(law, PARAMS)
        vals[name] = system.top.values(1, layout=system.layout())
        states[name] = system.layout()["top"]
    assert vals["ztorque"] == {"kp": z.kp, "ki": z.ki, "tmax": 4e4, "g_zeta": 1 / IMP.zeta,
                               "inv_hp": 0.1, "inv_lp": 1e3, "inv_w": 1e3, "x0": 4}
    assert vals["softtorque"] == {"kp": s.kp, "ki": s.ki, "tmax": 50e3, "i0": 9.58,
                                  "ic": 0.25 * 9.58, "x0": 4}
    assert vals["pi"] == {"kp": p.kp, "ki": p.ki, "tmax": np.inf, "x0": 4}
    assert [states[k] for k in ("pi", "softtorque", "ztorque")] == [(4, 5), (4, 5), (4, 8)]
    assert [len(field_part(laws[k], PARAMS).states) for k in ("pi", "softtorque", "ztorque")] \
        == [1, 1, 4]


@pytest.mark.slow
def test_engine_views_slice_the_case_state():
    """On the 5 km chain (n nodes) the controller reads the top-drive speed z[n] and the
    surface pipe torque, and writes its rates to z[2n:]; the observer's rates (lumped
    string, engine scaling) are F x̂ + B T + L (w0, T_pipe) over z[4:]; SoftTorque solves
    node 0's balance with the node-0 inertia the engine integrates (refused below I_comp)."""
    chain = LAND.chain()
    n = chain.inertia.size
    law = FieldLaw("ztorque", {"torque_limit": None})
    r = law.rules(LAND)[0]
    z = RNG.normal(size=(1, 2 * n + 4))
    z[0, 2 * n:] *= [1, 1, 1e4, 1e4]
    dz, out = loop_rates(law, LAND, 6.0, 123.0, z)
    x = z[0, 2 * n:]
    tp = chain.stiffness[0] * (z[0, 0] - z[0, 1]) + chain.damping[0] * (z[0, n] - z[0, n + 1])
    e = 6.0 - x[1] - r.impedance_factor / r.zeta * (x[2] - x[3])
    np.testing.assert_allclose(dz[0, 2 * n:], [e, (z[0, n] - x[1]) / r.speed_filter,
                                               (tp - x[2]) / r.low_pass,
                                               (x[2] - x[3]) / r.high_pass], rtol=1e-12)
    assert out[0, 0] == pytest.approx(r.kp * e + r.ki * x[0], rel=1e-12)
    np.testing.assert_allclose(dz[0, :n], z[0, n:2 * n] - 6.0, rtol=1e-15)
    o = ob.engine_observer(Chain.from_lumped(S))
    law = get_strategy("s3-observed").law({"kP": 100.0, "kD": 10.0, "kW": 10.0})
    z = RNG.normal(size=(1, 8))
    dz, out = loop_rates(law, PARAMS, 6.0, 245.0, z)
    np.testing.assert_allclose(dz[0, 4:], o.rhs(z[0, 4:], out[0, 0], [z[0, 2], _pipe(z)[0]]),
                               rtol=1e-12)
    s = SoftTorque.rule(IMP, compensation=0.5)
    lay = {"top": (4, 5)}
    assert SoftTorqueController([s], node0_inertia=12.0).values(1, layout=lay)["i0"] == 12.0
    with pytest.raises(ValueError, match="node0_inertia"):
        SoftTorqueController([s], node0_inertia=4.0).values(1, layout=lay)


@pytest.mark.slow
def test_compiled_observer_update_and_estimates():
    """The observer on the 5 km chain (the engine's Kalman design, its scaling) under S4:
    its rates F x̂ + B T + L (w0, T_pipe), and the estimates the law and the actuator read:
    the bit speed x̂[2n − 2] and the bit angle th0 − Σ of the estimated twists."""
    chain = LAND.chain()
    n = chain.inertia.size
    o = ob.engine_observer(chain)
    assert o.method == "kalman"
    m = o.F.shape[0]
    g = {"kP1": 300.0, "kP2": 40.0, "kD1": 20.0, "kD2": 7.0, "kW": 0.05}
    law = get_strategy("s4-observed").law(g)
    wr, wob = 6.0, 123.0
    z = RNG.normal(size=(1, 2 * n + m))
    z[0, n:2 * n] += wr
    z[0, 2 * n:] = RNG.normal(size=m)
    z[0, 2 * n + n - 1:2 * n + 2 * n - 1] += wr    # estimated speeds near w_ref
    dz, out = loop_rates(law, LAND, wr, wob, z)
    xh = z[0, 2 * n:]
    tp = chain.stiffness[0] * (z[0, 0] - z[0, 1]) + chain.damping[0] * (z[0, n] - z[0, n + 1])
    want = o.rhs(xh, out[0, 0], [z[0, n], tp])
    np.testing.assert_allclose(dz[0, 2 * n:], want, rtol=1e-10,
                               atol=1e-10 * np.max(np.abs(want)))
    wb_hat = xh[o.model.bit_speed_index]
    thb_hat = z[0, 0] - xh[:n - 1].sum()
    t = (-g["kP1"] * z[0, 0] - g["kP2"] * thb_hat + g["kD1"] * (wr - z[0, n])
         + g["kD2"] * (wr - wb_hat))
    assert out[0, 0] == pytest.approx(t, rel=1e-12)
    w = wob + g["kW"] * (wb_hat - wr)
    assert abs(w / wob - 1) < 0.2                  # inside the actuator's limit
    assert out[0, 1] == pytest.approx(w * 1e3, rel=1e-12)


WOUND = 70.0  # rad of twist: 19 kN·m, past the law's 17.3 kN·m peak, so the bit slips at once


# tolerances: ~4x the measured errors (relative to the series' range), which are RK4's at dt
# (measured bit/top: softtorque 2.1e-8/8.4e-6, ztorque 1.2e-10/8.4e-7, pi 4.0e-8/2.4e-5; the
# top's errors are in the first steps, |λ dt| = 0.34 on the top-drive's fast pole)
@pytest.mark.parametrize("name,options,duration,dt,tol_bit,tol_top", [
    ("softtorque", {"compensation": 0.3}, 10.0, 1e-3, 1e-7, 4e-5),
    ("ztorque", {}, 4.0, 1e-4, 5e-10, 4e-6),
    ("pi", {"torque_limit": 20e3}, 4.0, 1e-4, 2e-7, 1e-4)])
def test_compiled_parts_in_a_loop_follow_the_reference(name, options, duration, dt, tol_bit,
                                                       tol_top):
    """The engine's RK4 at the fixed step dt (dt_max; recorded every step) against the Radau
    reference of the same closed loop (60 RPM, 245 kN) from a wound-up pipe (the top-drive
    at w_ref, the bit at rest, the filters at the pipe's torque): the bit's slip and the
    controller's answer to it. From rest the soft loops take tens of seconds to break the
    bit free on the study's string."""
    rule = fc.make_rule(name, IMP, **options)
    law = FieldLaw(name, options)
    assert law.rules(PARAMS) == [rule]
    wr = 60.0 * ref.RPM
    y0 = np.zeros(4 + len(field_part(law, PARAMS).states))
    y0[[0, 2]] = WOUND, wr
    if name == "ztorque":
        tpipe = S.stiffness * WOUND + S.damping * wr
        y0[5:8] = wr, tpipe, tpipe
    st = SimSettings(duration=duration, integrator="rk4", dt_max=dt, early_exit=False)
    cases = prepare(60.0, 245.0, control=law, settings=st)
    (idx, prep), = cases.groups
    assert prep.dt[0] == dt            # the step is dt_max, below the stable step's bound
    cases = Cases([(idx, dataclasses.replace(prep, z0=y0[None, :]))], 1)
    rc, t = cases.recording(duration, dt)
    assert rc.dt[0] == pytest.approx(dt, rel=1e-12)
    *_, rec = record_cases(rc, st, t.size, workers=1)
    wb = rec[0, :, CHANNELS.index("bit_speed")]
    wt = rec[0, :, CHANNELS.index("top_speed")]
    sol = rf.solve(rf.loop_from_rule(ref.model_from(PARAMS), rule), 60.0, 245.0,
                   duration=duration, y0=y0)
    s = sol.series(t)
    assert np.ptp(s["bit_speed"]) > 1.0
    eb = np.max(np.abs(wb - s["bit_speed"])) / np.ptp(s["bit_speed"])
    et = np.max(np.abs(wt - s["top_speed"])) / np.ptp(s["top_speed"])
    assert eb < tol_bit and et < tol_top


# --- the reference against itself and tests/reference.py -----------------------------------
DURATION = 100.0


@pytest.mark.slow
def test_reference_pi_is_the_study_pd_law():
    """From rest, ∫(w_ref − w0) dt = w_ref t − th0: the PI (no limit) is the study's law with
    kP1 = Ki, kD1 = Kp. Two independent implementations (integrator state, Radau; angle,
    DOP853) at a stick-slip point."""
    m = ref.model_from(PARAMS)
    pi = StiffPI(kp=500.0, ki=2e3, inertia_top=m.I0, torque_limit=None)
    a = rf.solve(rf.loop_from_rule(m, pi), 60.0, 245.0, duration=DURATION)
    b = ref.solve(ref.Model(m.I, m.I0, m.k, m.c, m.torque, ref.Control(kP1=2e3, kD1=500.0)),
                  60.0, 245.0, duration=DURATION)
    t = np.linspace(0, DURATION, 2001)
    sa, sb = a.series(t), b.series(t)
    assert np.ptp(sb["bit_speed"]) > 20
    assert np.max(np.abs(sa["bit_speed"] - sb["bit_speed"])) < 1e-7 * np.ptp(sb["bit_speed"]) * 4
    assert a.sss() == pytest.approx(b.sss(), abs=1e-8)


def test_reference_inertia_compensation_is_a_lighter_top_drive():
    """Unsaturated, SoftTorque with I_comp is the PI on a top-drive of inertia I0 − I_comp."""
    m = ref.model_from(PARAMS)
    st = SoftTorque.rule(IMP, compensation=0.3, torque_limit=None)
    a = rf.solve(rf.loop_from_rule(m, st), 60.0, 245.0, duration=DURATION)
    light = ref.Model(m.I, m.I0 - st.inertia_comp, m.k, m.c, m.torque)
    b = rf.solve(rf.FieldLoop(light, "pi", st.kp, st.ki), 60.0, 245.0, duration=DURATION)
    t = np.linspace(0, DURATION, 2001)
    sa, sb = a.series(t), b.series(t)
    assert np.max(np.abs(sa["bit_speed"] - sb["bit_speed"])) < 1e-6
    assert np.max(np.abs(sa["top_speed"] - sb["top_speed"])) < 1e-6


@functools.cache
def _imposed_sss():
    return ref.solve(ref.model_from(PARAMS), 60.0, 245.0, duration=DURATION).sss()


@pytest.mark.slow
def test_reference_stiff_pi_approaches_imposed_speed():
    """Kp = 100 ζ, 1000 ζ (no limit): SSS → the imposed-speed SSS (tests/reference.py) like
    1/Kp (measured differences −0.0251, −0.00277: a ratio of 9.1)."""
    m = ref.model_from(PARAMS)
    d = []
    for f in (100.0, 1000.0):
        r = StiffPI.rule(IMP, kp_factor=f, torque_limit=None)
        d.append(rf.solve(rf.loop_from_rule(m, r), 60.0, 245.0, duration=DURATION).sss()
                 - _imposed_sss())
    assert _imposed_sss() > 1.5
    assert abs(d[1]) < 1e-2
    assert 5 < d[0] / d[1] < 20


# --- the figure, and computation without plotting -------------------------------------------
def test_reflection_figure(tmp_path):
    from stickslip.plotting.field import plot_reflection
    path = tmp_path / "r.png"
    rules = {n: fc.make_rule(n, IMP) for n in fc.rules()}
    plot_reflection(rules, IMP.zeta, IMP.f_c, path=path)
    assert path.stat().st_size > 10_000
    assert [p.name for p in tmp_path.iterdir()] == ["r.png"]


@pytest.mark.slow
def test_computation_does_not_import_plotting():
    import subprocess
    import sys
    code = ("import sys, stickslip.control.field, stickslip.control.observer, stickslip.parts, "
            "stickslip.engine.linearize, stickslip.models.linear;"
            "sys.exit('matplotlib' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


# --- steady rotation and linearisation ------------------------------------------------------
def _steady(rule, rpm, wob):
    m = ref.model_from(PARAMS)
    wr = rpm * ref.RPM
    tau = -PARAMS.bit_rock.torque(wr, wob)
    y = np.concatenate([[tau / m.k, 0.0, wr, wr], cf.field_steady_states(rule, tau)])
    if rule.kind == "ztorque":
        y[5] = wr          # w_f is returned as its deviation from w_ref
    return m, wr, y


RULE_CASES = [("pi", {}), ("softtorque", {"compensation": 0.4}), ("ztorque", {})]


@pytest.mark.parametrize("name,options", RULE_CASES)
def test_steady_states_balance_the_reference(name, options):
    """The closed form's steady states (tests/closed_forms.field_steady_states) balance the
    reference's right-hand side at 100 RPM; the package's generic equilibrium
    (models.systems.equilibrium, Newton on the engine's rates) is the closed form's and
    balances the reference too (at t = 0 deviation and absolute angles agree)."""
    rule = fc.make_rule(name, IMP, **options)
    m, wr, y = _steady(rule, 100.0, 245.0)
    ref_rhs = rf._Rhs(rf.loop_from_rule(m, rule), wr, 245.0)
    f = ref_rhs(0.0, y)
    np.testing.assert_allclose(f[:2], [wr, wr], rtol=1e-15)
    scale = np.abs(y[4:]).max()
    assert np.max(np.abs(f[2:])) < 1e-12 * scale
    law = FieldLaw(name, options)
    assert law.rules(PARAMS) == [rule]
    got = equilibrium(law, PARAMS, wr, 245.0)
    want = cf.field_equilibrium(Chain.from_lumped(S), rule, PARAMS.bit_rock.torque(wr, 245.0),
                                wr)
    # measured 0 for all three (bit for bit: Newton on the affine tangent loop)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=0)
    f = ref_rhs(0.0, got)
    np.testing.assert_allclose(f[:2], [wr, wr], rtol=1e-15)
    assert np.max(np.abs(f[2:])) < 1e-12 * scale


@pytest.mark.parametrize("name,options", RULE_CASES)
def test_loop_jacobian_eigenvalues_are_the_reference_rhs(name, options):
    """Central differences of the reference's right-hand side (absolute angles: one extra
    eigenvalue 0, the rigid turn) against the closed-form Jacobian in twist coordinates
    (tests/closed_forms.field_loop_jacobian), at 60 RPM; the package's generic Jacobian
    (models.linear.jacobian_rows: the bit angle relative to the top-drive's, speeds,
    states) is the closed form's in those coordinates."""
    rule = fc.make_rule(name, IMP, **options)
    m, wr, y = _steady(rule, 60.0, 245.0)
    f = rf._Rhs(rf.loop_from_rule(m, rule), wr, 245.0)
    jac = np.zeros((y.size, y.size))
    for i in range(y.size):
        h = 1e-6 * max(1.0, abs(y[i]))
        dy = np.zeros(y.size)
        dy[i] = h
        jac[:, i] = (f(0.0, y + dy) - f(0.0, y - dy)) / (2 * h)
    lam = cf.field_loop_jacobian(Chain.from_lumped(S), rule, PARAMS.bit_rock.slope(wr, 245.0))
    want = np.sort_complex(np.linalg.eigvals(jac))
    got = np.sort_complex(np.concatenate([np.linalg.eigvals(lam), [0.0]]))
    # measured 2.0e-10 (relative, absolute below 1): the central differences' error
    assert np.max(np.abs(got - want) / np.maximum(np.abs(want), 1.0)) < 1e-9
    gen = jacobian_rows(PARAMS, FieldLaw(name, options), wr, 245.0)
    t = cf.twist_coordinates(2, lam.shape[0] - 3)
    closed = np.linalg.solve(t, lam @ t)
    # measured 9.4e-12 for all three (entry by entry, relative to the largest entry of its
    # row; 3.1e-11 relative to the entry itself): the central differences' rounding
    err = np.abs(gen - closed) / np.abs(closed).max(axis=1, keepdims=True)
    assert err.max() < 1e-9
    np.testing.assert_array_equal(gen == 0, closed == 0)   # the same structure


# measured max |δ − expm(J t) δ0| / max |δ| over 30 s at ε = 1e-4: pi 2.8e-3, softtorque
# 7.4e-4, ztorque 1.3e-3; at ε = 1e-3 ten times more (first order in ε: the nonlinearity)
@pytest.mark.parametrize("name,options,tol", [("pi", {}, 1e-2),
                                              ("softtorque", {"compensation": 0.4}, 3e-3),
                                              ("ztorque", {}, 5e-3)])
def test_small_perturbations_follow_the_linearisation(name, options, tol):
    """From the steady rotation at 60 RPM, 245 kN (linearly unstable for all three), the bit
    speed raised by ε w_ref: the reference's deviation follows expm(J t) δ(0), with an error
    first order in ε."""
    rule = fc.make_rule(name, IMP, **options)
    m, wr, y = _steady(rule, 60.0, 245.0)
    jac = cf.field_loop_jacobian(Chain.from_lumped(S), rule, PARAMS.bit_rock.slope(wr, 245.0))
    assert np.max(np.linalg.eigvals(jac).real) > 0.03
    t = np.linspace(0, 30, 61)
    errs = []
    for eps in (1e-4, 1e-3):
        y0 = y.copy()
        y0[3] += eps * wr
        sol = rf.solve(rf.loop_from_rule(m, rule), 60.0, 245.0, duration=30.0, y0=y0,
                       rtol=1e-12, atol=1e-13)
        red = lambda a: np.vstack([a[0] - a[1], a[2:]])  # noqa: E731
        d = red(sol.state(t)) - red(y[:, None])
        pred = np.array([scipy.linalg.expm(jac * ti) @ d[:, 0] for ti in t]).T
        errs.append(np.max(np.abs(d - pred) / np.max(np.abs(d), axis=1)[:, None]))
    assert errs[0] < tol
    assert 7 < errs[1] / errs[0] < 13


def test_no_steady_rotation_without_integral_action_or_past_the_limit():
    """The closed form refuses by name; the generic equilibrium has NaN rows there (and a
    finite one just inside the limit), and init=steady is refused."""
    with pytest.raises(NoEquilibriumError, match="ki"):
        cf.field_steady_states(StiffPI(kp=1e3, ki=0.0, inertia_top=9.58), 5e3)
    with pytest.raises(NoEquilibriumError, match="torque_limit"):
        cf.field_steady_states(StiffPI.rule(IMP, torque_limit=4e3), 5e3)
    wr = 60.0 * ref.RPM
    tau = -PARAMS.bit_rock.torque(wr, 245.0)            # 6.9 kN·m
    for limit, finite in ((0.99 * tau, False), (1.01 * tau, True)):
        z = equilibrium(FieldLaw("pi", {"torque_limit": limit}), PARAMS, wr, 245.0)
        assert np.all(np.isfinite(z)) == finite and np.all(np.isnan(z)) != finite
    z = equilibrium(FieldLaw("pi", {}, [[1e3, 0.0], [1e3, 10.0]]), PARAMS, [wr, wr],
                    [245.0, 245.0])
    assert np.all(np.isnan(z[0])) and np.all(np.isfinite(z[1]))
    assert z[1, 4] == pytest.approx(tau / 10.0, rel=1e-9)
    with pytest.raises(NoEquilibriumError, match="integral action"):
        prepare(60.0, 245.0, control=FieldLaw("pi", {}, [[1e3, 0.0]]), init="steady",
                settings=SimSettings(duration=1.0))


@pytest.mark.parametrize("method", ["luenberger", "kalman"])
@pytest.mark.parametrize("law", [
    {"kP1": 100.0, "kD1": 10.0, "kW": 10.0, "wob_source": "bit"},                 # S3
    {"kP1": 300.0, "kP2": 50.0, "kD1": 20.0, "kD2": 5.0, "kW": 3.0, "wob_source": "bit"}])
def test_observed_pd_jacobian_is_the_reference_rhs(method, law):
    """S3 / S4 with the observed bit speed (and angle): the closed loop's Jacobian including
    the observer's 4 states, against central differences of the reference's right-hand side
    at the steady rotation (60 RPM, 245 kN; at t = 0 absolute and deviation angles agree)."""
    o = ob.design_observer(Chain.from_lumped(S), method)
    m = ref.model_from(PARAMS)
    ctl = ref.Control(**law)
    wr, wob = 60.0 * ref.RPM, 245.0
    tau = -PARAMS.bit_rock.torque(wr, wob)
    ph0 = -tau * (1 - ctl.kP2 / m.k) / (ctl.kP1 + ctl.kP2)      # model.md §6.1
    y = np.array([ph0, ph0 - tau / m.k, wr, wr, tau / m.k, wr, wr, -tau])
    f = rf._Rhs(rf.FieldLoop(m, "pd-observed", control=ctl, gain=o.L), wr, wob)
    assert np.max(np.abs(f(0.0, y)[2:])) < 1e-9 * tau
    jac = np.zeros((8, 8))
    for i in range(8):
        h = 1e-6 * max(1.0, abs(y[i]))
        dy = np.zeros(8)
        dy[i] = h
        jac[:, i] = (f(0.0, y + dy) - f(0.0, y - dy)) / (2 * h)
    got = cf.observed_pd_jacobian(Chain.from_lumped(S), o, bit_slope=PARAMS.bit_rock.slope(wr, wob),
                                  bit_dwob=PARAMS.bit_rock.dtorque_dwob(wr, wob), **law)
    # measured 1.5e-10 of the largest entry (the central differences' error)
    assert np.max(np.abs(got - jac)) < 1e-9 * np.max(np.abs(jac))


# --- `stickslip reflection`: the figure and table of |R(f)| ------------------------------------

def test_reflection_command_json_is_the_closed_form(capsys, tmp_path):
    """`reflection --json` on the 5 km well: every curve equals |(Z_TD - ζ)/(Z_TD + ζ)| of
    the rule set on that string, and SoftTorque's minimum sits at f_c (its reactance cancels
    there), where it is (4 - 1)/(4 + 1) = 0.6; the PNG is written where pointed."""
    import json
    from pathlib import Path

    from stickslip import cli
    from stickslip.control.field import make_rule, reflection, string_impedance
    from stickslip.models.parameters import Parameters

    cfg = Path(__file__).resolve().parents[1] / "examples" / "land_well_5km.toml"
    png = tmp_path / "r.png"
    assert cli.main(["reflection", "--config", str(cfg), "--json", "--plot", str(png)]) == 0
    d = json.loads(capsys.readouterr().out)
    imp = string_impedance(Parameters.from_toml(cfg).string)
    f = np.asarray(d["frequencies_hz"])
    assert d["zeta"] == imp.zeta and d["f_c"] == imp.f_c and f.size == 400
    for name in ("pi", "softtorque", "ztorque"):
        np.testing.assert_array_equal(d["reflection"][name],
                                      reflection(make_rule(name, imp), imp.zeta, f))
    soft = np.asarray(d["reflection"]["softtorque"])
    j = int(np.argmin(soft))
    assert f[j - 1] < imp.f_c < f[j + 1]
    assert reflection(make_rule("softtorque", imp), imp.zeta, [imp.f_c])[0] == \
        pytest.approx(0.6, abs=1e-12)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
