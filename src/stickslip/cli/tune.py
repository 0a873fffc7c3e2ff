"""``stickslip tune``: a strategy's gains tuned at one operating point, nominal or robust
(over sampled models), with the robust gains compared to the nominal ones on a grid."""
from __future__ import annotations

from .. import validation as v
from . import common as c

TUNE_KEYS = ("strategy", "gains", "cost", "sss", "status", "evaluations")
ROBUST_KEYS = ("objective", "samples", "sampling", "nominal_cost", "sample_costs")
#: the --plot-compare grid unless --compare-rpm / --compare-wob say otherwise
COMPARE_RPM, COMPARE_WOB = "40:160:5", "100:300:5"


def add(sub):
    t = sub.add_parser("tune", help="tune a strategy's gains at one operating point",
                       description=f"Find the gains of strategy {c.strategy_names(tuned=True)} "
                                   "minimising the cost of "
                                   "docs/model.md §8 at one operating point (multi-start, "
                                   "seeded). " + c.UNITS)
    t.add_argument("--strategy", required=True, help=c.strategy_names(tuned=True))
    t.add_argument("--rpm", type=float, required=True, help="top-drive speed [RPM], > 0")
    t.add_argument("--wob", type=float, required=True, help="weight-on-bit [kN], >= 0")
    t.add_argument("--starts", type=int, default=8,
                   help="starting points: the study's guess kP=1e4, kD=100 plus seeded others "
                        "(default 8)")
    t.add_argument("--seed", type=int, default=0, help="seed of the extra starts and, with --samples, of the sampled models (default 0)")
    t.add_argument("--json", action="store_true",
                   help='print {"strategy", "gains": {name: value}, "cost" [rad/s], "sss", '
                        '"status", "evaluations", "bounds": {name: [lo, hi]} (the box '
                        'searched), "wob_limit_mode"}')
    _robust_options(t)
    c.run_options(t)
    c.bit_speed_option(t)
    c.tuning_options(t)
    c.config_option(t)
    c.workers_option(t)
    c.cluster_options(t)
    t.set_defaults(func=run)


def _robust_options(t):
    t.add_argument("--samples", type=int, default=None, metavar="N",
                   help="robust tuning: minimise the objective over N models sampled from "
                        "the [uncertainty] table of --config (drawn from --seed)")
    t.add_argument("--objective", default=None, metavar="OBJ",
                   help="with --samples: mean (default) or cvar:A, 0 < A < 1 (the mean of "
                        "the worst 1-A fraction of the samples' costs)")
    t.add_argument("--sampling", default=None, metavar="METHOD",
                   help="with --samples: mc (default), sobol or lhs")
    t.add_argument("--plot-compare", default=None, metavar="FILE.png",
                   help="with --samples: also tune the nominal gains and write P(stick-slip) "
                        "over the samples on a grid for both gain sets side by side")
    t.add_argument("--compare-rpm", default=None, metavar="START:STOP:N",
                   help=f"the --plot-compare grid's speeds [RPM] (default {COMPARE_RPM})")
    t.add_argument("--compare-wob", default=None, metavar="START:STOP:N",
                   help=f"the --plot-compare grid's weights-on-bit [kN] (default {COMPARE_WOB})")


def run(a) -> int:
    from ..control.controllers import STRATEGIES
    from ..sweeps.tuning import tune

    v.choice("--strategy", a.strategy, tuple(STRATEGIES))
    a.strategy = c.apply_bit_speed(a)
    v.choice("--init", a.init, ("rest", "steady"))
    robust, grid = _robust_args(a)
    params = c.load_params(a.config)
    bounds, mode = c.tuning_choices(a, a.strategy)
    settings = c.sim_settings(a)
    kw = {"params": params, "settings": settings, "init": a.init, "starts": a.starts,
          "seed": a.seed, "workers": a.workers, "bounds": bounds or None,
          "wob_limit_mode": mode}
    with c.sweep_executor(a) as executor:
        kw["executor"] = executor
        r = tune(a.strategy, a.rpm, a.wob, **kw, **robust)
        compare = _compare(a, r, kw, robust, grid) if grid is not None else None
    searched = dict(zip(STRATEGIES[r.strategy].gains, STRATEGIES[r.strategy].bounds(bounds)))
    if a.json:
        _print_json(r, searched, mode, robust, compare)
    else:
        _print_text(r, searched, mode, robust, settings.stable_tol)
        if compare is not None:
            n = compare["nominal_gains"]
            print(f"  nominal gains {', '.join(f'{g}={x:.6g}' for g, x in n['gains'].items())}: "
                  f"robust cost {n['robust_cost']:.6g} rad/s; wrote {a.plot_compare}")
    return 0


def _robust_args(a):
    """``(robust keyword arguments of tune, compare grid (rpm, wob) or None)`` from --samples,
    --objective, --sampling, --plot-compare, --compare-rpm/--compare-wob, all checked before
    any run (the [uncertainty] table too)."""
    from ..models.uncertainty import from_toml
    from ..sweeps import robust
    if a.samples is None:
        for flag, x in (("--objective", a.objective), ("--sampling", a.sampling),
                        ("--plot-compare", a.plot_compare), ("--compare-rpm", a.compare_rpm),
                        ("--compare-wob", a.compare_wob)):
            if x is not None:
                raise v.InputError(f"{flag} needs --samples N (robust tuning)")
        return {}, None
    unc = from_toml(a.config) if a.config is not None else None
    if unc is None:
        raise v.InputError("--samples needs --config FILE with an [uncertainty] table (the "
                           "distributions the models are sampled from)")
    samples, obj, sampling = robust.check_request(a.samples, unc, a.objective, a.sampling)
    return ({"samples": samples, "uncertainty": unc, "objective": str(obj),
             "sampling": sampling}, _compare_grid(a))


def _compare_grid(a):
    """The --plot-compare grid (rpm, wob), its figure file checked; None without it."""
    if a.plot_compare is None:
        if a.compare_rpm is not None or a.compare_wob is not None:
            raise v.InputError("--compare-rpm/--compare-wob need --plot-compare FILE")
        return None
    from ..files import figure_format
    figure_format(a.plot_compare, "--plot-compare")
    c.check_outputs((a.plot_compare, "--plot-compare"), inputs=[(a.config, "--config")])
    return (v.grid_range("--compare-rpm", a.compare_rpm or COMPARE_RPM, unit="RPM",
                         strictly_positive=True),
            v.grid_range("--compare-wob", a.compare_wob or COMPARE_WOB, unit="kN",
                         minimum=0.0))


def _compare(a, r, kw, robust, grid) -> dict:
    """The robust gains against the nominal ones (:func:`stickslip.sweeps.robust.
    compare_nominal`), drawn side by side into --plot-compare."""
    from ..plotting.robust import plot_probability_compare
    from ..sweeps.robust import compare_nominal
    run = {k: x for k, x in kw.items() if k != "seed"}  # the result's seed is the same
    out = compare_nominal(r, robust["uncertainty"], *grid, **run)
    n = out["nominal_gains"]
    where = f"{r.samples} samples, SSS >= {kw['settings'].stable_tol:g}"
    plot_probability_compare(out["rpm"], out["wob"], {
        f"nominal gains\nJ = {n['cost']:.4g} nominal, {n['robust_cost']:.4g} {r.objective}":
            out["probability_nominal"],
        f"robust gains\nJ = {r.nominal_cost:.4g} nominal, {r.cost:.4g} {r.objective}":
            out["probability_robust"]},
        path=a.plot_compare,
        title=f"{r.strategy} tuned at {r.rpm:g} RPM, {r.wob:g} kN: P(stick-slip) over "
              f"{where}")
    return out


def _print_json(r, searched, mode, robust, compare):
    d = r.to_dict()
    out = {k: d[k] for k in TUNE_KEYS}
    out["bounds"] = {g: list(x) for g, x in searched.items()}
    out["wob_limit_mode"] = mode
    if robust:
        out.update({k: d[k] for k in ROBUST_KEYS})
        out["seed"] = r.seed
    if compare is not None:
        out["compare"] = compare
    c.print_json(out)


def _print_text(r, searched, mode, robust, stable_tol):
    from ..control.controllers import STRATEGIES
    from ..core.metrics import verdict
    print(f"strategy {r.strategy} at {r.rpm:g} RPM, {r.wob:g} kN (init {r.init}, "
          f"{r.starts} starts, seed {r.seed}; weight-on-bit limit: {mode})")
    print("  bounds " + ", ".join(f"{g} {lo:g}…{hi:g}" for g, (lo, hi) in searched.items()))
    strat = STRATEGIES[r.strategy]
    for g, x in r.gains.items():
        print(f"  {g:<4} = {x:12.6g} {strat.param(g).unit}")
    cost = r.cost
    if robust:
        print(f"  robust cost ({r.objective} over {r.samples} {r.sampling} samples) = "
              f"{r.cost:.6g} rad/s; these gains on the nominal model:")
        cost = r.nominal_cost
    terms = f"RMS top-drive speed error {r.rms_top_error:.4g} rad/s"
    if strat.cost_has_bit_range:
        terms += f" + bit speed range {r.bit_range:.4g} rad/s"
    print(f"  cost J = {cost:.6g} rad/s ({terms})")
    print(f"  SSS = {r.sss:.4g} ({verdict(r.sss, r.status, stable_tol)}; stable below "
          f"{stable_tol:g}), run status {r.status}, {r.evaluations} simulations")
