"""The weight-on-bit actuator and its limit (docs/model.md §7).

The command is the reference plus a feedback of a speed error:
``W = W_ref + kW (w_src - w_ref)``, ``w_src`` the top-drive speed (``source`` "top") or the
bit speed the controllers see (``"bit"``: measured, or the estimator's), none for ``"none"``.
How the limit ``f`` is read (``mode``): ``"saturate"`` clips the command to
``[(1 - f) W_ref, (1 + f) W_ref]`` (an actuator limit); ``"constrain"`` only floors it at 0
(the bit cannot pull), and a run whose command leaves the band is infeasible (the engine
stops it there; a constraint of the tuning).
"""
from __future__ import annotations

import math
from typing import ClassVar, NamedTuple

import numpy as np
from numba import njit

from .base import HOT, Part, interface

SOURCES = ("none", "top", "bit")
MODES = ("saturate", "constrain")


@interface
def command(self, s):
    """The weight-on-bit [N] at signals ``s``."""


@interface
def gain(self, s):
    """∂W/∂w_src [N·s/rad] at ``s``."""


@interface
def switching(self):
    """The feedback source whose switches of the clip a stepper must resolve (0: none)."""


@interface
def switches(self, s0, s1):
    """Whether the command crosses a clip bound between signals ``s0`` and ``s1``."""


@interface
def excursion(self, s):
    """``|W - W_ref| / W_ref`` at ``s`` (see the record's method)."""


@interface
def settled_excursion(self, dev, w_ref):
    """The excursion's bound for the rest of a run that settled with deviation ``dev``."""


@interface
def infeasible_above(self):
    """The excursion past which a run is infeasible (the constraint reading; else inf)."""


@njit(**HOT)
def feedback(rec, s):
    """kW (w_src - w_ref): the command's feedback term [N] (0 without a source)."""
    if rec.source == 1:
        return rec.kw * (s.top_speed - s.w_ref)
    if rec.source == 2:
        return rec.kw * (s.fb_speed - s.w_ref)
    return 0.0


class WobActuator(Part):
    """The actuator for a batch: gains ``kw`` [kN·s/rad] (scalar or one per case), the
    feedback ``source``, the limit ``limit`` f and its ``mode``."""

    role: ClassVar[str] = "wob"
    name: ClassVar[str] = "wob"
    inputs: ClassVar[tuple] = ("w_ref", "wob_ref", "top_speed", "fb_speed")
    outputs: ClassVar[tuple] = ("wob",)

    def __init__(self, kw=0.0, source="none", limit=0.2, mode="saturate"):
        self.kw = kw
        self.source = source
        self.limit = float(limit)
        self.mode = mode

    def values(self, cases, wob_ref=None, **context):
        w = np.asarray(wob_ref, dtype=float) * 1e3  # kN -> N
        f = self.limit
        constrain = self.mode == "constrain"
        return {"wob_ref": w, "kw": np.asarray(self.kw, dtype=float) * 1e3,
                "source": SOURCES.index(self.source), "constrain": int(constrain),
                "lo": 0.0 if constrain else (1.0 - f) * w,
                "hi": math.inf if constrain else (1.0 + f) * w,
                "band": f * w, "limit": f}

    class Record(NamedTuple):
        wob_ref: float   # W_ref [N]
        kw: float        # N·s/rad
        source: int      # SOURCES index
        constrain: int   # 1: the limit read as a constraint (MODES)
        lo: float        # the clip's bounds [N]
        hi: float
        band: float      # f W_ref [N]
        limit: float     # f

        def command(self, s):
            return min(max(self.wob_ref + feedback(self, s), self.lo), self.hi)

        def gain(self, s):
            """∂W/∂w_src [N·s/rad]: kW where the command is not clipped, else 0."""
            if self.source == 0 or self.kw == 0.0:
                return 0.0
            u = self.wob_ref + feedback(self, s)
            if self.constrain:
                return self.kw if u > 0.0 else 0.0
            return self.kw if self.lo < u < self.hi else 0.0

        def switching(self):
            """The source whose crossings of the clip the steppers resolve (0: none)."""
            if self.kw > 0 and self.limit > 0 and self.wob_ref > 0:
                return self.source
            return 0

        def switches(self, s0, s1):
            """Whether the unclipped command crosses a bound between signals ``s0`` and
            ``s1`` (read as a constraint, the only kink is at W = 0)."""
            u0 = feedback(self, s0)
            u1 = feedback(self, s1)
            if self.constrain:
                return (u0 + self.wob_ref) * (u1 + self.wob_ref) < 0.0
            b = self.band
            return (u0 - b) * (u1 - b) < 0.0 or (u0 + b) * (u1 + b) < 0.0

        def excursion(self, s):
            """``|W - W_ref| / W_ref`` at signals ``s``: of the clipped command when
            saturating (so at most f), of the unclipped one under the constraint reading.
            0 without feedback; inf for W_ref = 0 with a non-zero command."""
            if self.source == 0 or self.kw == 0.0:
                return 0.0
            u = feedback(self, s)
            if not self.constrain:
                u = min(max(u, -self.band), self.band)
            if u == 0.0:
                return 0.0
            return abs(u) / self.wob_ref if self.wob_ref > 0 else np.inf

        def settled_excursion(self, dev, w_ref):
            if self.source == 0 or not self.kw > 0:
                return 0.0
            du = self.kw * dev * w_ref
            if not self.constrain:
                du = min(du, self.limit * self.wob_ref)
            if not du > 0.0:
                return 0.0
            return du / self.wob_ref if self.wob_ref > 0 else np.inf

        def infeasible_above(self):
            return self.limit if self.constrain else np.inf
