"""SoftTorque (Kyllingstad & Nessjøen 2009; docs/model.md §14.3): a PI set from the string's
impedance and a tuning frequency, with the optional inertia compensation fed forward:
``T = sat((I_0 P - I_comp T_load) / (I_0 - I_comp))``, ``P = Kp e + Ki q``, ``q' = e`` (the
top-drive's acceleration solved exactly: ``T_load`` is all the string puts on node 0, the
pipe torque and node 0's damping; ``I_0`` the node-0 inertia the engine integrates)."""
from __future__ import annotations

from typing import ClassVar, NamedTuple

import numpy as np

from ..strings import drive
from . import FieldController


class SoftTorqueController(FieldController):
    """A SoftTorque rule (control.field) per case or for all."""

    name: ClassVar[str] = "softtorque"
    states: ClassVar[tuple] = ("q",)
    inputs: ClassVar[tuple] = ("w_ref", "top_speed", "top_load")

    def state_scales(self, wn):
        return np.array([wn])

    def values(self, cases, layout=None, **context):
        i0 = self.node0_inertia
        for r in self.rules:
            if not i0 > r.inertia_comp:
                raise ValueError("node0_inertia must exceed the compensated inertia I_comp")
        return {"kp": self.column(lambda r: r.kp), "ki": self.column(lambda r: r.ki),
                "tmax": self.column(lambda r: r.torque_limit), "i0": i0,
                "ic": self.column(lambda r: r.inertia_comp), "x0": layout["top"][0]}

    class Record(NamedTuple):
        kp: float
        ki: float
        tmax: float
        i0: float     # node 0's inertia [kg·m²]
        ic: float     # the compensated inertia I_comp
        x0: int

        def command(self, z, s):
            p = self.kp * (s.w_ref - s.top_speed) + self.ki * z[self.x0]
            return (self.i0 * p - self.ic * s.top_load) / (self.i0 - self.ic)

        def torque_limit(self):
            return self.tmax

        def close(self, string, z, dz, s):
            dz[self.x0] = s.w_ref - s.top_speed
            p = self.kp * (s.w_ref - s.top_speed) + self.ki * z[self.x0]
            t = (self.i0 * p - self.ic * s.top_load) / (self.i0 - self.ic)
            t = min(max(t, -self.tmax), self.tmax)
            drive(string, dz, t)
            return t
