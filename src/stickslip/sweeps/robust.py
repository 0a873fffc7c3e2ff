"""Robust tuning (docs/model.md §8.1): gains that minimise the expected
or tail cost over sampled models.

Every candidate gain vector is run on the same ``N`` models, drawn once from the seed by
:func:`stickslip.models.uncertainty.sample_parameters` (common random numbers: the search compares
candidates on the same models, so it is as deterministic as the nominal one). The robust
cost of a candidate reduces its per-sample costs ``J_1 .. J_N`` (each the nominal cost of
:mod:`stickslip.sweeps.tuning` on that model):

* ``mean``:       ``(1/N) sum_s J_s``;
* ``cvar:alpha``: the discrete conditional value at risk of Rockafellar and Uryasev,
  ``min_t  t + 1 / ((1 - alpha) N) * sum_s max(J_s - t, 0)``, the mean of the worst
  ``(1 - alpha)`` fraction of the samples, the boundary sample weighted by the fraction of
  it that fraction holds (:func:`cvar`). ``alpha -> 0`` gives the mean; ``(1 - alpha) N <= 1``
  the worst sample.

A candidate with a failed sample (diverged, stalled, infeasible, no equilibrium) costs
:data:`stickslip.sweeps.tuning.PENALTY`, whatever its other samples: it is never an optimum.

The candidates' rows for all models come from :func:`stickslip.sweeps.ensembles.prepare_samples`,
so each round of the search is one engine call holding every (candidate, sample) case.

The cost cutoff. The search needs a candidate's cost only when it is below its start's
cost ``f``. Both reductions are non-decreasing in every ``J_s`` and, the ``J_s`` being
``>= 0``, at least ``J_max / max((1 - alpha) N, 1)`` (the worst sample's weight; the mean
is alpha = 0, weight 1/N). So a sample run may stop once its own running lower bound passes
``f * max((1 - alpha) N, 1)``: the candidate's robust cost then provably exceeds ``f``,
and the reduction of the samples' costs and bounds is a lower bound above ``f``. No
decision changes (tests/test_robust_tuning.py runs the search with and without it). For the
mean the factor is ``N``, so the cutoff rarely fires; for ``cvar:0.9`` with ``N <= 10`` it
is 1, as strong as the nominal one.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import validation as v
from ..core.simulation import Cutoff
from .ensembles import prepare_samples, run_samples
from .tuning import _RECORD, PENALTY, CostFunction


@dataclass(frozen=True)
class Objective:
    """``mean`` (alpha 0) or ``cvar`` at level ``alpha`` in (0, 1)."""

    kind: str
    alpha: float = 0.0

    def __str__(self) -> str:
        return "mean" if self.kind == "mean" else f"cvar:{self.alpha:g}"

    def reduce(self, J, axis: int = -1) -> np.ndarray:
        """The robust cost of per-sample costs ``J`` along ``axis``; PENALTY if any sample
        failed (its cost is PENALTY)."""
        J = np.asarray(J, float)
        r = np.mean(J, axis=axis) if self.kind == "mean" else cvar(J, self.alpha, axis=axis)
        return np.where(np.any(J >= PENALTY, axis=axis), PENALTY, r)

    def cutoff_factor(self, n: int) -> float:
        """``J_robust >= J_max / factor`` for ``n`` samples (see the module docstring)."""
        return max((1.0 - self.alpha) * n, 1.0)


def parse_objective(text) -> Objective:
    """``"mean"`` or ``"cvar:A"`` with 0 < A < 1 (an Objective passes through)."""
    if isinstance(text, Objective):
        return text
    msg = f"objective must be mean or cvar:A with 0 < A < 1 (e.g. cvar:0.9), got {text!r}"
    if not isinstance(text, str):
        raise v.InputError(msg)
    if text.strip() == "mean":
        return Objective("mean")
    kind, sep, a = text.strip().partition(":")
    try:
        alpha = float(a)
    except ValueError:
        raise v.InputError(msg) from None
    if kind != "cvar" or not sep or not 0.0 < alpha < 1.0:
        raise v.InputError(msg)
    return Objective("cvar", alpha)


def cvar(J, alpha: float, axis: int = -1) -> np.ndarray:
    """Discrete CVaR_alpha of the samples along ``axis`` (Rockafellar-Uryasev): with the
    costs sorted worst first, ``J_(1) >= ... >= J_(N)``, and ``m = (1 - alpha) N``,
    ``sum_i min(max(m - (i - 1), 0), 1) J_(i) / m``: the worst ``floor(m)`` samples in full,
    the next one by the fraction ``m - floor(m)``, divided by ``m`` (for ``m <= 1``: the
    worst sample). ``alpha`` in [0, 1); 0 gives the mean."""
    J = np.moveaxis(np.asarray(J, float), axis, -1)
    n = J.shape[-1]
    m = (1.0 - alpha) * n
    w = np.clip(m - np.arange(n), 0.0, 1.0) / m
    worst_first = -np.sort(-J, axis=-1)
    return worst_first @ w


class RobustCost(CostFunction):
    """The robust cost (module docstring) of a strategy at operating points, with the
    cache, unit cube and cutoff interface of :class:`stickslip.sweeps.tuning.CostFunction`.
    ``models``: the sampled models (Parameters); ``params``: the nominal one.
    A cache record holds the robust ``cost``, ``status`` (``ok``, ``exceeded``: a bound;
    ``failed``: some sample failed), and per sample ``sample_costs``, ``sample_sss``."""

    def __init__(self, strategy, rpm, wob, *, models, objective, **kw):
        super().__init__(strategy, rpm, wob, **kw)
        self.models = list(models)
        if not self.models:
            raise v.InputError("samples must hold at least one model")
        self.objective = parse_objective(objective)

    def _evaluate(self, points, laws, cutoff):
        n, m = len(self.models), len(points)
        batch = prepare_samples(self.rpm[points], self.wob[points], self.models,
                                controls=laws, init=self.init, settings=self.settings)
        per_sample = np.tile(cutoff * self.objective.cutoff_factor(n), n)  # inf stays inf
        batch.cases = batch.cases.with_cutoff(Cutoff(per_sample, self.bit_weight))
        out, st, s = run_samples(batch, self.settings, workers=self.workers,
                                 executor=self.executor)
        J = batch.grid(self.case_costs(per_sample, out, st, s)).T  # (m candidates, n samples)
        stopped = batch.grid(st == "exceeded").T
        failed = np.any(J >= PENALTY, axis=1)
        bound = stopped.any(axis=1) & ~failed
        j = self.objective.reduce(J, axis=1)
        # a bound: above the cutoff whatever the rounding of the reduction
        j = np.where(bound, np.maximum(j, np.nextafter(cutoff, np.inf)), j)
        metrics = {k: np.full(m, np.nan) for k in _RECORD[1:]}
        metrics["status"] = np.where(failed, "failed", np.where(bound, "exceeded", "ok"))
        sss = np.where(stopped, np.nan, batch.grid(s["sss"]).T)
        return j, metrics, {"sample_costs": J, "sample_sss": sss}


def draw_models(params, uncertainty, samples, seed=0, sampling="mc") -> list:
    """The ``samples`` models of a robust study (:func:`~stickslip.models.uncertainty.sample_parameters`)."""
    from ..models.uncertainty import Uncertainty, sample_parameters
    if not isinstance(uncertainty, Uncertainty):
        raise v.InputError("samples need an uncertainty (the config's [uncertainty] table), "
                           f"got {type(uncertainty).__name__}")
    return sample_parameters(uncertainty, params, samples, seed, sampling)


def robust_cost(strategy, rpm, wob, gains: dict, *, models, objective="mean", params=None,
                settings=None, init="rest", bounds=None, wob_limit_mode="saturate",
                workers=None, executor=None):
    """The robust cost of fixed ``gains`` at one point: ``(J_robust, per-sample J (N,))``."""
    from ..control.controllers import Strategy, get_strategy
    from ..core.simulation import SimSettings
    from ..models.parameters import Parameters
    s = strategy if isinstance(strategy, Strategy) else get_strategy(strategy)
    g = s.check_gains(gains, bounds)
    c = RobustCost(s, [rpm], [wob], models=models, objective=objective,
                   params=Parameters() if params is None else params,
                   settings=SimSettings() if settings is None else settings, init=init,
                   bounds=bounds, wob_limit_mode=wob_limit_mode, workers=workers,
                   executor=executor)
    u = c.unit([[g[k] for k in s.gains]])
    j = c([0], u)[0]
    return float(j), np.asarray(c.record(0, u[0])["sample_costs"], float)


def stick_slip_maps(strategy, gain_sets: dict, rpm, wob, *, models, settings=None,
                    init="rest", wob_limit_mode="saturate", workers=None,
                    executor=None) -> dict:
    """P(stick-slip) over the samples on the grid ``wob`` x ``rpm`` (kN, RPM) for each
    named gain set ``{name: {gain: value}}``: ``{name: (p (n_wob, n_rpm), low, high)}``
    (:func:`stickslip.models.uncertainty.stick_slip_probability`, SSS >= settings.stable_tol)."""
    from ..control.controllers import Strategy, get_strategy
    from ..core import budget
    from ..core.simulation import SimSettings
    from ..models.uncertainty import stick_slip_probability
    s = strategy if isinstance(strategy, Strategy) else get_strategy(strategy)
    settings = SimSettings() if settings is None else settings
    R, W = np.meshgrid(np.asarray(rpm, float), np.asarray(wob, float))
    budget.check_memory("samples", "P(stick-slip) maps", len(models) * R.size,
                        budget.BYTES_PER_POINT["batch"])
    out = {}
    for name, gains in gain_sets.items():
        gains = s.check_gains(gains)
        g = np.array([[gains[k] for k in s.gains]] * R.size)
        laws = s.law_batch(g, wob_limit_mode=wob_limit_mode)
        batch = prepare_samples(R.ravel(), W.ravel(), models, controls=laws, init=init,
                                settings=settings)
        _, _, metrics = run_samples(batch, settings, workers=workers, executor=executor)
        p, lo, hi = stick_slip_probability(batch.grid(metrics["sss"]), settings.stable_tol)
        out[name] = tuple(x.reshape(R.shape) for x in (p, lo, hi))
    return out


def compare_nominal(result, uncertainty, rpm, wob, *, params=None, settings=None,
                    init="rest", starts=8, bounds=None, wob_limit_mode="saturate",
                    workers=None, executor=None) -> dict:
    """The robust gains of ``result`` (a robust :func:`~stickslip.sweeps.tuning.tune`)
    against nominal ones: the nominal gains tuned at the same point with the same options
    (``starts``, ``bounds``, ...; the result's seed), their robust cost over the same models
    (drawn again from ``uncertainty`` by the result's seed and sampling), and P(stick-slip)
    over those models for both gain sets on the grid ``wob`` x ``rpm`` (kN, RPM).

    Returns ``{"rpm", "wob", "nominal_gains": {"gains", "cost" (nominal J), "robust_cost"},
    "probability_nominal", "probability_robust"}`` (P arrays (n_wob, n_rpm))."""
    from ..core.simulation import SimSettings
    from ..models.parameters import Parameters
    from .tuning import tune
    if not result.samples:
        raise v.InputError("compare_nominal needs the result of a robust tuning (tune with "
                           "samples and an uncertainty)")
    params = Parameters() if params is None else params
    run = {"settings": SimSettings() if settings is None else settings, "init": init,
           "wob_limit_mode": wob_limit_mode, "workers": workers, "executor": executor}
    nominal = tune(result.strategy, result.rpm, result.wob, params=params, starts=starts,
                   seed=result.seed, bounds=bounds, **run)
    models = draw_models(params, uncertainty, result.samples, result.seed, result.sampling)
    j_nom, _ = robust_cost(result.strategy, result.rpm, result.wob, nominal.gains,
                           models=models, objective=result.objective, params=params,
                           bounds=bounds, **run)
    maps = stick_slip_maps(result.strategy, {"nominal": nominal.gains, "robust": result.gains},
                           rpm, wob, models=models, **run)
    return {"rpm": rpm, "wob": wob,
            "nominal_gains": {"gains": nominal.gains, "cost": nominal.cost,
                              "robust_cost": j_nom},
            "probability_nominal": maps["nominal"][0], "probability_robust": maps["robust"][0]}


def check_request(samples, uncertainty, objective, sampling) -> tuple:
    """Validate a robust request: ``(samples, Objective, sampling)``; ``samples`` None means
    nominal tuning, which takes no objective, sampling nor uncertainty."""
    from ..models.uncertainty import SAMPLERS, check_samples
    if samples is None:
        for name, x in (("objective", objective), ("sampling", sampling)):
            if x is not None:
                raise v.InputError(f"{name} needs samples (robust tuning: --samples N)")
        return None, None, None
    n = check_samples(samples)
    if uncertainty is None:
        raise v.InputError("samples need an [uncertainty] table in the config (the "
                           "distributions to sample the models from)")
    sampling = v.choice("sampling", "mc" if sampling is None else sampling, SAMPLERS)
    return n, parse_objective("mean" if objective is None else objective), sampling

