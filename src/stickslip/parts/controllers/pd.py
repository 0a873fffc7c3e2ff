"""The study's general law of S1-S4 (docs/model.md §7): proportional and derivative action
on the top-drive and on the bit as the controller sees it (measured, or the estimator's),

    T_top = kP1 (w_ref t - th0) + kP2 (w_ref t - thb) + kD1 (w_ref - th0') + kD2 (w_ref - thb'),

no states. The weight-on-bit feedback of S2-S4 is the actuator's (:mod:`..wob`)."""
from __future__ import annotations

from typing import ClassVar, NamedTuple

import numpy as np

from ..strings import drive
from . import TopPart


class PDLaw(TopPart):
    """The general law for a batch: gains [N·m/rad, N·m·s/rad], scalars or one per case."""

    name: ClassVar[str] = "pd"
    inputs: ClassVar[tuple] = ("w_ref", "top_angle", "top_speed", "fb_angle", "fb_speed")

    def __init__(self, kP1=0.0, kP2=0.0, kD1=0.0, kD2=0.0):
        self.gains = {"kp1": kP1, "kp2": kP2, "kd1": kD1, "kd2": kD2}

    @classmethod
    def from_law(cls, law):
        """From a ControlLaw or a LawBatch."""
        return cls(law.kP1, law.kP2, law.kD1, law.kD2)

    def steady_requirement(self):
        return ("init=steady needs a proportional gain (kP, or kP1 + kP2 > 0): without one "
                "there is no steady rotation at w_ref")

    def values(self, cases, **context):
        return {k: np.asarray(x, dtype=float) for k, x in self.gains.items()}

    class Record(NamedTuple):
        kp1: float
        kp2: float
        kd1: float
        kd2: float

        def close(self, string, z, dz, s):
            t = (-self.kp1 * s.top_angle - self.kp2 * s.fb_angle
                 + self.kd1 * (s.w_ref - s.top_speed) + self.kd2 * (s.w_ref - s.fb_speed))
            drive(string, dz, t)
            return t

        def linear_gains(self):
            return self.kp1, self.kp2, self.kd1, self.kd2
