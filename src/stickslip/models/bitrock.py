"""Bit-rock interaction laws: the torque the rock applies to the bit.

A law is a small immutable object with a NumPy implementation (``torque``, ``slope``) used
for set-up and linear analysis, and an integer ``law_id`` plus a coefficient vector that the
compiled engine dispatches on in :func:`compiled_torque`. Adding a law means adding a class
here and one branch to :func:`compiled_torque`; the engine and its callers do not change.

Sign convention: the torque opposes rotation, so it is negative for positive bit speed.
Units: speed in rad/s, weight-on-bit in kN at the interface (N inside the engine), torque in N·m.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import ClassVar

import numpy as np
from numba import njit

from .. import validation as v

N_COEF = 6  # length of the coefficient vector handed to the engine


@njit(cache=True, inline="always")
def tanh(x):
    """``tanh x`` as ``sign(x) (1 - 2 / (exp(2|x|) + 1))``, for the engine's hot path.

    The engine's RK4 stages form a serial chain through the bit torque, so the latency of
    tanh sets the speed of a step: libm's tanh takes ~50 ns at the bit speeds of a run
    (|b1 w| ~ 0.05-10, its expm1 branch), exp ~17 ns, and this form made a step ~1.5x
    faster. Its absolute error is below 3e-16 for every x (tests), far below the
    integration error; only the relative error of tiny |x| grows (tanh x ~ x there, so the
    torque still carries that absolute accuracy). Large |x| gives exactly +-1, nan stays nan.
    """
    return math.copysign(1.0 - 2.0 / (math.exp(2.0 * abs(x)) + 1.0), x)


@njit(cache=True, inline="always")
def compiled_torque(law_id, coef, w, wob_n):
    """Bit torque [N·m] at bit speed ``w`` [rad/s] and weight-on-bit ``wob_n`` [N].

    Divisions by constants are written as products with reciprocals: those are computed
    off the serial chain of RK4 stages, a division on it costs ~13 cycles."""
    if law_id == 0:  # tanh + rational velocity weakening, linear in weight-on-bit
        return -coef[0] * (wob_n * (1.0 / coef[4])) * (tanh(coef[1] * w)
                                                       + coef[2] * w / (1.0 + coef[3] * w * w))
    if law_id == 1:  # no bit-rock torque
        return 0.0
    if law_id == 2:  # linear viscous bit, linear in weight-on-bit
        return -coef[0] * (wob_n * (1.0 / coef[1])) * w
    return np.nan


@njit(cache=True, inline="always")
def compiled_slope(law_id, coef, w, wob_n):
    """d(torque)/d(bit speed) [N·m·s/rad] of :func:`compiled_torque` (the linearly implicit
    integrator's Jacobian, stickslip.core.integrators); the same formulas as each law's
    ``slope``. The laws are linear in the weight-on-bit, so d(torque)/dW is
    ``compiled_torque(law_id, coef, w, 1.0)``."""
    if law_id == 0:
        x = abs(coef[1] * w)
        e = math.exp(-2.0 * x)
        u = coef[3] * w * w
        sech2 = 4.0 * e / ((1.0 + e) * (1.0 + e))
        return -coef[0] * (wob_n * (1.0 / coef[4])) * (
            coef[1] * sech2 + coef[2] * (1.0 - u) / ((1.0 + u) * (1.0 + u)))
    if law_id == 1:
        return 0.0
    if law_id == 2:
        return -coef[0] * (wob_n * (1.0 / coef[1]))
    return np.nan


class BitRockLaw:
    """Interface of a bit-rock law (see module docstring)."""

    law_id: ClassVar[int]
    name: ClassVar[str]
    wob_calibration: float  # kN

    def coefficients(self) -> np.ndarray:
        """Coefficient vector (SI) for :func:`compiled_torque`."""
        raise NotImplementedError

    def torque(self, w, wob):
        """Torque [N·m] at bit speed ``w`` [rad/s] and weight-on-bit ``wob`` [kN]."""
        raise NotImplementedError

    def slope(self, w, wob):
        """d(torque)/d(bit speed) [N·m·s/rad]."""
        raise NotImplementedError

    def max_abs_slope(self, wob) -> float:
        """An upper bound of |slope| over all bit speeds, used to choose the step size."""
        raise NotImplementedError

    def max_abs_torque(self, wob) -> float:
        """An upper bound of |torque| over all bit speeds (may be inf)."""
        raise NotImplementedError

    def dtorque_dwob(self, w, wob):
        """d(torque)/d(weight-on-bit) [N·m/kN]; the laws here are linear in the weight-on-bit."""
        return self.torque(w, 1.0)

    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in fields(self)}  # type: ignore[arg-type]
        d["law"] = self.name
        return d


@dataclass(frozen=True)
class TanhRationalLaw(BitRockLaw):
    """The study's law (docs/model.md §3): ``T = -b0 (W/W_cal) (tanh(b1 w) + b2 w / (1 + b3 w²))``."""

    b0: float = 5671.0        # N·m
    b1: float = 0.4775        # s
    b2: float = 8.7854        # s
    b3: float = 4.5595        # s²
    wob_calibration: float = 245.0  # kN

    law_id: ClassVar[int] = 0
    name: ClassVar[str] = "tanh_rational"

    def __post_init__(self):
        for f, unit in (("b0", "N·m"), ("b1", "s"), ("b2", "s"), ("b3", "s²"),
                        ("wob_calibration", "kN")):
            object.__setattr__(self, f, v.positive(f"bit_rock.{f}", getattr(self, f), unit=unit))

    def coefficients(self):
        c = np.zeros(N_COEF)
        c[:5] = self.b0, self.b1, self.b2, self.b3, self.wob_calibration * 1e3
        return c

    def _u(self, w):
        """b3 w²; inf (not a warning) for |w| beyond ~1e154 rad/s, where the rational term's
        limits below are exact."""
        with np.errstate(over="ignore"):
            return self.b3 * w * w

    def torque(self, w, wob):
        w = np.asarray(w, dtype=float)
        return -self.b0 * (wob / self.wob_calibration) * (
            np.tanh(self.b1 * w) + self.b2 * w / (1.0 + self._u(w)))

    def slope(self, w, wob):
        w = np.asarray(w, dtype=float)
        # sech² x = 4 e^{-2|x|} / (1 + e^{-2|x|})²: no overflow of cosh at high speeds
        e = np.exp(-2.0 * np.abs(self.b1 * w))
        u = self._u(w)
        with np.errstate(invalid="ignore"):  # inf/inf where u = inf: replaced by its limit -1
            ratio = np.where(np.isinf(u), -1.0, (1.0 - u) / (1.0 + u))
        d = self.b1 * 4.0 * e / (1.0 + e) ** 2 + self.b2 * ratio / (1.0 + u)
        return -self.b0 * (wob / self.wob_calibration) * d

    def max_abs_slope(self, wob):
        # both terms of the derivative peak at w = 0
        return self.b0 * (wob / self.wob_calibration) * (self.b1 + self.b2)

    def max_abs_torque(self, wob):
        """Bound of |T| over all speeds: tanh <= 1, the rational term peaks at 1/sqrt(b3)."""
        return self.b0 * (wob / self.wob_calibration) * (1.0 + self.b2 / (2.0 * np.sqrt(self.b3)))


@dataclass(frozen=True)
class NoTorqueLaw(BitRockLaw):
    """No rock contact: the string is a linear damped oscillator (analytic test case)."""

    wob_calibration: float = 245.0

    law_id: ClassVar[int] = 1
    name: ClassVar[str] = "none"

    def __post_init__(self):
        object.__setattr__(self, "wob_calibration",
                           v.positive("bit_rock.wob_calibration", self.wob_calibration, unit="kN"))

    def coefficients(self):
        c = np.zeros(N_COEF)
        c[4] = self.wob_calibration * 1e3
        return c

    def torque(self, w, wob):
        return np.zeros_like(np.asarray(w, dtype=float))

    def slope(self, w, wob):
        return np.zeros_like(np.asarray(w, dtype=float))

    def max_abs_slope(self, wob):
        return 0.0

    def max_abs_torque(self, wob):
        return 0.0


@dataclass(frozen=True)
class ViscousLaw(BitRockLaw):
    """A linear viscous bit, ``T = -cb (W/W_cal) w`` (no stick-slip; closed-form tests)."""

    cb: float = 500.0               # N·m·s/rad
    wob_calibration: float = 245.0  # kN

    law_id: ClassVar[int] = 2
    name: ClassVar[str] = "viscous"

    def __post_init__(self):
        object.__setattr__(self, "cb", v.positive("bit_rock.cb", self.cb, unit="N·m·s/rad"))
        object.__setattr__(self, "wob_calibration",
                           v.positive("bit_rock.wob_calibration", self.wob_calibration, unit="kN"))

    def coefficients(self):
        c = np.zeros(N_COEF)
        c[0], c[1] = self.cb, self.wob_calibration * 1e3
        return c

    def torque(self, w, wob):
        return -self.cb * (wob / self.wob_calibration) * np.asarray(w, dtype=float)

    def slope(self, w, wob):
        return -self.cb * (wob / self.wob_calibration) * np.ones_like(np.asarray(w, dtype=float))

    def max_abs_slope(self, wob):
        return self.cb * wob / self.wob_calibration

    def max_abs_torque(self, wob):
        return np.inf


LAWS: dict[str, type[BitRockLaw]] = {cls.name: cls for cls in (TanhRationalLaw, NoTorqueLaw, ViscousLaw)}
