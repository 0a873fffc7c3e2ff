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
        # F x = A x - L (C x): the string model's A is sparse (a chain's couplings, ~5
        # entries a row) and C is 2 x m, so a rate costs O(m), not the O(m²) of the dense F
        from ...control.observer import engine_scaling
        o = self.obs
        s = engine_scaling(o.model)   # the scaling of o's F, B, L (observer.scaled)
        a = s[:, None] * o.model.A / s[None, :]
        rows, cols = np.nonzero(a)
        ptr = np.searchsorted(rows, np.arange(a.shape[0] + 1))
        return {"ap": Shared(ptr.astype(np.int64)), "ai": Shared(cols.astype(np.int64)),
                "ax": Shared(np.ascontiguousarray(a[rows, cols])),
                "C": Shared(np.ascontiguousarray(o.model.C / s[None, :], dtype=float).ravel()),
                "B": Shared(np.ascontiguousarray(o.B, dtype=float)),
                "L": Shared(np.ascontiguousarray(o.L, dtype=float).ravel()),
                "x0": layout["estimator"][0]}

    class Record(NamedTuple):
        ap: np.ndarray  # the scaled A by rows: row i's entries ap[i]:ap[i + 1]
        ai: np.ndarray  # their columns
        ax: np.ndarray  # their values
        C: np.ndarray   # (2·m) row-major, scaled: the measurements (w_0, T_0) of x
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
            y0 = s.top_speed
            y1 = s.pipe_torque
            for j in range(m):   # the innovation y - C x
                y0 -= self.C[j] * xh[j]
                y1 -= self.C[m + j] * xh[j]
            for i in range(m):
                acc = self.B[i] * t_top + self.L[2 * i] * y0 + self.L[2 * i + 1] * y1
                for k in range(self.ap[i], self.ap[i + 1]):
                    acc += self.ax[k] * xh[self.ai[k]]
                dx[i] = acc
