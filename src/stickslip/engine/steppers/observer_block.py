"""The bit-speed observer's block of RODAS3's stage systems, solved in O(N).

The observer (:mod:`stickslip.parts.estimators.observer`) integrates the string's linear
model ``x̂' = A x̂ + B T + L (y − C x̂)``, x̂ = (twists (n − 1), node speeds (n), bit torque).
Its A is the chain in twist–speed form: a twist's rate is the difference of its nodes'
speeds, a node's acceleration reads its two elements' twists and its neighbours' speeds,
the bit torque drives the bottom node and has no rate of its own. So the stage system of A
alone, ``(I − g A) U = R``, reduces exactly as the chain's own does: with the twists'
unknowns ``U_tw = R_tw + g D U_w`` (D the twists' differences) and the torque's ``U_q = R_q``,
one tridiagonal system in the speeds remains,

    (I − g A_ww − g² A_wt D) U_w = R_w + g A_wt R_tw + g A_wq U_q,

solved by Thomas elimination (no pivoting: it is the inverse inertias times the chain's
symmetric positive definite matrix). ``L C`` and ``B T`` are of rank 3 and enter, with the
couplings to the true string, by the Woodbury identity in :mod:`.rodas3`.

:func:`diagonals` lays A, B, L and C out as rows of one array (``OD_*``), checking that A
has this structure.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ...parts.base import HOT

#: the rows of the observer's array (width 2n): A_ww's sub-, main and super-diagonal,
#: those of A_wt D, A_wt's entries on a node's upper and lower element, A_wq (the bit
#: torque's column on the speeds), then B, L's two columns, C's two rows
(OD_WWL, OD_WWD, OD_WWU, OD_PL, OD_PD, OD_PU, OD_WTL, OD_WTU, OD_WQ,
 OD_B, OD_L0, OD_L1, OD_C0, OD_C1) = range(14)
OD_ROWS = 14


def measured_columns(n):
    """The columns of x̂ that C reads: the top element's twist, node 0's and node 1's
    speeds (:func:`diagonals` checks it; the stepper reads only these)."""
    return np.array([0, n - 1, n])


def diagonals(a, b, gain, c, n) -> np.ndarray:
    """The (OD_ROWS, 2n) array of the observer ``a`` (2n x 2n), ``b`` (2n), ``gain`` (2n x 2),
    ``c`` (2 x 2n), all in the engine's scaling, on a chain of ``n`` nodes; ValueError where
    ``a`` is not the chain's twist–speed form (module docstring)."""
    ne, m = n - 1, 2 * n
    d = np.zeros((ne, n))
    d[np.arange(ne), np.arange(ne)] = 1.0
    d[np.arange(ne), np.arange(1, n)] = -1.0
    aww, awt, awq = a[ne:ne + n, ne:ne + n], a[ne:ne + n, :ne], a[ne:ne + n, m - 1]
    band = np.abs(np.subtract.outer(np.arange(n), np.arange(n))) <= 1
    upper_lower = np.zeros((n, ne), dtype=bool)
    upper_lower[np.arange(1, n), np.arange(ne)] = True
    upper_lower[np.arange(ne), np.arange(ne)] = True
    if not (np.array_equal(a[:ne, :ne], np.zeros((ne, ne))) and np.array_equal(a[:ne, ne:ne + n], d)
            and not np.any(a[:ne, m - 1]) and not np.any(a[m - 1])
            and not np.any(aww[~band]) and not np.any(awt[~upper_lower])
            and not np.any(awq[:-1])):
        raise ValueError("the observer's model is not a chain in twist-speed form")
    measured = np.zeros((2, m), dtype=bool)
    measured[:, measured_columns(n)] = True
    if np.any(c[~measured]):
        raise ValueError("the observer's measurements are not the top-drive speed and the "
                         "top element's torque")
    p = awt @ d
    od = np.zeros((OD_ROWS, m))
    for rows, mat in (((OD_WWL, OD_WWD, OD_WWU), aww), ((OD_PL, OD_PD, OD_PU), p)):
        od[rows[0], 1:n] = np.diagonal(mat, -1)
        od[rows[1], :n] = np.diagonal(mat)
        od[rows[2], :n - 1] = np.diagonal(mat, 1)
    od[OD_WTL, 1:n] = awt[np.arange(1, n), np.arange(ne)]
    od[OD_WTU, :ne] = awt[np.arange(ne), np.arange(ne)]
    od[OD_WQ, :n] = awq
    od[OD_B], od[OD_L0], od[OD_L1] = b, gain[:, 0], gain[:, 1]
    od[OD_C0], od[OD_C1] = c[0], c[1]
    return od


#: the rows of the factors (per step size; a work array of width >= n): the pivots'
#: inverses, the eliminated super-diagonal, the multipliers, and g times A_wt's two
#: entries and A_wq (the speeds' right-hand side)
F_PIV, F_SUP, F_ML, F_TL, F_TU, F_TQ = range(6)
F_ROWS = 6


@njit(**HOT)
def factor(od, n, g, F):
    """Thomas elimination of the speeds' matrix for the stage factor g into ``F``."""
    piv, sup, ml = F[F_PIV], F[F_SUP], F[F_ML]
    for i in range(n):
        dg = 1.0 - g * od[OD_WWD, i] - g * g * od[OD_PD, i]
        low = -g * od[OD_WWL, i] - g * g * od[OD_PL, i] if i > 0 else 0.0
        if i > 0:
            dg -= low * sup[i - 1]
        piv[i] = 1.0 / dg
        ml[i] = low * piv[i]
        sup[i] = (-g * od[OD_WWU, i] - g * g * od[OD_PU, i]) * piv[i] if i < n - 1 else 0.0
        F[F_TL, i] = g * od[OD_WTL, i]
        F[F_TU, i] = g * od[OD_WTU, i]
        F[F_TQ, i] = g * od[OD_WQ, i]


@njit(fastmath={"contract"}, **HOT)
def solve(n, g, F, x, x0):
    """``(I − g A) U = R`` in place on the observer's 2n unknowns ``x[x0:x0 + 2n]`` with
    the factors (one multiply-add a row on each sweep's chain of dependences)."""
    piv, sup, ml = F[F_PIV], F[F_SUP], F[F_ML]
    tl, tu, tq = F[F_TL], F[F_TU], F[F_TQ]
    ne = n - 1
    s = x0 + ne            # the speeds' first row
    uq = x[x0 + 2 * n - 1]
    prev = (x[s] + tq[0] * uq + (tu[0] * x[x0] if ne > 0 else 0.0)) * piv[0]
    x[s] = prev
    for i in range(1, n):
        r = x[s + i] + tq[i] * uq + tl[i] * x[x0 + i - 1]
        if i < ne:
            r += tu[i] * x[x0 + i]
        prev = r * piv[i] - ml[i] * prev
        x[s + i] = prev
    nxt = x[s + ne]
    for i in range(n - 2, -1, -1):
        nxt = x[s + i] - sup[i] * nxt
        x[s + i] = nxt
    for e in range(ne):
        x[x0 + e] += g * (x[s + e] - x[s + e + 1])
