"""An independent scipy reference of the field controllers' closed loops (docs/model.md §14)
on the study's lumped two-inertia string, for the tests (and for the engine's tests once the
field controllers are wired into it).

Written from the specification in ABSOLUTE coordinates ``y = (th0, thb, w0, wb, controller
states ...)`` and integrated with scipy's Radau (implicit: the stiff PI's top-drive pole is
at −Kp/I0 ≈ −3400 1/s on the study's string, ZTorque's filters at −1/(1 ms)) at tight
tolerance with dense output. The bit law and the string come from ``tests/reference.py``.
From the package only *numbers* are read: the rule's gains and filter constants, and the
observer's gain matrix L (its A, B, C are rebuilt here from k, c, I, I0, so a test can
compare them). Nothing here imports stickslip.control.parts or the engine.

Controllers:
- ``pi``: T = sat(Kp e + Ki q), q' = e = w_ref − w0;
- ``softtorque``: P = Kp e + Ki q; the motor gives sat(P + I_comp w0'), w0' from the top-drive
  balance I0 w0' = T − T_pipe (solved: unsaturated, (I0 − I_comp) w0' = P − T_pipe);
- ``ztorque``: e = w_ref − w_f − g (y_lp − y_hp)/ζ, q' = e, w_f' = (w0 − w_f)/T_w,
  y_lp' = (T_pipe − y_lp)/T_lp, y_hp' = (y_lp − y_hp)/T_hp, T = sat(Kp e + Ki q);
- ``pd-observed``: the general PD law of §7 (S3: kP1, kD1, kW on the bit speed; S4 adds
  kP2, kD2) with the bit speed and angle replaced by a linear observer's estimates
  x̂ = (φ̂, ŵ0, ŵb, d̂): x̂' = A x̂ + B T + L (y − C x̂), y = (w0, T_pipe) (+ optional noise).
T_pipe = k (th0 − thb) + c (w0 − wb), the torque of the pipe on the top-drive.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.integrate import solve_ivp

import reference as ref

RPM = ref.RPM


@dataclass(frozen=True)
class FieldLoop:
    """A lumped string (``ref.Model`` numbers: I, I0, k, c, torque) and a field controller:
    ``kind`` in pi, softtorque, ztorque, pd-observed, and its numbers."""

    m: ref.Model
    kind: str
    kp: float = 0.0
    ki: float = 0.0
    torque_limit: float = math.inf
    inertia_comp: float = 0.0           # softtorque
    zeta: float = 1.0                   # ztorque
    impedance_factor: float = 1.0
    high_pass: float = 10.0
    low_pass: float = 1e-3
    speed_filter: float = 1e-3
    control: ref.Control | None = None  # pd-observed: the PD gains and weight-on-bit law
    gain: np.ndarray | None = None      # pd-observed: the observer's L (4 x 2)
    noise: object = None                # pd-observed: t -> (speed noise, torque noise)

    @property
    def n_ctrl(self) -> int:
        return {"pi": 1, "softtorque": 1, "ztorque": 4, "pd-observed": 4}[self.kind]


def loop_from_rule(m: ref.Model, rule) -> FieldLoop:
    """Copy the numbers of a stickslip.control.field rule."""
    kind = rule.kind
    extra = {}
    if kind == "softtorque":
        extra = {"inertia_comp": rule.inertia_comp}
    if kind == "ztorque":
        extra = {"zeta": rule.zeta, "impedance_factor": rule.impedance_factor,
                 "high_pass": rule.high_pass, "low_pass": rule.low_pass,
                 "speed_filter": rule.speed_filter}
    return FieldLoop(m, kind, rule.kp, rule.ki, rule.torque_limit, **extra)


def observer_matrices(m: ref.Model):
    """(A, B, C) of the lumped string's observer model, x = (φ = th0 − thb, w0, wb, d)."""
    A = np.array([[0.0, 1.0, -1.0, 0.0],
                  [-m.k / m.I0, -m.c / m.I0, m.c / m.I0, 0.0],
                  [m.k / m.I, m.c / m.I, -m.c / m.I, 1.0 / m.I],
                  [0.0, 0.0, 0.0, 0.0]])
    B = np.array([0.0, 1.0 / m.I0, 0.0, 0.0])
    C = np.array([[0.0, 1.0, 0.0, 0.0], [m.k, m.c, -m.c, 0.0]])
    return A, B, C


def _sat(t, tmax):
    return min(max(t, -tmax), tmax)


def field_top(L: FieldLoop, inertia, wr, w0, tpipe, tload, x):
    """A field controller on the top-drive node (inertia [kg·m²], speed w0): its motor
    torque, the node's acceleration and the controller states' rates. ``tpipe`` the pipe's
    torque at the top (ZTorque's measurement), ``tload`` everything but the motor acting on
    the node (the pipe's torque and the node's own damping)."""
    if L.kind in ("pi", "softtorque"):
        e = wr - w0
        p = L.kp * e + L.ki * x[0]
        dx = np.array([e])
        if L.kind == "pi" or L.inertia_comp == 0.0:
            ttop = _sat(p, L.torque_limit)
            return ttop, (ttop - tload) / inertia, dx
        th0dd = (p - tload) / (inertia - L.inertia_comp)
        ttop = p + L.inertia_comp * th0dd
        if abs(ttop) > L.torque_limit:
            ttop = math.copysign(L.torque_limit, ttop)
            th0dd = (ttop - tload) / inertia
        return ttop, th0dd, dx
    if L.kind == "ztorque":
        q, wf, ylp, yhp = x
        e = wr - wf - L.impedance_factor * (ylp - yhp) / L.zeta
        dx = np.array([e, (w0 - wf) / L.speed_filter, (tpipe - ylp) / L.low_pass,
                       (ylp - yhp) / L.high_pass])
        ttop = _sat(L.kp * e + L.ki * q, L.torque_limit)
        return ttop, (ttop - tload) / inertia, dx
    raise ValueError(f"no reference for {L.kind}")


class _Rhs:
    def __init__(self, loop: FieldLoop, w_ref, wob_ref):
        self.loop, self.w_ref, self.wob_ref = loop, w_ref, wob_ref
        if loop.kind == "pd-observed":
            self.A, self.B, self.C = observer_matrices(loop.m)

    def parts(self, t, y):
        """(th0'', thb'', T_top, W, T_bit, T_pipe, controller derivatives)."""
        L, m, wr = self.loop, self.loop.m, self.w_ref
        th0, thb, w0, wb = y[:4]
        x = y[4:]
        tpipe = m.k * (th0 - thb) + m.c * (w0 - wb)
        wob = self.wob_ref
        if L.kind == "pd-observed":
            xh = x
            wb_hat = xh[2]
            thb_hat = th0 - xh[0]
            g = L.control
            ttop = (g.kP1 * (wr * t - th0) + g.kP2 * (wr * t - thb_hat)
                    + g.kD1 * (wr - w0) + g.kD2 * (wr - wb_hat))
            if g.wob_source != "none":
                src = w0 if g.wob_source == "top" else wb_hat
                wob = self.wob_ref + g.kW * (src - wr)
                wob = min(max(wob, (1 - g.wob_limit) * self.wob_ref),
                          (1 + g.wob_limit) * self.wob_ref)
            meas = np.array([w0, tpipe])
            if L.noise is not None:
                meas = meas + np.asarray(L.noise(t), float)
            dx = self.A @ xh + self.B * ttop + L.gain @ (meas - self.C @ xh)
            th0dd = (ttop - tpipe) / m.I0
        else:
            ttop, th0dd, dx = field_top(L, m.I0, wr, w0, tpipe, tpipe, x)
        tb = m.torque(wb, wob)
        thbdd = (tb + tpipe) / m.I
        return th0dd, thbdd, ttop, wob, tb, tpipe, dx

    def __call__(self, t, y):
        th0dd, thbdd, *_, dx = self.parts(t, y)
        return np.concatenate([[y[2], y[3], th0dd, thbdd], dx])


@dataclass
class FieldSolution:
    loop: FieldLoop
    w_ref: float
    wob: float
    duration: float
    sol: object
    rhs: _Rhs

    def state(self, t):
        return self.sol(np.atleast_1d(np.asarray(t, float)))

    def series(self, t):
        """Channels like the engine's recording (SI; wob in kN), plus the controller states
        ``ctrl`` (n_ctrl, samples) and, for pd-observed, ``bit_speed_estimate``."""
        t = np.atleast_1d(np.asarray(t, float))
        y = self.state(t)
        out = np.array([self.rhs.parts(ti, y[:, i])[2:6] for i, ti in enumerate(t)])
        s = {"top_speed": y[2], "bit_speed": y[3], "twist": y[0] - y[1], "th0": y[0],
             "thb": y[1], "top_torque": out[:, 0], "wob": out[:, 1], "bit_torque": out[:, 2],
             "pipe_torque": out[:, 3], "ctrl": y[4:]}
        if self.loop.kind == "pd-observed":
            s["bit_speed_estimate"] = y[6]
        return s

    def sss(self, window_start=None, step=2e-3):
        """SSS = (w_max − w_min)/(2 w_ref) of the bit speed over [window_start, duration]
        (default the second half), extremes refined as in tests/reference.py."""
        ws = self.duration / 2.0 if window_start is None else window_start
        n = int(math.ceil((self.duration - ws) / step)) + 1
        t = np.linspace(ws, self.duration, n)
        w = self.state(t)[3]
        lo = ref._refined(t, w, np.argmin(w), -1)
        hi = ref._refined(t, w, np.argmax(w), +1)
        return (hi - lo) / (2.0 * self.w_ref)


def solve(loop: FieldLoop, rpm, wob, *, duration=100.0, y0=None, rtol=1e-9, atol=1e-9,
          method="Radau", max_step=np.inf) -> FieldSolution:
    """From rest (every angle, speed and controller state zero) unless ``y0``."""
    w_ref = rpm * RPM
    y = np.zeros(4 + loop.n_ctrl) if y0 is None else np.asarray(y0, float)
    f = _Rhs(loop, w_ref, wob)
    r = solve_ivp(f, (0.0, duration), y, method=method, rtol=rtol, atol=atol,
                  dense_output=True, max_step=max_step)
    if not r.success:
        raise RuntimeError(f"reference solve failed: {r.message}")
    return FieldSolution(loop, w_ref, wob, duration, r.sol, f)


# --- the same controllers on the N-node chain ---------------------------------------------------

def chain_rhs(cm, loop: FieldLoop, w_ref, wob):
    """du/dt of the chain ``cm`` (tests/reference_chain.ChainModel, absolute coordinates
    ``u = (θ_0..θ_N, θ'_0..θ'_N, controller states)``) with ``loop``'s controller on node 0
    (its inertia and absolute damping; ``loop.m`` unused) and the bit law on node N at the
    constant weight-on-bit ``wob`` [kN]."""
    n1 = cm.inertia.size
    inv = 1.0 / cm.inertia

    def f(t, u):
        th, om, x = u[:n1], u[n1:2 * n1], u[2 * n1:]
        te = cm.stiffness * (th[:-1] - th[1:]) + cm.damping * (om[:-1] - om[1:])
        net = -cm.absolute * om
        net[:-1] -= te
        net[1:] += te
        net[-1] += float(cm.law.torque(om[-1], wob))
        # node 0: the controller's torque against the pipe and the node's own damping
        _, th0dd, dx = field_top(loop, cm.inertia[0], w_ref, om[0], te[0],
                                 te[0] + cm.absolute[0] * om[0], x)
        acc = net * inv
        acc[0] = th0dd
        return np.concatenate([om, acc, dx])
    return f


def chain_sparsity(n1, p):
    """The pattern of chain_rhs's Jacobian (for scipy's grouped finite differences)."""
    m = 2 * n1 + p
    S = np.zeros((m, m), dtype=bool)
    i = np.arange(n1)
    S[i, n1 + i] = True                     # θ' = ω
    for d in (-1, 0, 1):                    # a node's balance: its neighbours' θ and ω
        j = i[(i + d >= 0) & (i + d < n1)]
        S[n1 + j, j + d] = S[n1 + j, n1 + j + d] = True
    top = np.r_[0, 1, n1, n1 + 1, np.arange(2 * n1, m)]
    S[np.ix_(np.r_[n1, np.arange(2 * n1, m)], top)] = True   # node 0 and the controller
    return sp.csr_matrix(S)


def solve_chain(cm, loop: FieldLoop, rpm, wob, *, duration, rtol=1e-9, atol=1e-9):
    """From rest, Radau with the exact sparsity: the bit speed's SSS over the second half
    (extremes refined as in tests/reference.py) and the solution."""
    w_ref = rpm * RPM
    n1 = cm.inertia.size
    return _radau_sss(chain_rhs(cm, loop, w_ref, wob), 2 * n1 + loop.n_ctrl,
                      chain_sparsity(n1, loop.n_ctrl), 2 * n1 - 1, w_ref, duration, rtol,
                      atol)


def _radau_sss(f, m, sparsity, bit, w_ref, duration, rtol, atol):
    """Radau from rest (``m`` states) with the Jacobian's ``sparsity``: the SSS of state
    ``bit`` (the bit's speed) over the second half, extremes refined as in
    tests/reference.py, and the solution."""
    r = solve_ivp(f, (0.0, duration), np.zeros(m), method="Radau", rtol=rtol, atol=atol,
                  dense_output=True, jac_sparsity=sparsity)
    if not r.success:
        raise RuntimeError(f"reference solve failed: {r.message}")
    t = np.linspace(duration / 2.0, duration, int(duration / 2.0 / 2e-3) + 1)
    w = r.sol(t)[bit]
    lo = ref._refined(t, w, np.argmin(w), -1)
    hi = ref._refined(t, w, np.argmax(w), +1)
    return (hi - lo) / (2.0 * w_ref), r


# --- the observer's PD law on the N-node chain ----------------------------------------------------

def chain_observer_matrices(cm):
    """(A, B, C) of the chain's observer model, rebuilt from its numbers: x = (twists θ_e −
    θ_{e+1} (N), node speeds (N+1), bit torque), y = (θ_0', T_pipe)."""
    n1 = cm.inertia.size
    ne = n1 - 1
    d = np.zeros((ne, n1))
    d[np.arange(ne), np.arange(ne)] = 1.0
    d[np.arange(ne), np.arange(1, n1)] = -1.0
    minv = np.diag(1.0 / cm.inertia)
    m = 2 * n1
    a = np.zeros((m, m))
    a[:ne, ne:ne + n1] = d
    a[ne:ne + n1, :ne] = -minv @ d.T @ np.diag(cm.stiffness)
    a[ne:ne + n1, ne:ne + n1] = -minv @ (d.T @ np.diag(cm.damping) @ d + np.diag(cm.absolute))
    a[m - 2, m - 1] = 1.0 / cm.inertia[-1]
    b = np.zeros(m)
    b[ne] = 1.0 / cm.inertia[0]
    c = np.zeros((2, m))
    c[0, ne] = 1.0
    c[1, 0], c[1, ne], c[1, ne + 1] = cm.stiffness[0], cm.damping[0], -cm.damping[0]
    return a, b, c


def chain_observed_rhs(cm, control, gain, w_ref, wob_ref):
    """du/dt of the chain with the general PD law (a ControlLaw's kP1, kP2, kD1, kD2 and its
    weight-on-bit feedback) on an observer's estimates of the bit's angle and speed;
    u = (θ (N+1), θ' (N+1), x̂ (2N+2)), absolute coordinates; ``gain`` the observer's L
    in these coordinates."""
    n1 = cm.inertia.size
    inv = 1.0 / cm.inertia
    a, b, c = chain_observer_matrices(cm)
    g = control

    def f(t, u):
        th, om, xh = u[:n1], u[n1:2 * n1], u[2 * n1:]
        te = cm.stiffness * (th[:-1] - th[1:]) + cm.damping * (om[:-1] - om[1:])
        thb_hat, wb_hat = th[0] - xh[:n1 - 1].sum(), xh[2 * n1 - 2]
        ttop = (g.kP1 * (w_ref * t - th[0]) + g.kP2 * (w_ref * t - thb_hat)
                + g.kD1 * (w_ref - om[0]) + g.kD2 * (w_ref - wb_hat))
        wob = wob_ref
        if g.wob_source != "none":
            src = om[0] if g.wob_source == "top" else wb_hat
            wob = min(max(wob_ref + g.kW * (src - w_ref), (1 - g.wob_limit) * wob_ref),
                      (1 + g.wob_limit) * wob_ref)
        net = -cm.absolute * om
        net[:-1] -= te
        net[1:] += te
        net[-1] += float(cm.law.torque(om[-1], wob))
        net[0] += ttop
        dx = a @ xh + b * ttop + gain @ (np.array([om[0], te[0]]) - c @ xh)
        return np.concatenate([om, net * inv, dx])
    return f


def solve_chain_observed(cm, control, gain, rpm, wob, *, duration, rtol=1e-9, atol=1e-9):
    """From rest (estimates too), Radau with the Jacobian's sparsity: the bit speed's SSS
    over the second half and the solution."""
    w_ref = rpm * RPM
    n1 = cm.inertia.size
    m = 4 * n1
    pattern = chain_sparsity(n1, 0).toarray()
    S = np.zeros((m, m), dtype=bool)
    S[:2 * n1, :2 * n1] = pattern
    S[:, 2 * n1:] |= True                       # the estimates (the observer's gain is dense)
    S[2 * n1:, np.r_[0, 1, n1, n1 + 1]] = True  # the measurements and the motor torque
    S[2 * n1 - 1, 2 * n1:] = True
    S[n1, 2 * n1:] = True
    return _radau_sss(chain_observed_rhs(cm, control, gain, w_ref, wob), m,
                      sp.csr_matrix(S), 2 * n1 - 1, w_ref, duration, rtol, atol)
