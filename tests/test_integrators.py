"""The chain kernel's linearly implicit integrator (stickslip.core.integrators: RODAS3 with one
O(N) tridiagonal solve per stage; docs/model.md §13.7).

- the stage solve equals a dense solve of (I − γhJ) U = R with J from linear.chain_jacobian
  (imposed; S2's corner A[bit, 0]; S4's corner A[0, bit]), and its speed system equals
  scipy.linalg.solve_banded;
- order 3 on a linear chain against the matrix exponential;
- stick-slip runs (SSS, period, time series) against the independent scipy reference
  (tests/reference_chain.py), imposed on the 5 km land well and controlled (S2, S3 gains)
  on the short string. Tolerances are 3-4x the errors measured at the method's step
  (LOCAL_TOL 1e-4, step min(dt_max, 1.5 / ω_max)), given with each test.
"""
import functools
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

import reference_chain as rc
from stickslip.core import engine as E
from stickslip.core import cases
from stickslip.core import integrators as I
from stickslip.models import systems as models
from stickslip.models.bitrock import ViscousLaw
from stickslip.control.controllers import ControlLaw
from stickslip.models.linear import chain_jacobian
from stickslip.models.parameters import Parameters
from stickslip.models.strings import Damping
from stickslip.core.simulation import SimSettings, simulate
from stickslip.validation import InputError

W_REF = 60.0 * math.pi / 30.0
SHORT = Parameters(string=rc.short_string(8))
S2 = ControlLaw(kP1=1e4, kD1=100.0, kW=10.0, wob_source="top")
S3 = ControlLaw(kP1=1e4, kD1=100.0, kW=100.0, wob_source="bit")
S4_PD = ControlLaw(kP1=1e4, kP2=1e3, kD1=100.0, kD2=50.0)  # S4's PD law on both ends
FULL = dict(early_exit=False)


def rows(params, control, method="implicit"):
    fp, ip = cases.rows(control, params, [W_REF], [245.0], SimSettings(integrator=method))
    return fp[0], ip[0]


def slip_state(params, control, n):
    """A state in the slip phase, off the equilibrium (bit at 0.8 rad/s: near the law's
    velocity-weakening peak; top-drive 10 % fast)."""
    z = models.chain_equilibrium(params.chain(), params, control, [W_REF], [245.0])[0]
    if control is None:
        z[0] = 0.0
    rng = np.random.default_rng(3)
    z[1:n] += 0.05 * rng.standard_normal(n - 1)
    z[n:] = W_REF * (1.0 + 0.1 * rng.standard_normal(n))
    z[2 * n - 1] = 0.8
    if control is None:
        z[n] = W_REF
    else:
        z[n] = 1.1 * W_REF
    return z


@pytest.mark.parametrize("elements", [1, 2, 3, 4, 5, 6, 7, 8, 13])
@pytest.mark.parametrize("control", [None, S2, S4_PD], ids=["imposed", "s2", "s4_pd"])
def test_stage_solve_equals_dense_solve(control, elements):
    """One stage: (I − γhJ) U = R solved by _prepare/_stage_solve (the twisted factorisation
    of A0 + Woodbury for the bit's tangent and the corners) against numpy's dense solve with
    J = linear.chain_jacobian at the same state (bit tangent and the weight-on-bit loop at the
    state's own command, unsaturated here). 1, 2, 3 and 8 elements: both parities of the
    twisted halves, imposed (node 0 dropped) and controlled (node 0 in)."""
    params = Parameters(string=rc.short_string(elements))
    fp, ip = rows(params, control)
    chain = params.chain()
    n = chain.inertia.size
    coef = fp[E.F_COEF:E.F_COEF + 6]
    z = slip_state(params, control, n)
    h = 0.0117
    g = I.GAMMA * h
    wk = np.zeros(I.work_size(n))
    cor = I._prepare(fp, ip, coef, n, z, h, wk)
    # the corners are in use: A[bit, 0] under S2 (weight-on-bit from the top-drive speed),
    # A[0, bit] under S4's PD law (kD2, kP2)
    assert (cor[2] != 0.0) == (control is S2) and (cor[1] != 0.0) == (control is S4_PD)
    rng = np.random.default_rng(7)
    r = rng.standard_normal(2 * n)
    if control is None:
        r[0] = r[n] = 0.0
    u = r.copy()
    y0 = rng.standard_normal(2 * n)
    y = y0.copy()
    I._stage_solve(fp, ip, n, g, wk, cor, u, y, False)
    assert np.array_equal(y, y0)  # into=False: y untouched
    u2 = r.copy()
    I._stage_solve(fp, ip, n, g, wk, cor, u2, y, True)
    assert np.array_equal(u2, u) and np.array_equal(y, y0 + u)  # into=True: y += U, fused

    law = params.bit_rock
    wb, wt = z[2 * n - 1], z[n]
    wob = 245.0
    if control is not None and control.wob_source != "none":
        src = wt if control.wob_source == "top" else wb
        wob = 245.0 + control.kW * (src - W_REF)
        assert abs(wob - 245.0) < control.wob_limit * 245.0  # unsaturated: the loop acts
    dtw = 0.0 if control is None else law.dtorque_dwob(wb, wob) * control.kW
    J = chain_jacobian(chain, control, np.array(law.slope(wb, wob)), np.array(dtw))
    keep = [i for i in range(2 * n) if control is not None or i not in (0, n)]
    want = np.linalg.solve(np.eye(len(keep)) - g * J, r[keep])
    np.testing.assert_allclose(u[keep], want, rtol=1e-11, atol=1e-13 * np.abs(want).max())
    if control is None:
        assert u[0] == 0.0 and u[n] == 0.0


def test_speed_system_equals_solve_banded():
    """The speed system (M + g C' + g² K', tridiagonal under imposed speed) solved by the
    module's twisted factorisation and the bit tangent's correction against
    scipy.linalg.solve_banded: a stage with R_φ = 0 and R_w = M^-1 b, whose speed system's
    right-hand side is then b (and U_φ = g U_w)."""
    params = SHORT
    fp, ip = rows(params, None)
    chain = params.chain()
    n = chain.inertia.size
    coef = fp[E.F_COEF:E.F_COEF + 6]
    z = slip_state(params, None, n)
    h = 0.0117
    g = I.GAMMA * h
    wk = np.zeros(I.work_size(n))
    cor = I._prepare(fp, ip, coef, n, z, h, wk)
    M, K, C = chain.matrices()
    A = M + g * C + g * g * K
    A[-1, -1] -= g * params.bit_rock.slope(z[2 * n - 1], 245.0)
    A[0, :] = 0.0
    A[0, 0] = 1.0  # node 0 held
    ab = np.zeros((3, n))
    ab[0, 1:] = np.diag(A, 1)
    ab[1] = np.diag(A)
    ab[2, :-1] = np.diag(A, -1)
    b = np.random.default_rng(5).standard_normal(n)
    b[0] = 0.0
    want = scipy.linalg.solve_banded((1, 1), ab, b)
    u = np.zeros(2 * n)
    u[n:] = b / np.diag(M)
    I._stage_solve(fp, ip, n, g, wk, cor, u, u, False)
    np.testing.assert_allclose(u[n:], want, rtol=1e-12, atol=1e-14 * np.abs(want).max())
    np.testing.assert_allclose(u[:n], g * want, rtol=1e-12, atol=1e-14 * g * np.abs(want).max())


def _textbook_rodas3(fp, ip, params, control, z, h):
    """One RODAS3 step as the module docstring writes it, dense: ``(I/(γh) − J) U_i =
    f(z + Σ a_ij U_j) + Σ (c_ij / h) U_j`` with f evaluated afresh at every stage point
    (E.rhs_point) and J = linear.chain_jacobian at z; returns (y, U_4)."""
    chain = params.chain()
    n = chain.inertia.size
    law = params.bit_rock
    wb, wt = z[2 * n - 1], z[n]
    coef = fp[E.F_COEF:E.F_COEF + 6]
    wob = E._chain_wob(fp, ip, wt, wb) / 1e3
    saturated = control is None or control.wob_source == "none" or not (
        abs(wob - 245.0) < control.wob_limit * 245.0)
    dtw = 0.0 if saturated else law.dtorque_dwob(wb, wob) * control.kW
    J = chain_jacobian(chain, control, np.array(law.slope(wb, wob)), np.array(dtw))
    keep = [i for i in range(2 * n) if control is not None or i not in (0, n)]
    lhs = np.eye(len(keep)) / (I.GAMMA * h) - J
    a = {1: {}, 2: {}, 3: {1: 2.0, 2: 0.0}, 4: {1: 2.0, 2: 0.0, 3: 1.0}}
    c = {1: {}, 2: {1: I.C21}, 3: {1: I.C31, 2: I.C32}, 4: {1: I.C41, 2: I.C42, 3: I.C43}}
    U = {}
    for i in (1, 2, 3, 4):
        point = z.copy()
        for j, aij in a[i].items():
            point += aij * U[j]
        r = E.rhs_point(fp, ip, point)[:2 * n] + sum(cij / h * U[j] for j, cij in c[i].items())
        U[i] = np.zeros(2 * n)
        U[i][keep] = np.linalg.solve(lhs, r[keep])
    return z + 2.0 * U[1] + U[3] + U[4], U[4]


@pytest.mark.parametrize("damping", ["modal", "rayleigh"])
@pytest.mark.parametrize("elements", [1, 2, 8])
@pytest.mark.parametrize("control", [None, S2, S3, S4_PD], ids=["imposed", "s2", "s3", "s4_pd"])
def test_step_equals_textbook_rodas3(control, elements, damping):
    """One kernel step (_rodas3: stages 3 and 4's right-hand sides from the affine rows'
    J U_j = (U_j − R_j) / g, only the bit's speed row evaluated) against the textbook step
    with f afresh at every stage point, from a slip state where the bit law bends (bit at
    0.8 rad/s; S3's weight-on-bit command saturated there, S2's not), and f(y) at its end
    (_end_rates, _chain_ends) against f afresh. Modal damping (β K) and Rayleigh's (α M on
    the absolute speeds too, the bit's included). Measured: y and U_4 within 5.6e-15 of the
    step's increment, f(y) within 1.2e-14 of max |f| (5.7e-15 with modal damping), (T_top, W,
    T_bit) equal; asserted 3e-14 and 1e-15."""
    string = rc.short_string(elements)
    if damping == "rayleigh":
        string = replace(string, damping=Damping("rayleigh", (0.02, 0.05)))
    params = Parameters(string=string)
    assert (params.chain().absolute_damping[-1] > 0) == (damping == "rayleigh")
    fp, ip = rows(params, control)
    n = params.chain().inertia.size
    coef = fp[E.F_COEF:E.F_COEF + 6]
    z = slip_state(params, control, n)
    h = 0.0117
    want_y, want_u4 = _textbook_rodas3(fp, ip, params, control, z, h)
    d, y = np.empty(2 * n), np.empty(2 * n)
    a, b, c, ys, ds = (np.empty(2 * n) for _ in range(5))
    te, wk = np.empty(n), np.zeros(I.work_size(n))
    E._chain_rhs(fp, ip, coef, n, z, d, te)
    I._rodas3(fp, ip, coef, n, z, d, h, y, a, b, c, ds, wk)
    step = np.abs(want_y - z).max()
    assert step > 1e-3  # a real step, not a settled point
    np.testing.assert_allclose(y - z, want_y - z, rtol=0, atol=3e-14 * step)
    np.testing.assert_allclose(ds, want_u4, rtol=0, atol=3e-14 * step)
    assert np.abs(want_u4).max() > 1e-3 * step  # the bend: the error estimate is not ~0
    # f(y), the next step's f(z), from the stages (_end_rates) and the bit's row and the
    # returned (T_top, W, T_bit) from _chain_ends, against f evaluated afresh at y
    fy = np.full(2 * n, np.nan)
    I._end_rates(n, I.GAMMA * h, a, b, c, ds, fy)
    ends = E._chain_ends(fp, ip, coef, n, y, fy)
    want = E.rhs_point(fp, ip, y)
    scale = np.abs(want[:2 * n]).max()
    np.testing.assert_allclose(fy, want[:2 * n], rtol=0, atol=3e-14 * scale)
    np.testing.assert_allclose(ends, want[2 * n:], rtol=1e-15)


def _linear_run(fp, ip, n, z0, h, steps):
    """``steps`` plain RODAS3 steps (the error-controlled substeps of chain_implicit_step
    would blur the order)."""
    coef = fp[E.F_COEF:E.F_COEF + 6]
    z, d, y = z0.copy(), np.empty(2 * n), np.empty(2 * n)
    a, b, c, ys, ds = (np.empty(2 * n) for _ in range(5))
    te, wk = np.empty(n), np.zeros(I.work_size(n))
    for _ in range(steps):
        E._chain_rhs(fp, ip, coef, n, z, d, te)
        I._rodas3(fp, ip, coef, n, z, d, h, y, a, b, c, ds, wk)  # no substeps
        z[:] = y
    return z


@pytest.mark.parametrize("control", [None, ControlLaw(kP1=1e4, kP2=50.0, kD1=100.0, kD2=30.0)],
                         ids=["imposed", "pd_both_ends"])
def test_third_order_on_a_linear_chain(control):
    """A linear chain (viscous bit, no weight-on-bit loop; PD on both ends puts the corner
    A[0, bit] in the system) from rest over 2 s: the error against expm(J t) falls 8x per
    halving of the step (measured orders 2.986-2.998, errors 4.3e-5 ... 8.5e-8 imposed)."""
    params = Parameters(string=rc.short_string(8), bit_rock=ViscousLaw())
    chain = params.chain()
    n = chain.inertia.size
    fp, ip = rows(params, control)
    z0 = np.zeros(2 * n)
    if control is None:
        z0[n] = W_REF
    zq = models.chain_equilibrium(chain, params, control, [W_REF], [245.0])[0]
    J = chain_jacobian(chain, control, np.array(params.bit_rock.slope(W_REF, 245.0)),
                       np.array(0.0))
    keep = [i for i in range(2 * n) if control is not None or i not in (0, n)]
    T = 2.0
    exact = zq.copy()
    exact[keep] += scipy.linalg.expm(J * T) @ (z0 - zq)[keep]
    errs = [np.abs(_linear_run(fp, ip, n, z0, T / k, k) - exact).max() for k in (50, 100, 200)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all((orders > 2.9) & (orders < 3.1)), (errs, orders)


@functools.cache
def land_well_reference():
    params = Parameters.from_toml(Path(__file__).parents[1] / "examples" / "land_well_5km.toml")
    sol = rc.solve(rc.model_from(params), 60.0, 245.0, duration=60.0, method="Radau",
                   rtol=1e-8, atol=1e-8)
    return params, sol


def test_land_well_stick_slip_matches_reference():
    """examples/land_well_5km.toml (104 elements), imposed 60 RPM, 245 kN, from rest, 60 s:
    stick-slip (SSS ~2.55). Measured with the implicit method: SSS 1.3e-5, bit speed 3.1e-4
    of its range, twist 5.6e-5, top torque 1.1e-4, node speeds 3.1e-4."""
    params, sol = land_well_reference()
    st = SimSettings(duration=60.0, integrator="implicit", **FULL)
    run = simulate(60.0, 245.0, params=params, record=False, settings=st)
    want = sol.sss()
    assert want > 1.0
    assert run.status == "ok"
    assert abs(run.sss - want) < 5e-5, (run.sss, want)
    assert abs(run.period_s - sol.period()) < 1e-3
    rec = simulate(60.0, 245.0, params=params, record=True, sample_interval=0.01, settings=st)
    ref = sol.series(rec.t)
    for ch, tol in (("bit_speed", 1e-3), ("twist", 2e-4), ("top_torque", 4e-4)):
        err = np.abs(rec.series[ch] - ref[ch]).max() / np.abs(ref[ch]).max()
        assert err < tol, (ch, err)
    err = np.abs(rec.node_speed - ref["node_speed"]).max() / np.abs(ref["node_speed"]).max()
    assert err < 1e-3, err


@functools.cache
def short_reference(control):
    return rc.solve(rc.model_from(SHORT, control), 60.0, 245.0, duration=100.0)


@pytest.mark.parametrize("control, sss_tol, tols", [
    # S2: stick-slip, weight-on-bit from the top-drive speed (the corner A[bit, 0]); measured
    # SSS 8.3e-5, bit speed 8.7e-4, top speed 3.4e-4, top torque 5.3e-4 of their ranges
    (S2, 3e-4, {"bit_speed": 3e-3, "top_speed": 1.2e-3, "top_torque": 2e-3}),
    # S3: the start-up transient with the weight-on-bit loop saturating (N_SUB substeps);
    # measured SSS 3.0e-6, bit speed 1.8e-4, wob 7.1e-4, top speed 1.8e-5
    (S3, 1e-5, {"bit_speed": 6e-4, "wob": 2.5e-3, "top_speed": 6e-5}),
], ids=["s2", "s3"])
def test_controlled_chain_matches_reference(control, sss_tol, tols):
    st = SimSettings(duration=100.0, integrator="implicit", **FULL)
    run = simulate(60.0, 245.0, control=control, params=SHORT, record=False, settings=st)
    sol = short_reference(control)
    assert abs(run.sss - sol.sss()) < sss_tol, (run.sss, sol.sss())
    rec = simulate(60.0, 245.0, control=control, params=SHORT, record=True, sample_interval=0.02,
                   settings=st)
    ref = sol.series(rec.t)
    for ch, tol in tols.items():
        err = np.abs(rec.series[ch] - ref[ch]).max() / np.abs(ref[ch]).max()
        assert err < tol, (ch, err)


def test_method_choice():
    """auto: implicit for a string from geometry of more than AUTO_MIN_NODES nodes, rk4 for
    the lumped string; the step rule; the setting is validated."""
    fp, ip = rows(SHORT, None, "auto")
    assert ip[E.I_METHOD] == E.METHOD_IMPLICIT
    M, K, _ = SHORT.chain().matrices()
    w_max = math.sqrt(scipy.linalg.eigh(K[1:, 1:], M[1:, 1:], eigvals_only=True)[-1])
    assert fp[E.F_DT] == pytest.approx(min(0.02, 1.5 / w_max), rel=1e-12)
    fp, ip = rows(SHORT, None, "rk4")
    assert ip[E.I_METHOD] == E.METHOD_RK4
    # the tridiagonal ω_max and lowest frequencies against the dense pencil (scipy's
    # generalized eigh), both tops, on the 104-element land well
    from stickslip.models.modes import natural_frequencies
    chain = Parameters.from_toml(
        Path(__file__).parents[1] / "examples" / "land_well_5km.toml").chain()
    M, K, _ = chain.matrices()
    for top, r0, skip in (("fixed", 1, 0), ("free", 0, 1)):
        dense = np.sqrt(np.clip(scipy.linalg.eigh(K[r0:, r0:], M[r0:, r0:], eigvals_only=True),
                                0.0, None))
        assert I.highest_frequency(chain, top) == pytest.approx(dense[-1], rel=1e-12)
        np.testing.assert_allclose(natural_frequencies(chain, top, 5), dense[skip:skip + 5],
                                   rtol=1e-11)
    fp, ip = rows(Parameters(), None, "auto")
    assert ip[E.I_METHOD] == E.METHOD_RK4
    with pytest.raises(InputError, match="integrator: 'implicit' integrates a string from"):
        rows(Parameters(), None, "implicit")
    with pytest.raises(InputError, match="integrator must be one of auto, rk4, implicit"):
        SimSettings(integrator="rk45")
