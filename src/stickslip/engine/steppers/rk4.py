"""The classical fourth-order Runge-Kutta step, with ``N_SUB`` substeps across a switch of
the weight-on-bit clip; the tuning cost's integral from the stages (fourth order)."""
from __future__ import annotations

from typing import ClassVar, NamedTuple

import numpy as np
from numba import njit

from ...parts.base import HOT, deref
from ...parts.wob import switches, switching
from ..loop import rhs, signals
from . import N_SUB, StepperPart


@njit(**HOT)
def rk4(lp, z, d, h, y, W):
    """One RK4 step from ``z`` (first stage ``d``) into ``y``; returns the step's integral
    of (w_ref - th0')^2 from the same stages. ``W``: the work rows (a, b, c, tmp, ., ., te)."""
    a, b, c, tmp, te = W[0], W[1], W[2], W[3], W[6]
    wr = deref(lp).case.w_ref
    m = z.size
    e1 = wr - signals(lp, z).top_speed
    for i in range(m):
        tmp[i] = z[i] + 0.5 * h * d[i]
    rhs(lp, tmp, a, te)
    e2 = wr - signals(lp, tmp).top_speed
    for i in range(m):
        tmp[i] = z[i] + 0.5 * h * a[i]
    rhs(lp, tmp, b, te)
    e3 = wr - signals(lp, tmp).top_speed
    for i in range(m):
        tmp[i] = z[i] + h * b[i]
    rhs(lp, tmp, c, te)
    e4 = wr - signals(lp, tmp).top_speed
    for i in range(m):
        y[i] = z[i] + h / 6.0 * (d[i] + 2 * a[i] + 2 * b[i] + c[i])
    return h / 6.0 * (e1 * e1 + 2 * e2 * e2 + 2 * e3 * e3 + e4 * e4)


@njit(**HOT)
def copy(src, dst):
    for i in range(src.size):
        dst[i] = src[i]


@njit(**HOT)
def crosses_clip(lp, z, y):
    """Whether the weight-on-bit clip switches between states ``z`` and ``y``."""
    wob = deref(lp).wob
    return switching(wob) != 0 and switches(wob, signals(lp, z), signals(lp, y))


def stable_step(rho, dt_max: float, courant: float):
    """RK4's fixed step from the fastest time scale: ``min(dt_max, courant / rho)``.

    ``rho`` bounds the spectral radius of the Jacobian over every state the run can visit
    (:func:`stickslip.engine.linearize.radius_bound`); RK4 is stable for |lambda h| up to
    ~2.8, and ``courant = 1.5`` keeps the stiff, strongly damped stick phase accurate too."""
    rho = np.asarray(rho, dtype=float)
    with np.errstate(divide="ignore"):
        dt = np.minimum(dt_max, courant / np.where(rho > 0, rho, 1.0))
    return np.where(np.isfinite(rho) & (rho > 0), dt, dt_max)


class RK4(StepperPart):
    """Classical RK4 at the case's fixed step."""

    name: ClassVar[str] = "rk4"
    method: ClassVar[str] = "rk4"

    def step_sizes(self, lin, settings):
        from ..linearize import radius_bound
        return stable_step(radius_bound(lin), settings.dt_max, settings.courant)

    def values(self, cases, **context):
        return {"none": 0.0}

    def workspace(self, m, nodes):
        """One case's work rows (reused case after case)."""
        return np.zeros((7, m))

    class Record(NamedTuple):
        none: float

        def step(self, lp, z, d, h, y, nd, wp):
            W = deref(wp)
            ys, ds, te = W[4], W[5], W[6]
            de2 = rk4(lp, z, d, h, y, W)
            if crosses_clip(lp, z, y):
                # the clip's kink inside the step would make it first order: N_SUB steps
                hs = h / N_SUB
                copy(z, ys)
                de2 = 0.0
                for _ in range(N_SUB):
                    rhs(lp, ys, ds, te)
                    de2 += rk4(lp, ys, ds, hs, y, W)
                    copy(y, ys)
            tt, w, tb = rhs(lp, y, nd, te)
            return de2, tt, w, tb
