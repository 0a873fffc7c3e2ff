"""The field's top-drive controllers and their tuning rules (docs/model.md §14).

Three speed controllers of the drilling industry, each a small frozen rule object that holds
its gains (SI) and knows its top-drive impedance:

- :class:`StiffPI`: the stiff PI speed loop of a standard top-drive drive, with a motor
  torque limit;
- :class:`SoftTorque`: a PI tuned from the string's characteristic impedance ζ and a tuning
  frequency f_c (Kyllingstad & Nessjøen 2009), with the optional inertia compensation;
- :class:`ZTorque`: an inner stiff PI whose speed error is corrected by the band-passed
  surface pipe torque divided by ζ (Dwars 2015).

:func:`string_impedance` gives the ζ, f_c and top-drive inertia the rules are set from, for
the study's lumped string and for a string from geometry (both overridable).
:func:`reflection` is the top-drive reflection coefficient |R(f)|; its figure is
:func:`stickslip.plotting.field.plot_reflection` (computation never imports plotting).

Everything is SI: rad/s, N·m, N·m·s/rad (ζ and Kp), N·m/rad (Ki), kg·m², s, Hz for f_c.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import validation as v
from ..validation import ControllerError

# --- documented defaults (docs/model.md §14.2–14.4, sources there) --------------------------
#: Stiff PI, DrillPyze after Aarsnes, di Meglio & Shor (2018): Kp = 100 ζ, Ki = 5 I_TD.
STIFF_KP_FACTOR = 100.0
STIFF_KI_PER_INERTIA = 5.0   # 1/s²: Ki = 5 I_TD
#: NORCE's stiff PI (Simulator/TopdriveController.cs): Kp = 50 ζ (Ki the same). Not the default.
NORCE_STIFF_KP_FACTOR = 50.0
#: SoftTorque, DrillPyze: Kp = 4 ζ, so |R(f_c)| = (4 − 1)/(4 + 1) = 0.6.
SOFT_KP_FACTOR = 4.0
#: ZTorque, DrillPyze: high-pass 10 s, low-pass 1 ms, speed filter 1 ms, impedance factor 1.
Z_HIGH_PASS = 10.0
Z_LOW_PASS = 1e-3
Z_SPEED_FILTER = 1e-3
Z_IMPEDANCE_FACTOR = 1.0
#: NORCE's ZTorque: impedance factor 0.25, high-pass 20 s, low-pass 5 ms. Not the default.
NORCE_ZTORQUE = {"impedance_factor": 0.25, "high_pass": 20.0, "low_pass": 5e-3}
#: Motor torque limit [N·m]: the order of a land rig's top-drive continuous rating, and 2.4×
#: the study law's largest bit torque at 300 kN (21.2 kN·m), so it binds in transients only.
TORQUE_LIMIT = 50e3


def _tau(name: str, value) -> float:
    x = v.number(name, value, unit="s")
    if x <= 0:
        raise ControllerError(f"{name} must be a filter time constant > 0 s, got {x:g}")
    return x


def _torque_limit(value) -> float:
    if value is None or (isinstance(value, float) and value == math.inf):
        return math.inf
    x = v.number("torque_limit", value, unit="N·m")
    if x <= 0:
        raise ControllerError(f"torque_limit must be > 0 N·m (the motor's largest torque), "
                              f"got {x:g}")
    return x


def _gain(name: str, value, unit: str) -> float:
    x = v.number(name, value, unit=unit)
    if x < 0:
        raise ControllerError(f"{name} must be >= 0 {unit}, got {x:g}")
    return x


def check_tuning_frequency(f_c, dt=None) -> float:
    """``f_c`` [Hz] in (0, Nyquist of the step ``dt`` [s]) = (0, 1/(2 dt)); without ``dt``
    only f_c > 0 is required."""
    f = v.number("tuning_frequency", f_c, unit="Hz")
    if dt is None:
        if f <= 0:
            raise ControllerError(f"tuning_frequency must be > 0 Hz, got {f:g}")
        return f
    step = v.positive("dt", dt, unit="s")
    nyquist = 0.5 / step
    if not 0 < f < nyquist:
        raise ControllerError(f"tuning_frequency must be in (0, {nyquist:g}) Hz (the Nyquist "
                              f"frequency of the step {step:g} s), got {f:g}")
    return f


# --- ζ, f_c and I_TD of a string ------------------------------------------------------------
@dataclass(frozen=True)
class StringImpedance:
    """What the rules are set from: ``zeta`` [N·m·s/rad], ``f_c`` [Hz] (the first
    fixed-top torsional mode), ``inertia_top`` I_TD [kg·m²], and how each was taken."""

    zeta: float
    f_c: float
    inertia_top: float
    source: str = ""


def string_impedance(string, zeta=None, f_c=None) -> StringImpedance:
    """ζ, f_c and I_TD of a string (docs/model.md §14.1); ``zeta`` and ``f_c`` override.

    - Lumped (``DrillString``): ζ = √(k I), the exact impedance of a uniform pipe of
      stiffness k = GJ/L and inertia I_pipe = ρJL, with I_pipe = I (the study lumps the whole
      string's inertia below the top-drive on its bit node, Chain.from_lumped); f_c =
      √(k/I)/(2π), the chain's first fixed-top mode.
    - Geometry (``GeometryString``): ζ = J√(Gρ) of the top section (the pipe the top-drive
      sees), f_c the discretised chain's first fixed-top mode (stickslip.models.modes).
    """
    from ..models.modes import natural_frequencies
    from ..models.strings import Chain, GeometryString
    if isinstance(string, GeometryString):
        chain = string.chain()
        z = string.sections[0].impedance
        how = "zeta = J sqrt(G rho) of the top section"
        i_td = string.top_drive_inertia
    else:
        chain = Chain.from_lumped(string)
        z = math.sqrt(string.stiffness * string.inertia_bit)
        how = "zeta = sqrt(k I) (I_pipe = the lumped inertia I)"
        i_td = string.inertia_top
    if i_td <= 0:
        raise ControllerError("string.top_drive_inertia must be > 0 kg·m² for a top-drive "
                              "controller (its impedance has the inertia in it)")
    fc = float(natural_frequencies(chain, top="fixed", count=1)[0]) / (2 * math.pi)
    fc_how = "f_c = first fixed-top mode"
    if zeta is not None:
        z = v.positive("zeta", zeta, unit="N·m·s/rad")
        how = "zeta given"
    if f_c is not None:
        fc = check_tuning_frequency(f_c)
        fc_how = "f_c given"
    return StringImpedance(z, fc, i_td, f"{how}; {fc_how}")


# --- the rules --------------------------------------------------------------------------------
@dataclass(frozen=True)
class StiffPI:
    """T_m = sat(Kp e + Ki ∫e dt), e = w_ref − w_TD, saturated at ±torque_limit (no
    anti-windup: the sources' form). ``kp`` N·m·s/rad, ``ki`` N·m/rad."""

    kp: float
    ki: float
    inertia_top: float
    torque_limit: float = TORQUE_LIMIT
    kind = "pi"

    def __post_init__(self):
        object.__setattr__(self, "kp", _gain("kp", self.kp, "N·m·s/rad"))
        object.__setattr__(self, "ki", _gain("ki", self.ki, "N·m/rad"))
        object.__setattr__(self, "inertia_top", v.positive("inertia_top", self.inertia_top,
                                                           unit="kg·m²"))
        object.__setattr__(self, "torque_limit", _torque_limit(self.torque_limit))

    @classmethod
    def rule(cls, imp: StringImpedance, kp_factor=STIFF_KP_FACTOR,
             ki_per_inertia=STIFF_KI_PER_INERTIA, torque_limit=TORQUE_LIMIT) -> "StiffPI":
        """Kp = kp_factor ζ (default 100, DrillPyze; NORCE 50), Ki = ki_per_inertia I_TD."""
        f = _gain("kp_factor", kp_factor, "")
        g = _gain("ki_per_inertia", ki_per_inertia, "1/s²")
        return cls(f * imp.zeta, g * imp.inertia_top, imp.inertia_top, torque_limit)

    def impedance(self, f, zeta=None):
        """Z_TD(s) = Kp + Ki/s + I_TD s at s = j2πf: the torque the top-drive opposes to a
        speed perturbation (the motor unsaturated)."""
        s = 2j * math.pi * np.asarray(f, dtype=float)
        return self.kp + self.ki / s + self.inertia_top * s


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
             torque_limit=TORQUE_LIMIT, dt=None) -> "SoftTorque":
        """Kp = kp_factor ζ (DrillPyze 4), Ki = (2π f_c)² (1 − compensation) I_TD; ``dt``
        (the step, s) checks f_c against its Nyquist frequency."""
        fc = check_tuning_frequency(imp.f_c, dt)
        f = _gain("kp_factor", kp_factor, "")
        k = v.number("compensation", compensation)
        i_eff = (1.0 - k) * imp.inertia_top
        return cls(f * imp.zeta, (2 * math.pi * fc) ** 2 * i_eff, imp.inertia_top,
                   torque_limit, compensation=k, f_c=fc)

    def impedance(self, f, zeta=None):
        """Kp + Ki/s + (I_TD − I_comp) s: the feed-forward removes I_comp of the inertia."""
        s = 2j * math.pi * np.asarray(f, dtype=float)
        return self.kp + self.ki / s + (self.inertia_top - self.inertia_comp) * s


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
            object.__setattr__(self, name, _tau(name, getattr(self, name)))
        object.__setattr__(self, "impedance_factor",
                           _gain("impedance_factor", self.impedance_factor, ""))

    @classmethod
    def rule(cls, imp: StringImpedance, kp_factor=STIFF_KP_FACTOR,
             ki_per_inertia=STIFF_KI_PER_INERTIA, torque_limit=TORQUE_LIMIT,
             high_pass=Z_HIGH_PASS, low_pass=Z_LOW_PASS, speed_filter=Z_SPEED_FILTER,
             impedance_factor=Z_IMPEDANCE_FACTOR) -> "ZTorque":
        """The inner loop is the stiff PI's rule; the filters and factor DrillPyze's."""
        inner = StiffPI.rule(imp, kp_factor, ki_per_inertia, torque_limit)
        return cls(inner.kp, inner.ki, imp.inertia_top, torque_limit, zeta=imp.zeta,
                   high_pass=high_pass, low_pass=low_pass, speed_filter=speed_filter,
                   impedance_factor=impedance_factor)

    def impedance(self, f, zeta=None):
        """Z = (C F_w + I_TD s) / (1 + g C B / ζ), with C = Kp + Ki/s, F_w = 1/(1 + T_w s),
        B = T_hp s / ((1 + T_hp s)(1 + T_lp s)): from I_TD s w = C (−F_w w − g B T/ζ) − T,
        the pipe torque T = −Z w on the top-drive (motor unsaturated)."""
        s = 2j * math.pi * np.asarray(f, dtype=float)
        c = self.kp + self.ki / s
        fw = 1.0 / (1.0 + self.speed_filter * s)
        b = self.high_pass * s / ((1.0 + self.high_pass * s) * (1.0 + self.low_pass * s))
        return (c * fw + self.inertia_top * s) / (1.0 + self.impedance_factor * c * b / self.zeta)


def reflection(rule, zeta, f):
    """|R(f)| = |(Z_TD − ζ)/(Z_TD + ζ)|, s = j2πf: the share of a torsional wave coming up the
    pipe (impedance ζ) that the top-drive reflects back down. ``f`` [Hz] > 0."""
    z = v.positive("zeta", zeta, unit="N·m·s/rad")
    f = np.asarray(f, dtype=float)
    if f.size == 0 or not np.all(np.isfinite(f)) or np.any(f <= 0):
        raise ControllerError("f must be finite frequencies > 0 Hz")
    zt = rule.impedance(f)
    return np.abs((zt - z) / (zt + z))


RULES = {"pi": StiffPI, "softtorque": SoftTorque, "ztorque": ZTorque}


def reflection_table(string, names=tuple(RULES), f=None, zeta=None, f_c=None) -> dict:
    """|R(f)| of each rule in ``names``, set by its tuning rule on ``string`` (ζ, f_c
    overridable), at ``f`` [Hz] (default 400 points, 1e-3 ... 10 Hz, log-spaced):
    ``{"zeta", "f_c", "frequencies_hz", "reflection": {name: [...]}}``."""
    imp = string_impedance(string, zeta, f_c)
    f = np.logspace(-3, 1, 400) if f is None else np.asarray(f, dtype=float)
    rules = {n: make_rule(n, imp) for n in names}
    return {"zeta": imp.zeta, "f_c": imp.f_c, "frequencies_hz": f,
            "reflection": {n: reflection(r, imp.zeta, f) for n, r in rules.items()},
            "rules": rules}


def make_rule(name: str, imp: StringImpedance, **options):
    """The rule ``name`` (pi, softtorque, ztorque) set from ``imp`` by its tuning rule."""
    import inspect
    cls = RULES[v.choice("controller", name, RULES)]
    allowed = [p for p in inspect.signature(cls.rule).parameters if p != "imp"]
    for key in options:
        if key not in allowed:
            raise ControllerError(f"{name}: unknown option {key!r}; allowed: "
                                  f"{', '.join(allowed)}")
    return cls.rule(imp, **options)
