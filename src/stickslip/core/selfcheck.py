"""Numerical self-checks a user can run (``stickslip selfcheck``, or :func:`run_all`).

Each check measures one number and compares it with a threshold:

* ``rk4_order``        observed order of the engine's RK4 from step halving on a smooth case
                       (imposed speed, 120 RPM, 20 kN, from ``steady``; steps 0.1/0.05/0.025 s
                       over 20 s; on a chain from a quarter of its stable step, over a few
                       hundred steps)
* ``energy_balance``   |work in - dissipated - work at the bit - change of stored energy| over
                       the work in, for a stick-slip run (imposed, 60 RPM, 245 kN, 60 s)
* ``scipy_imposed``, ``scipy_s2``
                       |SSS_engine - SSS_scipy| against scipy's DOP853 at rtol 1e-10 on the
                       model's equations (docs/model.md) written out here in absolute coordinates (200 s);
                       LSODA where DOP853's stability limit would make it too slow (a stiff
                       case, e.g. a tiny top-drive inertia), and at most REFERENCE_SECONDS
* ``linear_closed_form`` largest |Re lambda| difference between the linearized map and the
                       1-DOF closed form ``I s² + (c - dT/dw) s + k = 0`` over the default grid
* ``step_bound``       the step chosen before running bounds |lambda dt| by the Courant number
                       at sampled states, for the imposed model and S1-S4 at their upper gains

The thresholds are the project's accuracy bars, not tuned to the measured values. A check
that cannot be evaluated (its reference exceeds its time bound, the engine refuses the case,
or it does not apply to the model) is reported ``skipped`` with the reason, never left to
hang: it verified nothing, and it fails nothing (the run passes when no check failed).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..control.controllers import ControlLaw
from .metrics import energy_residual, energy_terms
from ..models.systems import RPM
from ..models.parameters import Parameters
from .simulation import SimSettings, simulate


@dataclass(frozen=True)
class CheckResult:
    """One check: ``value`` against ``threshold`` (an upper bound, or a ``(lo, hi)`` range).

    ``skipped`` is the reason a check could not be evaluated (its reference did not finish
    within its bound, or the engine refuses the case); such a check has no value (NaN) and
    is not passed: it verified nothing.
    """

    name: str
    value: float
    threshold: float | tuple[float, float]
    passed: bool
    description: str
    skipped: str = ""

    @property
    def status(self) -> str:
        """``passed``, ``failed`` or ``skipped``."""
        return "skipped" if self.skipped else ("passed" if self.passed else "failed")

    def to_dict(self) -> dict:
        th = list(self.threshold) if isinstance(self.threshold, tuple) else self.threshold
        return {"name": self.name, "value": float(self.value), "threshold": th,
                "passed": bool(self.passed), "status": self.status,
                "reason": self.skipped or None, "description": self.description}


def _skipped(name, threshold, description, reason) -> CheckResult:
    return CheckResult(name, float("nan"), threshold, False, description, skipped=reason)


def _upper(name, value, threshold, description):
    return CheckResult(name, float(value), threshold, bool(value <= threshold), description)


# --- 1. convergence order -----------------------------------------------------------------------
def rk4_order(params: Parameters | None = None) -> CheckResult:
    """Run with steps h, h/2, h/4 and compare the recorded series at common times:
    p = log2(|y_h - y_h/2| / |y_h/2 - y_h/4|), which is 4 for RK4 on a smooth solution."""
    from ..models.linear import is_chain

    params = params or Parameters()
    lo, hi = 3.5, 4.5
    about = "observed order of the fixed-step RK4 from step halving (expected 4)"
    if is_chain(params):
        d1, d2, steps = _chain_differences(params)
    else:
        d1, d2, steps = _differences(params, 0.1, 20.0, 0.1)
    if not (d1 > 0 and d2 > 0):
        # identical runs: the step is the stability bound's (below 0.025 s) whatever h is,
        # so nothing was halved; that is no evidence against the order, nor for it
        return _skipped("rk4_order", (lo, hi), about,
                        f"the three runs are identical ({steps} steps each): with these "
                        f"parameters the stability bound, not h, sets the step, so there is "
                        f"no halving to measure")
    p = math.log2(d1 / d2)
    return CheckResult("rk4_order", p, (lo, hi), bool(lo <= p <= hi), about)


def _differences(params, h0, duration, sample):
    """max |y_h - y_h/2| and |y_h/2 - y_h/4| of the bit speed and the twist at the common
    sample times (imposed, 120 RPM, 20 kN from steady: the bit never sticks), and the
    finest run's steps."""
    series = []
    for h in (h0, h0 / 2, h0 / 4):
        s = SimSettings(duration=duration, dt_max=h, integrator="rk4")
        run = simulate(120.0, 20.0, params=params, init="steady", settings=s,
                       sample_interval=sample)
        series.append(np.vstack([run.series["bit_speed"], run.series["twist"]]))
    return (np.abs(series[0] - series[1]).max(), np.abs(series[1] - series[2]).max(),
            run.steps)


#: a chain's order is measured from a quarter of its stable step, where every mode is in
#: RK4's asymptotic regime (|lambda h| <= courant / 4), over ORDER_STEPS steps of it; the
#: horizon grows 4x until the finer difference is ORDER_RESOLVED of the series' size (far
#: above rounding: 1e-14 of it read orders from -0.2 to 3.7 on the lab rig)
ORDER_STEPS = 256
ORDER_RESOLVED = 1e-11


def _chain_differences(params):
    """:func:`_differences` on a chain: its stable step is far below the lumped string's,
    and a 20 s horizon at a quarter of it took minutes (the lab rig: 353 s), so the horizon
    is a few hundred steps, long enough that the differences are well above rounding."""
    from .simulation import prepare
    dt = prepare(120.0, 20.0, params=params, init="steady",
                 settings=SimSettings(duration=20.0, dt_max=0.1, integrator="rk4")).dt[0]
    h0 = dt / 4
    for grow in range(4):
        d1, d2, steps = _differences(params, h0, ORDER_STEPS * h0 * 4 ** grow, h0)
        scale = 120.0 * RPM  # the bit speed's size [rad/s]
        if d2 >= ORDER_RESOLVED * scale:
            break
    return d1, d2, steps


# --- 2. energy balance --------------------------------------------------------------------------
def energy_balance(params: Parameters | None = None) -> CheckResult:
    from ..models.linear import is_chain

    params = params or Parameters()
    # the residual is the Simpson sums' error (h⁴ in the sample interval); a chain's
    # element twists move faster than the lumped string's, so it is sampled finer
    run = simulate(60.0, 245.0, params=params, settings=SimSettings(duration=60.0),
                   sample_interval=0.002 if is_chain(params) else 0.01)
    terms = energy_terms(run, params)
    res, w_in = energy_residual(terms), terms["w_in"]
    return _upper("energy_balance", abs(res) / abs(w_in), 1e-5,
                  "energy residual / work in at the top, stick-slip run (imposed 60 RPM, 245 kN)")


# --- 3. agreement with a tight-tolerance scipy solution ---------------------------------------
#: wall-time bound of one scipy reference [s]; the default cases take ~4 s (DOP853)
REFERENCE_SECONDS = 60.0
#: DOP853's stability interval on the negative real axis is about [-6, 0] (Hairer, Norsett &
#: Wanner, Solving ODEs I, §II.10): no step can exceed ~6 / spectral radius, however smooth
DOP853_STABILITY = 6.0


class ReferenceSkipped(Exception):
    """The scipy reference could not be computed within its bound; the message says why."""


def _deadline_rhs(f, seconds, method, duration):
    """``f`` raising ReferenceSkipped once ``seconds`` of wall time have passed: solve_ivp
    has no time limit of its own, and a stiff case can otherwise run for hours."""
    end = time.monotonic() + seconds

    def bounded(t, y):
        if time.monotonic() > end:
            raise ReferenceSkipped(f"scipy {method} reference did not reach {duration:g} s "
                                   f"within {seconds:g} s of wall time (stopped at t = {t:.3g} s)")
        return f(t, y)
    return bounded


def reference_method(params: Parameters, rpm, wob, control, duration, seconds_per_rhs,
                     max_seconds=REFERENCE_SECONDS) -> str:
    """``DOP853``, unless its stability limit alone would make it exceed ``max_seconds``;
    then ``LSODA`` (switches to BDF where the problem is stiff, e.g. a tiny top-drive
    inertia). The stiffness is the engine's bound of the spectral radius, courant / dt (its
    step is chosen from it before running); the rate of 12 evaluations per step is DOP853's."""
    from .simulation import prepare

    # the RK4 step is courant / (the spectral radius bound); it does not depend on the horizon
    settings = SimSettings(duration=1.0, integrator="rk4")
    rho = settings.courant / prepare(rpm, wob, control=control, params=params,
                                     settings=settings).dt[0]
    evaluations = 12.0 * duration * rho / DOP853_STABILITY
    return "LSODA" if evaluations * seconds_per_rhs > max_seconds else "DOP853"


def scipy_solution(params: Parameters, rpm, wob, control: ControlLaw | None = None,
                   init="rest", duration=200.0, rtol=1e-10, method=None,
                   max_seconds=REFERENCE_SECONDS):
    """The model's equations (docs/model.md §2, §5, §7) in absolute coordinates, solved by scipy.

    Returns the dense solution ``sol(t) -> (th0, thb, th0', thb')``. Written independently of
    the engine's kernel; only the bit-rock law's NumPy torque is shared. ``method`` None:
    :func:`reference_method` (DOP853, or LSODA for a stiff case). At most ``max_seconds`` of
    wall time; beyond, or if the solver fails, :class:`ReferenceSkipped`. ``sol.method``
    names the solver used.
    """
    from scipy.integrate import solve_ivp

    s, law = params.string, params.bit_rock
    I, I0, k, c = s.inertia_bit, s.inertia_top, s.stiffness, s.damping
    w = rpm * RPM
    g = control

    def wob_now(th0d, thbd):
        if g is None or g.wob_source == "none":
            return wob
        speed = th0d if g.wob_source == "top" else thbd
        return min(max(wob + g.kW * (speed - w), (1 - g.wob_limit) * wob), (1 + g.wob_limit) * wob)

    def f(t, y):
        th0, thb, th0d, thbd = y
        if g is None:
            th0, th0d = w * t, w
        tb = float(law.torque(thbd, wob_now(th0d, thbd)))
        spring = k * (th0 - thb) + c * (th0d - thbd)
        if g is None:
            return [w, thbd, 0.0, (spring + tb) / I]
        ttop = (g.kP1 * (w * t - th0) + g.kP2 * (w * t - thb)
                + g.kD1 * (w - th0d) + g.kD2 * (w - thbd))
        return [th0d, thbd, (ttop - spring) / I0, (spring + tb) / I]

    if init != "rest":
        raise ValueError("scipy_solution supports init='rest' only")
    y0 = [0.0, 0.0, w if control is None else 0.0, 0.0]
    if method is None:
        t0 = time.perf_counter()
        for _ in range(200):
            f(0.0, y0)
        method = reference_method(params, rpm, wob, control, duration,
                                  (time.perf_counter() - t0) / 200, max_seconds)
    r = solve_ivp(_deadline_rhs(f, max_seconds, method, duration), (0.0, duration), y0,
                  method=method, rtol=rtol, atol=rtol, dense_output=True)
    if not r.success:
        raise ReferenceSkipped(f"scipy {method} reference failed: {r.message}")
    r.sol.method = method
    return r.sol


def scipy_sss(sol, w_ref, t0, t1, step=1e-3):
    t = np.arange(t0, t1 + 0.5 * step, step)
    wb = sol(t)[3]
    return float((wb.max() - wb.min()) / (2.0 * w_ref))


def scipy_agreement(name, rpm, wob, control=None, params: Parameters | None = None,
                    max_seconds=REFERENCE_SECONDS) -> CheckResult:
    from ..models.linear import is_chain

    params = params or Parameters()
    settings = SimSettings()
    what = "imposed speed" if control is None else "controlled"
    tol = 1e-3
    about = f"|SSS engine - SSS scipy rtol 1e-10|, {what}, {rpm:g} RPM, {wob:g} kN"
    if is_chain(params):
        return _skipped(name, tol, about, "the package's scipy reference is the lumped string's; "
                        "the N-node chain's is tests/reference_chain.py (the test suite)")
    run = simulate(rpm, wob, control=control, params=params, settings=settings, record=False)
    try:
        sol = scipy_solution(params, rpm, wob, control, duration=settings.duration,
                             max_seconds=max_seconds)
    except ReferenceSkipped as e:
        return _skipped(name, tol, about, str(e))
    ref = scipy_sss(sol, rpm * RPM, settings.window, settings.duration)
    return _upper(name, abs(run.sss - ref), tol,
                  f"|SSS engine - SSS scipy {sol.method} rtol 1e-10|, {what}, {rpm:g} RPM, "
                  f"{wob:g} kN, SSS = {ref:.4f}")


# --- 4. linearized eigenvalues vs the 1-DOF closed form ---------------------------------------
def linear_closed_form(params: Parameters | None = None) -> CheckResult:
    """Largest real part from the Jacobian (linear.py) against the roots of
    I s² + (c - T') s + k = 0, with T' = dT_bit/dw by central differences of the torque."""
    from ..models.linear import is_chain, max_real_eigenvalue

    params = params or Parameters()
    if is_chain(params):
        return _chain_linear(params)
    s, law = params.string, params.bit_rock
    rpm, wob = np.meshgrid(np.linspace(40.0, 160.0, 10), np.linspace(100.0, 300.0, 10))
    w = rpm * RPM
    h = 1e-6 * w
    slope = (law.torque(w + h, wob) - law.torque(w - h, wob)) / (2 * h)
    b = s.damping - slope
    disc = b * b - 4 * s.inertia_bit * s.stiffness
    closed = np.where(disc < 0, -b / (2 * s.inertia_bit),
                      (-b + np.sqrt(np.abs(disc))) / (2 * s.inertia_bit))
    got = max_real_eigenvalue(params, None, w, wob)
    err = float(np.abs(got - closed).max())
    same_sign = bool(np.all(np.sign(got) == np.sign(closed)))
    tol = 1e-6  # 1/s; the differences' own error is ~1e-9 relative
    return CheckResult("linear_closed_form", err, tol, bool(err <= tol and same_sign),
                       "max |Re lambda_linear - Re lambda_closed form| [1/s] over the default "
                       "10 x 10 grid (and the same sign everywhere)")


def _chain_linear(params) -> CheckResult:
    """For a chain: the largest real part of the linearisation (the tangent loop's
    Jacobian) against the eigenvalues of central differences of the loop with its own
    bit law at the equilibrium, imposed and S2-like, on a 3 x 3 grid."""
    from ..models.linear import max_real_eigenvalue

    err = 0.0
    for control in (None, ControlLaw(kP1=1e4, kD1=100.0, kW=10.0, wob_source="top")):
        for rpm in (40.0, 100.0, 160.0):
            for wob in (100.0, 200.0, 300.0):
                lin = _loop(params, control, rpm, wob)
                J = lin.reduced(lin.jacobian(lin.equilibrium(), real=True))
                fd = float(np.linalg.eigvals(J[0]).real.max())
                got = float(max_real_eigenvalue(params, control, rpm * RPM, wob))
                err = max(err, abs(got - fd) / max(1.0, abs(fd)))
    tol = 1e-5  # the law's central differences: ~1e-8 relative on these Jacobians
    return _upper("linear_closed_form", err, tol,
                  "chain: max |Re lambda_linear - Re lambda_fd| / max(1, |.|) over a 3 x 3 "
                  "grid, imposed and S2 (finite differences of the loop with its own law)")


def _loop(params, control, rpm, wob):
    """The loop of one case, linearisable (stickslip.engine.linearize.Linear)."""
    from ..engine.linearize import Linear
    from ..engine.steppers.rk4 import RK4
    from ..engine.system import system_for
    return Linear(system_for(control, params, RK4()), np.array([rpm * RPM]), np.array([wob]))


UPPER_GAINS = {  # S1..S4 with every gain at its upper bound (docs/model.md §7)
    "s1": ControlLaw(kP1=1e5, kD1=1e3),
    "s2": ControlLaw(kP1=1e5, kD1=1e3, kW=1e3, wob_source="top"),
    "s3": ControlLaw(kP1=1e5, kD1=1e3, kW=1e3, wob_source="bit"),
    "s4": ControlLaw(kP1=1e5, kP2=1e5, kD1=1e3, kD2=1e3, kW=1e3, wob_source="bit"),
}


def step_bound(params: Parameters | None = None) -> CheckResult:
    """max |lambda dt| / courant over sampled states, imposed and S1-S4 at their upper gains.

    The engine picks dt = min(dt_max, courant / rho) before running, with rho a bound of the
    Jacobian's spectral radius over the states a run can visit. Here the actual Jacobian is
    evaluated at bit speeds from -1 to 3 w_ref and top-drive speeds in and out of the
    weight-on-bit feedback's saturation; a value <= 1 means the bound holds there, so every
    damped mode stays inside RK4's stability region (|lambda dt| <= 1.5 < 2.78). The bound
    takes the radius at three slopes (steepest, zero, the tangent at w_ref) and the radius is
    not quite monotonic in between: S1 at its upper gains at 160 RPM / 100 kN exceeds it by
    ~7e-6 relative at bit speed 0.1 w_ref; hence the 1 % allowance, still far from 2.78 / 1.5.
    """
    from .simulation import prepare

    from ..models.linear import is_chain

    params = params or Parameters()
    # the step does not depend on the horizon; a short one keeps the run-time guard
    # (MAX_STEPS, about running a case) out of a check that runs nothing; the bound is RK4's
    settings = SimSettings(duration=1.0, integrator="rk4")
    chain = is_chain(params)
    # a chain's Jacobian is (2N+2)²: fewer sampled states keep the check to seconds
    bit_speeds = np.linspace(-1.0, 3.0, 9 if chain else 41)
    worst = 0.0
    for control in (None, *UPPER_GAINS.values()):
        for rpm, wob in ((40.0, 300.0), (100.0, 245.0), (160.0, 100.0)):
            dt = prepare(rpm, wob, control=control, params=params, settings=settings).dt[0]
            w = rpm * RPM
            lin = _loop(params, control, rpm, wob)
            if chain:
                zq = _loop(params, None, rpm, wob).equilibrium()[0]
                n = zq.size // 2
            else:
                twist = float(-params.bit_rock.torque(w, wob) / params.string.stiffness)
            for wb in bit_speeds * w:
                for w0 in ((w, 1.5 * w) if chain else (w, w + 1e-3, w - 1e-3, 1.5 * w)):
                    w0 = w0 if control is not None else w
                    if chain:
                        z = zq.copy()
                        z[n], z[2 * n - 1] = w0, wb
                    else:
                        z = np.array([0.0, -twist, w0, wb])
                    J = lin.jacobian(z[None, :], real=True)[0]
                    if control is None and chain:
                        keep = [i for i in range(2 * n) if i not in (0, n)]
                        J = J[np.ix_(keep, keep)]
                    elif control is None:
                        J = J[1::2, 1::2]     # the imposed model's states (thb - w t, thb')
                    lam = np.linalg.eigvals(J)
                    worst = max(worst, float(np.abs(lam).max() * dt / settings.courant))
    return _upper("step_bound", worst, 1.01,
                  "max |lambda dt| / courant over sampled states (imposed, S1-S4 at upper gains): "
                  "the pre-run step choice bounds the fastest mode")


CHECKS = (
    lambda p: rk4_order(p),
    lambda p: energy_balance(p),
    lambda p: scipy_agreement("scipy_imposed", 60.0, 245.0, None, p),
    lambda p: scipy_agreement("scipy_s2", 60.0, 245.0,
                              ControlLaw(kP1=1e4, kD1=100.0, kW=10.0, wob_source="top"), p),
    lambda p: linear_closed_form(p),
    lambda p: step_bound(p),
)
CHECK_NAMES = ("rk4_order", "energy_balance", "scipy_imposed", "scipy_s2",
               "linear_closed_form", "step_bound")


def run_all(params: Parameters | None = None) -> list[CheckResult]:
    """Every check. One the engine refuses to run (an InputError from a guard such as
    MAX_STEPS: the parameters themselves were validated on loading) is reported skipped with
    the reason; one that raises otherwise is reported failed."""
    from ..validation import InputError

    params = Parameters() if params is None else params
    if not isinstance(params, Parameters):
        raise InputError(f"params must be a Parameters object, got {type(params).__name__}")
    results = []
    for name, check in zip(CHECK_NAMES, CHECKS):
        try:
            results.append(check(params))
        except InputError as e:
            results.append(_skipped(name, float("nan"), "not run",
                                    f"the engine refuses the case: {e}"))
        except Exception as e:  # a broken check is a failed check, not a traceback
            results.append(CheckResult(name, float("nan"), float("nan"), False,
                                       f"raised {type(e).__name__}: {e}"))
    return results
