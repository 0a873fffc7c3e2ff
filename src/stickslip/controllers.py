"""Top-drive control laws (docs/model.md §7).

One general law covers every strategy:

    T_top = kP1 (w_ref t - th0) + kP2 (w_ref t - thb) + kD1 (w_ref - th0') + kD2 (w_ref - thb')
    W     = sat( W_ref + kW (w_src - w_ref) ),   sat to [(1-f) W_ref, (1+f) W_ref]

with ``w_src`` the top-drive or the bit speed. A :class:`Strategy` names the free gains of
S1–S4, maps them onto the general law, and says which tuning cost it uses (docs/model.md §8).
Units: kP in N·m/rad, kD in N·m·s/rad, kW in kN·s/rad, speeds in rad/s.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import validation as v

WOB_SOURCES = ("none", "top", "bit")
#: how the study's "weight-on-bit variations smaller than 20 %" is read (docs/model.md §7):
#: "saturate" clips the command to (1 +- f) W_ref; "constrain" does not clip it, and a run
#: whose weight-on-bit leaves that band is infeasible (the tuner's constraint)
WOB_LIMIT_MODES = ("saturate", "constrain")

#: Gain bounds of docs/model.md §7, by gain-name prefix: (low, high, unit). The tuner searches within
#: them unless given other ``bounds`` (:func:`check_bounds`); the study states kP's and kD's,
#: kW's upper bound is this project's reading (docs/model.md §7)
GAIN_BOUNDS = {"kP": (0.0, 1e5, "N·m/rad"), "kD": (0.0, 1e3, "N·m·s/rad"),
               "kW": (0.0, 1e3, "kN·s/rad")}
#: the physical ceiling of a gain, 100x the study's bound: what a user may raise a tuning
#: bound to (and what a ControlLaw accepts). Beyond it the stable step of the stiffest case
#: needs more steps than a run is allowed (simulation.MAX_STEPS) long before.
GAIN_LIMITS = {"kP": 1e7, "kD": 1e5, "kW": 1e5}


def gain_bounds(name: str) -> tuple[float, float, str]:
    return GAIN_BOUNDS[name[:2]]


def gain_limit(name: str) -> float:
    return GAIN_LIMITS[name[:2]]


def check_bounds(strategy: "Strategy", bounds) -> dict[str, tuple[float, float]]:
    """User tuning bounds ``{gain: (lo, hi)}`` for ``strategy``, validated: names that are
    gains of the strategy, finite numbers with ``0 <= lo <= hi <= `` the gain's physical
    ceiling (:data:`GAIN_LIMITS`). Returns every gain's bounds, the study's where not given."""
    out = {g: gain_bounds(g)[:2] for g in strategy.gains}
    if bounds is None:
        return out
    if not isinstance(bounds, dict):
        raise v.InputError(f"bounds must be a mapping {{gain: (lo, hi)}} of "
                           f"{', '.join(strategy.gains)}")
    for name, pair in bounds.items():
        if name not in strategy.gains:
            raise v.InputError(f"bounds: unknown gain {name!r} for {strategy.name}; "
                               f"allowed: {', '.join(strategy.gains)}")
        unit, top = gain_bounds(name)[2], gain_limit(name)
        try:
            lo, hi = pair
        except (TypeError, ValueError):
            raise v.InputError(f"bounds: {name} must be a pair (lo, hi) [{unit}]") from None
        lo = v.in_range(f"bounds: {name} low", lo, 0.0, top, unit=unit)
        hi = v.in_range(f"bounds: {name} high", hi, 0.0, top, unit=unit)
        if lo > hi:
            raise v.InputError(f"bounds: {name} low ({lo:g}) must be <= high ({hi:g}) {unit}")
        out[name] = (lo, hi)
    return out


def bounds_dict(strategy: "Strategy", bounds) -> dict | None:
    """The bounds as recorded in metadata: ``{gain: [lo, hi]}`` of every gain of the strategy,
    or None for the study's bounds (so defaults keep their old fingerprints)."""
    b = check_bounds(strategy, bounds)
    if b == check_bounds(strategy, None):
        return None
    return {g: [float(lo), float(hi)] for g, (lo, hi) in b.items()}


@dataclass(frozen=True)
class ControlLaw:
    """The general law above. All gains default to zero (no feedback)."""

    kP1: float = 0.0
    kP2: float = 0.0
    kD1: float = 0.0
    kD2: float = 0.0
    kW: float = 0.0
    wob_source: str = "none"
    wob_limit: float = 0.2   # f: the commanded weight-on-bit stays within ±f·W_ref
    wob_limit_mode: str = "saturate"  # how it stays there (WOB_LIMIT_MODES)

    def __post_init__(self):
        for name in ("kP1", "kP2", "kD1", "kD2", "kW"):
            unit = gain_bounds(name)[2]
            object.__setattr__(self, name, v.in_range(name, getattr(self, name), 0.0,
                                                      gain_limit(name), unit=unit))
        v.choice("wob_source", self.wob_source, WOB_SOURCES)
        v.choice("wob_limit_mode", self.wob_limit_mode, WOB_LIMIT_MODES)
        object.__setattr__(self, "wob_limit", v.fraction("wob_limit", self.wob_limit))
        if self.kW > 0 and self.wob_source == "none":
            raise v.InputError("kW > 0 needs wob_source 'top' or 'bit'")

    @property
    def proportional(self) -> float:
        """kP1 + kP2: zero means no equilibrium at w_ref exists (docs/model.md §6)."""
        return self.kP1 + self.kP2

    def to_dict(self) -> dict:
        return {"kP1": self.kP1, "kP2": self.kP2, "kD1": self.kD1, "kD2": self.kD2,
                "kW": self.kW, "wob_source": self.wob_source, "wob_limit": self.wob_limit,
                "wob_limit_mode": self.wob_limit_mode}


LAW_GAINS = ("kP1", "kP2", "kD1", "kD2", "kW")


@dataclass(frozen=True, eq=False)
class LawBatch:
    """Many gain sets of the general law sharing one ``wob_source`` and ``wob_limit``.

    The gains are 1-D arrays of one length (units as in :class:`ControlLaw`). Tuning builds
    hundreds of candidate laws per engine call; this keeps them as arrays so the engine rows
    are filled in one vectorised pass instead of one Python object per case.
    """

    kP1: np.ndarray
    kP2: np.ndarray
    kD1: np.ndarray
    kD2: np.ndarray
    kW: np.ndarray
    wob_source: str = "none"
    wob_limit: float = 0.2
    wob_limit_mode: str = "saturate"

    def __post_init__(self):
        arrays = []
        for g in LAW_GAINS:
            try:
                arrays.append(np.atleast_1d(np.asarray(getattr(self, g), dtype=float)))
            except (TypeError, ValueError, OverflowError):
                lo, hi, unit = 0.0, gain_limit(g), gain_bounds(g)[2]
                raise v.InputError(f"{g} must be numbers in [{lo:g}, {hi:g}] {unit}") from None
        try:
            arrays = np.broadcast_arrays(*arrays)
        except ValueError:
            raise v.InputError("LawBatch gains must have matching lengths") from None
        for name, a in zip(LAW_GAINS, arrays):
            lo, hi, unit = 0.0, gain_limit(name), gain_bounds(name)[2]
            if a.ndim != 1:
                raise v.InputError(f"{name} must be a 1-D array of gains [{unit}]")
            if not np.all((a >= lo) & (a <= hi)):  # also rejects NaN
                bad = a[~((a >= lo) & (a <= hi))][0]
                raise v.InputError(f"{name} must be in [{lo:g}, {hi:g}] {unit}, got {bad!r}")
            a = a.copy()
            a.flags.writeable = False
            object.__setattr__(self, name, a)
        v.choice("wob_source", self.wob_source, WOB_SOURCES)
        v.choice("wob_limit_mode", self.wob_limit_mode, WOB_LIMIT_MODES)
        object.__setattr__(self, "wob_limit", v.fraction("wob_limit", self.wob_limit))
        if self.wob_source == "none" and np.any(self.kW > 0):
            raise v.InputError("kW > 0 needs wob_source 'top' or 'bit'")

    @classmethod
    def from_laws(cls, laws) -> "LawBatch":
        laws = list(laws)
        if not laws or not all(isinstance(c, ControlLaw) for c in laws):
            raise v.InputError("from_laws needs a non-empty sequence of ControlLaw")
        keys = {(c.wob_source, c.wob_limit, c.wob_limit_mode) for c in laws}
        if len(keys) != 1:
            raise v.InputError("a LawBatch needs one wob_source, wob_limit and wob_limit_mode "
                               "for all its laws")
        src, lim, mode = keys.pop()
        cols = {g: np.array([getattr(c, g) for c in laws]) for g in LAW_GAINS}
        return cls(**cols, wob_source=src, wob_limit=lim, wob_limit_mode=mode)

    @property
    def proportional(self) -> np.ndarray:
        return self.kP1 + self.kP2

    def __len__(self):
        return self.kP1.size

    def __getitem__(self, i) -> ControlLaw:
        return ControlLaw(**{g: float(getattr(self, g)[i]) for g in LAW_GAINS},
                          wob_source=self.wob_source, wob_limit=self.wob_limit,
                          wob_limit_mode=self.wob_limit_mode)

    def __iter__(self):
        return (self[i] for i in range(len(self)))


@dataclass(frozen=True)
class Strategy:
    """A named special case of :class:`ControlLaw` with its free gains and tuning cost."""

    name: str
    gains: tuple[str, ...]
    wob_source: str
    cost: str                  # "top_rms" or "top_rms_bit_range" (docs/model.md §8)
    description: str = ""

    def bounds(self, bounds: dict | None = None) -> list[tuple[float, float]]:
        """(lo, hi) of every free gain, in order: the study's, or ``bounds`` where given
        (validated by :func:`check_bounds`)."""
        b = check_bounds(self, bounds)
        return [b[g] for g in self.gains]

    def check_gains(self, gains: dict, bounds: dict | None = None) -> dict[str, float]:
        """Validate a {name: value} mapping: every free gain given, none unknown, all in
        bounds (the study's, or ``bounds`` as in :meth:`bounds`)."""
        if not isinstance(gains, dict):
            raise v.InputError(f"gains must be a mapping of {', '.join(self.gains)}")
        unknown = set(gains) - set(self.gains)
        if unknown:
            raise v.InputError(f"unknown gain {sorted(unknown, key=str)[0]!r} for {self.name}; "
                               f"allowed: {', '.join(self.gains)}")
        missing = [g for g in self.gains if g not in gains]
        if missing:
            raise v.InputError(f"missing gain {missing[0]!r} for {self.name}; "
                               f"give all of: {', '.join(self.gains)}")
        out = {}
        b = check_bounds(self, bounds)
        for g in self.gains:
            lo, hi = b[g]
            out[g] = v.in_range(g, gains[g], lo, hi, unit=gain_bounds(g)[2])
        return out

    def law(self, gains: dict, wob_limit: float = 0.2, wob_limit_mode: str = "saturate",
            bounds: dict | None = None) -> ControlLaw:
        g = self.check_gains(gains, bounds)
        mode = dict(wob_source=self.wob_source, wob_limit=wob_limit,
                    wob_limit_mode=wob_limit_mode)
        if self.name == "s4":
            return ControlLaw(kP1=g["kP1"], kP2=g["kP2"], kD1=g["kD1"], kD2=g["kD2"],
                              kW=g["kW"], **mode)
        return ControlLaw(kP1=g["kP"], kD1=g["kD"], kW=g.get("kW", 0.0), **mode)

    def law_columns(self) -> tuple[str | None, ...]:
        """For each general-law gain (kP1, kP2, kD1, kD2, kW), the free gain feeding it."""
        if self.name == "s4":
            return LAW_GAINS
        return ("kP", None, "kD", None, "kW" if "kW" in self.gains else None)

    def law_batch(self, gains: np.ndarray, wob_limit: float = 0.2,
                  wob_limit_mode: str = "saturate") -> LawBatch:
        """A :class:`LawBatch` from an (m, len(gains)) array, columns in ``self.gains`` order."""
        g = np.asarray(gains, dtype=float)
        if g.ndim != 2 or g.shape[1] != len(self.gains):
            raise v.InputError(f"gains for {self.name} must be an (m, {len(self.gains)}) array "
                               f"of {', '.join(self.gains)}")
        zero = np.zeros(g.shape[0])
        cols = {law_g: (g[:, self.gains.index(free)] if free else zero)
                for law_g, free in zip(LAW_GAINS, self.law_columns())}
        return LawBatch(**cols, wob_source=self.wob_source, wob_limit=wob_limit,
                        wob_limit_mode=wob_limit_mode)


STRATEGIES: dict[str, Strategy] = {s.name: s for s in (
    Strategy("s1", ("kP", "kD"), "none", "top_rms", "PD on the top-drive speed"),
    Strategy("s2", ("kP", "kD", "kW"), "top", "top_rms",
             "S1 + weight-on-bit from the top-drive speed"),
    Strategy("s3", ("kP", "kD", "kW"), "bit", "top_rms_bit_range",
             "S1 + weight-on-bit from the bit speed"),
    Strategy("s4", ("kP1", "kP2", "kD1", "kD2", "kW"), "bit", "top_rms_bit_range",
             "PD on top-drive and bit + weight-on-bit from the bit speed"),
)}


def get_strategy(name: str) -> Strategy:
    return STRATEGIES[v.choice("strategy", name, STRATEGIES)]
