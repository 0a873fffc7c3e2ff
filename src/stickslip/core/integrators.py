"""A linearly implicit integrator for the N-node chain (docs/model.md §13.7, METHOD_IMPLICIT).

The explicit RK4 step of a long string is bound by its stiffest eigenvalues — the bit law's
steep slope near w = 0 on the light bottom node, the modal damping's overdamped top modes —
not by its highest natural frequency. This module integrates the same right-hand side
(:func:`stickslip.core.engine._chain_rhs`) with **RODAS3**, the stiffly accurate, L-stable
Rosenbrock method of order 3 with four stages (three new right-hand sides a step, on the
chain's affine rows taken from the stages: below) of

    A. Sandu, J. G. Verwer, J. G. Blom, E. J. Spee, G. R. Carmichael, F. A. Potra,
    "Benchmarking stiff ODE solvers for atmospheric chemistry problems II: Rosenbrock
    solvers", Atmospheric Environment 31 (1997) 3459-3472 (the method "RODAS3"),

in the form of E. Hairer, G. Wanner, *Solving ODEs II* (Springer 1996), §IV.7 (autonomous,
transformed stages ``U_i``, exact Jacobian ``J`` at the step's start, ``γ = 1/2``):

    (I/(γh) − J) U_i = f(z + Σ_{j<i} a_ij U_j) + Σ_{j<i} (c_ij / h) U_j,   y = z + Σ m_i U_i
    a21 = 0, a31 = 2, a32 = 0, a41 = 2, a42 = 0, a43 = 1;
    c21 = 4, c31 = 1, c32 = −1, c41 = 1, c42 = −1, c43 = −8/3;   m = (2, 0, 1, 1).

Stage 2 evaluates at z itself (a21 = 0), so it reuses f(z); stage 4's point is
``y − U_4`` (a4j = m_j for j < 4: stiffly accurate).

**The stages' right-hand sides.** Every row of f but the bit's speed is affine in the state
(the chain's torques, the PD law on node 0; the bit law and the weight-on-bit actuator act
on the bit's speed row alone). On those rows ``f(z + ΔU) = f(z) + J ΔU`` exactly, and each
stage's own system gives ``J U_j = (U_j − R_j) / g`` (``R_j = g · (its right-hand side)``),
so no right-hand side is evaluated there: with ``R_1 = g f(z)``,

    R_3 = (2 + γ c31) U_1 + γ c32 U_2 − g f(z),     R_4 = (1 + γ c43) U_3

(the second as c41 = c31, c42 = c32), while the bit's speed row takes f at the stage
point (:func:`stickslip.core.engine._bit_rate`). So does f(y) at the step's end, the next
step's f(z): ``(FU1 U_1 + FU2 U_2 + FU3 U_3 + U_4) / g`` on the affine rows
(:func:`_end_rates`), the bit's row from :func:`stickslip.core.engine._chain_ends`; a step
refined in substeps evaluates f afresh. These differ from f evaluated afresh by rounding
only (tests/test_integrators.py: the textbook step, 3e-14).

**The stage solve, O(N).** With z = (angles φ, speeds w), ``J = [[0, I], [M⁻¹P, M⁻¹Q]]``
(P = −(K + K_c), Q = −(C + C_c) + D_b: the chain's stiffness and damping, the PD law's
gains on node 0 and the bit law's tangent on the bit node). Writing ``g = γh`` and
``R = g · (right-hand side of the stage)``, the angle rows give ``U_φ = R_φ + g U_w``, and
substituting them into the speed rows leaves ONE system in the speeds:

    (M + g (C + C_c − D_b) + g² (K + K_c)) U_w = M R_w + g P R_φ.

That matrix is ``A = A0 + E``. ``A0 = M + g C + g² K`` (plus the PD law's ``g kD1 + g² kP1``
on node 0) is symmetric tridiagonal, positive definite and depends on h alone. ``E`` lives
on the rows and columns {0, bit}: the bit's tangent ``−g D_b`` on the bit's diagonal, and
two corners, ``g kD2 + g² kP2`` at (0, bit) from the PD law and ``−g ∂T/∂W kW`` at (bit, 0)
from weight-on-bit feedback on the top-drive speed. A0 is factored once per step size by a
twisted factorisation (Thomas elimination from both ends to the middle row, then outwards:
two independent recurrences of N/2, which the processor overlaps, where one Thomas sweep is
one recurrence of N). E enters by the Woodbury identity,

    A^-1 r = y − Q (I + E_2 P)^-1 E_2 (y_0, y_bit),   y = A0^-1 r,  Q = A0^-1 [e_0, e_bit],

with E_2 the 2 x 2 block of E, P the {0, bit} rows of Q, and Q cached with the factors. So
a step costs a 2 x 2 inverse and, per stage, one A0 solve and one axpy; nothing of size N
is refactored. Under imposed speed node 0 is held (``U_w0 = 0``, its row and column
dropped) and the corners are zero. The Jacobian is exact at each step's start: the chain
part is the case's constant, only the bit node's tangent ``∂T/∂w + ∂T/∂W · ∂W/∂w`` (with
the saturation's ∂W/∂w = 0 outside the band) is evaluated, by :func:`bitrock.compiled_slope`.

**The cost quadrature.** ``∫ (w_ref − θ0')² dt`` over a step from its end values and
derivatives (the corrected trapezoid, fourth order: ``h/2 (g0 + g1) + h²/12 (g0' − g1')``);
zero under imposed speed, where θ0' = w_ref.

**The step** is :func:`implicit_step`, the rule of docs/model.md §13.7 and docs/choices.md.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import engine as E
from ..models.bitrock import compiled_slope, compiled_torque
from ..models.modes import frequencies_by_index
from .spans import ABS_MASK, INF_BITS, _address, bit_span, from_bits, span, tail

#: RODAS3's coefficients (module docstring); GAMMA is the method's diagonal γ
GAMMA = 0.5
C21, C31, C32, C41, C42, C43 = 4.0, 1.0, -1.0, 1.0, -1.0, -8.0 / 3.0
#: the affine rows' stage right-hand sides R_3 = S3U1 U_1 + S3U2 U_2 − g f(z) and
#: R_4 = S4U3 U_3 (module docstring, "The stages' right-hand sides")
S3U1, S3U2 = 2.0 + GAMMA * C31, GAMMA * C32
S4U3 = 1.0 + GAMMA * C43
#: and their f(y) = (FU1 U_1 + FU2 U_2 + FU3 U_3 + U_4) / g (y = z + 2 U_1 + U_3 + U_4)
FU1, FU2, FU3 = 2.0 - S3U1, -S3U2, 1.0 - S4U3
assert C41 == C31 and C42 == C32  # what R_4 = S4U3 U_3 takes

#: SimSettings.integrator / the CLI's --integrator
INTEGRATORS = ("auto", "rk4", "implicit", "imex")
#: local error tolerance of a step, relative to w_ref (see _error; docs/model.md §13.7)
LOCAL_TOL = 1e-4
#: the smallest error-controlled substep, as a fraction of the step (then accepted as is)
MIN_SUBSTEP = 1e-6


# --- the bit node's tangent -----------------------------------------------------------------

@njit(cache=True, inline="always")
def _wob_gain(fp, ip, wtop, wbit):
    """∂W/∂w_src [N·s/rad] of the weight-on-bit command at this state: kW where the command
    is not clipped (the saturation band, or W >= 0 under the constraint reading), else 0."""
    src = ip[E.I_WSRC]
    if src == 0 or fp[E.F_KW] == 0.0:
        return 0.0
    wr = fp[E.F_WREF]
    u = fp[E.F_WOB] + fp[E.F_KW] * ((wtop if src == 1 else wbit) - wr)
    if ip[E.I_WMODE] == E.WMODE_CONSTRAIN:
        return fp[E.F_KW] if u > 0.0 else 0.0
    lo = (1.0 - fp[E.F_WLIM]) * fp[E.F_WOB]
    hi = (1.0 + fp[E.F_WLIM]) * fp[E.F_WOB]
    return fp[E.F_KW] if lo < u < hi else 0.0


# --- the speed system: build, factor, solve ---------------------------------------------------
# The speed system's matrix is A = A0 + E: A0 = M + g C' + g² K' (the chain, the PD gains'
# diagonal on node 0) is symmetric tridiagonal and depends on the step h alone; E lives on
# rows and columns {0, bit} only (the bit's tangent on the bit's diagonal, the corners) and
# changes every step. A0 is factored once per h from BOTH ends towards the middle (a twisted
# factorisation: two serial chains of N/2 that the processor runs side by side, where one
# Thomas sweep is a chain of N), and E enters each step by the Woodbury identity through
# A0^-1 e_0 and A0^-1 e_bit (cached with the factors), so nothing of size N is refactored
# per step. The case's persistent work array ``wk`` (zeros at the case's start,
# work_size(n) floats):
W_KEY, W_CTOP, W_MID, W_PMID, W_OFFL, W_OFFR = range(6)  # h cached for; A[0, bit]; the
W0 = 6  # middle row, its 1/pivot, its sub- and super-diagonal


@njit(cache=True)
def work_size(n):
    """Floats of a chain case's implicit work array (engine allocates it, zeroed)."""
    return W0 + 11 * n


@njit(cache=True, inline="always")
def _views(wk, n):
    """(1/pivot, multiplier, elimination factor, M, g k_e, A0^-1 e_0, A0^-1 e_bit): n each;
    the rows above the middle hold the downward sweep's factors, the rows below it the
    upward sweep's (see _refresh)."""
    b = W0
    return (span(wk, b, n), span(wk, b + n, n), span(wk, b + 2 * n, n),
            span(wk, b + 3 * n, n), span(wk, b + 4 * n, n), span(wk, b + 5 * n, n),
            span(wk, b + 6 * n, n))


@njit(cache=True, inline="always")
def _first_row(ip):
    """The speed system's first unknown: node 1 under imposed speed (node 0 held, U_w0 = 0,
    its row and column dropped), else node 0."""
    return 1 if ip[E.I_MODEL] == E.MODEL_IMPOSED else 0


@njit(cache=True)
def _refresh(fp, ip, n, h, wk):
    """A0 for step h (inertias, g k_e, M + g C' + g² K' with the bit's base diagonal, no
    tangent, no corners), its twisted factorisation about the middle row k: rows i0..k-1
    eliminated downwards (``x_i = y_i − f_i x_{i+1}``), rows k+1..bit upwards (``x_i = y_i −
    f_i x_{i−1}``); then A0^-1 e_0 and A0^-1 e_bit for the per-step corrections."""
    ipv, ml, fe, ine, gk, q0, qb = _views(wk, n)
    dg, off = ipv, q0   # the diagonal and off-diagonal before elimination (overwritten)
    inv = E.NF + 2 * n
    kk = inv + n
    cc = kk + n
    ca = cc + n
    g = GAMMA * h
    nb = n - 1
    for i in range(n):
        ine[i] = 1.0 / fp[inv + i]
        dg[i] = ine[i] + g * fp[ca + i]
        off[i] = 0.0
        gk[i] = 0.0
        ml[i] = 0.0
        fe[i] = 0.0
    for e in range(n - 1):
        gk[e] = g * fp[kk + e]
        a = g * fp[cc + e] + g * gk[e]
        dg[e] += a
        dg[e + 1] += a
        off[e] = -a   # A0[e, e+1] = A0[e+1, e]
    i0 = _first_row(ip)
    c_top = 0.0
    if i0 == 0:
        dg[0] += g * fp[E.F_KD1] + g * g * fp[E.F_KP1]
        c_top = g * fp[E.F_KD2] + g * g * fp[E.F_KP2]   # A[0, bit]
    wk[W_CTOP] = c_top
    k = i0 + (n - i0) // 2
    nbot = nb - k
    # both halves in one loop (two chains of divisions side by side, as in _a0_sweeps)
    for j in range(nbot):
        _eliminate_down(i0 + j, i0, dg, off, ipv, fe, ml)
        _eliminate_up(nb - j, nb, dg, off, ipv, fe, ml)
    if k - i0 > nbot:
        _eliminate_down(k - 1, i0, dg, off, ipv, fe, ml)
    offl = off[k - 1] if k > i0 else 0.0
    offr = off[k] if k < nb else 0.0
    p = dg[k] - (offl * fe[k - 1] if k > i0 else 0.0) - (offr * fe[k + 1] if k < nb else 0.0)
    ipv[k] = 1.0 / p
    wk[W_MID] = k
    wk[W_PMID] = 1.0 / p
    wk[W_OFFL] = offl
    wk[W_OFFR] = offr
    for i in range(n):
        q0[i] = 0.0
        qb[i] = 0.0
    qb[nb] = 1.0
    _a0_solve(n, i0, wk, qb)
    if i0 == 0:
        q0[0] = 1.0
        _a0_solve(n, i0, wk, q0)
    wk[W_KEY] = h


@njit(cache=True, inline="always")
def _eliminate_down(i, i0, dg, off, ipv, fe, ml):
    """Row i of the top half (rows i0..k-1) eliminated downwards: pivot, its factor
    ``f_i = A0[i, i+1] / p_i`` and multiplier ``A0[i, i-1] / p_i``."""
    p = dg[i] - (off[i - 1] * fe[i - 1] if i > i0 else 0.0)
    ipv[i] = 1.0 / p
    fe[i] = off[i] * ipv[i]
    ml[i] = off[i - 1] * ipv[i] if i > i0 else 0.0


@njit(cache=True, inline="always")
def _eliminate_up(i, nb, dg, off, ipv, fe, ml):
    """Row i of the bottom half (rows k+1..nb) eliminated upwards."""
    p = dg[i] - (off[i] * fe[i + 1] if i < nb else 0.0)
    ipv[i] = 1.0 / p
    fe[i] = off[i - 1] * ipv[i]
    ml[i] = off[i] * ipv[i] if i < nb else 0.0


@njit(cache=True, inline="always")
def _a0_solve(n, i0, wk, x):
    """Solve A0 x = r in place on x[i0:n] (x[:i0] untouched) with the twisted factors:
    each row scaled by its 1/pivot, then :func:`_a0_sweeps`."""
    ipv = span(wk, W0, n)
    for i in range(i0, n):
        x[i] *= ipv[i]
    _a0_sweeps(n, i0, wk, x)


@njit(cache=True, fastmath={"contract"}, inline="always")
def _a0_sweeps(n, i0, wk, x):
    """:func:`_a0_solve`'s two sweeps on x[i0:n], each row already scaled by its 1/pivot:
    the two half sweeps to the middle row, then outwards; each loop runs both halves.

    In isolation both loops are bound by the latency of their two recurrences, one fused
    multiply-add a row (in the kernel that latency overlaps the work around it): the scaling is done before, in a loop that vectorises (in :func:`_stage_solve`,
    fused into the loop that builds the right-hand side), so the recurrence is ``y_i = x_i
    − l_i y_{i−1}`` and not ``x_i/p_i − l_i y_{i−1}``, which the compiler had fused the
    wrong way: a multiply and a fused multiply-subtract on the chain. The rows are read
    through raw pointers: an array's index gets numba's negative-index wraparound select,
    which made these loops bound by their instruction count instead. (Four chains, two
    such blocks coupled by Woodbury, measured slower, with the wraparound selects and
    again without them: their short remainders and the coupling's pass cost more than the
    shorter recurrences save.)"""
    px = _address(x, 0)
    ml = _address(wk, W0 + n)
    fe = _address(wk, W0 + 2 * n)
    nb = n - 1
    k = int(wk[W_MID])
    nt = k - i0        # top rows i0..k-1; nt == nbot or nbot + 1
    nbot = nb - k      # bottom rows k+1..nb
    yt = 0.0
    yb = 0.0
    for j in range(nbot):   # towards the middle: top rows downwards, bottom rows upwards
        it = i0 + j
        ib = nb - j
        yt = px[it] - ml[it] * yt
        px[it] = yt
        yb = px[ib] - ml[ib] * yb
        px[ib] = yb
    if nt > nbot:
        it = k - 1
        yt = px[it] - ml[it] * yt
        px[it] = yt
    # the middle row (scaled by its 1/pivot as the others): x_k/p − (l y_{k−1} + r y_{k+1})/p
    xm = px[k] - (wk[W_OFFL] * yt + wk[W_OFFR] * yb) * wk[W_PMID]
    px[k] = xm
    vt = xm
    vb = xm
    for j in range(nbot):   # outwards
        it = k - 1 - j
        vt = px[it] - fe[it] * vt
        px[it] = vt
        ib = k + 1 + j
        vb = px[ib] - fe[ib] * vb
        px[ib] = vb
    if nt > nbot:
        px[i0] = px[i0] - fe[i0] * vt


@njit(cache=True)
def _prepare(fp, ip, coef, n, z, h, wk):
    """The step's speed system at state z: A0 (refreshed when h changes) plus E on rows and
    columns {0, bit}: ``E = [[0, A[0, bit]], [A[bit, 0], δ]]`` with δ the bit's tangent
    (``−g ∂T/∂w``, and ``−g ∂T/∂W · kW`` under weight-on-bit feedback from the bit speed) and
    A[bit, 0] that feedback from the top-drive speed. Returns Woodbury's 2 x 2 ``(I + E P)^-1
    E`` (P = the {0, bit} rows of A0^-1 [e_0, e_bit]) as (m00, m01, m10, m11)."""
    if wk[W_KEY] != h:
        _refresh(fp, ip, n, h, wk)
    ipv, ml, fe, ine, gk, q0, qb = _views(wk, n)
    g = GAMMA * h
    nb = n - 1
    wtop, wbit = z[n], z[2 * n - 1]
    wob = E._chain_wob(fp, ip, wtop, wbit)
    slope = compiled_slope(ip[E.I_LAW], coef, wbit, wob)
    dtw = compiled_torque(ip[E.I_LAW], coef, wbit, 1.0) * _wob_gain(fp, ip, wtop, wbit)
    src = ip[E.I_WSRC]
    dl = -g * slope - (g * dtw if src == 2 else 0.0)
    cb = -g * dtw if (src == 1 and ip[E.I_MODEL] != E.MODEL_IMPOSED) else 0.0  # A[bit, 0]
    ct = wk[W_CTOP]
    # C = I + E P
    c00 = 1.0 + ct * q0[nb]
    c01 = ct * qb[nb]
    c10 = cb * q0[0] + dl * q0[nb]
    c11 = 1.0 + cb * qb[0] + dl * qb[nb]
    det = c00 * c11 - c01 * c10
    return (-c01 * cb / det, (c11 * ct - c01 * dl) / det,
            c00 * cb / det, (c00 * dl - c10 * ct) / det)


@njit(cache=True, inline="always")
def _woodbury(ip, n, cor, x):
    """Woodbury's coefficients ``cor [x_0, x_bit]`` of the columns A0^-1 e_0, A0^-1 e_bit,
    x = A0^-1 r (``cor`` from :func:`_prepare`; x_0 = 0 under imposed speed)."""
    t0 = x[0] if _first_row(ip) == 0 else 0.0
    tb = x[n - 1]
    return cor[0] * t0 + cor[1] * tb, cor[2] * t0 + cor[3] * tb


@njit(cache=True, fastmath={"contract"})
def _stage_solve(fp, ip, n, g, wk, cor, u, y, into):
    """``u`` holds R = g · (the stage's right-hand side); replace it by U solving
    (I − g J) U = R: the speeds' right-hand side M R_w + g P R_φ (P = −(K + K_c)) row by
    row; the speed system A U_w = (that): A0's solve, then Woodbury's correction ``U_w −=
    A0^-1 [e_0, e_bit] cor [x_0, x_bit]`` (``cor`` from :func:`_prepare`; A0^-1 e_0 = 0 under
    imposed speed, A0^-1 e_bit is 0 at node 0), in one pass with U_φ = R_φ + g U_w, and with
    ``y += U`` if ``into`` (the stage point's update, fused into that pass)."""
    ipv, ml, fe, ine, gk, q0, qb = _views(wk, n)
    nb = n - 1
    imposed = ip[E.I_MODEL] == E.MODEL_IMPOSED
    ph = span(u, 0, n)
    w = tail(u, n)
    if imposed:
        w[0] = 0.0
    else:
        w[0] = (ine[0] * w[0] - gk[0] * (ph[0] - ph[1])
                - g * (fp[E.F_KP1] * ph[0] + fp[E.F_KP2] * ph[nb])) * ipv[0]
    for i in range(1, nb):
        w[i] = (ine[i] * w[i] + gk[i - 1] * (ph[i - 1] - ph[i])
                - gk[i] * (ph[i] - ph[i + 1])) * ipv[i]
    w[nb] = (ine[nb] * w[nb] + gk[nb - 1] * (ph[nb - 1] - ph[nb])) * ipv[nb]
    _a0_sweeps(n, _first_row(ip), wk, w)
    c0, c1 = _woodbury(ip, n, cor, w)
    w[0] -= q0[0] * c0 + qb[0] * c1
    ph[0] = 0.0 if imposed else ph[0] + g * w[0]
    if into:
        y[0] += ph[0]
        y[n] += w[0]
    if c0 == 0.0:   # no top-drive column (imposed speed): its loads left out
        _correct(ph, w, qb, qb, n, 0.0, c1, g, y, into, False)
    else:
        _correct(ph, w, q0, qb, n, c0, c1, g, y, into, True)


@njit(cache=True, fastmath={"contract"}, inline="always")
def _correct(ph, w, q0, qb, n, c0, c1, g, y, into, top):
    """:func:`_stage_solve`'s last pass, rows 1..n-1: U_w −= c0 A0^-1 e_0 + c1 A0^-1 e_bit
    (the first term only if ``top``), U_φ += g U_w, and y += U if ``into``."""
    yph = span(y, 0, n)
    yw = tail(y, n)
    # each row's new U_w and U_φ held in locals: read back from memory after the stores that
    # may alias them (the compiler cannot tell), they would wait on those stores
    if top and into:
        for i in range(1, n):
            wi = w[i] - (q0[i] * c0 + qb[i] * c1)
            w[i] = wi
            pi = ph[i] + g * wi
            ph[i] = pi
            yph[i] += pi
            yw[i] += wi
    elif top:
        for i in range(1, n):
            wi = w[i] - (q0[i] * c0 + qb[i] * c1)
            w[i] = wi
            ph[i] += g * wi
    elif into:
        for i in range(1, n):
            wi = w[i] - qb[i] * c1
            w[i] = wi
            pi = ph[i] + g * wi
            ph[i] = pi
            yph[i] += pi
            yw[i] += wi
    else:
        for i in range(1, n):
            wi = w[i] - qb[i] * c1
            w[i] = wi
            ph[i] += g * wi


@njit(cache=True)
def _rodas3(fp, ip, coef, n, z, d, h, y, u1, u2, u3, u4, wk):
    """One RODAS3 step from z (d = f(z)) into y (also the stage points); the stage
    vectors in u1..u4."""
    m = 2 * n
    g = GAMMA * h
    cor = _prepare(fp, ip, coef, n, z, h, wk)
    ih = 1.0 / h
    for i in range(m):
        u1[i] = g * d[i]
    _stage_solve(fp, ip, n, g, wk, cor, u1, y, False)
    for i in range(m):
        u2[i] = g * (d[i] + C21 * ih * u1[i])
        y[i] = z[i] + 2.0 * u1[i]
    _stage_solve(fp, ip, n, g, wk, cor, u2, y, False)
    # stages 3 and 4 by the chain's linearity (module docstring): every row but the bit's
    # speed is affine, so f(z + ΔU) = d + J ΔU there, with J U_j = (U_j − R_j) / g from the
    # stage's own system; the bit's row is evaluated (E._bit_rate)
    b = m - 1
    for i in range(m):
        u3[i] = S3U1 * u1[i] + S3U2 * u2[i] - g * d[i]
    u3[b] = g * (E._bit_rate(fp, ip, coef, n, y)[0] + ih * (C31 * u1[b] + C32 * u2[b]))
    _stage_solve(fp, ip, n, g, wk, cor, u3, y, True)
    for i in range(m):
        u4[i] = S4U3 * u3[i]
    # the bit's row: f_b(y) + (C41 U1 + C42 U2 + C43 U3)_b / h, as the others' from R_3
    u4[b] = g * (E._bit_rate(fp, ip, coef, n, y)[0] + ih * (C41 * u1[b] + C42 * u2[b]
                                                            + C43 * u3[b]))
    _stage_solve(fp, ip, n, g, wk, cor, u4, y, True)


@njit(cache=True, inline="always")
def _end_rates(n, g, u1, u2, u3, u4, fy):
    """f(y) at the step's end into ``fy`` from the stages, on every row but the bit's speed
    (left as it was: :func:`engine._chain_ends` gives it): those rows are affine, so
    f(y) = f(z) + J (2 U_1 + U_3 + U_4) = (FU1 U_1 + FU2 U_2 + FU3 U_3 + U_4) / g (module
    docstring, "The stages' right-hand sides")."""
    ig = 1.0 / g
    for i in range(2 * n - 1):
        fy[i] = (FU1 * u1[i] + FU2 * u2[i] + FU3 * u3[i] + u4[i]) * ig


@njit(cache=True, inline="always")
def _cost(fp, ip, n, z, d, y, fy, h):
    """∫ (w_ref − θ0')² over the step, corrected trapezoid (fourth order); 0 if imposed."""
    if ip[E.I_MODEL] == E.MODEL_IMPOSED:
        return 0.0
    wr = fp[E.F_WREF]
    e0 = wr - z[n]
    e1 = wr - y[n]
    return 0.5 * h * (e0 * e0 + e1 * e1) + h * h / 12.0 * (-2.0 * e0 * d[n] + 2.0 * e1 * fy[n])


@njit(cache=True, inline="always")
def _error(fp, n, u4):
    """RODAS3's embedded error estimate (the stage U_4: the third-order solution minus the
    embedded second-order one) in units of LOCAL_TOL: max over the nodes of |U_4,w| / w_ref
    and |U_4,φ| wn / w_ref (the settle norm's scaling, wn the first mode), over LOCAL_TOL."""
    sc = 1.0 / (LOCAL_TOL * fp[E.F_WREF])
    wn = fp[E.F_WN]
    # max |U_4,φ| and max |U_4,w| as integer maxima of the bit patterns (bit_span: they
    # vectorise, a float maximum does not; NaN left out, as numba's max leaves it out); the
    # scalings are monotone, so max(|x|) · s is max(|x| · s) exactly
    bits = bit_span(u4, 0, 2 * n)
    mp = 0
    mw = 0
    for i in range(n):
        a = bits[i] & ABS_MASK
        b = bits[n + i] & ABS_MASK
        mp = max(mp, a if a <= INF_BITS else 0)
        mw = max(mw, b if b <= INF_BITS else 0)
    return max(from_bits(mw) * sc, from_bits(mp) * wn * sc)


@njit(cache=True)
def _substeps(fp, ip, coef, n, z, d, h, err, y, a, b, c, ys, ds, te, wk):
    """Integrate from z over h in error-controlled substeps (the step's estimate ``err``
    was above 1: the bit law's bend): the standard controller h_new = h (0.9 / err)^(1/3)
    (the estimate is O(h³)), factors in [0.2, 2], ending exactly at h. Returns the cost."""
    m = 2 * n
    zz = span(wk, W0 + 7 * n, m)
    dd = span(wk, W0 + 9 * n, m)
    zz[:] = z
    dd[:] = d
    de2 = 0.0
    tl = 0.0
    hs = h * max(0.2, min(0.9, 0.9 * err ** (-1.0 / 3.0)))
    while tl < h * (1.0 - 1e-12):
        hh = min(hs, h - tl)
        _rodas3(fp, ip, coef, n, zz, dd, hh, y, a, b, c, ds, wk)
        e = _error(fp, n, ds)
        if not math.isfinite(e):
            e = 1e10
        if e <= 1.0 or hh <= MIN_SUBSTEP * h:
            E._chain_rhs(fp, ip, coef, n, y, ys, te)
            de2 += _cost(fp, ip, n, zz, dd, y, ys, hh)
            zz[:] = y
            dd[:] = ys
            tl += hh
        hs = hh * max(0.2, min(2.0, 0.9 * max(e, 1e-10) ** (-1.0 / 3.0)))
    y[:] = zz
    return de2


@njit(cache=True)
def chain_implicit_step(fp, ip, coef, n, z, d, h, wsrc, wmode, y, a, b, c, ys, ds, te, wk):
    """:func:`engine._chain_step` with RODAS3: the same contract (d = f(z) on entry, y out,
    returns the step's ∫ (w_ref − θ0')²; the engine's work arrays a, b, c, ds, te) plus
    f(y) into ``ys`` on every row but the bit's speed (engine._step completes it) and the
    case's persistent work array ``wk`` (:func:`work_size`, zeroed at the case's start).
    A step whose embedded error estimate exceeds LOCAL_TOL is redone in error-controlled
    substeps (:func:`_substeps`); one in which the weight-on-bit saturation switches, in
    N_SUB equal substeps, as the RK4 step."""
    m = 2 * n
    _rodas3(fp, ip, coef, n, z, d, h, y, a, b, c, ds, wk)
    switches = wsrc != 0 and E._wob_switches(fp, wsrc, wmode, z[n], z[2 * n - 1], y[n],
                                             y[2 * n - 1])
    if not switches:
        err = _error(fp, n, ds)
        if not (err <= 1.0):
            return _substeps(fp, ip, coef, n, z, d, h, err, y, a, b, c, ys, ds, te, wk)
        _end_rates(n, GAMMA * h, a, b, c, ds, ys)
        if ip[E.I_MODEL] == E.MODEL_IMPOSED:
            return 0.0
        return _cost(fp, ip, n, z, d, y, ys, h)
    zz = span(wk, W0 + 7 * n, m)
    dd = span(wk, W0 + 9 * n, m)
    hs = h / E.N_SUB
    zz[:] = z
    dd[:] = d
    de2 = 0.0
    for _ in range(E.N_SUB):
        _rodas3(fp, ip, coef, n, zz, dd, hs, y, a, b, c, ds, wk)
        E._chain_rhs(fp, ip, coef, n, y, ys, te)
        de2 += _cost(fp, ip, n, zz, dd, y, ys, hs)
        zz[:] = y
        dd[:] = ys
    return de2


# --- Python side: the step rule and the method a case uses -------------------------------------

#: "auto" integrates a chain of more than this many nodes with the implicit method (the
#: lumped string, 2 nodes, keeps RK4 and its frozen numbers; docs/choices.md)
AUTO_MIN_NODES = 3
#: the implicit step is ``IMPLICIT_COURANT / ω_max`` (ω_max the undamped chain's highest
#: natural frequency), capped by ``SimSettings.dt_max``: docs/model.md §13.7, measured there
IMPLICIT_COURANT = 1.5


def method_id(method: str, chain) -> int:
    """engine.I_METHOD for a case: ``method`` (SimSettings.integrator: "auto", "rk4",
    "implicit") on ``chain`` (None: the lumped kernel, which has RK4 only)."""
    if method == "rk4":
        return E.METHOD_RK4
    if method == "imex":
        from ..validation import InputError
        raise InputError("integrator: 'imex' integrates a field controller's states (pi, "
                         "softtorque, ztorque); use 'auto', 'rk4' or 'implicit'")
    if chain is None:
        if method == "implicit":
            from ..validation import InputError
            raise InputError("integrator: 'implicit' integrates a string from geometry (the "
                             "N-node chain); the lumped [string] runs on 'rk4' (or 'auto')")
        return E.METHOD_RK4
    if method == "implicit" or chain.inertia.size > AUTO_MIN_NODES:
        return E.METHOD_IMPLICIT
    return E.METHOD_RK4


def highest_frequency(chain, top: str) -> float:
    """ω_max [rad/s] of the undamped chain (``top`` "fixed": node 0 held; "free"): the
    largest eigenvalue of M^-1/2 K M^-1/2, which is tridiagonal (an O(N) selection)."""
    size = chain.inertia.size - (1 if top == "fixed" else 0)
    return float(frequencies_by_index(chain, top, size - 1, size - 1)[0])


def implicit_step(chain, control, dt_max: float) -> float:
    """The implicit method's fixed step [s]: ``IMPLICIT_COURANT / ω_max``, ω_max the highest
    natural frequency of the undamped chain (top held under imposed speed, free with the
    top-drive inertia under control), at most ``dt_max``. Where the bit law bends, the step
    is refined by the error control of :func:`chain_implicit_step` (LOCAL_TOL)."""
    w_max = highest_frequency(chain, "fixed" if control is None else "free")
    return dt_max if w_max == 0.0 else min(dt_max, IMPLICIT_COURANT / w_max)
