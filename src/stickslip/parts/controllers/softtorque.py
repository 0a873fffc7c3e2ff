"""SoftTorque (Kyllingstad & Nessjøen 2009; docs/model.md §14.3): a PI set from the string's
impedance and a tuning frequency, with the optional inertia compensation fed forward:
``T = sat((I_0 P - I_comp T_load) / (I_0 - I_comp))``, ``P = Kp e + Ki q``, ``q' = e`` (the
top-drive's acceleration solved exactly: ``T_load`` is all the string puts on node 0, the
pipe torque and node 0's damping; ``I_0`` the node-0 inertia the engine integrates).
Its rule (DrillPyze): ``Kp = 4 zeta``, so ``|R(f_c)| = (4 - 1)/(4 + 1) = 0.6``, and
``Ki = (2 pi f_c)² (I_TD - I_comp)``."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numpy as np

from ... import validation as v
from ...control.field import StringImpedance, check_gain, check_tuning_frequency
from ...validation import ControllerError
from ..base import Gain
from ..strings import drive
from . import _INF, KP_FACTOR, TORQUE_LIMIT, ZETA, FieldController
from .pi import DEFAULT_TORQUE_LIMIT, StiffPI

SOFT_KP_FACTOR = 4.0


@dataclass(frozen=True)
class SoftTorque(StiffPI):
    """A PI with Kp = factor ζ and Ki = (2π f_c)² (I_TD − I_comp), so the top-drive's
    reactance cancels at f_c; ``compensation`` k ∈ [0, 1) sets I_comp = k I_TD, fed forward as
    I_comp dw_TD/dt (the motor then gives (I_TD PI − I_comp T_pipe)/(I_TD − I_comp), the
    acceleration solved exactly, before the limit)."""

    compensation: float = 0.0
    f_c: float = math.nan
    kind = "softtorque"

    def __post_init__(self):
        super().__post_init__()
        k = v.number("compensation", self.compensation)
        if not 0 <= k < 1:
            raise ControllerError(f"compensation must be in [0, 1) (I_comp = k I_TD below the "
                                  f"top-drive inertia), got {k:g}")
        object.__setattr__(self, "compensation", k)

    @property
    def inertia_comp(self) -> float:
        return self.compensation * self.inertia_top

    @classmethod
    def rule(cls, imp: StringImpedance, kp_factor=SOFT_KP_FACTOR, compensation=0.0,
             torque_limit=DEFAULT_TORQUE_LIMIT, dt=None) -> "SoftTorque":
        """Kp = kp_factor ζ (DrillPyze 4), Ki = (2π f_c)² (1 − compensation) I_TD; ``dt``
        (the step, s) checks f_c against its Nyquist frequency."""
        fc = check_tuning_frequency(imp.f_c, dt)
        f = check_gain("kp_factor", kp_factor, "")
        k = v.number("compensation", compensation)
        i_eff = (1.0 - k) * imp.inertia_top
        return cls(f * imp.zeta, (2 * math.pi * fc) ** 2 * i_eff, imp.inertia_top,
                   torque_limit, compensation=k, f_c=fc)

    def impedance(self, f):
        """Kp + Ki/s + (I_TD − I_comp) s: the feed-forward removes I_comp of the inertia."""
        s = 2j * math.pi * np.asarray(f, dtype=float)
        return self.kp + self.ki / s + (self.inertia_top - self.inertia_comp) * s


class SoftTorqueController(FieldController):
    """A SoftTorque rule per case or for all."""

    name: ClassVar[str] = "softtorque"
    description: ClassVar[str] = ("SoftTorque: PI set from zeta and f_c (Kyllingstad & "
                                  "Nessjøen 2009)")
    Rule: ClassVar[type] = SoftTorque
    options: ClassVar[tuple] = (
        KP_FACTOR,
        Gain("compensation", "", (0.0, 0.99), 0.999999, "SoftTorque: I_comp = this I_TD"),
        TORQUE_LIMIT, ZETA,
        Gain("f_c", "Hz", (0.0, 1e3), _INF, "SoftTorque's tuning frequency (default: the first "
             "fixed-top mode); in (0, Nyquist of the step)"))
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
