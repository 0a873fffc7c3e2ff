"""A linearly implicit integrator for the N-node chain (docs/model.md §13.7, METHOD_IMPLICIT).

The explicit RK4 step of a long string is bound by its stiffest eigenvalues — the bit law's
steep slope near w = 0 on the light bottom node, the modal damping's overdamped top modes —
not by its highest natural frequency. This module integrates the same right-hand side
(:func:`stickslip.engine._chain_rhs`) with **RODAS3**, the stiffly accurate, L-stable
Rosenbrock method of order 3 with four stages (three new right-hand sides a step) of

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

**The stage solve, O(N).** With z = (angles φ, speeds w), ``J = [[0, I], [M⁻¹P, M⁻¹Q]]``
(P = −(K + K_c), Q = −(C + C_c) + D_b: the chain's stiffness and damping, the PD law's
gains on node 0 and the bit law's tangent on the bit node). Writing ``g = γh`` and
``R = g · (right-hand side of the stage)``, the angle rows give ``U_φ = R_φ + g U_w``, and
substituting them into the speed rows leaves ONE system in the speeds:

    (M + g (C + C_c − D_b) + g² (K + K_c)) U_w = M R_w + g P R_φ.

That matrix is tridiagonal but for two corners: the PD law puts ``g kD2 + g² kP2`` at
(0, bit), weight-on-bit feedback from the top-drive speed puts ``−g ∂T/∂W kW`` at (bit, 0).
It is solved by the Thomas algorithm with the Sherman-Morrison correction for a cyclic
tridiagonal matrix (Press et al., *Numerical Recipes*, §2.7 "cyclic tridiagonal systems":
the two corners are ONE rank-one update after modifying the first and last diagonal
entries). Under imposed speed node 0 is held (its row is the identity with right-hand side
0) and the corners are zero. The Jacobian is exact at each step's start: the chain part is
the case's constant, only the bit node's tangent ``∂T/∂w + ∂T/∂W · ∂W/∂w`` (with the
saturation's ∂W/∂w = 0 outside the band) is evaluated, by :func:`bitrock.compiled_slope`.

**The cost quadrature.** ``∫ (w_ref − θ0')² dt`` over a step from its end values and
derivatives (the corrected trapezoid, fourth order: ``h/2 (g0 + g1) + h²/12 (g0' − g1')``);
zero under imposed speed, where θ0' = w_ref.

**The step** is :func:`implicit_step`, the rule of docs/model.md §13.7 and docs/choices.md.
"""
from __future__ import annotations

import math

import numpy as np
import scipy.linalg
from numba import njit

from . import engine as E
from .bitrock import compiled_slope, compiled_torque

#: RODAS3's coefficients (module docstring); GAMMA is the method's diagonal γ
GAMMA = 0.5
C21, C31, C32, C41, C42, C43 = 4.0, 1.0, -1.0, 1.0, -1.0, -8.0 / 3.0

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
# The case's persistent work array ``wk`` (zeros at the case's start, work_size(n) floats)
# caches what depends on the step h alone: the chain part of the matrix and its Thomas
# elimination of rows 0..n-2. Only the last row (the bit node) changes from step to step.
W_KEY, W_DLAST, W_LOB, W_S, W_CTOP = range(5)  # h cached for; bit row's base diagonal and
W0 = 5                                          # sub-diagonal; Sherman-Morrison s, corner


@njit(cache=True)
def work_size(n):
    """Floats of a chain case's implicit work array (engine allocates it, zeroed)."""
    return W0 + 10 * n


@njit(cache=True, inline="always")
def _views(wk, n):
    b = W0
    return (wk[b:b + n], wk[b + n:b + 2 * n], wk[b + 2 * n:b + 3 * n], wk[b + 3 * n:b + 4 * n],
            wk[b + 4 * n:b + 5 * n], wk[b + 5 * n:b + 6 * n])


@njit(cache=True)
def _refresh(fp, ip, n, h, wk):
    """The chain part for step h: inertias, g k_e, the matrix M + g C' + g² K' but for the
    bit row's tangent, eliminated (Thomas) over rows 0..n-2; the corners' constants."""
    ipiv, upp, q, ine, lo, gk = _views(wk, n)
    inv = E.NF + 2 * n
    kk = inv + n
    cc = kk + n
    ca = cc + n
    g = GAMMA * h
    nb = n - 1
    for i in range(n):
        ine[i] = 1.0 / fp[inv + i]
        ipiv[i] = ine[i] + g * fp[ca + i]   # the diagonal, eliminated below
        upp[i] = 0.0
        lo[i] = 0.0
        gk[i] = 0.0
    for e in range(n - 1):
        gk[e] = g * fp[kk + e]
        a = g * fp[cc + e] + g * gk[e]
        ipiv[e] += a
        ipiv[e + 1] += a
        upp[e] = -a
        lo[e + 1] = -a
    s = 0.0
    c_top = 0.0
    if ip[E.I_MODEL] == E.MODEL_IMPOSED:
        ipiv[0] = 1.0   # node 0 held: U_w0 = 0
        upp[0] = 0.0
    else:
        ipiv[0] += g * fp[E.F_KD1] + g * g * fp[E.F_KP1]
        c_top = g * fp[E.F_KD2] + g * g * fp[E.F_KP2]   # A[0, bit]
        feed_top = ip[E.I_WSRC] == 1 and fp[E.F_KW] != 0.0  # A[bit, 0] may be non-zero
        if n == 2:
            upp[0] += c_top   # the corners are the off-diagonal entries
            c_top = 0.0
        elif c_top != 0.0 or feed_top:
            # Numerical Recipes' cyclic form A = T' + u v^T, u = (s, 0.., A[bit, 0]),
            # v = (1, 0.., A[0, bit] / s), T' = T with T'00 = T00 - s, T'bb = Tbb - A A / s
            s = -ipiv[0]
            ipiv[0] -= s
    wk[W_DLAST] = ipiv[nb]
    wk[W_LOB] = lo[nb]
    wk[W_S] = s
    wk[W_CTOP] = c_top
    p = ipiv[0]
    ipiv[0] = 1.0 / p
    upp[0] = upp[0] / p
    for i in range(1, nb):
        p = ipiv[i] - lo[i] * upp[i - 1]
        ipiv[i] = 1.0 / p
        upp[i] = upp[i] * ipiv[i]
        lo[i] = lo[i] * ipiv[i]   # from here on lo holds the multipliers lo_i / p_i
    wk[W_KEY] = h


@njit(cache=True, fastmath={"contract"})
def _tri_solve(n, el, ipiv, upp, x):
    """Solve the eliminated tridiagonal system in place on x (n entries)."""
    prev = x[0] * ipiv[0]
    x[0] = prev
    for i in range(1, n):
        prev = x[i] * ipiv[i] - el[i] * prev
        x[i] = prev
    for i in range(n - 2, -1, -1):
        prev = x[i] - upp[i] * prev
        x[i] = prev


@njit(cache=True)
def _prepare(fp, ip, coef, n, z, h, wk):
    """The step's speed system at state z: the cached chain part (refreshed when h
    changes) plus the bit row's tangent, and the Sherman-Morrison vector q when the
    corners are in use. Returns (v_bit = A[0, bit] / s, 1 + v·q), (0, 0) without them."""
    if wk[W_KEY] != h:
        _refresh(fp, ip, n, h, wk)
    ipiv, upp, q, ine, lo, gk = _views(wk, n)
    g = GAMMA * h
    nb = n - 1
    wtop, wbit = z[n], z[2 * n - 1]
    wob = E._chain_wob(fp, ip, wtop, wbit)
    slope = compiled_slope(ip[E.I_LAW], coef, wbit, wob)
    dtw = compiled_torque(ip[E.I_LAW], coef, wbit, 1.0) * _wob_gain(fp, ip, wtop, wbit)
    src = ip[E.I_WSRC]
    dnb = wk[W_DLAST] - g * slope
    if src == 2:
        dnb -= g * dtw
    c_bit = -g * dtw if (src == 1 and ip[E.I_MODEL] != E.MODEL_IMPOSED) else 0.0  # A[bit, 0]
    lo[nb] = wk[W_LOB]
    s = wk[W_S]
    if n == 2:
        lo[nb] += c_bit
    elif s != 0.0:
        dnb -= c_bit * wk[W_CTOP] / s
    ipiv[nb] = 1.0 / (dnb - lo[nb] * upp[nb - 1])
    lo[nb] = lo[nb] * ipiv[nb]   # the bit row's multiplier (lo[nb] is rebuilt each step)
    if s == 0.0:
        return 0.0, 0.0
    for i in range(n):
        q[i] = 0.0
    q[0] = s
    q[nb] = c_bit
    _tri_solve(n, lo, ipiv, upp, q)
    ratio = wk[W_CTOP] / s
    return ratio, 1.0 + q[0] + ratio * q[nb]


@njit(cache=True, fastmath={"contract"})
def _stage_solve(fp, ip, n, g, wk, ratio, vq, u):
    """``u`` holds R = g · (the stage's right-hand side); replace it by U solving
    (I − g J) U = R. One pass forms M R_w + g P R_φ (P = −(K + K_c)) row by row and runs
    the Thomas forward sweep; the backward sweep also sets U_φ = R_φ + g U_w."""
    ipiv, upp, q, ine, el, gk = _views(wk, n)   # el: lo's multipliers (_refresh)
    nb = n - 1
    imposed = ip[E.I_MODEL] == E.MODEL_IMPOSED
    if imposed:
        prev = 0.0
    else:
        r = (ine[0] * u[n] - gk[0] * (u[0] - u[1])
             - g * (fp[E.F_KP1] * u[0] + fp[E.F_KP2] * u[nb]))
        prev = r * ipiv[0]
    u[n] = prev
    for i in range(1, nb):
        r = ine[i] * u[n + i] + gk[i - 1] * (u[i - 1] - u[i]) - gk[i] * (u[i] - u[i + 1])
        prev = r * ipiv[i] - el[i] * prev
        u[n + i] = prev
    r = ine[nb] * u[n + nb] + gk[nb - 1] * (u[nb - 1] - u[nb])
    prev = r * ipiv[nb] - el[nb] * prev
    u[n + nb] = prev
    if vq == 0.0:
        u[nb] += g * prev
        for i in range(nb - 1, -1, -1):
            prev = u[n + i] - upp[i] * prev
            u[n + i] = prev
            u[i] += g * prev
    else:
        for i in range(nb - 1, -1, -1):
            prev = u[n + i] - upp[i] * prev
            u[n + i] = prev
        f = (u[n] + ratio * u[n + nb]) / vq
        for i in range(n):
            u[n + i] -= f * q[i]
            u[i] += g * u[n + i]
    if imposed:
        u[0] = 0.0
        u[n] = 0.0


@njit(cache=True)
def _rodas3(fp, ip, coef, n, z, d, h, y, u1, u2, u3, fs, u4, te, wk):
    """One RODAS3 step from z (d = f(z)) into y (also the stage points); the stage
    vectors in u1..u4, the stages' right-hand side in fs."""
    m = 2 * n
    g = GAMMA * h
    ratio, vq = _prepare(fp, ip, coef, n, z, h, wk)
    ih = 1.0 / h
    for i in range(m):
        u1[i] = g * d[i]
    _stage_solve(fp, ip, n, g, wk, ratio, vq, u1)
    for i in range(m):
        u2[i] = g * (d[i] + C21 * ih * u1[i])
    _stage_solve(fp, ip, n, g, wk, ratio, vq, u2)
    for i in range(m):
        y[i] = z[i] + 2.0 * u1[i]
    E._chain_rhs(fp, ip, coef, n, y, fs, te)
    for i in range(m):
        u3[i] = g * (fs[i] + ih * (C31 * u1[i] + C32 * u2[i]))
    _stage_solve(fp, ip, n, g, wk, ratio, vq, u3)
    for i in range(m):
        y[i] += u3[i]
    E._chain_rhs(fp, ip, coef, n, y, fs, te)
    for i in range(m):
        u4[i] = g * (fs[i] + ih * (C41 * u1[i] + C42 * u2[i] + C43 * u3[i]))
    _stage_solve(fp, ip, n, g, wk, ratio, vq, u4)
    for i in range(m):
        y[i] += u4[i]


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
    # four running maxima, not one: a single one is a chain of dependent max operations
    # (the loop's latency); the maximum of the same numbers is the same number
    e0, e1, e2, e3 = 0.0, 0.0, 0.0, 0.0
    for i in range(0, n - 1, 2):
        e0 = max(e0, abs(u4[n + i]) * sc)
        e1 = max(e1, abs(u4[i]) * wn * sc)
        e2 = max(e2, abs(u4[n + i + 1]) * sc)
        e3 = max(e3, abs(u4[i + 1]) * wn * sc)
    if n % 2 == 1:
        e0 = max(e0, abs(u4[2 * n - 1]) * sc)
        e1 = max(e1, abs(u4[n - 1]) * wn * sc)
    return max(max(e0, e1), max(e2, e3))


@njit(cache=True)
def _substeps(fp, ip, coef, n, z, d, h, err, y, a, b, c, ys, ds, te, wk):
    """Integrate from z over h in error-controlled substeps (the step's estimate ``err``
    was above 1: the bit law's bend): the standard controller h_new = h (0.9 / err)^(1/3)
    (the estimate is O(h³)), factors in [0.2, 2], ending exactly at h. Returns the cost."""
    m = 2 * n
    zz = wk[W0 + 6 * n:W0 + 6 * n + m]
    dd = wk[W0 + 8 * n:W0 + 8 * n + m]
    zz[:] = z
    dd[:] = d
    de2 = 0.0
    tl = 0.0
    hs = h * max(0.2, min(0.9, 0.9 * err ** (-1.0 / 3.0)))
    while tl < h * (1.0 - 1e-12):
        hh = min(hs, h - tl)
        _rodas3(fp, ip, coef, n, zz, dd, hh, y, a, b, c, ys, ds, te, wk)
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
    returns the step's ∫ (w_ref − θ0')²; the engine's work arrays a, b, c, ys, ds, te) plus
    the case's persistent work array ``wk`` (:func:`work_size`, zeroed at the case's start).
    A step whose embedded error estimate exceeds LOCAL_TOL is redone in error-controlled
    substeps (:func:`_substeps`); one in which the weight-on-bit saturation switches, in
    N_SUB equal substeps, as the RK4 step."""
    m = 2 * n
    _rodas3(fp, ip, coef, n, z, d, h, y, a, b, c, ys, ds, te, wk)
    switches = wsrc != 0 and E._wob_switches(fp, wsrc, wmode, z[n], z[2 * n - 1], y[n],
                                             y[2 * n - 1])
    if not switches:
        err = _error(fp, n, ds)
        if not (err <= 1.0):
            return _substeps(fp, ip, coef, n, z, d, h, err, y, a, b, c, ys, ds, te, wk)
        if ip[E.I_MODEL] == E.MODEL_IMPOSED:
            return 0.0
        E._chain_rhs(fp, ip, coef, n, y, ys, te)
        return _cost(fp, ip, n, z, d, y, ys, h)
    zz = wk[W0 + 6 * n:W0 + 6 * n + m]
    dd = wk[W0 + 8 * n:W0 + 8 * n + m]
    hs = h / E.N_SUB
    zz[:] = z
    dd[:] = d
    de2 = 0.0
    for _ in range(E.N_SUB):
        _rodas3(fp, ip, coef, n, zz, dd, hs, y, a, b, c, ys, ds, te, wk)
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
        from .validation import InputError
        raise InputError("integrator: 'imex' integrates a field controller's states (pi, "
                         "softtorque, ztorque); use 'auto', 'rk4' or 'implicit'")
    if chain is None:
        if method == "implicit":
            from .validation import InputError
            raise InputError("integrator: 'implicit' integrates a string from geometry (the "
                             "N-node chain); the lumped [string] runs on 'rk4' (or 'auto')")
        return E.METHOD_RK4
    if method == "implicit" or chain.inertia.size > AUTO_MIN_NODES:
        return E.METHOD_IMPLICIT
    return E.METHOD_RK4


def highest_frequency(chain, top: str) -> float:
    """ω_max [rad/s] of the undamped chain (``top`` "fixed": node 0 held; "free"): the
    largest eigenvalue of M^-1/2 K M^-1/2, which is tridiagonal (an O(N) selection, where
    modes.natural_frequencies factors the dense pencil; the two agree to rounding, tested)."""
    k = np.asarray(chain.stiffness, float)
    m = np.asarray(chain.inertia, float)
    diag = np.zeros(m.size)
    diag[:-1] += k
    diag[1:] += k
    off = -k
    if top == "fixed":
        diag, off, m = diag[1:], off[1:], m[1:]
    s = 1.0 / np.sqrt(m)
    diag = diag * s * s
    off = off * s[:-1] * s[1:]
    if diag.size == 1:
        return math.sqrt(max(float(diag[0]), 0.0))
    w2 = scipy.linalg.eigh_tridiagonal(diag, off, eigvals_only=True, select="i",
                                       select_range=(diag.size - 1, diag.size - 1))
    return math.sqrt(max(float(w2[0]), 0.0))


def implicit_step(chain, control, dt_max: float) -> float:
    """The implicit method's fixed step [s]: ``IMPLICIT_COURANT / ω_max``, ω_max the highest
    natural frequency of the undamped chain (top held under imposed speed, free with the
    top-drive inertia under control), at most ``dt_max``. Where the bit law bends, the step
    is refined by the error control of :func:`chain_implicit_step` (LOCAL_TOL)."""
    w_max = highest_frequency(chain, "fixed" if control is None else "free")
    return dt_max if w_max == 0.0 else min(dt_max, IMPLICIT_COURANT / w_max)
