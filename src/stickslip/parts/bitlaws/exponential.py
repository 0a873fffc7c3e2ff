"""Coulomb friction with an exponential (Stribeck) decay from static to kinetic
(docs/model.md §3.2): ``T = -W R (mu_c + (mu_s - mu_c) exp(-|w| / w_s)) tanh(w / w_e)``.

The set-valued sign of dry friction at ``w = 0`` is smoothed: ``sign w`` becomes
``tanh(w / w_e)``, so the torque passes through zero with the slope ``-W R mu_s / w_e``
and a stuck bit creeps at the speed that makes the law balance the twist. ``w_e`` well
below the reference speed keeps that creep small (a stick is then ``|w| < stick_threshold
w_ref``, as for every law); a smaller ``w_e`` is closer to dry friction and stiffer.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numpy as np

from ..base import positive
from . import BitLaw
from .tanh_rational import tanh


@dataclass(frozen=True)
class ExponentialLaw(BitLaw):
    """Exponential-decay friction on a bit of ``radius`` R [m]: static ``mu_s``, kinetic
    ``mu_c``, decay speed ``stribeck_speed`` w_s [rad/s], sign smoothed over
    ``smoothing_speed`` w_e [rad/s]; linear in the weight-on-bit W."""

    radius: float = 0.155575          # m: a 12 1/4" bit
    mu_s: float = 0.8
    mu_c: float = 0.5
    stribeck_speed: float = 1.0 / 0.9  # rad/s
    smoothing_speed: float = 0.1       # rad/s

    name: ClassVar[str] = "exponential"
    params: ClassVar[tuple] = (
        positive("radius", "m", 0.155575, "bit radius the friction acts at"),
        positive("mu_s", "", 0.8, "static friction coefficient (at w = 0)"),
        positive("mu_c", "", 0.5, "kinetic friction coefficient (|w| >> stribeck_speed)"),
        positive("stribeck_speed", "rad/s", 1.0 / 0.9, "speed of the decay from mu_s to mu_c"),
        positive("smoothing_speed", "rad/s", 0.1, "speed over which sign(w) is smoothed"),
    )

    def values(self, cases, **context):
        return {"radius": self.radius, "mu_s": self.mu_s, "mu_c": self.mu_c,
                "inv_ws": 1.0 / self.stribeck_speed, "inv_we": 1.0 / self.smoothing_speed}

    def max_abs_torque(self, wob):
        """|tanh| <= 1 and the friction coefficient lies between mu_c and mu_s."""
        return wob * 1e3 * self.radius * max(self.mu_s, self.mu_c)

    def max_abs_slope(self, wob):
        """The largest |slope|: at w = 0 when the friction weakens with speed (mu_s >=
        mu_c); where a strengthening friction's rise and the smoothed sign meet it is just
        past 0, found by a bounded search of |slope| (linear in W: searched once at 1 kN)."""
        from scipy.optimize import minimize_scalar
        at0 = np.abs(self.slope(0.0, 1.0))
        span = 10.0 * max(self.smoothing_speed, self.stribeck_speed)
        w = np.linspace(0.0, span, 2001)
        k = int(np.argmax(np.abs(self.slope(w, 1.0))))
        best = at0
        if k > 0:
            r = minimize_scalar(lambda x: -abs(float(self.slope(x, 1.0))),
                                bounds=(w[k - 1], w[min(k + 1, w.size - 1)]), method="bounded",
                                options={"xatol": 1e-12 * span})
            best = max(at0, -r.fun)
        return best * np.asarray(wob, dtype=float)

    class Record(NamedTuple):
        radius: float
        mu_s: float
        mu_c: float
        inv_ws: float   # 1 / w_s [s/rad]
        inv_we: float   # 1 / w_e [s/rad]

        def torque(self, w, wob):
            mu = self.mu_c + (self.mu_s - self.mu_c) * math.exp(-abs(w) * self.inv_ws)
            return -wob * self.radius * mu * tanh(w * self.inv_we)

        def slope(self, w, wob):
            e = math.exp(-abs(w) * self.inv_ws)
            mu = self.mu_c + (self.mu_s - self.mu_c) * e
            dmu = -(self.mu_s - self.mu_c) * self.inv_ws * math.copysign(e, w)
            t = tanh(w * self.inv_we)
            return -wob * self.radius * (dmu * t + mu * (1.0 - t * t) * self.inv_we)
