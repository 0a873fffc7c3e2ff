"""What the field's top-drive controllers are tuned from (docs/model.md §14).

Each field controller (:mod:`stickslip.parts.controllers`: ``pi``, the stiff PI of a
standard top-drive; ``softtorque``, Kyllingstad & Nessjøen 2009; ``ztorque``, Dwars 2015)
declares its tuning rule, a small frozen object that holds its gains (SI) and knows its
top-drive impedance. This module holds what the rules share: the checks of their numbers,
:func:`make_rule` (a rule by its controller's name) and :func:`rules`.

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


# --- checks of a rule's numbers ---------------------------------------------------------------
def check_time_constant(name: str, value) -> float:
    x = v.number(name, value, unit="s")
    if x <= 0:
        raise ControllerError(f"{name} must be a filter time constant > 0 s, got {x:g}")
    return x


def check_torque_limit(value) -> float:
    if value is None or (isinstance(value, float) and value == math.inf):
        return math.inf
    x = v.number("torque_limit", value, unit="N·m")
    if x <= 0:
        raise ControllerError(f"torque_limit must be > 0 N·m (the motor's largest torque), "
                              f"got {x:g}")
    return x


def check_gain(name: str, value, unit: str) -> float:
    x = v.number(name, value, unit=unit)
    if x < 0:
        raise ControllerError(f"{name} must be >= 0 {unit}, got {x:g}")
    return x


#: the highest tuning frequency taken [Hz]: far above any drill-string's or lab rig's
#: torsional modes, and low enough that the rules' gains ((2π f_c)² I_TD) stay finite
MAX_TUNING_FREQUENCY = 1e4


def check_tuning_frequency(f_c, dt=None) -> float:
    """``f_c`` [Hz] in (0, Nyquist of the step ``dt`` [s]) = (0, 1/(2 dt)); without ``dt``
    in (0, MAX_TUNING_FREQUENCY]."""
    f = v.number("tuning_frequency", f_c, unit="Hz")
    if dt is None:
        if not 0 < f <= MAX_TUNING_FREQUENCY:
            raise ControllerError(f"tuning_frequency f_c must be in (0, "
                                  f"{MAX_TUNING_FREQUENCY:g}] Hz, got {f:g}")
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


def reflection(rule, zeta, f):
    """|R(f)| = |(Z_TD − ζ)/(Z_TD + ζ)|, s = j2πf: the share of a torsional wave coming up the
    pipe (impedance ζ) that the top-drive reflects back down. ``f`` [Hz] > 0."""
    z = v.positive("zeta", zeta, unit="N·m·s/rad")
    f = np.asarray(f, dtype=float)
    if f.size == 0 or not np.all(np.isfinite(f)) or np.any(f <= 0):
        raise ControllerError("f must be finite frequencies > 0 Hz")
    zt = rule.impedance(f)
    return np.abs((zt - z) / (zt + z))


def rules() -> dict:
    """The tuning rule of every field controller, by its name (each controller's module in
    :mod:`stickslip.parts.controllers` declares its ``Rule``)."""
    from ..parts.controllers import field_controllers
    return {name: c.Rule for name, c in field_controllers().items()}


def reflection_table(string, names=None, f=None, zeta=None, f_c=None) -> dict:
    """|R(f)| of each rule in ``names``, set by its tuning rule on ``string`` (ζ, f_c
    overridable), at ``f`` [Hz] (default 400 points, 1e-3 ... 10 Hz, log-spaced):
    ``{"zeta", "f_c", "frequencies_hz", "reflection": {name: [...]}}``."""
    imp = string_impedance(string, zeta, f_c)
    names = tuple(rules()) if names is None else names
    f = np.logspace(-3, 1, 400) if f is None else np.asarray(f, dtype=float)
    made = {n: make_rule(n, imp) for n in names}
    return {"zeta": imp.zeta, "f_c": imp.f_c, "frequencies_hz": f,
            "reflection": {n: reflection(r, imp.zeta, f) for n, r in made.items()},
            "rules": made}


def make_rule(name: str, imp: StringImpedance, **options):
    """The rule ``name`` (pi, softtorque, ztorque) set from ``imp`` by its tuning rule."""
    import inspect
    table = rules()
    cls = table[v.choice("controller", name, table)]
    allowed = [p for p in inspect.signature(cls.rule).parameters if p != "imp"]
    for key in options:
        if key not in allowed:
            raise ControllerError(f"{name}: unknown option {key!r}; allowed: "
                                  f"{', '.join(allowed)}")
    return cls.rule(imp, **options)
