"""The stiff PI speed loop of a rig's top-drive (docs/model.md §14.2): the motor torque
``T = sat(Kp e + Ki q)``, ``e = w_ref - w_TD``, ``q' = e``, saturated at the torque limit
(no anti-windup: the sources' form). State: ``q`` [rad]. Its rule (DrillPyze after Aarsnes,
di Meglio & Shor 2018): ``Kp = 100 zeta``, ``Ki = 5 I_TD``; or free gains Kp, Ki."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numpy as np

from ... import validation as v
from ...control.field import StringImpedance, check_gain, check_torque_limit
from ..base import Gain
from ..strings import drive
from . import KI_PER_INERTIA, KP_FACTOR, TORQUE_LIMIT, ZETA, FieldController

#: Kp = 100 zeta, Ki = 5 I_TD (DrillPyze); NORCE's Simulator/TopdriveController.cs uses
#: Kp = 50 zeta (the same Ki), not the default
STIFF_KP_FACTOR = 100.0
NORCE_STIFF_KP_FACTOR = 50.0
STIFF_KI_PER_INERTIA = 5.0   # 1/s²
#: Motor torque limit [N·m]: the order of a land rig's top-drive continuous rating, and 2.4×
#: the study law's largest bit torque at 300 kN (21.2 kN·m), so it binds in transients only.
DEFAULT_TORQUE_LIMIT = 50e3


@dataclass(frozen=True)
class StiffPI:
    """T_m = sat(Kp e + Ki ∫e dt), e = w_ref − w_TD, saturated at ±torque_limit (no
    anti-windup: the sources' form). ``kp`` N·m·s/rad, ``ki`` N·m/rad."""

    kp: float
    ki: float
    inertia_top: float
    torque_limit: float = DEFAULT_TORQUE_LIMIT
    kind = "pi"

    def __post_init__(self):
        object.__setattr__(self, "kp", check_gain("kp", self.kp, "N·m·s/rad"))
        object.__setattr__(self, "ki", check_gain("ki", self.ki, "N·m/rad"))
        object.__setattr__(self, "inertia_top", v.positive("inertia_top", self.inertia_top,
                                                           unit="kg·m²"))
        object.__setattr__(self, "torque_limit", check_torque_limit(self.torque_limit))

    @classmethod
    def rule(cls, imp: StringImpedance, kp_factor=STIFF_KP_FACTOR,
             ki_per_inertia=STIFF_KI_PER_INERTIA, torque_limit=DEFAULT_TORQUE_LIMIT):
        """Kp = kp_factor ζ (default 100, DrillPyze; NORCE 50), Ki = ki_per_inertia I_TD."""
        f = check_gain("kp_factor", kp_factor, "")
        g = check_gain("ki_per_inertia", ki_per_inertia, "1/s²")
        return cls(f * imp.zeta, g * imp.inertia_top, imp.inertia_top, torque_limit)

    @classmethod
    def free(cls, imp: StringImpedance, kp, ki, torque_limit=DEFAULT_TORQUE_LIMIT, **_rule):
        """The loop with free gains (the rule's other numbers do not apply)."""
        return cls(kp, ki, imp.inertia_top, torque_limit)

    def impedance(self, f):
        """Z_TD(s) = Kp + Ki/s + I_TD s at s = j2πf: the torque the top-drive opposes to a
        speed perturbation (the motor unsaturated)."""
        s = 2j * math.pi * np.asarray(f, dtype=float)
        return self.kp + self.ki / s + self.inertia_top * s


#: the free gains' bounds: up to ~3x the rule's Kp = 100 zeta on the study's string
#: (32 555 N·m·s/rad; its pole -Kp/I_TD already needs RK4 steps of 0.44 ms) and Ki to 1e4;
#: initial guess: the rule's gains on the study's string (Kp = 100 sqrt(k I), Ki = 5 I_TD)
KP = Gain("Kp", "N·m·s/rad", (0.0, 1e5), 1e7, "PI proportional gain on the top-drive speed "
          "error", initial=32555.0)
KI = Gain("Ki", "N·m/rad", (0.0, 1e4), 1e8, "PI integral gain on the top-drive speed error",
          initial=47.9)


class PIController(FieldController):
    """A StiffPI rule per case or for all."""

    name: ClassVar[str] = "pi"
    description: ClassVar[str] = "stiff PI speed loop of the top-drive (motor torque limit)"
    Rule: ClassVar[type] = StiffPI
    options: ClassVar[tuple] = (KP_FACTOR, KI_PER_INERTIA, TORQUE_LIMIT, ZETA)
    gains: ClassVar[tuple] = (KP, KI)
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
