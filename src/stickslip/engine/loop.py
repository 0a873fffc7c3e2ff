"""The closed loop's right-hand side, composed from the parts of a loop record (compiled).

A loop record (:class:`Loop`) holds one record per role; each role's interface functions
dispatch on the record's class, so this composition compiles to exactly the parts of the
run. Per evaluation: the string's measured signals, the estimator's feedback, the
actuator's weight-on-bit, the bit law's torque, the string's rates, the controller's
torque (which closes the string's node 0) and the estimator's states' rates.

The state ``z``: the string's node angles and speeds (2n), the controller's states, the
estimator's states (:mod:`stickslip.engine.system`). The engine's compiled functions take
the loop by reference, ``lp`` (:func:`~stickslip.parts.base.ref`), and their work arrays
likewise (``wp``): a record passed by value is every one of its fields as an argument.
"""
from __future__ import annotations

from typing import NamedTuple

from numba import njit

from ..parts.base import HOT, deref
from ..parts.bitlaws import dtorque_dwob, slope, torque
from ..parts.controllers import close
from ..parts.estimators import feedback, observe
from ..parts.strings import rates, sense
from ..parts.wob import command


class Bit(NamedTuple):
    """The bit role's record in a loop: the law's own (``law``), or, with ``linear`` 1, the
    law's tangent at ``(w0, wob0)``: ``t0 + ds (w - w0) + dw (W - wob0)`` (the
    linearisation's, stickslip.engine.linearize). One type for both, so that the kernel and
    the linearisation share their compiled right-hand side."""

    law: tuple
    linear: int
    t0: float
    w0: float
    wob0: float
    ds: float   # ∂T/∂w [N·m·s/rad]
    dw: float   # ∂T/∂W [N·m/N]

    def torque(self, w, wob):
        if self.linear:
            return self.t0 + self.ds * (w - self.w0) + self.dw * (wob - self.wob0)
        return torque(self.law, w, wob)

    def slope(self, w, wob):
        return self.ds if self.linear else slope(self.law, w, wob)

    def dtorque_dwob(self, w, wob):
        return self.dw if self.linear else dtorque_dwob(self.law, w, wob)


class Loop(NamedTuple):
    """One case's (or, with arrays, a batch's) records by role."""

    string: tuple
    bit: tuple
    wob: tuple
    top: tuple
    estimator: tuple
    stepper: tuple
    case: tuple


@njit(inline='always', **HOT)
def signals(lp, z):
    """The signals at state ``z`` (measured, with the estimator's feedback)."""
    sys = deref(lp)
    s = sense(sys.string, z, sys.case.w_ref, sys.case.wob_ref)
    return feedback(sys.estimator, z, s)


@njit(inline='always', **HOT)
def rhs(lp, z, dz, te):
    """The loop's rates at ``z`` into ``dz``; returns (T_top, W, T_bit) [N·m, N, N·m].
    ``te``: scratch of the state's size."""
    sys = deref(lp)
    s = signals(lp, z)
    w = command(sys.wob, s)
    tb = torque(sys.bit, s.bit_speed, w)
    rates(sys.string, z, dz, s.w_ref, tb, te)
    tt = close(sys.top, sys.string, z, dz, s)
    observe(sys.estimator, z, dz, s, tt)
    return tt, w, tb
