"""ZTorque (Dwars 2015; docs/model.md §14.4): an inner stiff PI whose speed error is
corrected by the band-passed surface pipe torque over the string's impedance:
``e = w_ref - w_f - g (y_lp - y_hp) / zeta``, ``q' = e``, ``w_f' = (w_TD - w_f) / T_w``,
``y_lp' = (T_0 - y_lp) / T_lp``, ``y_hp' = (y_lp - y_hp) / T_hp``, ``T = sat(Kp e + Ki q)``.
States: ``q`` [rad], ``w_f`` [rad/s] (absolute), ``y_lp``, ``y_hp`` [N·m]."""
from __future__ import annotations

from typing import ClassVar, NamedTuple

import numpy as np

from ..strings import drive
from . import FieldController


class ZTorqueController(FieldController):
    """A ZTorque rule (control.field) per case or for all."""

    name: ClassVar[str] = "ztorque"
    states: ClassVar[tuple] = ("q", "w_f", "y_lp", "y_hp")
    inputs: ClassVar[tuple] = ("w_ref", "top_speed", "pipe_torque")

    def state_scales(self, wn):
        z = self.rules[0].zeta
        return np.array([wn, 1.0, 1.0 / z, 1.0 / z])

    def state_guess(self, w_ref, bit_torque):
        g = np.zeros((np.size(w_ref), 4))
        g[:, 1] = w_ref
        return g

    def values(self, cases, layout=None, **context):
        return {"kp": self.column(lambda r: r.kp), "ki": self.column(lambda r: r.ki),
                "tmax": self.column(lambda r: r.torque_limit),
                "g_zeta": self.column(lambda r: r.impedance_factor / r.zeta),
                "inv_hp": self.column(lambda r: 1.0 / r.high_pass),
                "inv_lp": self.column(lambda r: 1.0 / r.low_pass),
                "inv_w": self.column(lambda r: 1.0 / r.speed_filter), "x0": layout["top"][0]}

    class Record(NamedTuple):
        kp: float
        ki: float
        tmax: float
        g_zeta: float   # g / zeta [rad/s per N·m]
        inv_hp: float   # 1 / T_hp [1/s]
        inv_lp: float
        inv_w: float
        x0: int

        def command(self, z, s):
            x = self.x0
            e = s.w_ref - z[x + 1] - self.g_zeta * (z[x + 2] - z[x + 3])
            return self.kp * e + self.ki * z[x]

        def torque_limit(self):
            return self.tmax

        def close(self, string, z, dz, s):
            x = self.x0
            e = s.w_ref - z[x + 1] - self.g_zeta * (z[x + 2] - z[x + 3])
            dz[x] = e
            dz[x + 1] = (s.top_speed - z[x + 1]) * self.inv_w
            dz[x + 2] = (s.pipe_torque - z[x + 2]) * self.inv_lp
            dz[x + 3] = (z[x + 2] - z[x + 3]) * self.inv_hp
            t = min(max(self.kp * e + self.ki * z[x], -self.tmax), self.tmax)
            drive(string, dz, t)
            return t
