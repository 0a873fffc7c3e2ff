"""A bit-speed observer from surface signals (docs/model.md §14.6): the bit's angle and
speed the controllers see are its estimates, from the top-drive speed, the surface pipe
torque and the motor torque, on the string's linear model with the bit torque an unknown
disturbance state (its design: :mod:`stickslip.control.observer`).

States: the 2n estimates ``x̂ = (twists (n - 1), node speeds (n), bit torque scaled)``,
``x̂' = F x̂ + B u + L (w_0, T_0)``; the bit speed estimate is ``x̂[2n - 2]``, the bit's
deviation angle ``phi_0 - sum of the estimated twists``.
"""
from __future__ import annotations

from typing import ClassVar, NamedTuple

import numpy as np

from ..base import Shared
from ..signals import with_feedback
from . import EstimatorPart


class Observer(EstimatorPart):
    """The observer ``obs`` (control.observer.Observer, in the engine's scaling) on a
    string of ``n`` nodes."""

    name: ClassVar[str] = "observer"
    inputs: ClassVar[tuple] = ("top_angle", "top_speed", "pipe_torque", "top_torque")
    feedback_estimated: ClassVar[bool] = True

    def __init__(self, obs, n):
        self.obs = obs
        self.n = n

    @classmethod
    def for_chain(cls, chain):
        from ...control.observer import engine_observer
        return cls(engine_observer(chain), chain.inertia.size)

    def n_states(self, string_nodes: int = 0) -> int:
        return 2 * self.n

    def state_guess(self, w_ref, bit_torque):
        """Estimate = truth at an untwisted steady rotation: no twists, every speed w_ref,
        the bit torque (in the engine's scaling)."""
        from ...control.observer import torque_scale
        n = self.n
        g = np.zeros((np.size(w_ref), 2 * n))
        g[:, n - 1:2 * n - 1] = np.reshape(w_ref, (-1, 1))
        g[:, 2 * n - 1] = np.asarray(bit_torque) / torque_scale(self.obs.model)
        return g

    def values(self, cases, layout=None, **context):
        o = self.obs
        return {"F": Shared(np.ascontiguousarray(o.F, dtype=float).ravel()),
                "B": Shared(np.ascontiguousarray(o.B, dtype=float)),
                "L": Shared(np.ascontiguousarray(o.L, dtype=float).ravel()),
                "x0": layout["estimator"][0]}

    class Record(NamedTuple):
        F: np.ndarray   # (m·m) row-major
        B: np.ndarray   # (m)
        L: np.ndarray   # (m·2) row-major
        x0: int         # the first estimate's index in the state

        def feedback(self, z, s):
            m = self.B.size
            n = m // 2
            xh = z[self.x0:self.x0 + m]
            angle = s.top_angle
            for e in range(n - 1):
                angle -= xh[e]
            return with_feedback(s, angle, xh[2 * n - 2])

        def observe(self, z, dz, s, t_top):
            m = self.B.size
            xh = z[self.x0:self.x0 + m]
            dx = dz[self.x0:self.x0 + m]
            for i in range(m):
                acc = self.B[i] * t_top + self.L[2 * i] * s.top_speed \
                    + self.L[2 * i + 1] * s.pipe_torque
                row = i * m
                for j in range(m):
                    acc += self.F[row + j] * xh[j]
                dx[i] = acc
