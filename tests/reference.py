"""An independent reference solution of the drill-string models, for the tests.

Written straight from the specification's equations (model.md §2, §3, §5, §6, §7) in
ABSOLUTE coordinates ``y = (th0, thb, th0', thb')`` and integrated with scipy's DOP853 at
tight tolerance with dense output. Nothing here imports the engine, its right-hand side,
its equilibrium or its initial states; the only thing read from the package is the
parameter *numbers* (inertias, stiffness, damping, law coefficients) of a ``Parameters``
object, so both sides simulate the same physical system.

Units: SI inside (rad, rad/s, N·m, kg·m²); the interface takes RPM and kN like the package.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

RPM = math.pi / 30.0  # rad/s per RPM


# --- bit-rock laws, from docs/model.md (§3) and the two analytic test laws -----------------------
def tanh_rational_torque(b0, b1, b2, b3, wob_cal):
    """T_bit(w, W) = -b0 (W / W_cal) (tanh(b1 w) + b2 w / (1 + b3 w²)); W in kN."""
    def torque(w, wob):
        return -b0 * (wob / wob_cal) * (math.tanh(b1 * w) + b2 * w / (1.0 + b3 * w * w))
    return torque


def viscous_torque(cb, wob_cal):
    def torque(w, wob):
        return -cb * (wob / wob_cal) * w
    return torque


def no_torque(w, wob):
    return 0.0


@dataclass(frozen=True)
class Control:
    """The general law of docs/model.md §7 (gains: kP N·m/rad, kD N·m·s/rad, kW kN·s/rad)."""

    kP1: float = 0.0
    kP2: float = 0.0
    kD1: float = 0.0
    kD2: float = 0.0
    kW: float = 0.0
    wob_source: str = "none"   # "none", "top" or "bit"
    wob_limit: float = 0.2


@dataclass(frozen=True)
class Model:
    """The string (SI), a bit torque function ``torque(w [rad/s], W [kN])`` and a control
    law (``None``: the imposed top-drive speed of docs/model.md §5)."""

    I: float
    I0: float
    k: float
    c: float
    torque: object
    control: Control | None = None
    meta: dict = field(default_factory=dict)


def model_from(params, control=None) -> Model:
    """Copy the numbers of a ``stickslip`` Parameters (and ControlLaw) into a Model."""
    s = params.string
    law = params.bit_rock
    if law.name == "tanh_rational":
        torque = tanh_rational_torque(law.b0, law.b1, law.b2, law.b3, law.wob_calibration)
    elif law.name == "viscous":
        torque = viscous_torque(law.cb, law.wob_calibration)
    elif law.name == "none":
        torque = no_torque
    else:
        raise ValueError(f"no reference for law {law.name}")
    ctl = None
    if control is not None:
        ctl = Control(control.kP1, control.kP2, control.kD1, control.kD2, control.kW,
                      control.wob_source, control.wob_limit)
    return Model(s.inertia_bit, s.inertia_top, s.stiffness, s.damping, torque, ctl)


# --- the equations of motion ----------------------------------------------------------------
def wob_command(m: Model, w_ref, wob_ref, th0d, thbd):
    """Commanded weight-on-bit [kN], saturated to [(1-f) W_ref, (1+f) W_ref] (docs/model.md §7)."""
    ctl = m.control
    if ctl is None or ctl.wob_source == "none":
        return wob_ref
    speed = th0d if ctl.wob_source == "top" else thbd
    w = wob_ref + ctl.kW * (speed - w_ref)
    return min(max(w, (1.0 - ctl.wob_limit) * wob_ref), (1.0 + ctl.wob_limit) * wob_ref)


def top_torque(m: Model, w_ref, t, th0, thb, th0d, thbd):
    """T_top of the general law (docs/model.md §7)."""
    g = m.control
    return (g.kP1 * (w_ref * t - th0) + g.kP2 * (w_ref * t - thb)
            + g.kD1 * (w_ref - th0d) + g.kD2 * (w_ref - thbd))


def accelerations(m: Model, w_ref, wob_ref, t, y):
    """(th0'', thb'', T_top, W, T_bit) at absolute state y = (th0, thb, th0', thb')."""
    th0, thb, th0d, thbd = y
    wob = wob_command(m, w_ref, wob_ref, th0d, thbd)
    tb = m.torque(thbd, wob)
    # I thb'' + k (thb - th0) + c (thb' - th0') = T_bit
    thbdd = (tb - m.k * (thb - th0) - m.c * (thbd - th0d)) / m.I
    if m.control is None:
        # th0 = w_ref t exactly: the motor supplies whatever torque that takes
        ttop = m.k * (th0 - thb) + m.c * (th0d - thbd)
        return 0.0, thbdd, ttop, wob, tb
    ttop = top_torque(m, w_ref, t, th0, thb, th0d, thbd)
    # I0 th0'' + k (th0 - thb) + c (th0' - thb') = T_top
    th0dd = (ttop - m.k * (th0 - thb) - m.c * (th0d - thbd)) / m.I0
    return th0dd, thbdd, ttop, wob, tb


def _rhs_imposed(m, w_ref, wob_ref):
    def f(t, u):  # u = (thb, thb'); th0 = w_ref t
        y = (w_ref * t, u[0], w_ref, u[1])
        return [u[1], accelerations(m, w_ref, wob_ref, t, y)[1]]
    return f


def _rhs_two_dof(m, w_ref, wob_ref):
    def f(t, y):
        a0, ab = accelerations(m, w_ref, wob_ref, t, y)[:2]
        return [y[2], y[3], a0, ab]
    return f


# --- initial states (docs/model.md §6) -----------------------------------------------------------------
def equilibrium(m: Model, w_ref, wob_ref):
    """Absolute state at t = 0 of the steady rotation at w_ref, found by solving the static
    balance of both bodies (speeds w_ref, so only the spring and the P gains act)."""
    tb = m.torque(w_ref, wob_ref)
    if m.control is None:
        # k (thb - th0) = T_bit, th0(0) = 0
        return np.array([0.0, tb / m.k, w_ref, w_ref])
    g = m.control
    # unknown angles (th0, thb) at t = 0:
    #   top:  k (th0 - thb) = kP1 (0 - th0) + kP2 (0 - thb)
    #   bit:  k (thb - th0) = T_bit(w_ref)
    A = np.array([[m.k + g.kP1, -m.k + g.kP2], [-m.k, m.k]])
    rhs = np.array([0.0, tb])
    if abs(np.linalg.det(A)) < 1e-12 * (m.k + g.kP1 + g.kP2) ** 2:
        raise ValueError("no equilibrium: the static balance is singular (no proportional gain)")
    th0, thb = np.linalg.solve(A, rhs)
    return np.array([th0, thb, w_ref, w_ref])


def initial(m: Model, w_ref, wob_ref, init="rest", perturbation=0.05):
    if init == "rest":
        y = np.zeros(4)
        if m.control is None:
            y[2] = w_ref  # the imposed top-drive turns at w_ref from t = 0
        return y
    y = equilibrium(m, w_ref, wob_ref)
    y[3] = w_ref * (1.0 + perturbation)
    return y


# --- solving -----------------------------------------------------------------------------------
@dataclass
class Solution:
    m: Model
    w_ref: float   # rad/s
    wob: float     # kN
    duration: float
    sol: object    # scipy OdeSolution (dense output)
    nfev: int

    def state(self, t):
        """Absolute state (4, len(t)) at times t."""
        t = np.atleast_1d(np.asarray(t, float))
        u = self.sol(t)
        if self.m.control is None:
            return np.vstack([self.w_ref * t, u[0], np.full(t.size, self.w_ref), u[1]])
        return u

    def series(self, t):
        """Channels like the engine's recording (SI; wob in kN)."""
        t = np.atleast_1d(np.asarray(t, float))
        y = self.state(t)
        out = np.array([accelerations(self.m, self.w_ref, self.wob, ti, y[:, i])[2:]
                        for i, ti in enumerate(t)])
        return {"top_speed": y[2], "bit_speed": y[3], "twist": y[0] - y[1],
                "top_torque": out[:, 0], "wob": out[:, 1], "bit_torque": out[:, 2],
                "th0": y[0], "thb": y[1]}

    def bit_extremes(self, t0, t1=None, step=2e-3):
        """Min and max of the bit speed over [t0, t1]: a fine dense-output grid refined by
        the vertex of a parabola through the best sample and its neighbours."""
        t1 = self.duration if t1 is None else t1
        n = int(math.ceil((t1 - t0) / step)) + 1
        t = np.linspace(t0, t1, n)
        w = self.state(t)[3]
        return _refined(t, w, np.argmin(w), -1), _refined(t, w, np.argmax(w), +1)

    def sss(self, window_start=None, t1=None):
        """SSS = (w_max - w_min) / (2 w_ref) over the window (docs/model.md §6)."""
        ws = self.duration / 2.0 if window_start is None else window_start
        lo, hi = self.bit_extremes(ws, t1)
        return (hi - lo) / (2.0 * self.w_ref)


def _refined(t, w, i, sign):
    if i == 0 or i == t.size - 1:
        return w[i]
    y0, y1, y2 = w[i - 1], w[i], w[i + 1]
    den = y0 - 2 * y1 + y2
    if den == 0:
        return y1
    s = 0.5 * (y0 - y2) / den          # vertex offset in steps, |s| <= 1/2 near an extremum
    v = y1 - 0.25 * (y0 - y2) * s
    return max(v, y1) if sign > 0 else min(v, y1)


def solve(m: Model, rpm, wob, *, init="rest", duration=200.0, perturbation=0.05,
          y0=None, rtol=1e-10, atol=1e-10, method="DOP853", max_step=np.inf) -> Solution:
    """Integrate the model at top-drive speed ``rpm`` [RPM] and weight-on-bit ``wob`` [kN]."""
    w_ref = rpm * RPM
    y = initial(m, w_ref, wob, init, perturbation) if y0 is None else np.asarray(y0, float)
    if m.control is None:
        f, u0 = _rhs_imposed(m, w_ref, wob), y[[1, 3]]
    else:
        f, u0 = _rhs_two_dof(m, w_ref, wob), y
    r = solve_ivp(f, (0.0, duration), u0, method=method, rtol=rtol, atol=atol,
                  dense_output=True, max_step=max_step)
    if not r.success:
        raise RuntimeError(f"reference solve failed: {r.message}")
    return Solution(m, w_ref, wob, duration, r.sol, r.nfev)
