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
row sums and â42 from the coupling condition b·Â c = 1/6 (the printed digits to 1e-10). The splitting is exact for any ``L``; ``L`` only
decides stability, so at each stage the block follows the motor: solved for the unsaturated
motor, and again with the block's first row without the controller's terms
(``L_00 = -(c_0 + d_0) / I_0``, the rest of the row zero) where that solution puts the
torque at its limit (the controller's torque is then a constant). The two LU
factorisations (partial pivoting) of ``I - γ h L`` depend on h alone and are kept for the
case's step; a stage is one p x p solve (two on the limit).

The step contract is :func:`stickslip.engine._chain_step`'s (``d = f(z)`` on entry, the new
state in ``y``, returns the step's ``∫ (w_ref - θ0')² dt``); that integral is the quadrature
on the four stage points with positive weights exact for cubics (so it never decreases
within a run, as the tuner's cost cutoff needs). A step in which the weight-on-bit
saturation switches is taken in ``N_SUB`` equal substeps, as RK4's.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from . import control_parts as _cp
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
STEP_COST = 4.0


def block_floats(ns: int) -> int:
    """Floats of the IMEX block in the row's "ctrl" slice (after the states' scales): the
    p x p block L row-major, then the saturated L_00."""
    p = 1 + ns
    return p * p + 1


@njit(cache=True)
def work_size(ns):
    """Floats of a case's IMEX work array (the offsets of :func:`_offsets`)."""
    p = 1 + ns
    return 2 * p * p + 7 * p + 1


@njit(cache=True, inline="always")
def _offsets(p):
    """Offsets in the work array (no slices in the step: a slice of an argument costs a
    reference count each time): the LU factors of I - γhL unsaturated and saturated (p²
    each, LINPACK's layout), their pivots, a scratch vector, a stage's right-hand side kept
    for a re-solve, I_1..I_3 (p each); the last float is the h of the factors (0: none)."""
    q = p * p
    return 0, q, 2 * q, 2 * q + p, 2 * q + 2 * p, 2 * q + 3 * p, 2 * q + 4 * p, \
        2 * q + 5 * p, 2 * q + 6 * p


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


@njit(cache=True, inline="always")
def _torque_slope(fp, off, p, z, n):
    """Σ_j (L_0j - Lsat_0j) z_S[j]: the command's part linear in the block, over I_0
    (row 0 of L holds the command's derivatives over I_0; the saturated row does not)."""
    s = (fp[off] - fp[off + p * p]) * z[n]
    for j in range(1, p):
        s += fp[off + j] * z[_s(n, j)]
    return s


@njit(cache=True)
def _factor(fp, off, p, sat, gh, wk, lo, po):
    """LU of I - gh L with partial pivoting into wk[lo:lo+p²], pivots at wk[po:po+p], in
    LINPACK's layout (dgefa: a step's row swap leaves the earlier columns' multipliers in
    place; :func:`_solve_block` is dgesl), the diagonal stored as its reciprocal."""
    for i in range(p):
        for j in range(p):
            wk[lo + i * p + j] = (1.0 if i == j else 0.0) - gh * _l(fp, off, p, sat, i, j)
    for k in range(p):
        r = k
        for i in range(k + 1, p):
            if abs(wk[lo + i * p + k]) > abs(wk[lo + r * p + k]):
                r = i
        wk[po + k] = r
        if r != k:
            for j in range(k, p):
                t = wk[lo + k * p + j]
                wk[lo + k * p + j] = wk[lo + r * p + j]
                wk[lo + r * p + j] = t
        d = 1.0 / wk[lo + k * p + k]
        wk[lo + k * p + k] = d
        for i in range(k + 1, p):
            f = wk[lo + i * p + k] * d
            wk[lo + i * p + k] = f
            for j in range(k + 1, p):
                wk[lo + i * p + j] -= f * wk[lo + k * p + j]


@njit(cache=True, inline="always")
def _solve_block(p, wk, lo, po, xo, z, n):
    """Solve (I - γhL) x = z_S (x at wk[xo:xo+p]) and put x into z's block variables."""
    for k in range(p):
        wk[xo + k] = z[_s(n, k)]
    for k in range(p):
        r = int(wk[po + k])
        if r != k:
            t = wk[xo + k]
            wk[xo + k] = wk[xo + r]
            wk[xo + r] = t
        for i in range(k + 1, p):
            wk[xo + i] -= wk[lo + i * p + k] * wk[xo + k]
    for k in range(p - 1, -1, -1):
        s = wk[xo + k]
        for j in range(k + 1, p):
            s -= wk[lo + k * p + j] * wk[xo + j]
        wk[xo + k] = s * wk[lo + k * p + k]
    for k in range(p):
        z[_s(n, k)] = wk[xo + k]


@njit(cache=True, inline="always")
def _apply(fp, off, p, sat, z, n, wk, oo):
    """wk[oo:oo+p] = L z_S."""
    for i in range(p):
        s = 0.0
        for j in range(p):
            s += _l(fp, off, p, sat, i, j) * z[_s(n, j)]
        wk[oo + i] = s


@njit(cache=True, inline="always")
def _implicit_part(fp, ip, n, p, off, z, wk, oo):
    """G(z) = L z_S + (T(z) - T_lin(z)) / I_0 e_0 into wk[oo:oo+p], the implicit part at
    ``z`` (T_lin the command, T its value after the limit: on the torque limit G holds the
    constant torque, so f - G never holds the stiff loop)."""
    _apply(fp, off, p, False, z, n, wk, oo)
    inv = E.NF + 2 * n + ip[E.I_NCS]
    tl = _command(fp, ip, n, z)
    tmax = fp[inv + 4 * n + 2]
    wk[oo] += (min(max(tl, -tmax), tmax) - tl) * fp[inv]


@njit(cache=True, inline="always")
def _implicit_stage(fp, ip, n, p, off, gh, wk, z, oo):
    """Solve a stage's block, Z_S = r_S + gh G(Z) (``z`` holds r on entry, Z on exit; its
    other variables are final), and put G(Z) into wk[oo:oo+p]. G is piecewise linear in
    Z_S: the command T_lin = rest + I_0 (affine part) is tried unsaturated, and where that
    solution puts it past the limit, the stage is solved with the torque at the limit."""
    lu_u, lu_s, pv_u, pv_s, xo, ko, _, _, _ = _offsets(p)
    inv = E.NF + 2 * n + ip[E.I_NCS]
    inv0 = fp[inv]
    tmax = fp[inv + 4 * n + 2]
    i0 = 1.0 / inv0
    rest = _command(fp, ip, n, z) - i0 * _torque_slope(fp, off, p, z, n)
    for k in range(p):
        wk[ko + k] = z[_s(n, k)]
    _solve_block(p, wk, lu_u, pv_u, xo, z, n)
    tl = rest + i0 * _torque_slope(fp, off, p, z, n)
    if abs(tl) <= tmax:
        _apply(fp, off, p, False, z, n, wk, oo)
        return
    t = tmax if tl > 0 else -tmax
    for k in range(p):
        z[_s(n, k)] = wk[ko + k]
    z[n] += gh * inv0 * (t - rest)
    _solve_block(p, wk, lu_s, pv_s, xo, z, n)
    _apply(fp, off, p, True, z, n, wk, oo)
    wk[oo] += inv0 * (t - rest)


@njit(cache=True)
def _ars343(fp, ip, coef, n, z, d, h, y, a, b, c, tmp, te, wk):
    """One ARS(3,4,3) step from z (d = f(z)) into y; a, b, c receive f at stages 2-4, tmp
    the stage points. Returns the step's e2 by the stage quadrature."""
    m = z.size
    ns = ip[E.I_NCS]
    p = 1 + ns
    off = E.NF + 2 * n + ns + 4 * n + E.CTRL_SCALE + ns  # the block in the row
    lu_u, lu_s, pv_u, pv_s, _, _, i1, i2, i3 = _offsets(p)
    key = wk.size - 1
    gh = GAMMA * h
    if wk[key] != h:  # the factors depend on h alone: once per case (and its last step)
        _factor(fp, off, p, False, gh, wk, lu_u, pv_u)
        _factor(fp, off, p, True, gh, wk, lu_s, pv_s)
        wk[key] = h
    wr = fp[E.F_WREF]
    _implicit_part(fp, ip, n, p, off, z, wk, i1)
    # stage 2: Z2 = z + h â21 E1 + h γ G(Z2), E_j = f(Z_j) - G(Z_j) on the block
    for i in range(m):
        tmp[i] = z[i] + h * H21 * d[i]
    for k in range(p):
        tmp[_s(n, k)] -= h * H21 * wk[i1 + k]
    _implicit_stage(fp, ip, n, p, off, gh, wk, tmp, i2)
    e2s = wr - tmp[n]
    E._chain_rhs(fp, ip, coef, n, tmp, a, te)
    # stage 3
    for i in range(m):
        tmp[i] = z[i] + h * (H31 * d[i] + H32 * a[i])
    for k in range(p):
        tmp[_s(n, k)] += h * (-H31 * wk[i1 + k] + (A32 - H32) * wk[i2 + k])
    _implicit_stage(fp, ip, n, p, off, gh, wk, tmp, i3)
    e3s = wr - tmp[n]
    E._chain_rhs(fp, ip, coef, n, tmp, b, te)
    # stage 4 (its G(Z4) is not needed: b4 multiplies f(Z4) whole)
    for i in range(m):
        tmp[i] = z[i] + h * (H41 * d[i] + H42 * a[i] + H43 * b[i])
    for k in range(p):
        tmp[_s(n, k)] += h * (-H41 * wk[i1 + k] + (A42 - H42) * wk[i2 + k]
                              + (A43 - H43) * wk[i3 + k])
    _implicit_stage(fp, ip, n, p, off, gh, wk, tmp, i1)  # (I_1 is no longer needed)
    e4s = wr - tmp[n]
    E._chain_rhs(fp, ip, coef, n, tmp, c, te)
    for i in range(m):
        y[i] = z[i] + h * (B1 * a[i] + B2 * b[i] + GAMMA * c[i])
    e1 = wr - z[n]
    return h * (Q1 * e1 * e1 + Q2 * e2s * e2s + Q3 * e3s * e3s + Q4 * e4s * e4s)


@njit(cache=True)
def chain_imex_step(fp, ip, coef, n, z, d, h, wsrc, wmode, y, a, b, c, tmp, ys, ds, te, wk):
    """engine._chain_step's contract with ARS(3,4,3); N_SUB substeps across a switch of the
    weight-on-bit saturation (as RK4's)."""
    de2 = _ars343(fp, ip, coef, n, z, d, h, y, a, b, c, tmp, te, wk)
    if wsrc != 0 and E._wob_switches(fp, wsrc, wmode, z[n], E._wob_bit_speed(ip, n, z), y[n],
                                     E._wob_bit_speed(ip, n, y)):
        hs = h / E.N_SUB
        ys[:] = z
        de2 = 0.0
        for _ in range(E.N_SUB):
            E._chain_rhs(fp, ip, coef, n, ys, ds, te)
            de2 += _ars343(fp, ip, coef, n, ys, ds, hs, y, a, b, c, tmp, te, wk)
            ys[:] = y
    return de2
