"""A linear viscous bit, ``T = -cb (W/W_cal) w`` (no stick-slip; closed-form tests)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, NamedTuple

from ..base import positive
from . import BitLaw


@dataclass(frozen=True)
class ViscousLaw(BitLaw):
    """``T = -cb (W/W_cal) w``."""

    cb: float = 500.0               # N·m·s/rad
    wob_calibration: float = 245.0  # kN

    name: ClassVar[str] = "viscous"
    params: ClassVar[tuple] = (positive("cb", "N·m·s/rad", 500.0, "viscous coefficient"),
                               positive("wob_calibration", "kN", 245.0))

    def values(self, cases, **context):
        return {"cb": self.cb, "inv_wcal": 1.0 / (self.wob_calibration * 1e3)}

    class Record(NamedTuple):
        cb: float
        inv_wcal: float

        def torque(self, w, wob):
            return -self.cb * (wob * self.inv_wcal) * w

        def slope(self, w, wob):
            return -self.cb * (wob * self.inv_wcal)
