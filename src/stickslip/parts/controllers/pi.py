"""The stiff PI speed loop of a rig's top-drive (docs/model.md §14.2): the motor torque
``T = sat(Kp e + Ki q)``, ``e = w_ref - w_TD``, ``q' = e``, saturated at the torque limit
(no anti-windup: the sources' form). State: ``q`` [rad]."""
from __future__ import annotations

from typing import ClassVar, NamedTuple

import numpy as np

from ..strings import drive
from . import FieldController


class PIController(FieldController):
    """A StiffPI rule (control.field) per case or for all."""

    name: ClassVar[str] = "pi"
    states: ClassVar[tuple] = ("q",)
    inputs: ClassVar[tuple] = ("w_ref", "top_speed")

    def state_scales(self, wn):
        return np.array([wn])

    def values(self, cases, layout=None, **context):
        return {"kp": self.column(lambda r: r.kp), "ki": self.column(lambda r: r.ki),
                "tmax": self.column(lambda r: r.torque_limit), "x0": layout["top"][0]}

    class Record(NamedTuple):
        kp: float     # N·m·s/rad
        ki: float     # N·m/rad
        tmax: float   # N·m
        x0: int

        def command(self, z, s):
            return self.kp * (s.w_ref - s.top_speed) + self.ki * z[self.x0]

        def torque_limit(self):
            return self.tmax

        def close(self, string, z, dz, s):
            dz[self.x0] = s.w_ref - s.top_speed
            t = min(max(self.kp * (s.w_ref - s.top_speed) + self.ki * z[self.x0], -self.tmax),
                    self.tmax)
            drive(string, dz, t)
            return t
