"""ZTorque (Dwars 2015; docs/model.md §14.4): an inner stiff PI whose speed error is
corrected by the band-passed surface pipe torque over the string's impedance:
``e = w_ref - w_f - g (y_lp - y_hp) / zeta``, ``q' = e``, ``w_f' = (w_TD - w_f) / T_w``,
``y_lp' = (T_0 - y_lp) / T_lp``, ``y_hp' = (y_lp - y_hp) / T_hp``, ``T = sat(Kp e + Ki q)``.
States: ``q`` [rad], ``w_f`` [rad/s] (absolute), ``y_lp``, ``y_hp`` [N·m]. Its rule
(DrillPyze): the inner loop the stiff PI's, high-pass 10 s, low-pass 1 ms, speed filter
1 ms, impedance factor 1 (NORCE's: 0.25, 20 s, 5 ms; not the default)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numpy as np

from ... import validation as v
from ...control.field import StringImpedance, check_gain, check_time_constant
from ..base import Gain
from ..strings import drive
from . import _INF, KI_PER_INERTIA, KP_FACTOR, TORQUE_LIMIT, ZETA, FieldController
from .pi import DEFAULT_TORQUE_LIMIT, STIFF_KI_PER_INERTIA, STIFF_KP_FACTOR, StiffPI

Z_HIGH_PASS = 10.0
Z_LOW_PASS = 1e-3
Z_SPEED_FILTER = 1e-3
Z_IMPEDANCE_FACTOR = 1.0
NORCE_ZTORQUE = {"impedance_factor": 0.25, "high_pass": 20.0, "low_pass": 5e-3}


@dataclass(frozen=True)
class ZTorque(StiffPI):
    """Inner stiff PI on e = w_ref − w_f − g (y_lp − y_hp)/ζ: ``w_f`` the top-drive speed
    through a first-order low-pass (``speed_filter``), ``y_lp`` the surface pipe torque
    through a low-pass (``low_pass``), ``y_hp`` that through a slower one (``high_pass``), so
    y_lp − y_hp is the pipe torque band-passed (high-pass ∘ low-pass); g the
    ``impedance_factor``."""

    zeta: float = math.nan
    high_pass: float = Z_HIGH_PASS
    low_pass: float = Z_LOW_PASS
    speed_filter: float = Z_SPEED_FILTER
    impedance_factor: float = Z_IMPEDANCE_FACTOR
    kind = "ztorque"

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "zeta", v.positive("zeta", self.zeta, unit="N·m·s/rad"))
        for name in ("high_pass", "low_pass", "speed_filter"):
            object.__setattr__(self, name, check_time_constant(name, getattr(self, name)))
        object.__setattr__(self, "impedance_factor",
                           check_gain("impedance_factor", self.impedance_factor, ""))

    @classmethod
    def rule(cls, imp: StringImpedance, kp_factor=STIFF_KP_FACTOR,
             ki_per_inertia=STIFF_KI_PER_INERTIA, torque_limit=DEFAULT_TORQUE_LIMIT,
             high_pass=Z_HIGH_PASS, low_pass=Z_LOW_PASS, speed_filter=Z_SPEED_FILTER,
             impedance_factor=Z_IMPEDANCE_FACTOR) -> "ZTorque":
        """The inner loop is the stiff PI's rule; the filters and factor DrillPyze's."""
        inner = StiffPI.rule(imp, kp_factor, ki_per_inertia, torque_limit)
        return cls(inner.kp, inner.ki, imp.inertia_top, torque_limit, zeta=imp.zeta,
                   high_pass=high_pass, low_pass=low_pass, speed_filter=speed_filter,
                   impedance_factor=impedance_factor)

    def impedance(self, f):
        """Z = (C F_w + I_TD s) / (1 + g C B / ζ), with C = Kp + Ki/s, F_w = 1/(1 + T_w s),
        B = T_hp s / ((1 + T_hp s)(1 + T_lp s)): from I_TD s w = C (−F_w w − g B T/ζ) − T,
        the pipe torque T = −Z w on the top-drive (motor unsaturated)."""
        s = 2j * math.pi * np.asarray(f, dtype=float)
        c = self.kp + self.ki / s
        fw = 1.0 / (1.0 + self.speed_filter * s)
        b = self.high_pass * s / ((1.0 + self.high_pass * s) * (1.0 + self.low_pass * s))
        return (c * fw + self.inertia_top * s) / (1.0 + self.impedance_factor * c * b / self.zeta)


class ZTorqueController(FieldController):
    """A ZTorque rule per case or for all."""

    name: ClassVar[str] = "ztorque"
    description: ClassVar[str] = ("ZTorque: stiff PI corrected by the band-passed pipe torque "
                                  "/ zeta (Dwars 2015)")
    Rule: ClassVar[type] = ZTorque
    options: ClassVar[tuple] = (
        KP_FACTOR, KI_PER_INERTIA, TORQUE_LIMIT,
        Gain("high_pass", "s", (0.0, 1e3), _INF, "ZTorque high-pass time constant (> 0)"),
        Gain("low_pass", "s", (0.0, 1.0), _INF, "ZTorque low-pass time constant (> 0)"),
        Gain("speed_filter", "s", (0.0, 1.0), _INF, "ZTorque speed filter time constant (> 0)"),
        Gain("impedance_factor", "", (0.0, 10.0), _INF, "ZTorque: g of the correction g T/zeta"),
        ZETA)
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
