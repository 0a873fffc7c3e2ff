"""No rock contact: the string is a linear damped oscillator (analytic test cases)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, NamedTuple

from ..base import positive
from . import BitLaw


@dataclass(frozen=True)
class NoTorqueLaw(BitLaw):
    """``T = 0``."""

    wob_calibration: float = 245.0  # kN (unused; kept so a config may name it)

    name: ClassVar[str] = "none"
    params: ClassVar[tuple] = (positive("wob_calibration", "kN", 245.0),)

    def values(self, cases, **context):
        return {"zero": 0.0}

    def max_abs_torque(self, wob):
        return 0.0

    class Record(NamedTuple):
        zero: float

        def torque(self, w, wob):
            return 0.0

        def slope(self, w, wob):
            return 0.0
