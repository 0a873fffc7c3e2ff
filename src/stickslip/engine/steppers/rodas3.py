"""A linearly implicit step for the N-node chain (docs/model.md §13.7).

The explicit RK4 step of a long string is bound by its stiffest eigenvalues (the bit law's
steep slope near w = 0 on the light bottom node, the modal damping's overdamped top modes),
not by its highest natural frequency. This stepper integrates the same right-hand side with
**RODAS3**, the stiffly accurate, L-stable Rosenbrock method of order 3 with four stages of

    A. Sandu, J. G. Verwer, J. G. Blom, E. J. Spee, G. R. Carmichael, F. A. Potra,
    "Benchmarking stiff ODE solvers for atmospheric chemistry problems II: Rosenbrock
    solvers", Atmospheric Environment 31 (1997) 3459-3472,

in the form of E. Hairer, G. Wanner, *Solving ODEs II* (Springer 1996), §IV.7 (autonomous,
transformed stages ``U_i``, exact Jacobian ``J`` at the step's start, ``γ = 1/2``):

    (I/(γh) − J) U_i = f(z + Σ_{j<i} a_ij U_j) + Σ_{j<i} (c_ij / h) U_j,   y = z + Σ m_i U_i
    a21 = 0, a31 = 2, a32 = 0, a41 = 2, a42 = 0, a43 = 1;
    c21 = 4, c31 = 1, c32 = −1, c41 = 1, c42 = −1, c43 = −8/3;   m = (2, 0, 1, 1).

**The stages' right-hand sides.** Every row of f but the bit's speed is affine in the state
(the chain's torques, a linear top law on node 0; the bit law and the actuator act on the
bit's speed row alone). There ``f(z + ΔU) = f(z) + J ΔU`` exactly, and each stage's own
system gives ``J U_j = (U_j − R_j) / g`` (``R_j = g · (its right-hand side)``, ``g = γh``),
so ``R_3 = (2 + γ c31) U_1 + γ c32 U_2 − g f(z)`` and ``R_4 = (1 + γ c43) U_3``, and the
step's end ``f(y) = (FU1 U_1 + FU2 U_2 + FU3 U_3 + U_4) / g`` on those rows; the bit's speed
row is evaluated at the stage point (O(1)).

**The stage solve, O(N).** With z = (angles φ, speeds w), ``J = [[0, I], [M⁻¹P, M⁻¹Q]]``
and the angle rows ``U_φ = R_φ + g U_w``, one system in the speeds remains:
``(M + g (C + C_c − D_b) + g² (K + K_c)) U_w = M R_w + g P R_φ``, i.e. ``A = A0 + E``:
``A0`` symmetric tridiagonal (the chain and the top law's gains on node 0), factored once
per step size by a twisted factorisation (Thomas elimination from both ends to the middle
row: two independent recurrences of N/2 the processor overlaps); ``E`` on rows and columns
{0, bit} (the bit's tangent, the top law's bit gains, the actuator's feedback from the
top-drive speed) enters by the Woodbury identity through ``A0^-1 e_0`` and ``A0^-1 e_bit``,
cached with the factors. Under imposed speed node 0 is held (its row and column dropped).

**Contacts** (a string in a deviated well, docs/model.md §17.3) make every speed row
nonlinear: their slopes at the step's start join A0's diagonal (A0 refactored at every
step), and each contact's remainder over that tangent is added at the stage points, carried
into the later stages' sums (:func:`contact_remainders`); a step across a contact's switch
is redone in substeps that end just past it (:func:`contact_switch`).

**An observer's states** (S3, S4 on the estimated bit speed) are solved beside the
string's: the observer's model is the chain too (:mod:`.observer_block`, O(N)), and its
couplings to the string are five rank-1 terms (the section "the bit-speed observer's
states" below).

**The cost quadrature**: ``∫ (w_ref − θ0')² dt`` over a step by the corrected trapezoid
(fourth order).

**The step's length** is the error control's (:func:`controlled_step`): the embedded
estimate against the case's tolerance (``Record.tol``, SimSettings.step_tol), lengths from
a ladder (:func:`level`), at most the case's longest step; a step across a switch of the
weight-on-bit clip is redone in N_SUB substeps.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numpy as np
from numba import njit

from ...parts.base import HOT, Shared, default, deref, interface
from ...parts.bitlaws import dtorque_dwob, slope, torque
from ...parts.controllers import close, held, stateful, torque_limit
from ...parts.strings import contact, in_contact, nodes, switch_speed
from ...parts.controllers import command as top_command
from ...parts.estimators import feedback_estimated
from ...parts.wob import command, gain
from ..loop import rhs, signals
from . import N_SUB, StepperPart
from . import observer_block as ob
from .rk4 import copy, crosses_clip

#: RODAS3's coefficients (module docstring); GAMMA its diagonal γ
GAMMA = 0.5
C21, C31, C32, C41, C42, C43 = 4.0, 1.0, -1.0, 1.0, -1.0, -8.0 / 3.0
S3U1, S3U2 = 2.0 + GAMMA * C31, GAMMA * C32
S4U3 = 1.0 + GAMMA * C43
FU1, FU2, FU3 = 2.0 - S3U1, -S3U2, 1.0 - S4U3
assert C41 == C31 and C42 == C32  # what R_4 = S4U3 U_3 takes
#: the default local error tolerance of a step, relative to w_ref (see error_estimate;
#: SimSettings.step_tol)
LOCAL_TOL = 1e-5
#: the smallest error-controlled step, as a fraction of the case's longest (then accepted
#: as is)
MIN_SUBSTEP = 1e-6
#: a case's first step, as a fraction of its longest; the factors by which the next step
#: may shrink or grow
FIRST_STEP, SHRINK, GROW = 1e-3, 0.2, 2.0
#: the step lengths per octave (:func:`level`)
LEVELS = 4
#: the implicit step is IMPLICIT_COURANT / ω_max (ω_max the undamped chain's highest
#: natural frequency), capped by SimSettings.dt_max (docs/model.md §13.7)
IMPLICIT_COURANT = 1.5
#: the scalars of a case's factorisation (Work.sc): the step it is for, A[0, bit], the
#: middle row, its 1/pivot, its sub- and super-diagonal; 1 while a controller with states
#: drives the motor below its limit at the step's start (0: saturated)
SC_KEY, SC_CTOP, SC_MID, SC_PMID, SC_OFFL, SC_OFFR, SC_ON, SC_NEXT, SC_TAKEN = range(9)
#: a controller with states (its tangent Record.G): its columns of the loop's state are
#: node 0's and node 1's angles and speeds, then its own states
TOP_COLS = 4


@interface
def linear_gains(self):
    """A stateless linear top law's gains ``(kP1, kP2, kD1, kD2)``: its torque
    ``-kP1 phi_0 - kP2 phi_fb + kD1 (w_ref - w_0) + kD2 (w_ref - w_fb)`` (the implicit
    stepper's Jacobian on node 0); zeros for imposed speed."""


@default(linear_gains)
def _no_linear_gains(self):
    return 0.0, 0.0, 0.0, 0.0  # a controller with states: its block is the stepper's own


#: the rows of a case's factors (Work.F, n each): 1 / pivot (before factoring: A0's
#: diagonal), multipliers, elimination factors, node inertias, g k_e, A0^-1 e_0 (before
#: factoring: A0's off-diagonal), A0^-1 e_bit
F_IPV, F_ML, F_FE, F_INE, F_GK, F_Q0, F_QB = range(7)


class Work(NamedTuple):
    """A case's work arrays: the factors (F_* rows), the four stages, scratch, two state
    copies, the factorisation's scalars (SC_*). Few arrays: the hot calls pass them
    (numba passes every field of a tuple as its own argument)."""

    F: np.ndarray     # (7, n)
    U: np.ndarray     # (4, m) the stages
    ys: np.ndarray
    te: np.ndarray
    zz: np.ndarray
    dd: np.ndarray
    sc: np.ndarray
    X: np.ndarray     # a controller's states' block for the step size (top_refresh)
    O: np.ndarray     # (5, m) the observer's block: Z_0..Z_4 (obs_refresh)
    OF: np.ndarray    # (observer_block.F_ROWS, n) its model's factors
    K: np.ndarray     # its Woodbury matrices and the step's bit tangent (K_*)
    CT: np.ndarray    # (4, n) the nodes' contact torques and slopes at the step's start,
                      # their remainders at stages 3 and 4 (contact_remainders)


# --- A0: build, factor, solve ---------------------------------------------------------------

@njit(**HOT)
def chain_gains(lp):
    """The top law's gains on the string's own coordinates (A0's): :func:`linear_gains`;
    on an observer's estimates the bit terms act on the estimator's states (the feedback
    angle is node 0's minus the estimated twists: kP2 joins kP1), :func:`obs_refresh`."""
    sys = deref(lp)
    kp1, kp2, kd1, kd2 = linear_gains(sys.top)
    if feedback_estimated(sys.estimator):
        return kp1 + kp2, 0.0, kd1, 0.0
    return kp1, kp2, kd1, kd2


@njit(**HOT)
def first_row(lp):
    """The speed system's first unknown: node 1 when node 0 is held, else node 0."""
    sys = deref(lp)
    return 1 if held(sys.top) else 0


@njit(**HOT)
def assemble(lp, n, g, z, wp):
    """A0 = M + g C' + g² K' into (diagonal ``ipv``, off-diagonal ``q0``), g k_e into
    ``gk``; returns A[0, bit] (the top law's bit gains). In a well, C' has the contacts'
    slopes at ``z`` (kept in Work.CT with their torques)."""
    sys = deref(lp)
    w = deref(wp)
    ch = sys.string
    dg, off, ine, gk = w.F[F_IPV], w.F[F_Q0], w.F[F_INE], w.F[F_GK]
    for i in range(n):
        ine[i] = 1.0 / ch.inv[i]
        dg[i] = ine[i] + g * ch.ca[i]
        off[i] = 0.0
        gk[i] = 0.0
        w.F[F_ML, i] = 0.0
        w.F[F_FE, i] = 0.0
    for e in range(n - 1):
        gk[e] = g * ch.k[e]
        a = g * ch.c[e] + g * gk[e]
        dg[e] += a
        dg[e + 1] += a
        off[e] = -a
    if in_contact(ch):
        ct = w.CT
        for i in range(n):
            ct[0, i], ct[1, i] = contact(ch, i, z[n + i])
            dg[i] -= g * ct[1, i]
    if first_row(lp) == 0:
        kp1, kp2, kd1, kd2 = chain_gains(lp)
        dg[0] += g * kd1 + g * g * kp1
        return g * kd2 + g * g * kp2
    return 0.0


@njit(**HOT)
def eliminate_down(i, i0, dg, off, ipv, fe, ml):
    """Row i of the top half eliminated downwards: pivot, factor, multiplier."""
    p = dg[i] - (off[i - 1] * fe[i - 1] if i > i0 else 0.0)
    ipv[i] = 1.0 / p
    fe[i] = off[i] * ipv[i]
    ml[i] = off[i - 1] * ipv[i] if i > i0 else 0.0


@njit(**HOT)
def eliminate_up(i, nb, dg, off, ipv, fe, ml):
    """Row i of the bottom half eliminated upwards."""
    p = dg[i] - (off[i] * fe[i + 1] if i < nb else 0.0)
    ipv[i] = 1.0 / p
    fe[i] = off[i - 1] * ipv[i]
    ml[i] = off[i] * ipv[i] if i < nb else 0.0


@njit(**HOT)
def refresh(lp, n, h, z, wp):
    """A0 for step h (at z in a well) and its twisted factorisation about the middle row
    k (rows i0..k-1 eliminated downwards, k+1..bit upwards); then A0^-1 e_0 and
    A0^-1 e_bit."""
    w = deref(wp)
    g = GAMMA * h
    nb = n - 1
    ipv, ml, fe, q0, qb = w.F[F_IPV], w.F[F_ML], w.F[F_FE], w.F[F_Q0], w.F[F_QB]
    dg, off = ipv, q0   # overwritten by the factors
    w.sc[SC_CTOP] = assemble(lp, n, g, z, wp)
    i0 = first_row(lp)
    k = i0 + (n - i0) // 2
    nbot = nb - k
    for j in range(nbot):   # both halves in one loop: two chains of divisions side by side
        eliminate_down(i0 + j, i0, dg, off, ipv, fe, ml)
        eliminate_up(nb - j, nb, dg, off, ipv, fe, ml)
    if k - i0 > nbot:
        eliminate_down(k - 1, i0, dg, off, ipv, fe, ml)
    offl = off[k - 1] if k > i0 else 0.0
    offr = off[k] if k < nb else 0.0
    p = dg[k] - (offl * fe[k - 1] if k > i0 else 0.0) - (offr * fe[k + 1] if k < nb else 0.0)
    ipv[k] = 1.0 / p
    w.sc[SC_MID], w.sc[SC_PMID], w.sc[SC_OFFL], w.sc[SC_OFFR] = k, 1.0 / p, offl, offr
    for i in range(n):
        q0[i] = 0.0
        qb[i] = 0.0
    qb[nb] = 1.0
    a0_solve(n, i0, w.F, w.sc, qb)
    if i0 == 0:
        q0[0] = 1.0
        a0_solve(n, i0, w.F, w.sc, q0)
    if stateful(deref(lp).top):
        top_refresh(lp, g, wp)
    if feedback_estimated(deref(lp).estimator):
        obs_refresh(lp, n, g, wp)
    w.sc[SC_KEY] = h


@njit(**HOT)
def a0_solve(n, i0, F, sc, x):
    """Solve A0 x = r in place on x[i0:n] with the twisted factors."""
    ipv = F[F_IPV]
    for i in range(i0, n):
        x[i] *= ipv[i]
    a0_sweeps(n, i0, F, sc, x)


@njit(fastmath={"contract"}, **HOT)
def a0_sweeps(n, i0, F, sc, x):
    """:func:`a0_solve`'s two sweeps on x[i0:n], each row already scaled by its 1/pivot:
    the two half sweeps to the middle row, then outwards (each loop runs both halves, so
    the two recurrences of one fused multiply-add a row overlap)."""
    ml, fe = F[F_ML], F[F_FE]
    nb = n - 1
    k = int(sc[SC_MID])
    nt = k - i0
    nbot = nb - k
    yt = 0.0
    yb = 0.0
    for j in range(nbot):
        it = i0 + j
        ib = nb - j
        yt = x[it] - ml[it] * yt
        x[it] = yt
        yb = x[ib] - ml[ib] * yb
        x[ib] = yb
    if nt > nbot:
        yt = x[k - 1] - ml[k - 1] * yt
        x[k - 1] = yt
    xm = x[k] - (sc[SC_OFFL] * yt + sc[SC_OFFR] * yb) * sc[SC_PMID]
    x[k] = xm
    vt = xm
    vb = xm
    for j in range(nbot):
        it = k - 1 - j
        vt = x[it] - fe[it] * vt
        x[it] = vt
        ib = k + 1 + j
        vb = x[ib] - fe[ib] * vb
        x[ib] = vb
    if nt > nbot:
        x[i0] = x[i0] - fe[i0] * vt


# --- a controller with states: its block eliminated from the stage systems ------------------
#
# The controller's states x and its torque T are affine in (phi_0, phi_1, w_0, w_1, x) while
# the motor is below its limit (Record.G: their tangent, the torque's row first). A stage's
# rows of x, ``(I - g A) U_x = R_x + g B U_cols``, give U_x from node 0's and 1's unknowns;
# put into node 0's speed row, the torque adds ``-g (alpha_0 U_w0 + alpha_1 U_w1)`` to its
# matrix row (Woodbury's rank-2 correction, with the bit's) and ``g r_T`` to its right-hand
# side. Work.X: S = (I - g A)^-1 (p·p), a_x S (p), g S b for the columns phi_0, phi_1 and
# g S b~ for w_0, w_1 (4p), alpha_0, alpha_1, rho_0, rho_1, the stage's known part of U_x
# (p), scratch (2 p·p).

@njit(**HOT)
def gauss_jordan(M, p):
    """``[A | I]`` (p x 2p, row-major, in place) to ``[I | A^-1]``, partial pivoting."""
    w = 2 * p
    for c in range(p):
        r = c
        for i in range(c + 1, p):
            if abs(M[i * w + c]) > abs(M[r * w + c]):
                r = i
        for j in range(w):
            M[c * w + j], M[r * w + j] = M[r * w + j], M[c * w + j]
        piv = 1.0 / M[c * w + c]
        for j in range(w):
            M[c * w + j] *= piv
        for i in range(p):
            if i != c:
                f = M[i * w + c]
                for j in range(w):
                    M[i * w + j] -= f * M[c * w + j]


@njit(**HOT)
def tilde(G, row, c, g):
    """Row ``row`` of the tangent at column c, a speed column (w_0, w_1) with g times its
    angle's added (the angles' unknowns are R_phi + g U_w)."""
    return G[row + c] + (g * G[row + c - 2] if c >= 2 else 0.0)


@njit(**HOT)
def top_refresh(lp, g, wp):
    """Work.X for the stage factor g (module section above)."""
    st = deref(lp).stepper
    X = deref(wp).X
    G, p = st.G, st.p
    k = TOP_COLS + p
    pp = p * p
    M = X[pp + 6 * p + 4:]
    for i in range(p):
        for j in range(p):
            M[i * 2 * p + j] = (1.0 if i == j else 0.0) - g * G[k + i * k + TOP_COLS + j]
            M[i * 2 * p + p + j] = 1.0 if i == j else 0.0
    gauss_jordan(M, p)
    for i in range(p):
        for j in range(p):
            X[i * p + j] = M[i * 2 * p + p + j]
    for j in range(p):   # a_x S
        X[pp + j] = 0.0
        for i in range(p):
            X[pp + j] += G[TOP_COLS + i] * X[i * p + j]
    base = pp + 5 * p
    for c in range(TOP_COLS):   # g S b_c; a speed column's b~ adds g b of its angle's
        for i in range(p):
            acc = 0.0
            for j in range(p):
                acc += X[i * p + j] * tilde(G, k + j * k, c, g)
            X[pp + p + c * p + i] = g * acc
        dot = 0.0
        for j in range(p):
            dot += X[pp + j] * tilde(G, k + j * k, c, g)
        # alpha_0, alpha_1 (the speeds' columns), rho_0, rho_1 (the angles')
        X[base + (c + 2) % 4] = tilde(G, 0, c, g) + g * dot


@njit(**HOT)
def top_pre(lp, n, g, u, wp):
    """Before a stage's solve: the known part of U_x (from R_x, R_phi0, R_phi1) into
    Work.X, and the torque's ``g r_T`` into node 0's speed row of ``u``."""
    sys = deref(lp)
    w = deref(wp)
    X = w.X
    p, x0 = sys.stepper.p, sys.stepper.x0
    pp = p * p
    base = pp + 5 * p
    r0, r1 = u[0], u[1]
    rt = X[base + 2] * r0 + X[base + 3] * r1
    for i in range(p):
        acc = X[pp + p + i] * r0 + X[pp + 2 * p + i] * r1
        for j in range(p):
            acc += X[i * p + j] * u[x0 + j]
        X[base + 4 + i] = acc
        rt += X[pp + i] * u[x0 + i]
    u[n] += g * rt * w.sc[SC_ON] * sys.string.inv[0]


@njit(**HOT)
def top_post(lp, n, u, y, into, wp):
    """After a stage's solve: U_x from node 0's and 1's speeds (into ``u``; ``y += U_x``
    if ``into``)."""
    sys = deref(lp)
    X = deref(wp).X
    p, x0 = sys.stepper.p, sys.stepper.x0
    pp = p * p
    uw0, uw1 = u[n], u[n + 1]
    for i in range(p):
        ux = X[pp + 5 * p + 4 + i] + X[pp + 3 * p + i] * uw0 + X[pp + 4 * p + i] * uw1
        u[x0 + i] = ux
        if into:
            y[x0 + i] += ux


@njit(**HOT)
def top_rates(lp, n, y, wp):
    """Node 0's speed rate and the controller's states' rates at ``y`` into Work.ys (their
    rows), O(p): the rows a stage evaluates at its point (the motor's limit is not
    affine)."""
    sys = deref(lp)
    r = deref(wp).ys
    s = signals(lp, y)
    r[n] = 0.0 - s.pipe_torque - sys.string.ca[0] * y[n]
    if in_contact(sys.string):
        r[n] += contact(sys.string, 0, y[n])[0]
    return close(sys.top, sys.string, y, r, s)


@njit(**HOT)
def top_stage_rows(lp, n, y, u, ih, g, c1, c2, c3, u1, u2, u3, wp):
    """A stage's right-hand side on node 0's speed row and the states' rows, evaluated at
    its point ``y``: ``g (f(y) + (c1 U_1 + c2 U_2 + c3 U_3) / h)``."""
    st = deref(lp).stepper
    top_rates(lp, n, y, wp)
    r = deref(wp).ys
    for k in range(st.p + 1):
        i = n if k == 0 else st.x0 + k - 1
        u[i] = g * (r[i] + ih * (c1 * u1[i] + c2 * u2[i] + c3 * u3[i]))


@njit(**HOT)
def top_end(lp, n, y, fy, wp):
    """f(y) on node 0's speed row and the states' rows (evaluated: the stages' affine sum
    does not hold across the motor's limit)."""
    st = deref(lp).stepper
    top_rates(lp, n, y, wp)
    r = deref(wp).ys
    fy[n] = r[n]
    for k in range(st.p):
        fy[st.x0 + k] = r[st.x0 + k]


@njit(**HOT)
def top_woodbury(lp, n, z, g, ct, cb, dl, wp):
    """:func:`woodbury`'s correction with the controller's states' rank-2 part on node 0's
    row (columns 0 and 1): ``(I + V^T Q)^-1 V^T`` on (y_0, y_bit, y_1)."""
    sys = deref(lp)
    w = deref(wp)
    s = signals(lp, z)
    on = 1.0 if abs(top_command(sys.top, z, s)) < torque_limit(sys.top) else 0.0
    w.sc[SC_ON] = on
    p = sys.stepper.p
    base = p * p + 5 * p
    e00 = -g * w.X[base] * on
    e01 = -g * w.X[base + 1] * on
    nb = n - 1
    q0, qb = w.F[F_Q0], w.F[F_QB]
    k00 = 1.0 + e00 * q0[0] + e01 * q0[1] + ct * q0[nb]
    k01 = e00 * qb[0] + e01 * qb[1] + ct * qb[nb]
    k10 = cb * q0[0] + dl * q0[nb]
    k11 = 1.0 + cb * qb[0] + dl * qb[nb]
    det = k00 * k11 - k01 * k10
    i00, i01, i10, i11 = k11 / det, -k01 / det, -k10 / det, k00 / det
    return (i00 * e00 + i01 * cb, i00 * ct + i01 * dl, i10 * e00 + i11 * cb,
            i10 * ct + i11 * dl, i00 * e01, i10 * e01)


# --- the bit-speed observer's states, solved with the string's -------------------------------
#
# On an observer's estimates (feedback_estimated) the stage matrix is S - sum_k u_k v_k^T: S
# the string's stage operator (A0 with chain_gains) beside the observer model's
# (observer_block), and five rank-1 couplings:
#   0: the bit's tangent, u = g/I_bit e_wb, v = dT/dw e_wb + dT/dW kW e_src (per step);
#   1: the law's bit terms on the estimates, u = g/I_0 e_w0, v = kP2 sum e_twist^ - kD2 e_wb^;
#   2: the motor torque into the observer, u = g B, v = dT_top/dz;
#   3, 4: the innovation, u = g L_j, v = dy_j/dz - C_j (y = top-drive speed, pipe torque).
# Woodbury: U = x + Z (I - V^T Z)^-1 V^T x with x = S^-1 R and Z = S^-1 U, kept per step size
# (Z_0, Z_1 on the string's rows, Z_2..Z_4 on the observer's) with rows 1..4 of V^T Z; row
# 0 and the 5 x 5 inverse per step. Every v_k is sparse but the innovation's C rows: O(N).

#: Work.K: V^T Z (5 x 5), (I - V^T Z)^-1, Gauss-Jordan's scratch, the step's bit tangent
#: (dT/dw, dT/dW kW, the feedback source's column or -1)
K_VZ, K_INV, K_GJ, K_SL, K_SIZE = 0, 25, 50, 100, 104
NO_COR = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@njit(**HOT)
def obs_v(lp, n, j, x, K):
    """v_j^T x (the section above) for a vector x of the loop's state."""
    sys = deref(lp)
    st = sys.stepper
    xo = st.xo
    if j == 0:
        col = int(K[K_SL + 2])
        return K[K_SL] * x[2 * n - 1] + (K[K_SL + 1] * x[col] if col >= 0 else 0.0)
    if j <= 2:
        kp1, kp2, kd1, kd2 = linear_gains(sys.top)
        acc = -kd2 * x[xo + 2 * n - 2]
        if kp2 != 0.0:
            for e in range(n - 1):
                acc += kp2 * x[xo + e]
        if j == 2:
            acc -= (kp1 + kp2) * x[0] + kd1 * x[n]
        return acc
    ch = sys.string
    if j == 3:
        acc = x[n]
        row = st.od[ob.OD_C0]
    else:
        acc = ch.k[0] * (x[0] - x[1]) + ch.c[0] * (x[n] - x[n + 1])
        row = st.od[ob.OD_C1]
    for i in (0, n - 1, n):   # C's columns (observer_block.measured_columns)
        acc -= row[i] * x[xo + i]
    return acc


@njit(**HOT)
def obs_column(od, row, xo, n, g, F, z):
    """Z = S^-1 (g times the observer's column ``row`` of od), on the observer's rows."""
    for i in range(2 * n):
        z[xo + i] = g * od[row, i]
    ob.solve(n, g, F, z, xo)


@njit(**HOT)
def obs_refresh(lp, n, g, wp):
    """Work.O and rows 1..4 of V^T Z for the stage factor g (A0's factors done)."""
    sys = deref(lp)
    w = deref(wp)
    st = sys.stepper
    O, K, F = w.O, w.K, w.OF
    ob.factor(st.od, n, g, F)
    for k in range(5):
        for i in range(O.shape[1]):
            O[k, i] = 0.0
    O[0, 2 * n - 1] = g * sys.string.inv[n - 1]
    O[1, n] = g * sys.string.inv[0]
    kp1, kp2, _, _ = chain_gains(lp)
    for k in range(2):
        stage_solve(O[k], O[k], w.F, w.sc, NO_COR, g, n, 0, kp1, kp2, False)
    obs_column(st.od, ob.OD_B, st.xo, n, g, F, O[2])
    obs_column(st.od, ob.OD_L0, st.xo, n, g, F, O[3])
    obs_column(st.od, ob.OD_L1, st.xo, n, g, F, O[4])
    for j in range(1, 5):
        for k in range(5):
            K[K_VZ + 5 * j + k] = obs_v(lp, n, j, O[k], K)


@njit(**HOT)
def obs_woodbury(lp, n, g, sl, dtw, src, wp):
    """The step's row 0 of V^T Z (the bit's tangent ``sl``, ``dtw`` at its start) and
    (I - V^T Z)^-1; returns no correction for :func:`stage_solve` (its Woodbury is this)."""
    w = deref(wp)
    O, K = w.O, w.K
    K[K_SL] = sl
    K[K_SL + 1] = dtw
    K[K_SL + 2] = n if src == 1 else (deref(lp).stepper.xo + 2 * n - 2 if src == 2 else -1)
    for k in range(5):
        K[K_VZ + k] = obs_v(lp, n, 0, O[k], K)
    M = K[K_GJ:K_GJ + 50]
    for i in range(5):
        for j in range(5):
            M[i * 10 + j] = (1.0 if i == j else 0.0) - K[K_VZ + 5 * i + j]
            M[i * 10 + 5 + j] = 1.0 if i == j else 0.0
    gauss_jordan(M, 5)
    for i in range(5):
        for j in range(5):
            K[K_INV + 5 * i + j] = M[i * 10 + 5 + j]
    return NO_COR


@njit(**HOT)
def obs_solve(lp, n, u, y, g, into, wp):
    """A stage's solve with the observer's states (the section above); ``y += U`` if
    ``into``."""
    sys = deref(lp)
    w = deref(wp)
    O, K = w.O, w.K
    xo = sys.stepper.xo
    kp1, kp2, _, _ = chain_gains(lp)
    stage_solve(u, y, w.F, w.sc, NO_COR, g, n, 0, kp1, kp2, False)
    ob.solve(n, g, w.OF, u, xo)
    t0, t1, t2 = obs_v(lp, n, 0, u, K), obs_v(lp, n, 1, u, K), obs_v(lp, n, 2, u, K)
    t3, t4 = obs_v(lp, n, 3, u, K), obs_v(lp, n, 4, u, K)
    c = K[K_GJ:K_GJ + 5]   # (scratch: the inverse is read from K_INV)
    for k in range(5):
        r = K_INV + 5 * k
        c[k] = K[r] * t0 + K[r + 1] * t1 + K[r + 2] * t2 + K[r + 3] * t3 + K[r + 4] * t4
    for i in range(2 * n):
        u[i] += c[0] * O[0, i] + c[1] * O[1, i]
    for i in range(xo, xo + 2 * n):
        u[i] += c[2] * O[2, i] + c[3] * O[3, i] + c[4] * O[4, i]
    if into:
        for i in range(u.size):
            y[i] += u[i]


@njit(**HOT)
def obs_end_rates(lp, n, g, wp, fy):
    """f(y) on the observer's rows from the stages (affine rows, as :func:`end_rates`)."""
    w = deref(wp)
    xo = deref(lp).stepper.xo
    ig = 1.0 / g
    u1, u2, u3, u4 = w.U[0], w.U[1], w.U[2], w.U[3]
    for i in range(xo, xo + 2 * n):
        fy[i] = (FU1 * u1[i] + FU2 * u2[i] + FU3 * u3[i] + u4[i]) * ig


# --- the step's speed system and its stage solves ---------------------------------------------

@njit(**HOT)
def woodbury(lp, n, z, h, wp):
    """The step's speed system at state z: A0 (refreshed when h changes) plus E on rows and
    columns {0, bit}: ``E = [[0, A[0, bit]], [A[bit, 0], δ]]``, δ the bit's tangent
    (``−g ∂T/∂w``, and ``−g ∂T/∂W kW`` under feedback from the bit speed), A[bit, 0] the
    feedback from the top-drive speed. Returns Woodbury's 2 x 2 ``(I + E P)^-1 E`` (P the
    {0, bit} rows of A0^-1 [e_0, e_bit]) as (m00, m01, m10, m11), then its column of
    node 1 (zero but for a controller with states, :func:`top_woodbury`)."""
    sys = deref(lp)
    w = deref(wp)
    if w.sc[SC_KEY] != h or in_contact(sys.string):   # (contacts: A0 at every step's z)
        refresh(lp, n, h, z, wp)
    g = GAMMA * h
    nb = n - 1
    s = signals(lp, z)
    wob = command(sys.wob, s)
    sl = slope(sys.bit, s.bit_speed, wob)
    dtw = dtorque_dwob(sys.bit, s.bit_speed, wob) * gain(sys.wob, s)
    src = sys.wob.source
    dl = -g * sl - (g * dtw if src == 2 else 0.0)
    cb = -g * dtw if (src == 1 and not held(sys.top)) else 0.0  # A[bit, 0]
    ct = w.sc[SC_CTOP]
    if feedback_estimated(sys.estimator):
        return obs_woodbury(lp, n, g, sl, dtw, src, wp)
    if stateful(sys.top):
        return top_woodbury(lp, n, z, g, ct, cb, dl, wp)
    q0, qb = w.F[F_Q0], w.F[F_QB]
    c00 = 1.0 + ct * q0[nb]
    c01 = ct * qb[nb]
    c10 = cb * q0[0] + dl * q0[nb]
    c11 = 1.0 + cb * qb[0] + dl * qb[nb]
    det = c00 * c11 - c01 * c10
    return (-c01 * cb / det, (c11 * ct - c01 * dl) / det,
            c00 * cb / det, (c00 * dl - c10 * ct) / det, 0.0, 0.0)


@njit(fastmath={"contract"}, **HOT)
def stage_solve(u, y, F, sc, cor, g, n, i0, kp1, kp2, into):
    """``u`` holds R = g · (the stage's right-hand side); replace it by U solving
    (I − g J) U = R: the speeds' right-hand side M R_w + g P R_φ row by row, A0's solve,
    Woodbury's correction ``U_w −= A0^-1 [e_0, e_bit] cor [x_0, x_bit]``, U_φ = R_φ + g U_w,
    and ``y += U`` if ``into``. ``i0`` 1 when node 0 is held (its rows dropped), ``kp1``,
    ``kp2`` the top law's proportional gains. (Few arrays as arguments: called four times
    a step and not inlined, it would pass every field of a tuple on its own.)"""
    ipv, ine, gk, q0, qb = F[F_IPV], F[F_INE], F[F_GK], F[F_Q0], F[F_QB]
    nb = n - 1
    ph = u[:n]
    v = u[n:2 * n]
    if i0 == 1:
        v[0] = 0.0
    else:
        v[0] = (ine[0] * v[0] - gk[0] * (ph[0] - ph[1])
                - g * (kp1 * ph[0] + kp2 * ph[nb])) * ipv[0]
    for i in range(1, nb):
        v[i] = (ine[i] * v[i] + gk[i - 1] * (ph[i - 1] - ph[i])
                - gk[i] * (ph[i] - ph[i + 1])) * ipv[i]
    v[nb] = (ine[nb] * v[nb] + gk[nb - 1] * (ph[nb - 1] - ph[nb])) * ipv[nb]
    a0_sweeps(n, i0, F, sc, v)
    t0 = v[0] if i0 == 0 else 0.0
    c0 = cor[0] * t0 + cor[1] * v[nb] + cor[4] * v[1]
    c1 = cor[2] * t0 + cor[3] * v[nb] + cor[5] * v[1]
    v[0] -= q0[0] * c0 + qb[0] * c1
    ph[0] = 0.0 if i0 == 1 else ph[0] + g * v[0]
    yph = y[:n]
    yw = y[n:2 * n]
    if into:
        yph[0] += ph[0]
        yw[0] += v[0]
    # each row's new values held in locals: read back after stores that may alias them,
    # they would wait on those stores
    for i in range(1, n):
        wi = v[i] - (q0[i] * c0 + qb[i] * c1)
        v[i] = wi
        pi = ph[i] + g * wi
        ph[i] = pi
        if into:
            yph[i] += pi
            yw[i] += wi


@njit(**HOT)
def bit_rate(lp, n, z):
    """The bit's acceleration at z alone (O(1)), as the right-hand side computes it."""
    sys = deref(lp)
    ch = sys.string
    s = signals(lp, z)
    wob = command(sys.wob, s)
    tb = torque(sys.bit, s.bit_speed, wob)
    e = n - 2
    te = ch.k[e] * (z[e] - z[e + 1]) + ch.c[e] * (z[n + e] - z[n + e + 1])
    if in_contact(ch):
        tb += contact(ch, n - 1, z[2 * n - 1])[0]
    return (te - 0.0 - ch.ca[n - 1] * z[2 * n - 1] + tb) * ch.inv[n - 1]


@njit(**HOT)
def contact_remainders(lp, n, z, y, u, scale, keep, less, wp):
    """On the speed rows of the nodes above the bit (whose row is evaluated): each
    contact's remainder r at y over its tangent at the step's start z (Work.CT rows 0, 1),
    kept in CT row ``keep`` (if >= 0), and ``u`` += scale (r − CT row ``less`` (if >= 0)) /
    I_i. The stages' sums are exact for the affine rest of the rows; a stage's remainder
    enters the sums of the stages after it through J U = (U − R) / g (module docstring,
    "contacts")."""
    ch = deref(lp).string
    ct = deref(wp).CT
    for i in range(n - 1):
        r = contact(ch, i, y[n + i])[0] - ct[0, i] - ct[1, i] * (y[n + i] - z[n + i])
        if keep >= 0:
            ct[keep, i] = r
        u[n + i] += scale * ch.inv[i] * (r - (ct[less, i] if less >= 0 else 0.0))


@njit(**HOT)
def solve(lp, n, u, y, cor, g, i0, kp1, kp2, into, wp):
    """:func:`stage_solve`, with a controller's states eliminated around it."""
    w = deref(wp)
    if feedback_estimated(deref(lp).estimator):
        obs_solve(lp, n, u, y, g, into, wp)
        return
    top = stateful(deref(lp).top)
    if top:
        top_pre(lp, n, g, u, wp)
    stage_solve(u, y, w.F, w.sc, cor, g, n, i0, kp1, kp2, into)
    if top:
        top_post(lp, n, u, y, into, wp)


@njit(**HOT)
def rodas3(lp, n, z, d, h, y, wp):
    """One RODAS3 step from z (d = f(z)) into y (also the stage points); the stages in
    w.U."""
    sys = deref(lp)
    w = deref(wp)
    m = z.size
    g = GAMMA * h
    u1, u2, u3, u4 = w.U[0], w.U[1], w.U[2], w.U[3]
    cor = woodbury(lp, n, z, h, wp)
    i0 = first_row(lp)
    kp1, kp2, _, _ = chain_gains(lp)
    ih = 1.0 / h
    for i in range(m):
        u1[i] = g * d[i]
    solve(lp, n, u1, y, cor, g, i0, kp1, kp2, False, wp)
    for i in range(m):
        u2[i] = g * (d[i] + C21 * ih * u1[i])
        y[i] = z[i] + 2.0 * u1[i]
    solve(lp, n, u2, y, cor, g, i0, kp1, kp2, False, wp)
    # stages 3 and 4 by the chain's linearity (module docstring); the bit's row evaluated,
    # and a controller's (its motor limit is not affine)
    b = 2 * n - 1
    for i in range(m):
        u3[i] = S3U1 * u1[i] + S3U2 * u2[i] - g * d[i]
    if in_contact(sys.string):
        contact_remainders(lp, n, z, y, u3, g, 2, -1, wp)
    u3[b] = g * (bit_rate(lp, n, y) + ih * (C31 * u1[b] + C32 * u2[b]))
    if stateful(sys.top):
        top_stage_rows(lp, n, y, u3, ih, g, C31, C32, 0.0, u1, u2, u3, wp)
    solve(lp, n, u3, y, cor, g, i0, kp1, kp2, True, wp)
    for i in range(m):
        u4[i] = S4U3 * u3[i]
    if in_contact(sys.string):
        contact_remainders(lp, n, z, y, u4, g, 3, 2, wp)
    u4[b] = g * (bit_rate(lp, n, y) + ih * (C41 * u1[b] + C42 * u2[b] + C43 * u3[b]))
    if stateful(sys.top):
        top_stage_rows(lp, n, y, u4, ih, g, C41, C42, C43, u1, u2, u3, wp)
    solve(lp, n, u4, y, cor, g, i0, kp1, kp2, True, wp)


# --- the step's end ----------------------------------------------------------------------------

@njit(**HOT)
def end_rates(n, g, wp, fy):
    """f(y) into ``fy`` from the stages, on every row but the bit's speed (affine rows:
    f(y) = (FU1 U_1 + FU2 U_2 + FU3 U_3 + U_4) / g)."""
    w = deref(wp)
    ig = 1.0 / g
    u1, u2, u3, u4 = w.U[0], w.U[1], w.U[2], w.U[3]
    for i in range(2 * n - 1):
        fy[i] = (FU1 * u1[i] + FU2 * u2[i] + FU3 * u3[i] + u4[i]) * ig


@njit(**HOT)
def ends(lp, n, y, fy, wp):
    """The bit's speed row of f(y) and the loop's outputs (T_top, W, T_bit) at y, in O(1):
    the top law's torque on node 0's own balance (a scratch row: the others are the
    stages')."""
    sys = deref(lp)
    w = deref(wp)
    ch = sys.string
    s = signals(lp, y)
    wob = command(sys.wob, s)
    tb = torque(sys.bit, s.bit_speed, wob)
    fy[2 * n - 1] = bit_rate(lp, n, y)
    scratch = w.ys
    scratch[n] = 0.0 - s.pipe_torque - ch.ca[0] * y[n]
    if in_contact(ch):
        scratch[n] += contact(ch, 0, y[n])[0]
    tt = close(sys.top, sys.string, y, scratch, s)
    return tt, wob, tb


@njit(**HOT)
def cost(lp, n, z, d, y, fy, h):
    """∫ (w_ref − θ0')² over the step, corrected trapezoid (fourth order); 0 when held."""
    sys = deref(lp)
    if held(sys.top):
        return 0.0
    wr = sys.case.w_ref
    e0 = wr - z[n]
    e1 = wr - y[n]
    return 0.5 * h * (e0 * e0 + e1 * e1) + h * h / 12.0 * (-2.0 * e0 * d[n] + 2.0 * e1 * fy[n])


@njit(**HOT)
def error_estimate(lp, n, u4):
    """RODAS3's embedded estimate (the stage U_4) in units of its tolerance: max over the
    nodes of |U_4,w| / w_ref and |U_4,φ| wn / w_ref (the settle norm's scaling); an
    observer's estimates alike (its twists as angles; its speeds and its bit torque, in
    rad/s in the engine's scaling, as speeds)."""
    sys = deref(lp)
    mp = 0.0
    mw = 0.0
    for i in range(n):
        a = abs(u4[i])
        b = abs(u4[n + i])
        if a > mp:
            mp = a
        if b > mw:
            mw = b
    if feedback_estimated(sys.estimator):
        xo = sys.stepper.xo
        for i in range(2 * n):
            a = abs(u4[xo + i])
            if i < n - 1:
                mp = max(mp, a)
            else:
                mw = max(mw, a)
    sc = 1.0 / (sys.stepper.tol * sys.case.w_ref)
    return max(mw * sc, mp * sys.case.wn * sc)


@njit(**HOT)
def contact_switch(lp, n, z, y):
    """The fraction of the step from z to y at which the first node's contact switches
    (its speed crosses ±ω_s: the friction law's kink), by linear interpolation; 1 where
    none does (and on a string without contacts)."""
    ch = deref(lp).string
    ws = switch_speed(ch)
    first = 1.0
    for i in range(n):
        wa, wb = z[n + i], y[n + i]
        a = abs(wa) - ws
        b = abs(wb) - ws
        if (a < 0.0) != (b < 0.0):
            first = min(first, a / (a - b))
        elif a >= 0.0 and b >= 0.0 and (wa < 0.0) != (wb < 0.0):   # through the band
            first = min(first, a / (abs(wa) + abs(wb)))
    return first


#: a substep that stops at a contact's switch ends this far past its estimate (relative to
#: the substep): the next starts on the law's smooth side
PAST_SWITCH = 0.01


@njit(**HOT)
def substeps(lp, n, z, d, h, err, sw, y, wp):
    """Integrate from z over h in substeps: error-controlled (the step's estimate ``err``
    was above 1 at the smallest step), h_new = h (0.9 / err)^(1/3), factors in [0.2, 2],
    and in a well ending just past each contact's switch (``sw``: the step's first, as a
    fraction of it), so that no substep holds a kink of the friction law; ending exactly at
    h. Returns the cost integral."""
    w = deref(wp)
    copy(z, w.zz)
    copy(d, w.dd)
    de2 = 0.0
    tl = 0.0
    hs = h * max(0.2, min(0.9, 0.9 * err ** (-1.0 / 3.0))) if err > 1.0 else h
    if sw < 1.0:
        hs = min(hs, max(sw * (1.0 + PAST_SWITCH), MIN_SUBSTEP) * h)
    while tl < h * (1.0 - 1e-12):
        hh = min(hs, h - tl)
        rodas3(lp, n, w.zz, w.dd, hh, y, wp)
        e = error_estimate(lp, n, w.U[3])
        if not math.isfinite(e):
            e = 1e10
        floor = hh <= MIN_SUBSTEP * h
        f = contact_switch(lp, n, w.zz, y) if in_contact(deref(lp).string) else 1.0
        if f * (1.0 + 2.0 * PAST_SWITCH) < 1.0 and not floor:   # a switch well inside
            hs = max(f * (1.0 + PAST_SWITCH) * hh, MIN_SUBSTEP * h)
            continue
        if e <= 1.0 or floor:
            rhs(lp, y, w.ys, w.te)
            de2 += cost(lp, n, w.zz, w.dd, y, w.ys, hh)
            copy(y, w.zz)
            copy(w.ys, w.dd)
            tl += hh
            if f < 1.0:   # just past a switch: the rest in one go
                hs = h
                continue
        hs = hh * max(0.2, min(2.0, 0.9 * max(e, 1e-10) ** (-1.0 / 3.0)))
    copy(w.zz, y)
    return de2


@njit(**HOT)
def clip_substeps(lp, n, z, d, h, y, wp):
    """N_SUB equal substeps across a switch of the weight-on-bit clip (as RK4's)."""
    w = deref(wp)
    hs = h / N_SUB
    copy(z, w.zz)
    copy(d, w.dd)
    de2 = 0.0
    for _ in range(N_SUB):
        rodas3(lp, n, w.zz, w.dd, hs, y, wp)
        rhs(lp, y, w.ys, w.te)
        de2 += cost(lp, n, w.zz, w.dd, y, w.ys, hs)
        copy(y, w.zz)
        copy(w.ys, w.dd)
    return de2


@njit(**HOT)
def level(h, cap):
    """The longest step of the ladder ``cap 2^(-k / LEVELS)`` (k = 0, 1, ...) not above
    ``h``: steps from a few lengths, so that A0's factors serve many steps."""
    if h >= cap:
        return cap
    k = math.ceil(math.log2(cap / h) * LEVELS - 1e-9)
    return cap * 2.0 ** (-k / LEVELS)


@njit(**HOT)
def controlled_step(lp, n, z, d, hmax, y, wp):
    """RODAS3 from z over the step the error control proposes (at most ``hmax``), redone
    shorter while its estimate is above 1; returns (the step, its estimate) and keeps the
    next step's proposal, ``h (0.9 / err)^(1/3)`` within [SHRINK, GROW] of it (a step cut
    short by ``hmax`` leaves a longer proposal as it is)."""
    w = deref(wp)
    cap = deref(lp).case.dt
    floor = MIN_SUBSTEP * cap
    prop = w.sc[SC_NEXT] if w.sc[SC_NEXT] > 0.0 else FIRST_STEP * cap
    h = min(hmax, level(prop, cap))
    limited = hmax < level(prop, cap)
    while True:
        rodas3(lp, n, z, d, h, y, wp)
        err = error_estimate(lp, n, w.U[3])
        if not math.isfinite(err):
            err = 1e10
        if err <= 1.0 or h <= floor:
            break
        h = max(level(h * max(SHRINK, 0.9 * err ** (-1.0 / 3.0)), cap), floor)
        limited = False
    nxt = h * max(SHRINK, min(GROW, 0.9 * max(err, 1e-10) ** (-1.0 / 3.0)))
    w.sc[SC_NEXT] = max(prop, nxt) if limited else nxt
    w.sc[SC_TAKEN] = h
    return h, err


@njit(**HOT)
def implicit_step(lp, z, d, hmax, y, nd, wp):
    """One step (the steppers' contract) of the error control's length (at most ``hmax``;
    :func:`controlled_step`); refined where the clip or a contact's switch asks."""
    w = deref(wp)
    n = nodes(deref(lp).string)
    h, err = controlled_step(lp, n, z, d, hmax, y, wp)
    if crosses_clip(lp, z, y):
        de2 = clip_substeps(lp, n, z, d, h, y, wp)
        copy(w.dd, nd)   # f at the last substep's end
    else:
        sw = contact_switch(lp, n, z, y) if in_contact(deref(lp).string) else 1.0
        if not (err <= 1.0) or sw < 1.0:
            de2 = substeps(lp, n, z, d, h, err, sw, y, wp)
            copy(w.dd, nd)
        else:
            end_rates(n, GAMMA * h, wp, nd)
            if in_contact(deref(lp).string):
                contact_remainders(lp, n, z, y, nd, 1.0, -1, 3, wp)
            if feedback_estimated(deref(lp).estimator):
                obs_end_rates(lp, n, GAMMA * h, wp, nd)
            if stateful(deref(lp).top):
                top_end(lp, n, y, nd, wp)
            de2 = cost(lp, n, z, d, y, nd, h)
    tt, wob, tb = ends(lp, n, y, nd, wp)
    return de2, tt, wob, tb


def top_tangent(lin) -> np.ndarray:
    """(cases, (1 + p)(4 + p)): a controller's tangent at the steady rotation with the
    motor below its limit (it is affine there): the torque's derivatives by node 0's and
    1's angles and speeds and by its states, then each state's rate's (central
    differences of the loop's outputs and rates; exact but for rounding)."""
    system = lin.system
    n = system.nodes
    a, b = system.layout()["top"]
    cols = np.r_[0, 1, n, n + 1, np.arange(a, b)]
    z = lin.guess()
    c, k = lin.cases, cols.size
    rates = lin.jacobian(z, slope=np.zeros(c), cols=cols, rows=np.arange(a, b))
    # the torque's differences: every case's 2k displaced states in one call
    h = lin.steps(z)[:, cols]
    zz = np.repeat(z[:, None, :], 2 * k, axis=1)
    j = np.arange(k)
    zz[:, 2 * j, cols] += h
    zz[:, 2 * j + 1, cols] -= h
    step = zz[:, 2 * j, cols] - zz[:, 2 * j + 1, cols]  # as represented
    idx = np.repeat(np.arange(c), 2 * k)
    t = lin.rates(zz.reshape(-1, z.shape[1]), idx, slope=np.zeros(c))[1][:, 0].reshape(c, k, 2)
    torque = (t[..., 0] - t[..., 1]) / step
    return np.concatenate([torque, rates.reshape(c, -1)], axis=1)


def observer_array(system) -> np.ndarray:
    """The observer's model in the engine's scaling as observer_block's array."""
    from ...control.observer import engine_scaling
    est = system.estimator
    o = est.obs
    s = engine_scaling(o.model)
    a = s[:, None] * o.model.A / s[None, :]
    return ob.diagonals(a, o.B, o.L, o.model.C / s[None, :], system.nodes)


@dataclass(frozen=True)
class Rodas3(StepperPart):
    """RODAS3 on the chain, its steps from its error estimate (``tol``, relative to w_ref)
    up to the case's longest step (``step_sizes``)."""

    name: ClassVar[str] = "rodas3"
    method: ClassVar[str] = "implicit"
    adaptive: ClassVar[bool] = True
    tol: float = LOCAL_TOL

    def values(self, cases, lin=None, **context):
        out = {"G": np.zeros((cases, 1)), "x0": 0, "p": 0,
               "od": Shared(np.zeros((ob.OD_ROWS, 2))), "xo": 0, "tol": self.tol}
        if lin is None:   # (the linearisation's own loop)
            return out
        system = lin.system
        if system.top.stateful:
            a, b = system.layout()["top"]
            out.update(G=top_tangent(lin), x0=a, p=b - a)
        if system.estimator.feedback_estimated:
            if system.top.stateful:
                raise ValueError("the implicit step solves an observer's states beside a "
                                 "stateless top law only")
            out.update(od=Shared(observer_array(system)), xo=system.layout()["estimator"][0])
        return out

    def step_sizes(self, lin, settings):
        """Each case's longest step: dt_max, or (``resolve_waves``) at most
        IMPLICIT_COURANT / ω_max, ω_max the chain's highest natural frequency."""
        if not settings.resolve_waves:
            return np.full(lin.cases, settings.dt_max)
        from ...models.modes import frequencies_by_index
        chain = lin.system.string.chains[0]
        top = "fixed" if lin.system.held() else "free"
        size = chain.inertia.size - (1 if top == "fixed" else 0)
        w_max = float(frequencies_by_index(chain, top, size - 1, size - 1)[0])
        dt = settings.dt_max if w_max == 0.0 else min(settings.dt_max, IMPLICIT_COURANT / w_max)
        return np.full(lin.cases, dt)

    def workspace(self, m, nodes):
        """One case's work arrays (the factorisation's key is reset for every case)."""
        n = nodes
        p = m - 2 * n
        return Work(np.zeros((7, n)), np.zeros((4, m)), np.zeros(m), np.zeros(m),
                    np.zeros(m), np.zeros(m), np.zeros(9), np.zeros(3 * p * p + 6 * p + 8),
                    np.zeros((5, m)), np.zeros((ob.F_ROWS, n)), np.zeros(K_SIZE),
                    np.zeros((4, n)))

    class Record(NamedTuple):
        G: np.ndarray   # a controller's tangent ((1 + p)(4 + p)), TOP_COLS; else unused
        x0: int         # its first state's row
        p: int          # its states
        od: np.ndarray  # an observer's model (observer_block.diagonals); else unused
        xo: int         # its first state's row
        tol: float      # the local error tolerance (error_estimate)

        def step(self, lp, z, d, h, y, nd, wp):
            return implicit_step(lp, z, d, h, y, nd, wp)

        def begin(self, wp):
            sc = deref(wp).sc
            sc[SC_KEY] = 0.0  # a new case: its own factors and steps
            sc[SC_NEXT] = 0.0

        def taken(self, h, wp):
            return deref(wp).sc[SC_TAKEN]
