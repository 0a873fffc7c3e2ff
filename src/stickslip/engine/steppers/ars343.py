"""The IMEX step of a stiff speed loop (docs/model.md §14.11).

A stiff PI speed loop puts an eigenvalue of ``-(Kp + c_0 + d_0) / I_0`` (about -3400 1/s for
the study's string) on the top-drive, and ZTorque's inner loop and millisecond filters do the
same through its states; explicit RK4 must then step at ~0.5 ms where the string and the
bit need 20 ms. Those stiff terms are linear (the controller's law, motor unsaturated), and
they sit in a small block of the state: the top-drive speed ``z[n]`` and the controller's
``ns`` states (p = 1 + ns variables). This stepper splits the right-hand side

    f(z) = L z_S + (f(z) - L z_S),

``L`` the p x p block of the loop's Jacobian over those variables (from the linearisation),
and integrates the first part implicitly and the rest explicitly with the IMEX Runge-Kutta
method ARS(3,4,3) of

    U. M. Ascher, S. J. Ruuth, R. J. Spiteri, "Implicit-explicit Runge-Kutta methods for
    time-dependent partial differential equations", Applied Numerical Mathematics 25 (1997)
    151-167, §2.7 (three implicit stages, four explicit, order 3, L-stable implicit part),

    implicit (first row zero):  γ;  (1-γ)/2, γ;  β1, β2, γ      explicit:  γ;  â31, â32;
    â41, â42, â43;   both: b = (0, β1, β2, γ), c = (0, γ, (1+γ)/2, 1),

γ = 0.4358665215 (root of 6x³ - 18x² + 9x - 1), β1 = -3γ²/2 + 4γ - 1/4, β2 = 3γ²/2 - 5γ + 5/4.
The explicit entries: the paper's â31 = 0.3212788860 and â42 = â43, with â32 and â41 from the
row sums and â42 from the coupling condition b·Â c = 1/6. The splitting is exact for any
``L``; ``L`` only decides stability, so at each stage the block follows the motor: solved
for the unsaturated motor, and again with the block's first row without the controller's
terms (``L_00 = -(c_0 + d_0) / I_0``) where that solution puts the torque at its limit. The
inverses of ``I - γ h L`` for both depend on h alone and are kept for the case's step; a
stage's solve is then one p x p product. The cost integral is the quadrature on the four
stage points with positive weights exact for cubics.
"""
from __future__ import annotations

from typing import ClassVar, NamedTuple

import numpy as np
from numba import njit

from ...parts.base import HOT, deref
from ...parts.controllers import command, torque_limit
from ..loop import rhs, signals
from . import N_SUB, StepperPart
from .rk4 import copy, crosses_clip, stable_step

GAMMA = 0.435866521508459
B1 = -1.5 * GAMMA * GAMMA + 4.0 * GAMMA - 0.25
B2 = 1.5 * GAMMA * GAMMA - 5.0 * GAMMA + 1.25
C3 = 0.5 * (1.0 + GAMMA)
#: implicit tableau (below the diagonal; the diagonal is GAMMA)
A32 = 0.5 * (1.0 - GAMMA)
A42, A43 = B1, B2
#: explicit tableau
H21 = GAMMA
H31 = 0.3212788860
H32 = C3 - H31
H42 = (1.0 / 6.0 - B2 * H32 * GAMMA) / (GAMMA * (GAMMA + C3))
H43 = H42
H41 = 1.0 - H42 - H43
#: weights of the cost quadrature on the stage points (0, γ, (1+γ)/2, 1), exact for cubics
_NODES = np.array([0.0, GAMMA, C3, 1.0])
Q1, Q2, Q3, Q4 = np.linalg.solve(np.vander(_NODES, 4, increasing=True).T,
                                 1.0 / np.arange(1.0, 5.0))


class Work(NamedTuple):
    """A case's work arrays: the explicit stages' rates and points, the implicit block's
    G at three stages, its inverses (unsaturated, saturated) and their scratch, the
    command's slope over the block and that times the unsaturated inverse, the h they are
    for."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    tmp: np.ndarray
    ys: np.ndarray
    ds: np.ndarray
    te: np.ndarray
    g1: np.ndarray
    g2: np.ndarray
    g3: np.ndarray
    r: np.ndarray
    wu: np.ndarray     # (I - γhL)^-1, row-major
    ws: np.ndarray     # the same with the saturated first row
    scratch: np.ndarray
    sg: np.ndarray     # σ_j = I_0 (L_0j - Lsat_0j)
    sw: np.ndarray     # σ W_u
    key: np.ndarray    # [the h of the inverses] (0: none)


@njit(**HOT)
def index(n, k):
    """Index in z of the block's k-th variable: the top-drive speed, then the states."""
    return n if k == 0 else 2 * n + k - 1


@njit(**HOT)
def entry_of(st, p, sat, i, j):
    """L_ij, the first row without the controller's terms when the motor is saturated."""
    if sat and i == 0:
        return st.lsat if j == 0 else 0.0
    return st.L[i * p + j]


@njit(**HOT)
def invert(st, p, sat, gh, inv, s):
    """``inv`` = (I - gh L)^-1 (row-major) by Gauss-Jordan elimination with partial
    pivoting, ``s`` its scratch (I - γhL is well conditioned: its eigenvalues 1 - γhλ, with
    Re λ < 0 for the block's stiff loop)."""
    for i in range(p):
        for j in range(p):
            s[i * p + j] = (1.0 if i == j else 0.0) - gh * entry_of(st, p, sat, i, j)
            inv[i * p + j] = 1.0 if i == j else 0.0
    for k in range(p):
        r = k
        for i in range(k + 1, p):
            if abs(s[i * p + k]) > abs(s[r * p + k]):
                r = i
        if r != k:
            for j in range(p):
                s[k * p + j], s[r * p + j] = s[r * p + j], s[k * p + j]
                inv[k * p + j], inv[r * p + j] = inv[r * p + j], inv[k * p + j]
        d = 1.0 / s[k * p + k]
        for j in range(p):
            s[k * p + j] *= d
            inv[k * p + j] *= d
        for i in range(p):
            if i != k:
                f = s[i * p + k]
                for j in range(p):
                    s[i * p + j] -= f * s[k * p + j]
                    inv[i * p + j] -= f * inv[k * p + j]


@njit(**HOT)
def setup(st, p, gh, wp):
    """What depends on h alone: both inverses, the command's slope over the block
    σ_j = I_0 (L_0j - Lsat_0j) [N·m per unit of z_j] and σ W_u."""
    w = deref(wp)
    invert(st, p, False, gh, w.wu, w.scratch)
    invert(st, p, True, gh, w.ws, w.scratch)
    for j in range(p):
        w.sg[j] = (1.0 / st.inv_top) * (st.L[j] - (st.lsat if j == 0 else 0.0))
    for j in range(p):
        acc = 0.0
        for i in range(p):
            acc += w.sg[i] * w.wu[i * p + j]
        w.sw[j] = acc


@njit(**HOT)
def implicit_part(lp, n, p, z, g):
    """G(z) = L z_S + (T(z) - T_lin(z)) / I_0 e_0 into g[:p] (T_lin the command, T its
    value after the limit: on the limit G holds the constant torque, so f - G never holds
    the stiff loop)."""
    sys = deref(lp)
    st = sys.stepper
    for i in range(p):
        acc = 0.0
        for j in range(p):
            acc += st.L[i * p + j] * z[index(n, j)]
        g[i] = acc
    tl = command(sys.top, z, signals(lp, z))
    tmax = torque_limit(sys.top)
    g[0] += (min(max(tl, -tmax), tmax) - tl) * st.inv_top


@njit(**HOT)
def implicit_stage(lp, n, p, gh, wp, z, g):
    """Solve a stage's block, Z_S = r_S + gh G(Z) (``z`` holds r on entry, Z on exit; its
    other variables are final), and put G(Z) = (Z_S - r_S) / gh into g[:p]. G is piecewise
    linear in Z_S: the command T_lin = rest + σ·Z_S is tried unsaturated (Z_S = W_u r_S),
    and where that puts it past the limit ±T_max the stage is solved with the torque at
    the limit: (I - gh L_sat) Z_S = r_S + gh (±T_max - rest) / I_0 e_0."""
    sys = deref(lp)
    w = deref(wp)
    r = w.r
    s_r = 0.0
    s_u = 0.0
    for k in range(p):
        rk = z[index(n, k)]
        r[k] = rk
        s_r += w.sg[k] * rk
        s_u += w.sw[k] * rk
    rest = command(sys.top, z, signals(lp, z)) - s_r
    tl = rest + s_u
    tmax = torque_limit(sys.top)
    mo = w.wu
    cst = 0.0
    if abs(tl) > tmax:
        mo = w.ws
        cst = gh * sys.stepper.inv_top * ((tmax if tl > 0 else -tmax) - rest)
    ig = 1.0 / gh
    for i in range(p):
        x = cst * mo[i * p]
        for j in range(p):
            x += mo[i * p + j] * r[j]
        z[index(n, i)] = x
        g[i] = (x - r[i]) * ig


@njit(**HOT)
def ars343(lp, z, d, h, y, wp):
    """One ARS(3,4,3) step from z (d = f(z)) into y; a, b, c receive f at stages 2-4, tmp
    the stage points. Returns the step's e2 by the stage quadrature. (The stages written
    out: a loop over the tableau's rows measured twice the step's cost.)"""
    sys = deref(lp)
    w = deref(wp)
    m = z.size
    n = (m - sys.stepper.ns) // 2
    p = sys.stepper.ns + 1
    gh = GAMMA * h
    if w.key[0] != h:  # depends on h alone: once per case (and its last step)
        setup(sys.stepper, p, gh, wp)
        w.key[0] = h
    wr = sys.case.w_ref
    a, b, c, tmp, g1, g2, g3 = w.a, w.b, w.c, w.tmp, w.g1, w.g2, w.g3
    implicit_part(lp, n, p, z, g1)
    for i in range(m):   # stage 2: Z2 = z + h â21 E1 + h γ G(Z2), E_j = f(Z_j) - G(Z_j)
        tmp[i] = z[i] + h * H21 * d[i]
    for k in range(p):
        tmp[index(n, k)] -= h * H21 * g1[k]
    implicit_stage(lp, n, p, gh, wp, tmp, g2)
    e2s = wr - tmp[n]
    rhs(lp, tmp, a, w.te)
    for i in range(m):   # stage 3
        tmp[i] = z[i] + h * (H31 * d[i] + H32 * a[i])
    for k in range(p):
        tmp[index(n, k)] += h * (-H31 * g1[k] + (A32 - H32) * g2[k])
    implicit_stage(lp, n, p, gh, wp, tmp, g3)
    e3s = wr - tmp[n]
    rhs(lp, tmp, b, w.te)
    for i in range(m):   # stage 4 (its G(Z4) is not needed: b4 multiplies f(Z4) whole)
        tmp[i] = z[i] + h * (H41 * d[i] + H42 * a[i] + H43 * b[i])
    for k in range(p):
        tmp[index(n, k)] += h * (-H41 * g1[k] + (A42 - H42) * g2[k] + (A43 - H43) * g3[k])
    implicit_stage(lp, n, p, gh, wp, tmp, g1)  # (G_1 is no longer needed)
    e4s = wr - tmp[n]
    rhs(lp, tmp, c, w.te)
    for i in range(m):
        y[i] = z[i] + h * (B1 * a[i] + B2 * b[i] + GAMMA * c[i])
    e1 = wr - z[n]
    return h * (Q1 * e1 * e1 + Q2 * e2s * e2s + Q3 * e3s * e3s + Q4 * e4s * e4s)


class Ars343(StepperPart):
    """ARS(3,4,3) with the top-drive speed and the controller's states implicit."""

    name: ClassVar[str] = "ars343"
    method: ClassVar[str] = "imex"

    @staticmethod
    def block_indices(system):
        """The implicit block's coordinates in the loop's state: node 0's speed, then the
        controller's states."""
        n = system.nodes
        a, b = system.layout()["top"]
        return np.r_[n, np.arange(a, b)]

    def block(self, lin):
        """(cases, p, p): the loop Jacobian's block over :meth:`block_indices` with the
        motor unsaturated and no bit slope (the controller is linear there)."""
        idx = self.block_indices(lin.system)
        return lin.jacobian(lin.guess(), slope=np.zeros(lin.cases), cols=idx, rows=idx)

    def radius_bounds(self, lin):
        """``(rho, rho_explicit, block)``: the RK4 step's bound and the IMEX explicit
        part's (the Jacobian less the block), from one set of Jacobians."""
        from ..linearize import radius_bound
        block = self.block(lin)
        keep, _ = lin.reduction()
        where = {k: i for i, k in enumerate(keep)}
        idx = np.array([where[k] for k in self.block_indices(lin.system)])
        rho, rho_e = radius_bound(lin, (idx, block))
        return rho, rho_e, block

    def step_sizes(self, lin, settings):
        _, rho_e, _ = self.radius_bounds(lin)
        return stable_step(rho_e, settings.dt_max, settings.courant)

    def values(self, cases, lin=None, **context):
        if lin is None:  # the linearisation's own loop: a placeholder of the right shape
            p = 1 + 4
            return {"L": np.zeros((cases, p * p)), "lsat": 0.0, "inv_top": 1.0, "ns": 0}
        block = self.block(lin)
        p = block.shape[-1]
        inv0, damp = lin.system.string.top_damping_rate()
        return {"L": block.reshape(cases, p * p), "lsat": damp, "inv_top": inv0, "ns": p - 1}

    def workspace(self, m, nodes):
        return Work(*[np.zeros(m) for _ in range(11)], *[np.zeros(m * m) for _ in range(3)],
                    np.zeros(m), np.zeros(m), np.zeros(1))

    class Record(NamedTuple):
        L: np.ndarray    # the block, row-major (p·p)
        lsat: float      # its L_00 with the motor saturated: -(c_0 + d_0) / I_0
        inv_top: float   # 1 / I_0
        ns: int          # the controller's states (p - 1)

        def begin(self, wp):
            deref(wp).key[0] = 0.0

        def step(self, lp, z, d, h, y, nd, wp):
            w = deref(wp)
            de2 = ars343(lp, z, d, h, y, wp)
            if crosses_clip(lp, z, y):  # N_SUB substeps across the clip's switch
                hs = h / N_SUB
                copy(z, w.ys)
                de2 = 0.0
                for _ in range(N_SUB):
                    rhs(lp, w.ys, w.ds, w.te)
                    de2 += ars343(lp, w.ys, w.ds, hs, y, wp)
                    copy(y, w.ys)
            tt, wob, tb = rhs(lp, y, nd, w.te)
            return de2, tt, wob, tb
