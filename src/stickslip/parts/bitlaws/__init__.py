"""The bit role: bit-rock laws, the torque the rock applies to the bit.

A law is one module of this package: a frozen dataclass subclass of :class:`BitLaw` with
its parameters declared (:class:`~stickslip.parts.base.Param`), and its ``Record`` with the
compiled ``torque(self, w, wob)`` [N·m] at bit speed ``w`` [rad/s] and weight-on-bit
``wob`` [N]. A law may also give its exact ``slope`` (∂T/∂w) and ``dtorque_dwob`` (∂T/∂W);
without them the engine takes a central difference of ``torque``, and ∂T/∂W = T(w, 1 N)
(the law linear in the weight-on-bit).

Sign convention: the torque opposes rotation, negative for a positive bit speed. At the
interface of :class:`BitLaw` (Python) the weight-on-bit is in kN, as everywhere.
"""
from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from ..base import Part, default, interface


@interface
def torque(self, w, wob):
    """Bit torque [N·m] at bit speed ``w`` [rad/s] and weight-on-bit ``wob`` [N]."""


@interface
def slope(self, w, wob):
    """∂T/∂w [N·m·s/rad]."""


@interface
def dtorque_dwob(self, w, wob):
    """∂T/∂W [N·m/N]."""


#: relative step of the central difference of a law's torque (its slope, without its own)
SLOPE_STEP = 1e-6


@default(slope)
def _central_slope(self, w, wob):
    h = SLOPE_STEP * max(abs(w), 1.0)
    return (torque(self, w + h, wob) - torque(self, w - h, wob)) / (2.0 * h)


@default(dtorque_dwob)
def _linear_in_wob(self, w, wob):
    return torque(self, w, 1.0)


class BitLaw(Part):
    """Base of the bit-rock laws (see the module docstring). Python-side evaluation
    (:meth:`torque`, :meth:`slope`, :meth:`dtorque_dwob`) runs the law's compiled code."""

    role: ClassVar[str] = "bit"
    label_prefix: ClassVar[str] = "bit_rock."
    inputs: ClassVar[tuple] = ("bit_speed", "wob")
    outputs: ClassVar[tuple] = ("bit_torque",)
    #: the bit speed [rad/s] where ``|slope|`` is largest (the step-size bound reads it there)
    steepest_speed: ClassVar[float] = 0.0

    def __post_init__(self):
        self.check()

    def record(self):
        """The law's compiled record for one case."""
        return self.Record(**self.values(1))

    def values(self, cases, **context):
        raise NotImplementedError

    def _eval(self, what, w, wob):
        """The law's compiled code (``what``: 0 torque, 1 slope, 2 ∂T/∂W) at every
        (w [rad/s], wob [kN])."""
        from .evaluate import evaluate
        w, W = np.broadcast_arrays(np.asarray(w, dtype=float), np.asarray(wob, dtype=float))
        return evaluate(self.record(), what, w.ravel(), W.ravel() * 1e3).reshape(w.shape)

    def torque(self, w, wob):
        """Torque [N·m] at bit speed ``w`` [rad/s] and weight-on-bit ``wob`` [kN]."""
        return self._eval(0, w, wob)

    def slope(self, w, wob):
        """∂T/∂w [N·m·s/rad]."""
        return self._eval(1, w, wob)

    def dtorque_dwob(self, w, wob):
        """∂T/∂W [N·m/kN]."""
        return self._eval(2, w, wob) * 1e3

    def max_abs_slope(self, wob) -> float:
        """``|slope|`` at :attr:`steepest_speed` (its largest: the step-size bound)."""
        return np.abs(self.slope(self.steepest_speed, wob))

    def max_abs_torque(self, wob) -> float:
        """An upper bound of ``|torque|`` over all bit speeds (inf when the law has none)."""
        return math.inf

    def to_dict(self) -> dict:
        d = super().to_dict()
        d["law"] = self.name
        return d


def laws() -> dict:
    """The bit-rock laws by name (every module of this package)."""
    from .. import registry
    return registry(__name__, BitLaw)
