"""The study's velocity-weakening law (docs/model.md §3), linear in the weight-on-bit:
``T = -b0 (W/W_cal) (tanh(b1 w) + b2 w / (1 + b3 w²))``."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

from numba.extending import register_jitable

from ..base import positive
from . import BitLaw


@register_jitable
def tanh(x):
    """``tanh x`` as ``sign(x) (1 - 2 / (exp(2|x|) + 1))``, for the engine's hot path.

    The RK4 stages form a serial chain through the bit torque, so the latency of tanh sets
    the speed of a step: libm's tanh takes ~50 ns at the bit speeds of a run (|b1 w| ~
    0.05-10, its expm1 branch), exp ~17 ns, and this form made a step ~1.5x faster. Its
    absolute error is below 3e-16 for every x (tests); only the relative error of tiny |x|
    grows (tanh x ~ x there, so the torque keeps that absolute accuracy). Large |x| gives
    exactly +-1, nan stays nan."""
    return math.copysign(1.0 - 2.0 / (math.exp(2.0 * abs(x)) + 1.0), x)


@dataclass(frozen=True)
class TanhRationalLaw(BitLaw):
    """``T = -b0 (W/W_cal) (tanh(b1 w) + b2 w / (1 + b3 w²))`` (the study's, fitted at
    ``wob_calibration``)."""

    b0: float = 5671.0        # N·m
    b1: float = 0.4775        # s
    b2: float = 8.7854        # s
    b3: float = 4.5595        # s²
    wob_calibration: float = 245.0  # kN

    name: ClassVar[str] = "tanh_rational"
    params: ClassVar[tuple] = (
        positive("b0", "N·m", 5671.0, "torque scale at the calibration weight-on-bit"),
        positive("b1", "s", 0.4775, "tanh rate"),
        positive("b2", "s", 8.7854, "velocity-weakening strength"),
        positive("b3", "s²", 4.5595, "velocity-weakening width"),
        positive("wob_calibration", "kN", 245.0, "weight-on-bit the law was fitted at"),
    )

    def values(self, cases, **context):
        return {"b0": self.b0, "b1": self.b1, "b2": self.b2, "b3": self.b3,
                "inv_wcal": 1.0 / (self.wob_calibration * 1e3)}

    def max_abs_torque(self, wob):
        """tanh <= 1 and the rational term peaks at 1/sqrt(b3)."""
        return self.b0 * (wob / self.wob_calibration) * (1.0 + self.b2 / (2.0 * math.sqrt(self.b3)))

    class Record(NamedTuple):
        b0: float
        b1: float
        b2: float
        b3: float
        inv_wcal: float   # 1 / W_cal [1/N]

        # products with reciprocals keep the divisions off the chain of stages (~13 cycles)
        def torque(self, w, wob):
            return -self.b0 * (wob * self.inv_wcal) * (tanh(self.b1 * w)
                                                       + self.b2 * w / (1.0 + self.b3 * w * w))

        def slope(self, w, wob):
            x = abs(self.b1 * w)
            e = math.exp(-2.0 * x)
            u = self.b3 * w * w
            sech2 = 4.0 * e / ((1.0 + e) * (1.0 + e))
            # (1 - u) / (1 + u)² in two divisions: (1 + u)² overflows from |w| ~ 1e154
            r = (1.0 - u) / (1.0 + u) if u < math.inf else -1.0
            return -self.b0 * (wob * self.inv_wcal) * (self.b1 * sech2 + self.b2 * r / (1.0 + u))
