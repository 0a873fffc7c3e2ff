"""Uncertain model parameters: distributions, seeded sampling, and samples as Parameters.

A config's ``[uncertainty]`` table gives a distribution for any model parameter by its
dotted key (``"bit_rock.b0"``, ``"string.damping_ratio"``, ``"string.section[1].od"``, ...;
:func:`parameter_keys` lists them for a given string and law). Every value is SI, as in the
config (diameters in m, whatever a section's ``diameter_unit``).

    normal      mean, std > 0            optional low / high: truncated to them
    truncnormal mean, std > 0, low and/or high
    lognormal   median > 0, sigma > 0    (of the logarithm); optional low / high
    uniform     low < high

A parameter that must be positive may not be given a distribution that reaches zero or
below (a normal without ``low``), and the bounds must contain the nominal value (the
config's own). Samples are drawn on the unit cube by a seeded generator — plain Monte Carlo
(numpy's PCG64), a scrambled Sobol sequence or a Latin hypercube (scipy.stats.qmc) — and
mapped through each distribution's inverse CDF; all samples of a study are drawn at once
from the seed, so they do not depend on how the work is later split over workers or
machines.
"""
from __future__ import annotations

import math
import re
import warnings
from dataclasses import dataclass, fields, replace

import numpy as np
from scipy import stats
from scipy.stats import qmc

from .. import validation as v
from .parameters import DrillString, Parameters
from .strings import GeometryString
from ..validation import ConfigError

DISTRIBUTIONS = {"normal": {"mean", "std", "low", "high"},
                 "truncnormal": {"mean", "std", "low", "high"},
                 "lognormal": {"median", "sigma", "low", "high"},
                 "uniform": {"low", "high"}}
SAMPLERS = ("mc", "sobol", "lhs")

_LUMPED = {"inertia_bit": "kg·m²", "inertia_top": "kg·m²", "natural_frequency": "rad/s",
           "damping_ratio": "", "stiffness": "N·m/rad", "damping": "N·m·s/rad"}
_GEOMETRY = {"top_drive_inertia": "kg·m²", "bit_inertia": "kg·m²"}
_SECTION = {"length": "m", "od": "m", "id": "m", "shear_modulus": "Pa", "density": "kg/m³",
            "tool_joint_factor": ""}
_DAMPING = {"modal_ratio": ("modal_ratio", 0, ""), "viscous_per_metre":
            ("viscous_per_metre", 0, "N·m·s/rad per m"), "rayleigh_alpha": ("rayleigh", 0, "1/s"),
            "rayleigh_beta": ("rayleigh", 1, "s")}
#: keys whose value may be zero (every other parameter must be > 0)
_ZERO_OK = {"damping_ratio", "damping", "top_drive_inertia", "bit_inertia", "modal_ratio",
            "viscous_per_metre", "rayleigh_alpha", "rayleigh_beta", "b2"}
_SECTION_KEY = r"^string\.section\[(\d+)\]\.(\w+)$"  # (a pattern: re caches it)


class UncertaintyError(ConfigError):
    """A bad ``[uncertainty]`` table or sampling request."""


@dataclass(frozen=True)
class Distribution:
    """One parameter's distribution (see the module docstring); ``low``/``high`` truncate."""

    kind: str
    a: float          # mean (normal, truncnormal), median (lognormal), low (uniform)
    b: float          # std, sigma, high
    low: float = -math.inf
    high: float = math.inf

    def _base(self):
        if self.kind in ("normal", "truncnormal"):
            return stats.norm(loc=self.a, scale=self.b)
        if self.kind == "lognormal":
            return stats.lognorm(s=self.b, scale=self.a)
        return stats.uniform(loc=self.a, scale=self.b - self.a)

    def ppf(self, u):
        """Inverse CDF of the (truncated) distribution at ``u`` in [0, 1)."""
        base = self._base()
        if self.kind in ("normal", "truncnormal"):
            lo, hi = (self.low - self.a) / self.b, (self.high - self.a) / self.b
            return stats.truncnorm.ppf(u, lo, hi, loc=self.a, scale=self.b)
        flo, fhi = base.cdf(self.low), base.cdf(self.high)
        return np.clip(base.ppf(flo + np.asarray(u) * (fhi - flo)), self.low, self.high)

    def support(self) -> tuple[float, float]:
        if self.kind == "uniform":
            return self.a, self.b
        lo = max(self.low, 0.0) if self.kind == "lognormal" else self.low
        return lo, self.high

    def to_dict(self) -> dict:
        names = {"normal": ("mean", "std"), "truncnormal": ("mean", "std"),
                 "lognormal": ("median", "sigma"), "uniform": ("low", "high")}[self.kind]
        d = {"dist": self.kind, names[0]: self.a, names[1]: self.b}
        if self.kind != "uniform":
            d.update({k: x for k, x in (("low", self.low), ("high", self.high))
                      if math.isfinite(x)})
        return d


@dataclass(frozen=True)
class Uncertainty:
    """The uncertain parameters of a study: dotted key -> Distribution, in the table's order."""

    parameters: tuple  # ((key, Distribution), ...)

    @property
    def names(self) -> list[str]:
        return [k for k, _ in self.parameters]

    def __len__(self):
        return len(self.parameters)

    def sample(self, n: int, seed: int = 0, method: str = "mc") -> np.ndarray:
        """``n`` samples (n, d), column j the j-th parameter's values (SI)."""
        u = unit_samples(n, len(self), seed, method)
        return np.column_stack([dist.ppf(u[:, j]) for j, (_, dist) in enumerate(self.parameters)])

    def to_dict(self) -> dict:
        return {k: d.to_dict() for k, d in self.parameters}


def unit_samples(n, d: int, seed, method: str = "mc") -> np.ndarray:
    """``n`` points of the unit cube [0, 1)^d from ``seed`` by ``method`` (SAMPLERS)."""
    n = v.integer("samples", n, minimum=1)
    seed = v.integer("seed", seed, minimum=0)
    v.choice("sampling method", method, SAMPLERS)
    if method == "mc":
        return np.random.default_rng(seed).random((n, d))
    engine = (qmc.Sobol(d, scramble=True, seed=seed) if method == "sobol"
              else qmc.LatinHypercube(d, seed=seed))
    with warnings.catch_warnings():  # Sobol's balance warning for n not a power of two
        warnings.simplefilter("ignore", UserWarning)
        return engine.random(n)


def parameter_keys(params: Parameters) -> dict[str, str]:
    """Every key an ``[uncertainty]`` table may name for ``params``, with its unit."""
    s = params.string
    if isinstance(s, DrillString):
        keys = {f"string.{k}": u for k, u in _LUMPED.items()}
    else:
        keys = {f"string.{k}": u for k, u in _GEOMETRY.items()}
        for i in range(1, len(s.sections) + 1):
            keys.update({f"string.section[{i}].{k}": u for k, u in _SECTION.items()})
        for k, (kind, _, u) in _DAMPING.items():
            if kind == s.damping.kind:
                keys[f"string.damping.{k}"] = u
    keys.update({f"bit_rock.{f.name}": "" for f in fields(params.bit_rock)})
    return keys


def nominal(params: Parameters, key: str) -> float:
    """The value ``key`` has in ``params`` (SI)."""
    s = params.string
    m = re.match(_SECTION_KEY, key)
    if m:
        return float(getattr(s.sections[int(m.group(1)) - 1], m.group(2)))
    group, name = key.split(".", 1)
    if group == "bit_rock":
        return float(getattr(params.bit_rock, name))
    if name.startswith("damping."):
        kind, idx, _ = _DAMPING[name.split(".", 1)[1]]
        return float(s.damping.value[idx])
    return float(getattr(s, name))


def from_dict(table, params: Parameters, source: str = "config") -> Uncertainty:
    """The ``[uncertainty]`` table, checked against ``params`` (the nominal model)."""
    if not isinstance(table, dict) or not table:
        raise UncertaintyError(f"{source}: [uncertainty] must be a table of "
                               "\"key\" = { dist = ... } entries")
    allowed = parameter_keys(params)
    out = []
    for key, spec in table.items():
        if key not in allowed:
            raise UncertaintyError(
                f"{source}: [uncertainty] unknown parameter {key!r}; allowed: "
                f"{', '.join(allowed)}")
        out.append((key, _distribution(key, spec, params, allowed[key], source)))
    _check_exclusive([k for k, _ in out], params, source)
    return Uncertainty(tuple(out))


def from_toml(path, params: Parameters | None = None) -> Uncertainty | None:
    """The ``[uncertainty]`` table of a config file (None if it has none), checked against
    ``params`` (default: the file's own model)."""
    from .parameters import read_config

    data, p = read_config(path)
    source = f"config {p.name}"
    if params is None:
        params = Parameters.from_dict(data, source=source)
    if "uncertainty" not in data:
        return None
    return from_dict(data["uncertainty"], params, source)


def sample_parameters(unc: Uncertainty, params: Parameters, n: int, seed: int = 0,
                      method: str = "mc") -> list[Parameters]:
    """``n`` models drawn from ``unc`` around ``params``: sample ``s`` is ``params`` with the
    uncertain parameters set to row ``s`` of :meth:`Uncertainty.sample` (same seed, same
    models, however the work is later split)."""
    return apply_rows(params, unc.names, unc.sample(check_samples(n), seed, method), seed)


def apply_rows(params: Parameters, names, values, seed=None, start=0) -> list[Parameters]:
    """:func:`apply` to each row of ``values`` (samples ``start``, ``start + 1``, ... of the
    draw by ``seed``): a row that is no valid model (e.g. a drawn inner diameter above the
    outer one) is refused as a sample, with its drawn values."""
    out = []
    for s, row in enumerate(values, start=start):
        try:
            out.append(apply(params, names, row))
        except v.InputError as e:
            drawn = ", ".join(f"{k} = {x:.6g}" for k, x in zip(names, row))
            which = f"sample {s}" + ("" if seed is None else f" (seed {seed})")
            raise UncertaintyError(f"[uncertainty] {which} ({drawn}) is not a valid model: "
                                   f"{v.one_line(e)}; narrow the distributions") from None
    return out


def _check_exclusive(keys, params, source):
    """The lumped string's derived pairs: one of each may be uncertain, not both."""
    for a, b in (("natural_frequency", "stiffness"), ("damping_ratio", "damping")):
        if f"string.{a}" in keys and f"string.{b}" in keys:
            raise UncertaintyError(f"{source}: [uncertainty] give string.{a} or string.{b}, "
                                   "not both")


def _distribution(key, spec, params, unit, source) -> Distribution:
    where = f"{source}: [uncertainty] {key}"
    if not isinstance(spec, dict) or "dist" not in spec:
        raise UncertaintyError(f"{where} must be a table with dist = one of "
                               f"{', '.join(DISTRIBUTIONS)}")
    kind = spec["dist"]
    if kind not in DISTRIBUTIONS:
        raise UncertaintyError(f"{where}: dist must be one of {', '.join(DISTRIBUTIONS)}, "
                               f"got {kind!r}")
    extra = set(spec) - DISTRIBUTIONS[kind] - {"dist"}
    if extra:
        raise UncertaintyError(f"{where}: unknown key {sorted(extra)[0]!r} for {kind}; allowed: "
                               f"{', '.join(sorted(DISTRIBUTIONS[kind]))}")
    num = {k: _number(where, k, x) for k, x in spec.items() if k != "dist"}
    need = {"normal": ("mean", "std"), "truncnormal": ("mean", "std"),
            "lognormal": ("median", "sigma"), "uniform": ("low", "high")}[kind]
    for k in need:
        if k not in num:
            raise UncertaintyError(f"{where}: {kind} needs {k}")
    lo, hi = num.get("low", -math.inf), num.get("high", math.inf)
    if kind == "truncnormal" and not (math.isfinite(lo) or math.isfinite(hi)):
        raise UncertaintyError(f"{where}: truncnormal needs low and/or high")
    if lo >= hi:
        raise UncertaintyError(f"{where}: low ({lo:g}) must be < high ({hi:g})")
    a, b = num[need[0]], num[need[1]]
    if kind == "uniform":
        lo, hi = a, b
    elif b <= 0:
        raise UncertaintyError(f"{where}: {need[1]} must be > 0 (a spread), got {b:g}")
    elif kind == "lognormal" and a <= 0:
        raise UncertaintyError(f"{where}: median must be > 0, got {a:g}")
    dist = Distribution(kind, a, b, lo, hi)
    _check_physical(where, key, dist, nominal(params, key), unit)
    return dist


def _number(where, k, x) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise UncertaintyError(f"{where}: {k} must be a finite number, got {x!r}")
    return float(x)


def _check_physical(where, key, dist, nom, unit):
    lo, hi = dist.support()
    floor = 0.0
    zero_ok = key.rsplit(".", 1)[-1] in _ZERO_OK
    u = f" {unit}" if unit else ""
    if lo < floor or (lo == floor and not zero_ok and dist.kind != "lognormal"):
        bound = ">= 0" if zero_ok else "> 0"
        raise UncertaintyError(f"{where}: the parameter must be {bound}, but {dist.kind} "
                               f"reaches {lo:g}{u}; give low {bound}")
    if not lo <= nom <= hi:
        raise UncertaintyError(f"{where}: bounds [{lo:g}, {hi:g}]{u} exclude the nominal "
                               f"value {nom:g}{u}")


def apply(params: Parameters, names, values) -> Parameters:
    """``params`` with the parameters ``names`` set to ``values`` (SI). The lumped string's
    natural frequency and damping ratio are its modal form: setting one keeps the others
    (inertia, and the ratio or the frequency) at their values in ``params``."""
    law, string = {}, {}
    for key, x in zip(names, values):
        group, name = key.split(".", 1)
        (law if group == "bit_rock" else string)[name] = float(x)
    p = params
    if law:
        p = replace(p, bit_rock=replace(p.bit_rock, **law))
    if string:
        p = replace(p, string=(_lumped(p.string, string) if isinstance(p.string, DrillString)
                               else _geometry(p.string, string)))
    return p


def _lumped(s: DrillString, ch: dict) -> DrillString:
    i = ch.get("inertia_bit", s.inertia_bit)
    wn = ch.get("natural_frequency", s.natural_frequency)
    xi = ch.get("damping_ratio", s.damping_ratio)
    k = ch.get("stiffness", i * wn ** 2)
    c = ch.get("damping", 2.0 * xi * math.sqrt(k / i) * i)
    return DrillString(inertia_bit=i, inertia_top=ch.get("inertia_top", s.inertia_top),
                       stiffness=k, damping=c)


def _geometry(s: GeometryString, ch: dict) -> GeometryString:
    secs = list(s.sections)
    top = {}
    damping = list(s.damping.value)
    for name, x in ch.items():
        m = re.match(_SECTION_KEY, f"string.{name}")
        if m:
            i = int(m.group(1)) - 1
            secs[i] = replace(secs[i], **{m.group(2): x})
        elif name.startswith("damping."):
            damping[_DAMPING[name.split(".", 1)[1]][1]] = x
        else:
            top[name] = x
    return replace(s, sections=tuple(secs), damping=replace(s.damping, value=tuple(damping)),
                   **top)


def check_samples(samples) -> int:
    """``--samples N``: a positive integer."""
    return v.integer("samples", samples, minimum=1)


# --- reductions over the samples of a grid point ---------------------------------------------

def stick_slip_probability(sss, tol: float, confidence: float = 0.95, axis: int = 0):
    """P(SSS >= tol) over ``axis`` (the samples) with its Clopper-Pearson interval at
    ``confidence``: ``(p, low, high)``. NaN samples (failed runs) are left out of the count;
    a point with none left gives NaN."""
    sss = np.asarray(sss, float)
    ok = np.isfinite(sss)
    n = ok.sum(axis=axis)
    k = (ok & (sss >= tol)).sum(axis=axis)
    a = 1.0 - v.fraction("confidence", confidence, open_low=True, open_high=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = np.where(n > 0, k / np.maximum(n, 1), np.nan)
        low = np.where(k > 0, stats.beta.ppf(a / 2, k, n - k + 1), 0.0)
        high = np.where(k < n, stats.beta.ppf(1 - a / 2, k + 1, n - k), 1.0)
    empty = n == 0
    return p, np.where(empty, np.nan, low), np.where(empty, np.nan, high)


def sss_quantiles(sss, q=(0.05, 0.5, 0.95), axis: int = 0):
    """The mean and quantiles of SSS over ``axis`` (NaN samples left out)."""
    sss = np.asarray(sss, float)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN point gives NaN
        return np.nanmean(sss, axis=axis), np.nanquantile(sss, q, axis=axis)
