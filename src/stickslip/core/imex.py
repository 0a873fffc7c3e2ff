"""The IMEX step of the field controllers (docs/model.md §14.11, METHOD_IMEX).

A stiff PI speed loop puts an eigenvalue of ``-(Kp + c_0 + d_0) / I_0`` (about -3400 1/s for
the study's string) on the top-drive, and ZTorque's inner loop and millisecond filters do the
same through its states; explicit RK4 must then step at ~0.5 ms where the string and the
bit need 20 ms. Those stiff terms are linear (the controller's law, motor unsaturated), and
they sit in a small block of the state: the top-drive speed ``z[n]`` and the controller's
``ns`` states ``z[2n:2n+ns]`` (p = 1 + ns variables). This module splits the right-hand side

    f(z) = L z_S + (f(z) - L z_S),

``L`` the p x p block of the loop Jacobian over those variables (``field_linear.stiff_block``,
in the case's row), and integrates the first part implicitly and the rest explicitly with
the IMEX Runge-Kutta method ARS(3,4,3) of

    U. M. Ascher, S. J. Ruuth, R. J. Spiteri, "Implicit-explicit Runge-Kutta methods for
    time-dependent partial differential equations", Applied Numerical Mathematics 25 (1997)
    151-167, §2.7 (three implicit stages, four explicit, order 3, L-stable implicit part),

    implicit (first row zero):  γ;  (1-γ)/2, γ;  β1, β2, γ      explicit:  γ;  â31, â32;
    â41, â42, â43;   both: b = (0, β1, β2, γ), c = (0, γ, (1+γ)/2, 1),

γ = 0.4358665215 (root of 6x³ - 18x² + 9x - 1), β1 = -3γ²/2 + 4γ - 1/4, β2 = 3γ²/2 - 5γ + 5/4.
The explicit entries: the paper's â31 = 0.3212788860 and â42 = â43, with â32 and â41 from the
row sums and â42 from the coupling condition b·Â c = 1/6 (the printed digits to 1e-10).
The splitting is exact for any ``L``; ``L`` only decides stability, so at each stage the block
follows the motor: solved for the unsaturated motor, and again with the block's first row
without the controller's terms (``L_00 = -(c_0 + d_0) / I_0``, the rest of the row zero)
where that solution puts the torque at its limit (the controller's torque is then a
constant). The inverses of ``I - γ h L`` for both (Gauss-Jordan, partial pivoting) depend
on h alone and are kept for the case's step; a stage's solve is then one p x p product
(:func:`_implicit_stage`).

The step contract is :func:`stickslip.core.engine._chain_step`'s (``d = f(z)`` on entry, the new
state in ``y``, returns the step's ``∫ (w_ref - θ0')² dt``); that integral is the quadrature
on the four stage points with positive weights exact for cubics (so it never decreases
within a run, as the tuner's cost cutoff needs). A step in which the weight-on-bit
saturation switches is taken in ``N_SUB`` equal substeps, as RK4's.
"""
from __future__ import annotations

import numpy as np
from numba import njit, types
from numba.extending import overload

from ..control import parts as _cp
from . import engine as E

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


#: an IMEX step's cost in RK4 steps of the same case (benchmarks/bench_field.py): "auto"
#: integrates a field controller with IMEX where RK4's stable step is more than this many
#: times shorter than IMEX's (the stiff PI and ZTorque; SoftTorque's loop is not stiff)
STEP_COST = 2.4


def block_floats(ns: int) -> int:
    """Floats of the IMEX block in the row's "ctrl" slice (after the states' scales): the
    p x p block L row-major, then the saturated L_00."""
    p = 1 + ns
    return p * p + 1


@njit(cache=True)
def work_size(ns):
    """Floats of a case's IMEX work array (the offsets of :func:`_offsets`)."""
    p = 1 + ns
    return 3 * p * p + 2 * p + 1


@njit(cache=True, inline="always")
def _offsets(p):
    """Offsets in the work array (no slices in the step: a slice of an argument costs a
    reference count each time): the inverses of I - γhL unsaturated and saturated (p²
    each, row-major), a p² scratch for their elimination, the command's slope σ over the
    block (p) and σ times the unsaturated inverse (p); the last float is the h of the
    inverses (0: none)."""
    q = p * p
    return 0, q, 2 * q, 3 * q, 3 * q + p


@njit(cache=True, inline="always")
def _s(n, k):
    """Index in z of the block's k-th variable: the top-drive speed, then the states."""
    return n if k == 0 else 2 * n + k - 1


@njit(cache=True, inline="always")
def _l(fp, off, p, sat, i, j):
    """L_ij, the first row without the controller's terms when the motor is saturated."""
    if sat and i == 0:
        return fp[off + p * p] if j == 0 else 0.0
    return fp[off + i * p + j]


@njit(cache=True, inline="always")
def _command(fp, ip, n, z):
    """The controller's torque command before the limit at ``z`` (control_parts'
    field_command, with the pipe torque as engine._control composes it)."""
    inv = E.NF + 2 * n + ip[E.I_NCS]
    kind = ip[E.I_CTRL]
    tpipe = fp[inv + n] * (z[0] - z[1]) + fp[inv + 2 * n] * (z[n] - z[n + 1])
    if kind == E.CTRL_SOFTTORQUE:
        tpipe += fp[inv + 3 * n] * z[n]
    return _cp.field_command(kind, fp, inv + 4 * n, fp[E.F_WREF], z[n], tpipe, z, 2 * n)


@njit(cache=True)
def _invert(fp, off, p, sat, gh, wk, io, so):
    """wk[io:io+p²] = (I - gh L)^-1 (row-major) by Gauss-Jordan elimination with partial
    pivoting, wk[so:so+p²] its scratch. The explicit inverse makes a stage's solve one
    p x p product, without the pivots' branches; I - γhL is well conditioned (its
    eigenvalues 1 - γhλ, Re λ < 0 for the block's stiff loop)."""
    for i in range(p):
        for j in range(p):
            wk[so + i * p + j] = (1.0 if i == j else 0.0) - gh * _l(fp, off, p, sat, i, j)
            wk[io + i * p + j] = 1.0 if i == j else 0.0
    for k in range(p):
        r = k
        for i in range(k + 1, p):
            if abs(wk[so + i * p + k]) > abs(wk[so + r * p + k]):
                r = i
        if r != k:
            for j in range(p):
                t = wk[so + k * p + j]
                wk[so + k * p + j] = wk[so + r * p + j]
                wk[so + r * p + j] = t
                t = wk[io + k * p + j]
                wk[io + k * p + j] = wk[io + r * p + j]
                wk[io + r * p + j] = t
        d = 1.0 / wk[so + k * p + k]
        for j in range(p):
            wk[so + k * p + j] *= d
            wk[io + k * p + j] *= d
        for i in range(p):
            if i != k:
                f = wk[so + i * p + k]
                for j in range(p):
                    wk[so + i * p + j] -= f * wk[so + k * p + j]
                    wk[io + i * p + j] -= f * wk[io + k * p + j]


@njit(cache=True)
def _setup(fp, off, p, gh, i0, wk):
    """What depends on h alone (once per case, and for its last step): both inverses, the
    command's slope over the block σ_j = I_0 (L_0j - Lsat_0j) [N·m per unit of z_j] (row 0
    of L holds the command's derivatives over I_0, the saturated row does not; I_0 = ``i0``
    the node-0 inertia) and σ W_u."""
    wu, ws, so, sg, sw = _offsets(p)
    _invert(fp, off, p, False, gh, wk, wu, so)
    _invert(fp, off, p, True, gh, wk, ws, so)
    for j in range(p):
        wk[sg + j] = i0 * (fp[off + j] - (fp[off + p * p] if j == 0 else 0.0))
    for j in range(p):
        s = 0.0
        for i in range(p):
            s += wk[sg + i] * wk[wu + i * p + j]
        wk[sw + j] = s


@njit(cache=True, inline="always")
def _implicit_part(fp, ip, n, p, off, z, g):
    """G(z) = L z_S + (T(z) - T_lin(z)) / I_0 e_0 into g[:p], the implicit part at
    ``z`` (T_lin the command, T its value after the limit: on the torque limit G holds the
    constant torque, so f - G never holds the stiff loop)."""
    for i in range(p):
        s = 0.0
        for j in range(p):
            s += fp[off + i * p + j] * z[_s(n, j)]
        g[i] = s
    inv = E.NF + 2 * n + ip[E.I_NCS]
    tl = _command(fp, ip, n, z)
    tmax = fp[inv + 4 * n + 2]
    g[0] += (min(max(tl, -tmax), tmax) - tl) * fp[inv]


@njit(cache=True, inline="always")
def _implicit_stage(fp, ip, n, p, gh, wk, z, g, r):
    """Solve a stage's block, Z_S = r_S + gh G(Z) (``z`` holds r on entry, Z on exit; its
    other variables are final), and put G(Z) = (Z_S - r_S) / gh into g[:p] (r_S into r). G is
    piecewise linear in Z_S: the command T_lin = rest + σ·Z_S is tried unsaturated
    (Z_S = W_u r_S), and where that puts it past the limit ±T_max the stage is solved with
    the torque at the limit: (I - gh L_sat) Z_S = r_S + gh (±T_max - rest) / I_0 e_0."""
    wu, ws, _, sg, sw = _offsets(p)
    inv = E.NF + 2 * n + ip[E.I_NCS]
    inv0 = fp[inv]
    tmax = fp[inv + 4 * n + 2]
    s_r = 0.0
    s_u = 0.0
    for k in range(p):
        rk = z[_s(n, k)]
        r[k] = rk
        s_r += wk[sg + k] * rk
        s_u += wk[sw + k] * rk
    rest = _command(fp, ip, n, z) - s_r
    tl = rest + s_u
    mo = wu
    cst = 0.0
    if abs(tl) > tmax:
        mo = ws
        cst = gh * inv0 * ((tmax if tl > 0 else -tmax) - rest)
    ig = 1.0 / gh
    for i in range(p):
        x = cst * wk[mo + i * p]
        for j in range(p):
            x += wk[mo + i * p + j] * r[j]
        z[_s(n, i)] = x
        g[i] = (x - r[i]) * ig


@njit(cache=True, inline="always")
def _ars343(fp, ip, coef, n, z, d, h, y, a, b, c, tmp, te, wk, tok):
    """One ARS(3,4,3) step from z (d = f(z)) into y; a, b, c receive f at stages 2-4, tmp
    the stage points. Returns the step's e2 by the stage quadrature. ``tok`` the engine's
    size token (engine._run_case): for a sized case (the study's chain, n = 2) the sizes
    are constants, so the loops over the state and the block unroll, and the stages' G and
    r are buffers on the stack (engine._buffer), which the compiler keeps apart from the
    row and the work array (in those, each store would force the row's entries to be
    reloaded). The stages are written out, not looped over: a loop over the tableau's rows
    (one copy of the right-hand side) measured twice the step's cost."""
    if len(tok) > 0:
        m = len(tok)
        n = 2
    else:
        m = z.size
    p = m - 2 * n + 1
    off = E.NF + 2 * n + (p - 1) + 4 * n + E.CTRL_SCALE + (p - 1)  # the block in the row
    own = np.empty(0 if len(tok) > 0 else 4 * m)
    g1 = E._buffer(tok, own, 0, m)  # G at stages 1-3 (p <= m entries)
    g2 = E._buffer(tok, own, 1, m)
    g3 = E._buffer(tok, own, 2, m)
    r = E._buffer(tok, own, 3, m)
    key = wk.size - 1
    gh = GAMMA * h
    if wk[key] != h:  # depends on h alone: once per case (and its last step)
        _setup(fp, off, p, gh, 1.0 / fp[E.NF + 2 * n + p - 1], wk)
        wk[key] = h
    wr = fp[E.F_WREF]
    _implicit_part(fp, ip, n, p, off, z, g1)
    # stage 2: Z2 = z + h â21 E1 + h γ G(Z2), E_j = f(Z_j) - G(Z_j) on the block
    for i in range(m):
        tmp[i] = z[i] + h * H21 * d[i]
    for k in range(p):
        tmp[_s(n, k)] -= h * H21 * g1[k]
    _implicit_stage(fp, ip, n, p, gh, wk, tmp, g2, r)
    e2s = wr - tmp[n]
    E._chain_rhs(fp, ip, coef, n, tmp, a, te)
    # stage 3
    for i in range(m):
        tmp[i] = z[i] + h * (H31 * d[i] + H32 * a[i])
    for k in range(p):
        tmp[_s(n, k)] += h * (-H31 * g1[k] + (A32 - H32) * g2[k])
    _implicit_stage(fp, ip, n, p, gh, wk, tmp, g3, r)
    e3s = wr - tmp[n]
    E._chain_rhs(fp, ip, coef, n, tmp, b, te)
    # stage 4 (its G(Z4) is not needed: b4 multiplies f(Z4) whole)
    for i in range(m):
        tmp[i] = z[i] + h * (H41 * d[i] + H42 * a[i] + H43 * b[i])
    for k in range(p):
        tmp[_s(n, k)] += h * (-H41 * g1[k] + (A42 - H42) * g2[k] + (A43 - H43) * g3[k])
    _implicit_stage(fp, ip, n, p, gh, wk, tmp, g1, r)  # (G_1 is no longer needed)
    e4s = wr - tmp[n]
    E._chain_rhs(fp, ip, coef, n, tmp, c, te)
    for i in range(m):
        y[i] = z[i] + h * (B1 * a[i] + B2 * b[i] + GAMMA * c[i])
    e1 = wr - z[n]
    E.keep(own, own)
    return h * (Q1 * e1 * e1 + Q2 * e2s * e2s + Q3 * e3s * e3s + Q4 * e4s * e4s)


@njit(cache=True)
def _ars343_call(fp, ip, coef, n, z, d, h, y, a, b, c, tmp, te, wk, tok):
    """:func:`_ars343` as a call: the general chain's step, and the rare substeps."""
    return _ars343(fp, ip, coef, n, z, d, h, y, a, b, c, tmp, te, wk, tok)


@njit(cache=True)
def _switch_substeps(fp, ip, coef, n, z, h, y, a, b, c, tmp, ys, ds, te, wk, tok):
    """N_SUB substeps of h from z into y across a switch of the weight-on-bit saturation
    (as RK4's); returns their e2. Not inlined: rare."""
    m = len(tok) if len(tok) > 0 else z.size
    hs = h / E.N_SUB
    for i in range(m):
        ys[i] = z[i]
    de2 = 0.0
    for _ in range(E.N_SUB):
        E._rhs_call(fp, ip, coef, n, ys, ds, te)
        de2 += _ars343_call(fp, ip, coef, n, ys, ds, hs, y, a, b, c, tmp, te, wk, tok)
        for i in range(m):
            ys[i] = y[i]
    return de2


@njit(cache=True, inline="always")
def _switches(fp, ip, n, wsrc, wmode, z, y):
    """The weight-on-bit saturation switches within the step from z to y."""
    return wsrc != 0 and E._wob_switches(fp, wsrc, wmode, z[n], E._wob_bit_speed(ip, n, z),
                                         y[n], E._wob_bit_speed(ip, n, y))


#: the sized kernel (engine.SIZED_STATES) that gets the stages inlined: the study's chain with
#: ZTorque's four states (m = 8). Inlined, a ZTorque step costs ~210 ns against ~560 ns as
#: a call (benchmarks/bench_field.py; the state stays in registers), but that kernel's
#: first compile takes longer (docs/choices.md); the stiff PI (m = 5) keeps the call.
INLINED_SIZE = 2 * 2 + _cp.NCS[_cp.CTRL_ZTORQUE]


def chain_imex_step(fp, ip, coef, n, z, d, h, wsrc, wmode, y, a, b, c, tmp, ys, ds, te, wk,
                    tok):
    """engine._chain_step's contract with ARS(3,4,3), for compiled callers (the engine's
    _step): N_SUB substeps across a switch of the weight-on-bit saturation (as RK4's). The
    size token ``tok`` picks the code at compile time (the overload below): the sized case
    of INLINED_SIZE states gets the stages inlined; the study's chain without states (the
    S1-S4 kernel, never IMEX) gets none, so its compile time is unchanged; every other
    size calls them (:func:`_ars343_call`, compiled for its size)."""
    raise NotImplementedError("chain_imex_step is called from compiled code only")


@overload(chain_imex_step, inline="always")
def _chain_imex_step_impl(fp, ip, coef, n, z, d, h, wsrc, wmode, y, a, b, c, tmp, ys, ds, te,
                          wk, tok):
    size = len(tok) if isinstance(tok, types.BaseTuple) else 0
    if size == 4:  # n = 2 without controller states: no IMEX case (engine._batch_sizes)
        def none(fp, ip, coef, n, z, d, h, wsrc, wmode, y, a, b, c, tmp, ys, ds, te, wk, tok):
            return np.nan
        return none
    if size == INLINED_SIZE:
        def inlined(fp, ip, coef, n, z, d, h, wsrc, wmode, y, a, b, c, tmp, ys, ds, te, wk,
                    tok):
            de2 = _ars343(fp, ip, coef, n, z, d, h, y, a, b, c, tmp, te, wk, tok)
            if _switches(fp, ip, n, wsrc, wmode, z, y):
                de2 = _switch_substeps(fp, ip, coef, n, z, h, y, a, b, c, tmp, ys, ds, te, wk,
                                       tok)
            return de2
        return inlined

    def called(fp, ip, coef, n, z, d, h, wsrc, wmode, y, a, b, c, tmp, ys, ds, te, wk, tok):
        de2 = _ars343_call(fp, ip, coef, n, z, d, h, y, a, b, c, tmp, te, wk, tok)
        if _switches(fp, ip, n, wsrc, wmode, z, y):
            de2 = _switch_substeps(fp, ip, coef, n, z, h, y, a, b, c, tmp, ys, ds, te, wk, tok)
        return de2
    return called
