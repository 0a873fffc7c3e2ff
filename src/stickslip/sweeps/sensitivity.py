"""Variance-based (Sobol') sensitivity of SSS to the uncertain parameters
(docs/model.md §16).

The estimator is SALib's, not ours: Saltelli's cross-sampled design on the unit cube
(``SALib.sample.sobol.sample``, a scrambled Sobol' sequence of dimension 2d, seeded) is mapped
column by column through each parameter's inverse CDF (:meth:`~stickslip.models.uncertainty.Distribution.ppf`), the
``N (d + 2)`` models are run at every operating point in ONE batch
(:func:`stickslip.sweeps.ensembles.prepare_samples` / :func:`~stickslip.sweeps.ensembles.run_samples`), and
``SALib.analyze.sobol.analyze`` gives the first-order and total indices S1, ST with their
bootstrap confidence intervals (second order off). The same seed gives the same indices,
however the runs are split over threads, executors or machines.

A point is not analysed (its indices NaN, with the reason) when

  * a run failed (diverged or infeasible): Saltelli's estimator needs the whole matrix, and
    dropping rows would bias it silently;
  * every run settled (early exit: the oscillation decayed below ``settle_tol``) or SSS is
    the same in every run: there is no stick-slip variance to apportion.

A point whose indices are computed but whose confidence half-widths exceed ``MAX_HALF_WIDTH``
is marked ``imprecise`` (indices kept): typically a few rare stick-slip runs among settled
ones carry all of the variance, and the estimator cannot tell 0 from 1 there.
"""
from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass

import numpy as np

from .. import validation as v
from ..models.parameters import Parameters
from ..core.simulation import SimSettings
from ..models.uncertainty import Uncertainty, apply_rows

#: base sample count N (a power of two); the study runs N (d + 2) models per point.
#: docs/choices.md (sensitivity) gives the measured confidence intervals behind it.
DEFAULT_SAMPLES = 512
CONFIDENCE = 0.95       # of the bootstrap intervals S1_conf, ST_conf (half-widths)
RESAMPLES = 100         # bootstrap resamples (SALib's default)
POINT_STATUS = ("ok", "imprecise", "failed", "no_variance")
#: an index lies in [0, 1]; a 95 % interval +-0.5 wide spans that whole range
MAX_HALF_WIDTH = 0.5
_MAX_JSON_BYTES = 256 * 1024 * 1024


def model_runs(samples: int, d: int) -> int:
    """Runs per operating point of Saltelli's design without second order: N (d + 2)."""
    return samples * (d + 2)


def check_samples(samples, name: str = "samples") -> int:
    """The base sample count: an integer >= 2 and a power of two (the Sobol' sequence keeps
    its balance properties only for powers of two; scipy warns otherwise)."""
    n = v.integer(name, samples, minimum=2)
    if n & (n - 1):
        raise v.InputError(f"{name} must be a power of two (Saltelli's design on a Sobol' "
                           f"sequence), e.g. {1 << (n.bit_length() - 1)} or "
                           f"{1 << n.bit_length()}; got {n}")
    return n


INSTALL_HINT = ("sensitivity needs SALib, in the uncertainty extra: "
                "pip install 'stickslip[uncertainty]'")


def require_salib() -> None:
    """InputError (one line, exit 2 from the CLI) if SALib is not installed."""
    try:
        import SALib  # noqa: F401
    except ImportError:
        raise v.InputError(INSTALL_HINT) from None


def check_uncertainty(unc) -> Uncertainty:
    """At least two uncertain parameters: with one, S1 = ST = 1 by definition (all of the
    variance is its own), which costs 3 N runs to learn nothing; its effect on SSS is what
    a probabilistic map shows."""
    if not isinstance(unc, Uncertainty):
        raise v.InputError("uncertainty must be an Uncertainty (a config's [uncertainty] "
                           "table: stickslip.models.uncertainty.from_toml)")
    if len(unc) < 2:
        raise v.InputError(f"sensitivity needs at least 2 uncertain parameters, [uncertainty] "
                           f"has {len(unc)} ({', '.join(unc.names)}): with one, S1 = ST = 1 "
                           "by definition")
    return unc


def saltelli_unit(d: int, samples: int, seed: int) -> np.ndarray:
    """Saltelli's (N (d + 2), d) design on the unit cube (SALib), from ``seed``."""
    from SALib.sample import sobol

    problem = {"num_vars": d, "names": [f"x{j}" for j in range(d)], "bounds": [[0.0, 1.0]] * d}
    return sobol.sample(problem, samples, calc_second_order=False, scramble=True, seed=seed)


def design(unc: Uncertainty, samples: int, seed: int) -> np.ndarray:
    """Saltelli's design in the parameters' own values (SI): unit cube -> each ``ppf``."""
    u = saltelli_unit(len(unc), samples, seed)
    return np.column_stack([dist.ppf(u[:, j]) for j, (_, dist) in enumerate(unc.parameters)])


def analyze(names, y, seed: int) -> dict:
    """SALib's first-order and total indices of the outputs ``y`` (in design order):
    ``{"S1", "S1_conf", "ST", "ST_conf"}``. SALib seeds its bootstrap only from a nonzero
    seed (0 falls back to numpy's global generator), so it is given ``seed + 1``."""
    from SALib.analyze import sobol

    problem = {"num_vars": len(names), "names": list(names)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        si = sobol.analyze(problem, np.asarray(y, float), calc_second_order=False,
                           num_resamples=RESAMPLES, conf_level=CONFIDENCE, seed=seed + 1)
    return {k: np.asarray(si[k], float) for k in ("S1", "S1_conf", "ST", "ST_conf")}


@dataclass
class SensitivityResult:
    """Sobol' indices of SSS per grid point: arrays ``(n_wob, n_rpm, d)`` (``[i][j][p]`` at
    ``wob[i]``, ``rpm[j]``, parameter ``names[p]``); per point a ``status`` (POINT_STATUS),
    a ``reason`` (None when ok), the mean and standard deviation of SSS over the runs, the
    fraction of runs in stick-slip (SSS >= stable_tol) and the number of failed runs."""

    rpm: np.ndarray
    wob: np.ndarray
    names: list
    samples: int
    seed: int
    strategy: str
    S1: np.ndarray
    S1_conf: np.ndarray
    ST: np.ndarray
    ST_conf: np.ndarray
    status: np.ndarray
    reason: np.ndarray
    sss_mean: np.ndarray
    sss_std: np.ndarray
    stick_slip_fraction: np.ndarray
    failed_runs: np.ndarray
    uncertainty: dict
    settings: dict
    confidence: float = CONFIDENCE

    @property
    def runs_per_point(self) -> int:
        return model_runs(self.samples, len(self.names))

    def to_dict(self) -> dict:
        """JSON-ready (NaN -> None); every grid array ``[i][j]`` at ``wob[i]``,
        ``rpm[j]``."""
        return {"rpm": _list(self.rpm), "wob": _list(self.wob), "parameters": list(self.names),
                "samples": self.samples, "runs_per_point": self.runs_per_point,
                "seed": self.seed, "strategy": self.strategy, "confidence": self.confidence,
                "S1": _list(self.S1), "S1_conf": _list(self.S1_conf), "ST": _list(self.ST),
                "ST_conf": _list(self.ST_conf), "status": self.status.tolist(),
                "reason": self.reason.tolist(), "sss_mean": _list(self.sss_mean),
                "sss_std": _list(self.sss_std),
                "stick_slip_fraction": _list(self.stick_slip_fraction), "failed_runs": self.failed_runs.tolist(),
                "uncertainty": self.uncertainty, "settings": self.settings}

    @classmethod
    def from_dict(cls, d: dict) -> "SensitivityResult":
        try:
            arr = {k: _array(d[k]) for k in ("rpm", "wob", "S1", "S1_conf", "ST", "ST_conf",
                                             "sss_mean", "sss_std", "stick_slip_fraction")}
            return cls(names=list(d["parameters"]), samples=int(d["samples"]),
                       seed=int(d["seed"]), strategy=str(d["strategy"]),
                       status=np.array(d["status"], dtype=object),
                       reason=np.array(d["reason"], dtype=object),
                       failed_runs=np.array(d["failed_runs"], dtype=np.int64),
                       uncertainty=dict(d["uncertainty"]), settings=dict(d["settings"]),
                       confidence=float(d["confidence"]), **arr)
        except (KeyError, TypeError, ValueError) as e:
            raise v.InputError(f"not a sensitivity result (missing or bad {v.one_line(e)})") from None

    def save(self, path):
        """Write the result as JSON to ``path`` (atomically)."""
        from ..files import atomic_write_text
        atomic_write_text(path, json.dumps(self.to_dict(), allow_nan=False) + "\n",
                          "sensitivity output")

    @classmethod
    def load(cls, path) -> "SensitivityResult":
        from ..files import NotReadable, read_regular
        try:
            doc = json.loads(read_regular(path, _MAX_JSON_BYTES).decode("utf-8"))
        except NotReadable as e:
            raise v.InputError(f"sensitivity file {path} {e}") from None
        except FileNotFoundError:
            raise v.InputError(f"sensitivity file {path} does not exist") from None
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise v.InputError(f"sensitivity file {path} is not JSON ({v.one_line(e)})") from None
        if not isinstance(doc, dict):
            raise v.InputError(f"sensitivity file {path} is not a sensitivity result")
        return cls.from_dict(doc)

    def plot(self, path=None, title=None):
        """The first-order and total Sobol' indices of each parameter; the figure
        (matplotlib), also written to ``path`` (PNG, PDF or SVG by its extension) if
        given."""
        from ..plotting.sobol import plot_sobol
        return plot_sobol(self, path=path, title=title)


def _list(a):
    """An array as nested lists with NaN -> None (strict JSON)."""
    a = np.asarray(a, float)
    return np.where(np.isfinite(a), a, None).tolist() if a.ndim else (
        float(a) if np.isfinite(a) else None)


def _array(x) -> np.ndarray:
    return np.array(x, dtype=float)  # None -> nan


def _control(control):
    """(control law or None, its label) from None, a strategy name or a control law."""
    if control is None or control == "imposed":
        return None, "imposed"
    if isinstance(control, str):
        from ..control.controllers import FieldStrategy, get_strategy
        s = get_strategy(control)
        if not isinstance(s, FieldStrategy):
            raise v.InputError(f"strategy {control} needs gains: pass control="
                               f"get_strategy({control!r}).law(gains)")
        return s.law(), control
    return control, getattr(control, "name", None) or type(control).__name__


def _point(names, sss, status, seed, stable_tol=0.1) -> tuple:
    """(S1, S1_conf, ST, ST_conf, status, reason) of one point's runs (design order)."""
    nan = np.full(len(names), np.nan)
    failed = int(np.sum(~np.isfinite(sss)))
    if failed:
        return (nan, nan, nan, nan, "failed",
                f"{failed} of {sss.size} runs failed (diverged or infeasible); Saltelli's "
                "estimator needs every run, so the point is not analysed")
    if np.all(status == "settled"):
        return (nan, nan, nan, nan, "no_variance",
                f"every run settled (SSS <= {np.max(sss):.3g}): no stick-slip variance to "
                "apportion")
    if np.ptp(sss) <= np.finfo(float).eps * max(1.0, float(np.max(np.abs(sss)))):
        return (nan, nan, nan, nan, "no_variance",
                f"SSS is the same ({sss[0]:.6g}) in every run: no variance to apportion")
    si = analyze(names, sss, seed)
    out = si["S1"], si["S1_conf"], si["ST"], si["ST_conf"]
    widest = max(np.max(si["S1_conf"]), np.max(si["ST_conf"]))
    if not widest <= MAX_HALF_WIDTH:
        slipping = int(np.sum(sss >= stable_tol))
        return (*out, "imprecise",
                f"a confidence half-width is {widest:.3g} (> {MAX_HALF_WIDTH:g}: the index "
                f"could be anywhere in [0, 1]); {slipping} of {sss.size} runs stick-slip "
                f"(SSS >= {stable_tol:g}); use more samples")
    return (*out, "ok", None)


def run_sensitivity(control=None, rpm=60.0, wob=100.0, *, params: Parameters | None = None,
                    uncertainty: Uncertainty, samples: int = DEFAULT_SAMPLES, seed: int = 0,
                    settings: SimSettings | None = None, init: str = "rest", workers=None,
                    executor=None, progress=None, chunk_size=None) -> SensitivityResult:
    """Sobol' indices of SSS with respect to each parameter of ``uncertainty`` at every point
    of the grid ``wob`` [kN] x ``rpm`` [RPM] (each a number or a list).

    control      None or ``"imposed"`` (speed held), a strategy set by its rule (``"pi"``,
                 ``"softtorque"``, ...) or a control law (e.g. ``get_strategy("s1").law(g)``)
    samples      the base sample count N (a power of two >= 2): N (d + 2) model runs per
                 point for d uncertain parameters, all points in one batch
    params       the nominal model (default the study's); ``init`` its initial state
    seed         seeds Saltelli's design and SALib's bootstrap: same seed, same indices
    workers, executor, chunk_size  as :func:`stickslip.core.simulation.run_cases` (results never
                 depend on them); ``progress``: None (a bar on a terminal), True or False
    """
    from .ensembles import prepare_samples, run_samples
    from ..progress import ProgressBar, wants_bar

    require_salib()
    check_uncertainty(uncertainty)
    samples = check_samples(samples)
    seed = v.integer("seed", seed, minimum=0)
    if progress not in (None, True, False):
        raise v.InputError(f"progress must be true, false or None, got {progress!r}")
    if chunk_size is not None:
        chunk_size = v.integer("chunk_size", chunk_size, minimum=1)
    rpm = v.axis_values("rpm", rpm, unit="RPM", strictly_positive=True)
    wob = v.axis_values("wob", wob, unit="kN")
    params = Parameters() if params is None else params
    settings = SimSettings() if settings is None else settings
    law, label = _control(control)

    names = uncertainty.names
    from ..core import budget
    from .probabilistic import BYTES_PER_CASE
    runs = samples * (len(names) + 2)
    budget.check_memory("samples", f"Sobol' indices from {runs} runs at {rpm.size * wob.size} "
                        "points", runs * rpm.size * wob.size, BYTES_PER_CASE)
    models = apply_rows(params, names, design(uncertainty, samples, seed), seed)
    W, R = np.meshgrid(wob, rpm, indexing="ij")  # point k = i * n_rpm + j
    batch = prepare_samples(R.ravel(), W.ravel(), models, control=law, init=init,
                            settings=settings)
    if chunk_size is None:  # ~20 progress steps, chunks big enough to keep threads busy
        chunk_size = max(64, math.ceil(batch.size / 20))
    bar = ProgressBar(batch.size, f"sensitivity {label}", enabled=wants_bar(progress),
                      unit="runs")
    with bar:
        _, _, metrics = run_samples(batch, settings, chunk_size=chunk_size, workers=workers,
                                    executor=executor,
                                    on_chunk=lambda idx, _m: bar.update(idx.size))
    sss = batch.grid(metrics["sss"])           # (runs, points)
    status = batch.grid(metrics["status"])
    shape, d = W.shape, len(names)
    out = {k: np.full((batch.n_points, d), np.nan) for k in ("S1", "S1_conf", "ST", "ST_conf")}
    pstat = np.empty(batch.n_points, dtype=object)
    reason = np.empty(batch.n_points, dtype=object)
    for k in range(batch.n_points):
        s1, s1c, st, stc, pstat[k], reason[k] = _point(names, sss[:, k], status[:, k], seed,
                                                      settings.stable_tol)
        out["S1"][k], out["S1_conf"][k], out["ST"][k], out["ST_conf"][k] = s1, s1c, st, stc
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a point of failed runs only
        mean, std = np.nanmean(sss, axis=0), np.nanstd(sss, axis=0)
        slip = np.nanmean(np.where(np.isfinite(sss), sss >= settings.stable_tol, np.nan), axis=0)
    return SensitivityResult(
        rpm=rpm, wob=wob, names=names, samples=samples, seed=seed, strategy=label,
        **{k: a.reshape(*shape, d) for k, a in out.items()},
        status=pstat.reshape(shape), reason=reason.reshape(shape),
        sss_mean=mean.reshape(shape), sss_std=std.reshape(shape),
        stick_slip_fraction=slip.reshape(shape),
        failed_runs=np.sum(~np.isfinite(sss), axis=0).reshape(shape),
        uncertainty=uncertainty.to_dict(), settings=settings.to_dict())
