"""Command-line interface: a thin layer over the Python API.

Bad input gives one line on stderr and exit status 2; an interrupt exits 130 (Ctrl-C) or
143 (SIGTERM, taken the same way: message, checkpoint kept, lock released).
"""
from __future__ import annotations

import argparse
import math
import json
import os
import sys
from contextlib import contextmanager

import numpy as np

from . import __version__
from . import signals
from . import validation as v
from .signals import exit_status

UNITS = "Units: top-drive speed in RPM, weight-on-bit in kN, time in s."


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse prints usage otherwise)
        sys.stderr.write(f"{self.prog}: error: {v.one_line(message)}\n")
        raise SystemExit(2)


def _json_default(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(type(x).__name__)


def _clean(obj):
    """NaN/inf -> None so the output is strict JSON."""
    if isinstance(obj, dict):
        return {k: _clean(x) for k, x in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(x) for x in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if np.isfinite(obj) else None
    return obj


def print_json(obj):
    print(json.dumps(_clean(obj), default=_json_default, allow_nan=False))


def parse_gains(text: str | None) -> dict:
    """``kP=1e4,kD=100`` -> {"kP": 1e4, "kD": 100.0}."""
    if text is None:
        return {}
    gains = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        name, sep, val = item.partition("=")
        if not sep:
            raise v.InputError(f"--gains must be NAME=VALUE[,NAME=VALUE...], got {item!r}")
        if name.strip() in gains:
            raise v.InputError(f"--gains: {name.strip()} is given twice")
        try:
            gains[name.strip()] = float(val)
        except ValueError:
            raise v.InputError(f"--gains: {name.strip()} must be a number, got {val!r}") from None
    return gains


def parse_bounds(items) -> dict:
    """``["kW=0:200", ...]`` (``--bounds``, repeatable) -> {"kW": (0.0, 200.0)}; the values
    are checked against the strategy later (:func:`stickslip.control.controllers.check_bounds`)."""
    out = {}
    for item in items or []:
        name, sep, rng = item.partition("=")
        lo, sep2, hi = rng.partition(":")
        name = name.strip()
        if not sep or not sep2 or not name:
            raise v.InputError(f"--bounds must be NAME=LO:HI (e.g. kW=0:200), got {item!r}")
        if name in out:
            raise v.InputError(f"--bounds: {name} is given twice")
        try:
            out[name] = (float(lo), float(hi))
        except ValueError:
            raise v.InputError(f"--bounds: {name} needs numbers LO:HI, got {rng!r}") from None
    return out


def tuning_choices(a, strategy=None) -> tuple[dict, str]:
    """(bounds, wob_limit_mode) from the config's [tuning] table and --bounds/--wob-limit
    (the command line wins, gain by gain). With ``strategy``, the config's bounds of gains
    that strategy lacks are left out (a config serves every strategy); --bounds are not."""
    from .control.controllers import WOB_LIMIT_MODES, get_strategy
    from .models.parameters import tuning_from_toml
    cli = parse_bounds(a.bounds)
    if a.wob_limit is not None:
        v.choice("--wob-limit", a.wob_limit, WOB_LIMIT_MODES)
    cfg = tuning_from_toml(a.config)
    conf = cfg["bounds"]
    if strategy is not None:
        gains = get_strategy(strategy).gains
        conf = {g: x for g, x in conf.items() if g in gains}
    mode = a.wob_limit or cfg["wob_limit"] or "saturate"
    return {**conf, **cli}, mode


def load_params(path):
    """The config's parameters (the study's without a config); every command takes a
    lumped string and a string from geometry alike."""
    from .models.parameters import Parameters
    return Parameters() if path is None else Parameters.from_toml(path)


def apply_bit_speed(a) -> str:
    """``--strategy`` with ``--bit-speed`` applied: ``observed`` maps s3 -> s3-observed,
    s4 -> s4-observed; refused (one line, exit 2) for a strategy without a bit term."""
    from .control.controllers import BIT_SPEEDS, STRATEGIES, bit_speed_name
    bit = v.choice("--bit-speed", a.bit_speed, BIT_SPEEDS)
    if bit == "measured":
        return a.strategy
    if a.strategy == "imposed":
        raise v.InputError("--bit-speed observed: strategy imposed has no controller to feed; "
                           "use it with s3 or s4")
    v.choice("--strategy", a.strategy, tuple(STRATEGIES))
    return bit_speed_name(a.strategy, bit)


def control_from_args(strategy: str, gains_text: str | None):
    """The control law for ``--strategy``/``--gains`` (None for the imposed-speed model)."""
    from .control.controllers import STRATEGIES, get_strategy
    v.choice("--strategy", strategy, ("imposed", *STRATEGIES))
    gains = parse_gains(gains_text)
    if strategy == "imposed":
        if gains:
            raise v.InputError("--gains is not allowed with --strategy imposed (it has no controller)")
        return None
    from .control.controllers import FieldStrategy
    if isinstance(get_strategy(strategy), FieldStrategy):  # its rule's numbers, overridable
        return get_strategy(strategy).law(gains)
    if not gains:
        s = get_strategy(strategy)
        raise v.InputError(f"--strategy {strategy} needs --gains {','.join(g + '=...' for g in s.gains)}")
    return get_strategy(strategy).law(gains)


def workers_arg(a):
    """--workers checked up front (1 to the threads available; never clamped)."""
    import numba
    return v.workers(a.workers, numba.config.NUMBA_NUM_THREADS)


@contextmanager
def _executor(a):
    """The executor of a sweep from --scheduler / --cluster (see :func:`_add_cluster_args`):
    None (local threads, --workers), a Client of the running scheduler, or a Client of a
    LocalCluster started here and closed on the way out (also on Ctrl-C). Bad values, an
    unreachable scheduler or no dask.distributed: an InputError (one line, exit 2)."""
    from .core.cluster import start
    with start(getattr(a, "scheduler", None), getattr(a, "cluster", None)) as client:
        yield client


def check_outputs(*pairs, inputs=(), stdout=()):
    """Check every (path, option) output before a run starts: writable, no two the same, and
    none of them an input (``inputs``: (path, option) pairs, e.g. the --config file or the
    log). Only the options in ``stdout`` may be ``-`` (standard output), and only where the
    command writes them there; a ``--plot`` extension must name its format."""
    import os

    from .files import check_writable, figure_format, is_stdout, same_file
    seen = {}
    for path, name in pairs:
        if path is None:
            continue
        check_writable(path, name, allow_stdout=name in stdout)
        if name == "--plot":
            figure_format(path, name)
        for src, src_name in inputs:
            if src is not None and not is_stdout(path) and same_file(path, src):
                raise v.InputError(f"{name} must not be the input {src_name} ({src}): it "
                                   f"would be overwritten")
        key = "<stdout>" if is_stdout(path) else os.path.realpath(path)
        if key in seen:
            raise v.InputError(f"{name} and {seen[key]} must be different files, both are {path}")
        seen[key] = name


def cmd_simulate(a) -> int:
    from .core.simulation import SimSettings, simulate_batch

    params = load_params(a.config)
    control = control_from_args(apply_bit_speed(a), a.gains)
    from .files import is_stdout

    check_outputs((a.plot, "--plot"), (a.csv, "--csv"), inputs=[(a.config, "--config")],
                  stdout=("--csv",))
    # "-" alone means "the CSV is standard output" (no table); /dev/stdout, /dev/fd/1 get
    # the table and then the CSV, but JSON mixed with CSV is refused however it is spelt
    csv_to_stdout = a.csv == "-"
    if is_stdout(a.csv) and a.json:
        raise v.InputError("--csv - and --json both write to standard output; choose one")
    settings = SimSettings(duration=a.duration, window_start=a.window_start,
                           integrator=a.integrator)
    rpms = a.rpm or [100.0]
    observed = getattr(control, "bit_speed", "measured") == "observed"
    batch = simulate_batch(rpms, [a.wob] * len(rpms), control=control, params=params,
                           init=a.init, settings=settings,
                           record=bool(a.plot or a.csv or observed), workers=a.workers)
    runs = list(batch)
    errors = [r.estimation_error(settings.window) for r in runs] if observed else None
    if a.json:
        objs = [r.to_dict() for r in runs]
        for d, e in zip(objs, errors or ()):
            d["bit_speed_error_rpm"] = {"rms": e[0] * 30 / math.pi, "max": e[1] * 30 / math.pi}
        print_json(objs[0] if len(objs) == 1 else objs)
    elif not csv_to_stdout:  # with --csv - standard output holds the CSV only
        print(f"{'RPM':>7} {'WOB kN':>7} {'SSS':>8} {'status':>9} {'stick':>6} "
              f"{'period s':>9} {'bit RPM min':>11} {'bit RPM max':>11}")
        for r in runs:
            d = r.to_dict()
            per = "-" if d["period_s"] is None else f"{d['period_s']:.2f}"
            stick = "-" if d["stick_fraction"] is None else f"{d['stick_fraction']:.2f}"
            f = lambda x: "-" if x is None else f"{x:.1f}"  # noqa: E731
            sss = "-" if d["sss"] is None else f"{d['sss']:.4f}"
            print(f"{r.rpm:7.1f} {r.wob:7.1f} {sss:>8} {d['status']:>9} {stick:>6} {per:>9} "
                  f"{f(d['bit_rpm_min']):>11} {f(d['bit_rpm_max']):>11}")
        for r, e in zip(runs, errors or ()):
            print(f"{r.rpm:7.1f} RPM: bit-speed estimation error over the window "
                  f"(t >= {settings.window:g} s, recorded samples): RMS {e[0] * 30 / math.pi:.3g} RPM, "
                  f"max {e[1] * 30 / math.pi:.3g} RPM")
    if a.csv:
        from .core.results import runs_to_csv
        runs_to_csv(runs, a.csv)
    if a.plot:
        from .plotting.figures import plot_runs
        plot_runs(runs, path=a.plot)
    return 0


def _print_map_table(result):
    """The map as a table: one row per weight-on-bit, one column per top-drive speed."""
    linear = result.method == "linear"
    z = result.max_real_eig if linear else result.sss
    what = "largest real eigenvalue part [1/s]" if linear else "SSS"
    print(f"{what}; rows: weight-on-bit [kN], columns: top-drive speed [RPM]")
    print(f"{'':>8}" + "".join(f"{r:>9.1f}" for r in result.rpm))
    stalled = np.zeros(z.shape, bool) if linear else result.status == "stalled"
    for i, w in enumerate(result.wob):
        cells = ("stalled" if st else "-" if not np.isfinite(x) else f"{x:.4f}"
                 for x, st in zip(z[i], stalled[i]))
        print(f"{w:>8.1f}" + "".join(f"{c:>9}" for c in cells))
    kind = "max Re(eig) < 0" if linear else f"SSS < {result.stable_tol:g}, not stalled"
    print(f"stable fraction ({kind}): {result.stable_fraction():.3f}")


def _print_probability_table(result):
    """A probabilistic map as a table of P(stick-slip) [95 % interval]."""
    print(f"probability of stick-slip P(SSS >= {result.stable_tol:g}) over {result.samples} "
          "samples [95 % Clopper-Pearson interval]; rows: weight-on-bit [kN], columns: "
          "top-drive speed [RPM]")
    print(f"{'':>8}" + "".join(f"{r:>18.1f}" for r in result.rpm))
    ci = result.probability_ci
    for i, w in enumerate(result.wob):
        cells = ("-" if not np.isfinite(p) else f"{p:.2f} [{lo:.2f},{hi:.2f}]"
                 for p, (lo, hi) in zip(result.probability[i], ci[i]))
        print(f"{w:>8.1f}" + "".join(f"{c:>18}" for c in cells))


def _check_sampling_options(a, tuned):
    """--samples and its companions, before anything is imported or run."""
    if a.samples is None:
        for given, opt in ((a.keep_samples, "--keep-samples"), (a.sampling is not None,
                                                                "--sampling")):
            if given:
                raise v.InputError(f"{opt} needs --samples N (a probabilistic map)")
        if a.seed is not None and not tuned:
            raise v.InputError("--seed needs --samples N (it seeds the sampling) or a tuned "
                               "map (it seeds the tuning)")
        return
    from .models.uncertainty import SAMPLERS
    v.integer("--samples", a.samples, minimum=1)
    if a.sampling is not None:
        v.choice("--sampling", a.sampling, SAMPLERS)
    if a.method == "linear":
        raise v.InputError("--samples needs --method nonlinear: the probabilistic map is of "
                           "the simulated SSS (a linear map per sample is not supported)")
    if a.config is None:
        raise v.InputError("--samples needs --config FILE with an [uncertainty] table")
    if a.keep_samples and a.out is None:
        raise v.InputError("--keep-samples needs --out FILE.nc (the samples are kept there)")


def cmd_map(a) -> int:
    from .control.controllers import STRATEGIES

    # cheap checks first: bad input is reported before the numerical stack is imported
    v.choice("--strategy", a.strategy, ("imposed", *STRATEGIES))
    a.strategy = apply_bit_speed(a)
    v.choice("--method", a.method, ("nonlinear", "linear"))
    v.choice("--init", a.init, ("rest", "steady"))
    rpm = v.grid_range("--rpm", a.rpm, unit="RPM", strictly_positive=True)
    wob = v.grid_range("--wob", a.wob, unit="kN", minimum=0.0)
    gains = parse_gains(a.gains)
    if a.strategy == "imposed" and gains:
        raise v.InputError("--gains is not allowed with --strategy imposed (it has no controller)")
    tuned = a.strategy != "imposed" and a.method == "nonlinear" and not gains
    _check_sampling_options(a, tuned)
    check_outputs((a.out, "--out"), (a.plot, "--plot"), inputs=[(a.config, "--config")])
    from .sweeps.maps import MapInterrupted, run_map
    from .core.simulation import SimSettings

    params = load_params(a.config)
    uncertainty = None
    if a.samples is not None:
        from .models.uncertainty import from_toml
        uncertainty = from_toml(a.config, params)
        if uncertainty is None:
            raise v.InputError(f"--samples needs an [uncertainty] table in --config; "
                               f"{a.config} has none")
    bounds, mode = tuning_choices(a, a.strategy if a.strategy != "imposed" else None)
    if not tuned and not a.bounds:  # the config's bounds serve tuned maps only
        bounds = {}
    settings = SimSettings(duration=a.duration, window_start=a.window_start,
                           integrator=a.integrator)
    workers = workers_arg(a)
    if a.method == "linear":  # eigenvalues, no simulations: nothing for a cluster to run
        from .core.cluster import parse_cluster
        if a.cluster is not None:
            parse_cluster(a.cluster)  # still a bad value is refused
        a.scheduler = a.cluster = None
    try:
        # the checkpoint goes beside --out (FILE.nc.ckpt); without --out there is none
        with _executor(a) as executor:
            result = run_map(a.strategy, rpm, wob, init=a.init, method=a.method,
                             params=params, settings=settings, gains=gains or None,
                             out=a.out, restart=a.restart, progress=False if a.json else None,
                             workers=workers, executor=executor, warm_start=a.warm_start,
                             seed=0 if a.seed is None else a.seed,
                             bounds=bounds or None, wob_limit_mode=mode,
                             uncertainty=uncertainty, samples=a.samples,
                             sampling=a.sampling if a.samples is not None else None,
                             keep_samples=a.keep_samples)
    except MapInterrupted as e:
        sys.stderr.write(f"stickslip map: {e}\n")
        return exit_status()
    try:
        if a.plot:
            result.plot(a.plot)
        if a.json:
            print_json(result.to_json_dict())
        else:
            (_print_probability_table if a.samples is not None else _print_map_table)(result)
            if a.out:
                print(f"wrote {a.out}")
    except KeyboardInterrupt:  # the map itself is complete (and written, with --out)
        where = f"; it is written to {a.out}" if a.out else ""
        sys.stderr.write(f"stickslip map: stopped after the map was complete{where}\n")
        return exit_status()
    return 0


TUNE_KEYS = ("strategy", "gains", "cost", "sss", "status", "evaluations")


def cmd_tune(a) -> int:
    from .control.controllers import STRATEGIES
    from .core.simulation import SimSettings
    from .sweeps.tuning import tune

    v.choice("--strategy", a.strategy, tuple(STRATEGIES))
    a.strategy = apply_bit_speed(a)
    v.choice("--init", a.init, ("rest", "steady"))
    robust, grid = _robust_args(a)
    params = load_params(a.config)
    bounds, mode = tuning_choices(a, a.strategy)
    settings = SimSettings(duration=a.duration, window_start=a.window_start,
                           integrator=a.integrator)
    kw = dict(params=params, settings=settings, init=a.init, starts=a.starts, seed=a.seed,
              workers=a.workers, bounds=bounds or None, wob_limit_mode=mode)
    with _executor(a) as executor:
        kw["executor"] = executor
        r = tune(a.strategy, a.rpm, a.wob, **kw, **robust)
        compare = _robust_compare(a, r, kw, robust, grid) if grid is not None else None
    searched = dict(zip(STRATEGIES[r.strategy].gains, STRATEGIES[r.strategy].bounds(bounds)))
    if a.json:
        d = r.to_dict()
        out = {k: d[k] for k in TUNE_KEYS}
        out["bounds"] = {g: list(x) for g, x in searched.items()}
        out["wob_limit_mode"] = mode
        if robust:
            out.update({k: d[k] for k in ROBUST_KEYS})
            out["seed"] = r.seed
        if compare is not None:
            out["compare"] = compare
        print_json(out)
        return 0
    print(f"strategy {r.strategy} at {r.rpm:g} RPM, {r.wob:g} kN (init {r.init}, "
          f"{r.starts} starts, seed {r.seed}; weight-on-bit limit: {mode})")
    print("  bounds " + ", ".join(f"{g} {lo:g}…{hi:g}" for g, (lo, hi) in searched.items()))
    strat = STRATEGIES[r.strategy]
    for g, x in r.gains.items():
        print(f"  {g:<4} = {x:12.6g} {strat.param(g).unit}")
    if robust:
        print(f"  robust cost ({r.objective} over {r.samples} {r.sampling} samples) = "
              f"{r.cost:.6g} rad/s; these gains on the nominal model:")
        r.cost = r.nominal_cost
    terms = f"RMS top-drive speed error {r.rms_top_error:.4g} rad/s"
    if strat.cost_has_bit_range:
        terms += f" + bit speed range {r.bit_range:.4g} rad/s"
    print(f"  cost J = {r.cost:.6g} rad/s ({terms})")
    stable = ("stalled" if r.status == "stalled" else
              "stable" if r.sss < settings.stable_tol else "stick-slip")
    if r.status == "infeasible":
        stable = "infeasible"
    print(f"  SSS = {r.sss:.4g} ({stable}; stable below {settings.stable_tol:g}), "
          f"run status {r.status}, {r.evaluations} simulations")
    if compare is not None:
        n = compare["nominal_gains"]
        print(f"  nominal gains {', '.join(f'{g}={x:.6g}' for g, x in n['gains'].items())}: "
              f"robust cost {n['robust_cost']:.6g} rad/s; wrote {a.plot_compare}")
    return 0


ROBUST_KEYS = ("objective", "samples", "sampling", "nominal_cost", "sample_costs")
#: the --plot-compare grid unless --compare-rpm / --compare-wob say otherwise
COMPARE_RPM, COMPARE_WOB = "40:160:5", "100:300:5"


def _robust_args(a):
    """``(robust keyword arguments of tune, compare grid (rpm, wob) or None)`` from --samples,
    --objective, --sampling, --plot-compare, --compare-rpm/--compare-wob, all checked before
    any run (the [uncertainty] table too)."""
    from .sweeps import robust
    from .models.uncertainty import from_toml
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
    grid = None
    if a.plot_compare is not None:
        from .files import figure_format
        figure_format(a.plot_compare, "--plot-compare")
        check_outputs((a.plot_compare, "--plot-compare"), inputs=[(a.config, "--config")])
        grid = (v.grid_range("--compare-rpm", a.compare_rpm or COMPARE_RPM, unit="RPM",
                             strictly_positive=True),
                v.grid_range("--compare-wob", a.compare_wob or COMPARE_WOB, unit="kN",
                             minimum=0.0))
    elif a.compare_rpm is not None or a.compare_wob is not None:
        raise v.InputError("--compare-rpm/--compare-wob need --plot-compare FILE")
    return dict(samples=samples, uncertainty=unc, objective=str(obj),
                sampling=sampling), grid


def _robust_compare(a, r, kw, robust, grid) -> dict:
    """Tune the nominal gains too, and map P(stick-slip) over the samples for both gain
    sets on ``grid``; write the --plot-compare figure."""
    from .sweeps import robust as R
    from .plotting.robust import plot_probability_compare
    from .sweeps.tuning import tune
    nominal = tune(a.strategy, a.rpm, a.wob, **kw)
    models = R.draw_models(kw["params"], robust["uncertainty"], robust["samples"], a.seed,
                           robust["sampling"])
    run = dict(models=models, settings=kw["settings"], init=kw["init"],
               wob_limit_mode=kw["wob_limit_mode"], workers=kw["workers"],
               executor=kw["executor"])
    j_nom, _ = R.robust_cost(a.strategy, a.rpm, a.wob, nominal.gains,
                             objective=robust["objective"], params=kw["params"],
                             bounds=kw["bounds"], **run)
    rpm, wob = grid
    maps = R.stick_slip_maps(a.strategy, {"nominal": nominal.gains, "robust": r.gains},
                             rpm, wob, **run)
    where = f"{r.samples} samples, SSS >= {kw['settings'].stable_tol:g}"
    plot_probability_compare(rpm, wob, {
        f"nominal gains\nJ = {nominal.cost:.4g} nominal, {j_nom:.4g} {r.objective}":
            maps["nominal"][0],
        f"robust gains\nJ = {r.nominal_cost:.4g} nominal, {r.cost:.4g} {r.objective}":
            maps["robust"][0]},
        path=a.plot_compare,
        title=f"{r.strategy} tuned at {r.rpm:g} RPM, {r.wob:g} kN: P(stick-slip) over "
              f"{where}")
    return {"rpm": rpm, "wob": wob,
            "nominal_gains": {"gains": nominal.gains, "cost": nominal.cost,
                              "robust_cost": j_nom},
            "probability_nominal": maps["nominal"][0], "probability_robust": maps["robust"][0]}


def cmd_reproduce(a) -> int:
    from .sweeps.maps import MapInterrupted
    from .study.reproduce import run_reproduce

    from .study.reproduce import check_plan_bounds

    params = load_params(a.config)
    v.integer("seed", a.seed, minimum=0)  # before --out is created
    bounds, mode = tuning_choices(a)
    check_plan_bounds(bounds)
    workers = workers_arg(a)
    try:
        with _executor(a) as executor:
            res = run_reproduce(a.out, quick=a.quick, seed=a.seed, params=params,
                                workers=workers, bounds=bounds or None, wob_limit_mode=mode,
                                executor=executor)
    except MapInterrupted as e:
        sys.stderr.write(f"stickslip reproduce: {e}\n")
        return exit_status()
    print(f"wrote {res.out}/report.html, report.md, summary.json and "
          f"{len(res.figures)} figures in {sum(res.timings.values()):.0f} s")
    for key, d in res.summary["strategies"].items():
        mx = d.get("max_sss")
        print(f"  {key:15s} stable {100 * d['stable_fraction']:5.1f} %"
              + ("" if mx is None else f"   max SSS {mx:.3f}"))
    return 0


def _print_scoreboard(result):
    """The compare's scoreboard as a table: one row per strategy."""
    from .sweeps.compare import SCORE_KEYS
    heads = ("strategy", "stable", "max SSS", "mean SSS", "mean WOB", "peak T_top",
             "RMS T_top", "RMS speed err")
    units = ("", "fraction", "", "", "[kN]", "[kN m]", "[kN m]", "[RPM]")
    print("".join(f"{h:>14}" for h in heads))
    print("".join(f"{u:>14}" for u in units))
    for name, b in result.scoreboard().items():
        cells = [name] + ["-" if not np.isfinite(b[k]) else f"{b[k]:.4g}" for k in SCORE_KEYS]
        print("".join(f"{c:>14}" for c in cells))
    print(f"grid: {result.wob.size} wob x {result.rpm.size} rpm; over the steady-state window "
          "of every point (docs/choices.md, compare)")


def cmd_compare(a) -> int:
    from .sweeps.compare import FIGURE_NAME, check_strategies

    # cheap checks first: bad input is reported before the numerical stack is imported
    names = check_strategies(a.strategies)
    v.choice("--init", a.init, ("rest", "steady"))
    rpm = v.grid_range("--rpm", a.rpm, unit="RPM", strictly_positive=True)
    wob = v.grid_range("--wob", a.wob, unit="kN", minimum=0.0)
    if a.out is not None and os.path.exists(a.out) and not os.path.isdir(a.out):
        raise v.InputError(f"--out must be a folder; {a.out} is not one")
    from .sweeps.maps import MapInterrupted
    from .sweeps.compare import run_compare
    from .models.parameters import tuning_from_toml
    from .core.simulation import SimSettings

    params = load_params(a.config)
    cfg = tuning_from_toml(a.config)  # the config's [tuning] serves the tuned maps
    settings = SimSettings(duration=a.duration, window_start=a.window_start,
                           integrator=a.integrator)
    workers = workers_arg(a)
    try:
        with _executor(a) as executor:
            result = run_compare(names, rpm, wob, params=params, settings=settings,
                                 init=a.init, out=a.out, workers=workers, seed=a.seed,
                                 warm_start=a.warm_start, bounds=cfg["bounds"] or None,
                                 wob_limit_mode=cfg["wob_limit"] or "saturate",
                                 progress=True, executor=executor)
    except MapInterrupted as e:
        sys.stderr.write(f"stickslip compare: {e}\n")
        return exit_status()
    if a.out is not None:
        result.plot(os.path.join(a.out, FIGURE_NAME))
    if a.json:
        print_json(result.to_json_dict())
    else:
        _print_scoreboard(result)
        if a.out is not None:
            print(f"wrote {a.out}")
    return 0


def cmd_selfcheck(a) -> int:
    from .core.selfcheck import run_all

    results = run_all(load_params(a.config))
    if a.json:
        print_json({"passed": all(r.passed for r in results),
                    "checks": [r.to_dict() for r in results]})
    else:
        for r in results:
            if r.skipped:
                print(f"SKIP  {r.name:<20} skipped: {v.one_line(r.skipped)}")
                continue
            th = (f"in [{r.threshold[0]:g}, {r.threshold[1]:g}]" if isinstance(r.threshold, tuple)
                  else f"<= {r.threshold:.3g}")
            print(f"{'PASS' if r.passed else 'FAIL'}  {r.name:<20} {r.value:11.4g}  ({th})  "
                  f"{r.description}")
    return 0 if all(r.passed for r in results) else 1


def _pairs(items, flag) -> dict:
    """``["bit_speed=COL", ...]`` -> {"bit_speed": "COL"}; each channel once."""
    out = {}
    for item in items or []:
        key, sep, val = item.partition("=")
        if not sep or not key.strip() or not val.strip():
            raise v.InputError(f"{flag} must be CHANNEL=VALUE, got {item!r}")
        if key.strip() in out:
            raise v.InputError(f"{flag}: {key.strip()} is given twice")
        out[key.strip()] = val.strip()
    return out


def _load_log(a):
    """The log of FILE with --channel/--unit."""
    from .analysis import Log
    return Log.load(a.file, channels=_pairs(a.channel, "--channel"),
                    units=_pairs(a.unit, "--unit"))


def _print_mapping(log, a):
    """The channel mapping used, once the command has succeeded (so bad input still gives
    one line only): stdout, or stderr with --json so the JSON stays the only output."""
    out = sys.stderr if a.json else sys.stdout
    for line in log.mapping_lines():
        print(f"channel {line}", file=out)


def cmd_analyze(a) -> int:
    from .analysis import analyze

    check_outputs((a.plot, "--plot"), (a.csv, "--csv"), inputs=[(a.file, "FILE")])
    log = _load_log(a)
    r = analyze(log, a.window, every=a.every, despike_method=a.despike)
    _print_mapping(log, a)
    if a.json:
        print_json(r.to_dict())
    else:
        d = r.to_dict()
        f = lambda x, fmt: "-" if x is None else format(x, fmt)  # noqa: E731
        print(f"window {d['t_start']:g} to {d['t_end']:g} s ({d['samples']} samples, "
              f"gaps {d['gap_s']:.3g} s); despike {d['despike']}: "
              + ", ".join(f"{k} {n}" for k, n in d["spikes_removed"].items()) + " replaced")
        print(f"SSS = {d['sss']:.4f} (reference {d['reference_rpm']:.2f} RPM, "
              f"{d['sss_reference']}), stick fraction {d['stick_fraction']:.3f}")
        print(f"period {f(d['period_s'], '.3f')} s (crossings), "
              f"{f(d['spectral_period_s'], '.3f')} s (spectrum)")
        print(f"bit speed mean {d['bit_rpm_mean']:.1f}, min {d['bit_rpm_min']:.1f}, "
              f"max {d['bit_rpm_max']:.1f} RPM")
        for w in r.windows:
            print(f"  {w['t_start']:9.2f}-{w['t_end']:9.2f} s  SSS {w['sss']:.4f}  stick "
                  f"{w['stick_fraction']:.3f}  period {f(w['period_s'], '.3f')} s")
    if a.csv:
        r.write_csv(a.csv)
    if a.plot:
        r.plot(a.plot)
    return 0


def cmd_calibrate(a) -> int:
    from .analysis import calibrate

    check_outputs((a.out, "--out"), (a.plot, "--plot"),
                  inputs=[(a.file, "FILE"), (a.config, "--config")])
    params = load_params(a.config)
    log = _load_log(a)
    r = calibrate(log, a.window, law=a.law, wob=a.wob, params=params,
                  despike_method=a.despike)
    _print_mapping(log, a)
    d = r.to_dict()
    if a.json:
        print_json(d)
    else:
        print(f"bit-rock law {d['bit_rock']['law']} at {d['wob_calibration_kn']:.4g} kN "
              f"(RMSE {d['fit']['rmse']:.4g} N·m, R² {d['fit']['r2']:.4f}, "
              f"{d['fit']['samples']} slip samples, {d['fit']['excluded']} stuck excluded):")
        for k, x in d["bit_rock"].items():
            if k != "law":
                print(f"  {k} = {x['value']:.6g} ± {x['stderr']:.2g}")
        s = d["string"]
        if s.get("geometry"):
            print(f"string from geometry ({s['elements']} elements): first mode (top held) "
                  f"{s['natural_frequency']:.4g} rad/s, modal damping ratio "
                  f"{s['modal_ratio']:.4g} fitted (from {s['start_modal_ratio']:.4g})")
        else:
            print(f"string: inertia {s['inertia_bit']:.4g} kg·m², natural frequency "
                  f"{s['natural_frequency']:.4g} rad/s, damping ratio {s['damping_ratio']:.4g}")
        m = d["match"]
        fmt = lambda x: "-" if x is None else f"{x:.4g}"  # noqa: E731
        print(f"match at {d['rpm']:.4g} RPM, {d['wob_kn']:.4g} kN: SSS {fmt(m['sss_measured'])} "
              f"measured / {fmt(m['sss_model'])} model; period {fmt(m['period_measured_s'])} / "
              f"{fmt(m['period_model_s'])} s ({m['candidates']} candidates simulated)")
        for n in d["notes"]:
            print(f"note: {n}")
    if a.out:
        r.write_toml(a.out)
        if not a.json:
            print(f"wrote {a.out}")
    if a.plot:
        r.plot(a.plot)
    return 0


def _log_options(p):
    """FILE and the options every log-reading command shares."""
    p.add_argument("file", metavar="FILE",
                   help="log: .csv/.tsv/.txt (header row), .mat (v5 or v7.3) or .nc/.h5")
    p.add_argument("--window", default=None, metavar="A:B",
                   help="time window [s] of the log (either end may be empty; default all)")
    p.add_argument("--channel", action="append", default=[], metavar="CHANNEL=COLUMN",
                   help="use COLUMN for CHANNEL (time, bit_speed, top_speed, bit_torque, "
                        "top_torque, wob); repeatable. Default: found by name")
    p.add_argument("--unit", action="append", default=[], metavar="CHANNEL=UNIT",
                   help="unit of a channel: speeds rpm|rad/s, torques N.m|kN.m, wob kN|N|klbf, "
                        "time s|ms; repeatable. Default: from the name, else rpm, N.m, kN, s")
    p.add_argument("--despike", default="hampel",
                   help="spike removal: hampel (default: 7-sample running median, outliers "
                        "only), median (every sample) or none")


def cmd_modes(a) -> int:
    from .models.modes import TOPS, modes

    v.choice("--top", a.top, TOPS)
    if a.count is not None:
        v.integer("--count", a.count, minimum=1)
    check_outputs((a.plot, "--plot"), inputs=[(a.config, "--config")])
    params = load_params(a.config)
    chain = params.chain()
    if a.count is not None and a.count > chain.elements:  # N elements: N modes, either top
        raise v.InputError(f"--count must be <= {chain.elements} (the modes of the chain's "
                           f"{chain.elements} elements), got {a.count}")
    r = modes(chain, a.top, a.count)
    sections = getattr(params.string, "sections", ())
    if a.json:
        print_json(r.to_json_dict(sections))
    else:
        n = chain.elements
        print(f"top {a.top}, {n} element{'s' if n != 1 else ''}; natural frequencies of the undamped string:")
        print(f"{'mode':>4} {'f Hz':>10} {'omega rad/s':>12} {'period s':>9} {'damping ratio':>13}")
        for j, (w, z) in enumerate(zip(r.omega, r.damping_ratios), start=1):
            print(f"{j:>4} {w / (2 * np.pi):>10.5g} {w:>12.5g} {2 * np.pi / w:>9.4g} {z:>13.4g}")
        for i, s in enumerate(sections, start=1):
            print(f"section {i}: impedance {s.impedance:.5g} N·m·s/rad, wave speed "
                  f"{s.wave_speed:.5g} m/s{' (rigid)' if s.rigid else ''}")
    if a.plot:
        from .plotting.figures import plot_modes
        plot_modes(r, path=a.plot)
    return 0


def cmd_reflection(a) -> int:
    from .control.field import reflection_table, rules

    RULES = rules()
    names = [x.strip() for x in a.strategies.split(",") if x.strip()]
    if not names:
        raise v.InputError(f"--strategies must name one or more of {', '.join(RULES)}")
    for n in names:
        v.choice("--strategies", n, RULES)
    check_outputs((a.plot, "--plot"), inputs=[(a.config, "--config")])
    params = load_params(a.config)
    zeta = None if a.zeta is None else v.positive("--zeta", a.zeta, unit="N·m·s/rad")
    f_c = None if a.f_c is None else v.positive("--f-c", a.f_c, unit="Hz")
    t = reflection_table(params.string, names, zeta=zeta, f_c=f_c)
    f = t["frequencies_hz"]
    if a.json:
        print_json({"zeta": t["zeta"], "f_c": t["f_c"], "frequencies_hz": f.tolist(),
                    "reflection": {n: r.tolist() for n, r in t["reflection"].items()}})
    else:
        print(f"zeta = {t['zeta']:.5g} N·m·s/rad, f_c = {t['f_c']:.4g} Hz")
        at = np.array([0.5 * t["f_c"], t["f_c"], 2 * t["f_c"], 5 * t["f_c"]])
        from .control.field import reflection
        print(f"{'strategy':>10} " + " ".join(f"|R| at {x:.3g} Hz" for x in at))
        for n, rule in t["rules"].items():
            print(f"{n:>10} " + " ".join(f"{r:>{len(f'|R| at {x:.3g} Hz')}.3f}"
                                         for r, x in zip(reflection(rule, t["zeta"], at), at)))
    if a.plot:
        from .plotting.field import plot_reflection
        plot_reflection(t["rules"], t["zeta"], f_c=t["f_c"], f=f, path=a.plot)
    return 0


def cmd_explore(a) -> int:
    from .app import require_framework
    require_framework()  # without the app extra: how to install it, exit 2
    from .app.server import serve
    return serve(config=a.config, host=a.host, port=a.port, open_browser=not a.no_browser)


def axis_arg(name: str, text: str, *, unit: str, strictly_positive: bool = False):
    """``60`` or ``40,60,80`` (values) or ``START:STOP:N`` (as map's) -> a 1-D array."""
    if ":" in str(text):
        return v.grid_range(name, text, unit=unit, minimum=None if strictly_positive else 0.0,
                            strictly_positive=strictly_positive)
    try:
        values = [float(x) for x in str(text).split(",")]
    except ValueError:
        raise v.InputError(f"{name} must be numbers separated by commas or START:STOP:N "
                           f"({unit}), got {text!r}") from None
    return v.axis_values(name, values, unit=unit, strictly_positive=strictly_positive)


def _print_sensitivity(r):
    """Per grid point: each parameter's S1 and ST with their confidence half-widths."""
    c = f"{100 * r.confidence:g} %"
    print(f"Sobol' indices of SSS, strategy {r.strategy}: N = {r.samples} base samples, "
          f"{r.runs_per_point} runs per point, seed {r.seed} (± {c} bootstrap half-widths)")
    width = max(len(n) for n in r.names)
    for i, w in enumerate(r.wob):
        for j, rpm in enumerate(r.rpm):
            print(f"{rpm:g} RPM, {w:g} kN: SSS mean {r.sss_mean[i, j]:.4g}, "
                  f"std {r.sss_std[i, j]:.4g}, stick-slip in "
                  f"{100 * r.stick_slip_fraction[i, j]:.3g} % of the runs")
            if r.status[i, j] not in ("ok", "imprecise"):
                print(f"  not analysed: {r.reason[i, j]}")
                continue
            if r.status[i, j] == "imprecise":
                print(f"  imprecise: {r.reason[i, j]}")
            for p, name in enumerate(r.names):
                print(f"  {name:<{width}}  S1 {r.S1[i, j, p]:7.3f} ± {r.S1_conf[i, j, p]:.3f}"
                      f"   ST {r.ST[i, j, p]:7.3f} ± {r.ST_conf[i, j, p]:.3f}")


def cmd_sensitivity(a) -> int:
    from .sweeps.sensitivity import DEFAULT_SAMPLES, check_samples, check_uncertainty, require_salib

    # cheap checks first: bad input is reported before the numerical stack runs
    require_salib()
    a.strategy = apply_bit_speed(a)
    control = control_from_args(a.strategy, a.gains)
    v.choice("--init", a.init, ("rest", "steady"))
    rpm = axis_arg("--rpm", a.rpm, unit="RPM", strictly_positive=True)
    wob = axis_arg("--wob", a.wob, unit="kN")
    samples = check_samples(DEFAULT_SAMPLES if a.samples is None else a.samples,
                            "--samples")
    seed = v.integer("--seed", a.seed, minimum=0)
    if a.config is None:
        raise v.InputError("--config FILE is required: the file's [uncertainty] table names "
                           "the uncertain parameters")
    check_outputs((a.out, "--out"), (a.plot, "--plot"), inputs=[(a.config, "--config")])
    if a.plot:
        from .plotting.sobol import MAX_PANELS
    if a.plot and rpm.size * wob.size > MAX_PANELS:  # before the runs, not after them
        raise v.InputError(f"--plot draws a panel per point, at most {MAX_PANELS}; the grid "
                           f"has {rpm.size * wob.size} (leave out --plot; --json and --out "
                           "hold every point)")
    from .sweeps.sensitivity import run_sensitivity
    from .core.simulation import SimSettings
    from .models.uncertainty import from_toml

    params = load_params(a.config)
    unc = from_toml(a.config, params)
    if unc is None:
        raise v.InputError(f"--config {a.config} has no [uncertainty] table (the uncertain "
                           "parameters and their distributions)")
    check_uncertainty(unc)
    settings = SimSettings(duration=a.duration, window_start=a.window_start,
                           integrator=a.integrator)
    with _executor(a) as executor:
        r = run_sensitivity(control, rpm, wob, params=params, uncertainty=unc,
                            samples=samples, seed=seed, settings=settings, init=a.init,
                            workers=workers_arg(a), executor=executor,
                            progress=False if a.json else None)
    r.strategy = a.strategy  # the name given (the API labels a law by its type)
    if a.out:
        r.save(a.out)
    if a.plot:
        r.plot(a.plot)
    if a.json:
        print_json(r.to_dict())
    else:
        _print_sensitivity(r)
        if a.out:
            print(f"wrote {a.out}")
    return 0


def _run_options(p, *, init=True):
    """Options every simulating command shares: initial state, horizon, window."""
    if init:
        p.add_argument("--init", default="rest", help="initial state: rest (default) or steady")
    p.add_argument("--duration", type=float, default=200.0, help="simulated horizon [s] (default 200)")
    p.add_argument("--window-start", type=float, default=None,
                   help="start of the steady-state window for SSS [s] (default: half the horizon)")
    p.add_argument("--integrator", default="auto",
                   help="integrator: auto (default: implicit for a string from geometry of "
                        "more than 3 nodes, imex for a stiff field controller, else rk4), rk4, "
                        "implicit (docs/model.md §13.7) or imex (pi, softtorque, ztorque: "
                        "§14.11)")


def _bit_speed_option(p):
    p.add_argument("--bit-speed", default="measured", metavar="SOURCE",
                   help="measured (default) or observed: s3/s4 run on the bit-speed observer's "
                        "estimate from the top-drive speed and surface torque (s3-observed, "
                        "s4-observed; refused for strategies without a bit term)")


def _strategy_names() -> str:
    """``s1, s2, s3, s4``: the registered strategies, for help texts."""
    from .control.controllers import STRATEGIES
    return ", ".join(STRATEGIES)


def _gain_units() -> str:
    """``kP N·m/rad, kD N·m·s/rad, ...``: each declared gain's unit, for help texts."""
    from .control.controllers import parameters
    return ", ".join(f"{p.name} {p.unit}" for p in parameters().values())


def _tuning_options(p):
    """The study's unstated choices as inputs (docs/model.md §7, §8)."""
    from .control.controllers import bounds_help
    p.add_argument("--bounds", action="append", default=[], metavar="NAME=LO:HI",
                   help="tuning bounds of a gain, e.g. kW=0:200 (within the gain's physical "
                        "limits, 100x the study's bound for the PD and weight-on-bit gains); "
                        "repeatable; overrides [tuning.bounds] of --config. Default: "
                        + bounds_help())
    p.add_argument("--wob-limit", default=None, metavar="MODE",
                   help="the ±20 %% weight-on-bit limit read as: saturate (default: the command "
                        "is clipped) or constrain (no clipping; a run leaving the band is "
                        "infeasible)")


def _config_option(p):
    p.add_argument("--config", default=None, help="TOML file with [string] and [bit_rock] parameters")


def _workers_option(p):
    p.add_argument("--workers", type=int, default=None,
                   help="threads, 1 to the number of cores (default: all cores)")


def _add_cluster_args(p):
    """--scheduler / --cluster of a sweep (one or the other); the command runs its cases
    on ``with _executor(a) as executor: ...``."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the cases on the running dask.distributed scheduler at ADDRESS "
                        "(e.g. tcp://HOST:8786; needs stickslip[distributed])")
    g.add_argument("--cluster", default=None, metavar="local:N",
                   help="run the cases on a dask LocalCluster of N worker processes of one "
                        "thread each, started for this command (needs stickslip[distributed])")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="stickslip", description="Torsional stick-slip of drill-strings. " + UNITS)
    p.add_argument("--version", action="version", version=f"stickslip {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    s = sub.add_parser("simulate", help="simulate operating points and report stick-slip severity",
                       description="Simulate the drill-string at one or more top-drive speeds. " + UNITS)
    s.add_argument("--rpm", type=float, action="append",
                   help="top-drive speed [RPM], > 0; repeat for several runs (default 100)")
    s.add_argument("--wob", type=float, default=245.0, help="weight-on-bit [kN], >= 0 (default 245)")
    s.add_argument("--strategy", default="imposed",
                   help="imposed (default: top-drive speed held exactly) or "
                        + _strategy_names())
    s.add_argument("--gains", default=None,
                   help=f"controller gains, e.g. kP=1e4,kD=100,kW=10 ({_gain_units()})")
    s.add_argument("--json", action="store_true", help="print JSON (one object per run, a list for several)")
    s.add_argument("--plot", default=None, metavar="FILE.png",
                   help="write a plot of bit speed [RPM] vs time [s]; .png, .pdf or .svg")
    s.add_argument("--csv", default=None, metavar="FILE.csv",
                   help="write the time series (units in column names); - for standard output")
    _run_options(s)
    _bit_speed_option(s)
    _config_option(s)
    _workers_option(s)
    s.set_defaults(func=cmd_simulate)

    m = sub.add_parser("map", help="stability map: SSS over top-drive speed x weight-on-bit",
                       description="Stability map over a grid of top-drive speed [RPM] x "
                                   "weight-on-bit [kN] (docs/model.md §6, §9). " + UNITS)
    m.add_argument("--strategy", default="imposed",
                   help=f"imposed (default) or {_strategy_names()} (tuned per point, or "
                        "fixed --gains)")
    m.add_argument("--rpm", default="40:160:10", metavar="START:STOP:N",
                   help="top-drive speeds [RPM], N evenly spaced, both ends included "
                        "(default 40:160:10)")
    m.add_argument("--wob", default="100:300:10", metavar="START:STOP:N",
                   help="weights-on-bit [kN], N evenly spaced, both ends included "
                        "(default 100:300:10)")
    m.add_argument("--method", default="nonlinear",
                   help="nonlinear (default: simulate, SSS) or linear (largest real part of "
                        "the eigenvalues about the steady rotation [1/s])")
    m.add_argument("--gains", default=None,
                   help=f"fixed controller gains, e.g. kP=1e4,kD=100 ({_gain_units()}); "
                        "required with --method linear")
    m.add_argument("--warm-start", action="store_true",
                   help="tuned maps: seed each point with its neighbour's optimum")
    m.add_argument("--seed", type=int, default=None,
                   help="seed of a tuned map's tuning and of --samples' draw (default 0)")
    m.add_argument("--samples", type=int, default=None, metavar="N",
                   help="probabilistic map: N models drawn from the [uncertainty] table of "
                        "--config, each run at every point; gives per point the probability "
                        "of stick-slip P(SSS >= 0.1) with its 95 %% Clopper-Pearson interval and "
                        "the mean and 5/50/95 %% quantiles of SSS (a tuned strategy is tuned "
                        "on the nominal model, every sample then runs with those gains)")
    m.add_argument("--sampling", default=None, metavar="METHOD",
                   help="with --samples: mc (default: seeded Monte Carlo), sobol (scrambled "
                        "Sobol) or lhs (Latin hypercube)")
    m.add_argument("--keep-samples", action="store_true",
                   help="with --samples and --out: keep every sample's SSS and status in the "
                        "NetCDF (dimension sample, with the sampled parameter values); "
                        "default: only the per-point reductions")
    m.add_argument("--out", default=None, metavar="FILE.nc",
                   help="write the map as NetCDF; a checkpoint FILE.nc.ckpt beside it lets an "
                        "interrupted map resume (run the same command again)")
    m.add_argument("--restart", action="store_true",
                   help="discard an existing checkpoint and start the map over")
    m.add_argument("--plot", default=None, metavar="FILE.png",
                   help="write the map as a filled contour plot (linear: stable/unstable); "
                        ".png, .pdf or .svg")
    m.add_argument("--json", action="store_true",
                   help='print {"rpm": [...], "wob": [...], "sss": [[...]]}, sss[i][j] at '
                        'wob[i], rpm[j] (linear: max_real_eig); with --samples {"rpm", "wob", '
                        '"samples", "probability", "probability_ci" ([low, high] per point), '
                        '"sss_mean", "sss_q05", "sss_q50", "sss_q95"}')
    _run_options(m)
    _bit_speed_option(m)
    _tuning_options(m)
    _config_option(m)
    _workers_option(m)
    _add_cluster_args(m)
    m.set_defaults(func=cmd_map)

    t = sub.add_parser("tune", help="tune a strategy's gains at one operating point",
                       description=f"Find the gains of strategy {_strategy_names()} "
                                   "minimising the cost of "
                                   "docs/model.md §8 at one operating point (multi-start, "
                                   "seeded). " + UNITS)
    t.add_argument("--strategy", required=True, help=_strategy_names())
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
    _run_options(t)
    _bit_speed_option(t)
    _tuning_options(t)
    _config_option(t)
    _workers_option(t)
    _add_cluster_args(t)
    t.set_defaults(func=cmd_tune)

    co = sub.add_parser("compare", help="strategies side by side on one grid: maps and a "
                                        "scoreboard",
                        description="Run every strategy's stability map on the same grid "
                                    "and string (tuned per point where it has free gains, "
                                    "by its rule otherwise; imposed: speed held) and score "
                                    "each: stable fraction, max and mean SSS, mean "
                                    "weight-on-bit, peak and RMS top-drive torque and RMS "
                                    "top-drive speed error over the steady-state window "
                                    "(docs/choices.md, compare). " + UNITS)
    co.add_argument("--strategies", required=True, metavar="NAME,NAME,...",
                    help=f"imposed or {_strategy_names()}, separated by commas")
    co.add_argument("--rpm", default="40:160:10", metavar="START:STOP:N",
                    help="top-drive speeds [RPM] (default 40:160:10)")
    co.add_argument("--wob", default="100:300:10", metavar="START:STOP:N",
                    help="weights-on-bit [kN] (default 100:300:10)")
    co.add_argument("--warm-start", action="store_true",
                    help="tuned maps: seed each point with its neighbour's optimum")
    co.add_argument("--seed", type=int, default=0, help="tuning seed (default 0)")
    co.add_argument("--out", default=None, metavar="DIR",
                    help="write into folder DIR (created if missing): compare.png (the maps "
                         "side by side), compare.json and each map as map_NAME.nc")
    co.add_argument("--json", action="store_true",
                    help='print {"rpm": [...], "wob": [...], "strategies": {NAME: '
                         '{"stable_fraction", "max_sss", "mean_sss", "mean_wob_kn", '
                         '"peak_top_torque_knm", "rms_top_torque_knm", '
                         '"rms_speed_error_rpm", "sss": [[...]]}}}, sss[i][j] at wob[i], '
                         'rpm[j]')
    _run_options(co)
    _config_option(co)
    _workers_option(co)
    _add_cluster_args(co)
    co.set_defaults(func=cmd_compare)

    se = sub.add_parser("sensitivity", help="Sobol' indices of SSS with respect to the "
                                            "uncertain parameters",
                        description="Variance-based sensitivity (docs/model.md §16): the "
                                    "first-order and total Sobol' indices of SSS with respect "
                                    "to each parameter of the config's [uncertainty] table, at "
                                    "each operating point, by SALib (Saltelli's design, "
                                    "N (d + 2) runs per point for d parameters). " + UNITS)
    se.add_argument("--rpm", required=True, metavar="RPM[,RPM...]",
                    help="top-drive speed(s) [RPM], > 0: a value, a list separated by commas "
                         "or START:STOP:N")
    se.add_argument("--wob", required=True, metavar="KN[,KN...]",
                    help="weight(s)-on-bit [kN], >= 0: a value, a list or START:STOP:N")
    se.add_argument("--samples", type=int, default=None, metavar="N",
                    help="base sample count, a power of two (default 512: docs/choices.md, "
                         "sensitivity); N (d + 2) runs per point for d parameters")
    se.add_argument("--seed", type=int, default=0,
                    help="seed of the design and the bootstrap (default 0)")
    se.add_argument("--strategy", default="imposed",
                    help=f"imposed (default) or {_strategy_names()} (s1-s4 need --gains)")
    se.add_argument("--gains", default=None,
                    help=f"controller gains, e.g. kP=1e4,kD=100 ({_gain_units()})")
    se.add_argument("--json", action="store_true",
                    help='print {"rpm", "wob", "parameters", "samples", "runs_per_point", '
                         '"S1": [[[...]]], "S1_conf", "ST", "ST_conf", "status": [[...]], '
                         '"reason", "sss_mean", "sss_std", ...}: S1[i][j][p] at wob[i], '
                         'rpm[j], parameters[p]; a point not analysed has null indices, '
                         'its status and reason')
    se.add_argument("--plot", default=None, metavar="FILE.png",
                    help="write a bar chart of S1 and ST with confidence intervals per "
                         "parameter (a panel per point); .png, .pdf or .svg")
    se.add_argument("--out", default=None, metavar="FILE.json",
                    help="write the result as JSON (SensitivityResult.load reads it)")
    _run_options(se)
    _bit_speed_option(se)
    _config_option(se)
    _workers_option(se)
    _add_cluster_args(se)
    se.set_defaults(func=cmd_sensitivity)

    c = sub.add_parser("selfcheck", help="run the numerical self-checks (exit 1 if any fails)",
                       description="Numerical self-checks: RK4 convergence order, energy balance "
                                   "of a stick-slip run, agreement with scipy DOP853 at rtol "
                                   "1e-10 (SSS within 1e-3), linearized eigenvalues against "
                                   "the 1-DOF closed form, and the pre-run step bound for S1-S4 "
                                   "at their upper gains. A check that cannot be evaluated "
                                   "within its bound is reported SKIP with the reason. Exit 0 "
                                   "when all pass, 1 otherwise (a failed or skipped check). "
                                   + UNITS)
    c.add_argument("--json", action="store_true",
                   help='print {"passed": bool, "checks": [{"name", "value", "threshold", '
                        '"passed", "status", "reason", "description"}]} (status: passed, '
                        'failed or skipped; reason: why skipped, else null)')
    _config_option(c)
    c.set_defaults(func=cmd_selfcheck)

    r = sub.add_parser("reproduce", help="reproduce the whole study: figures, data, summary and report",
                       description="Run every stage of the study (docs/model.md §10) into --out: PNG figures "
                                   "with their NetCDF data, summary.json, report.md and a "
                                   "self-contained report.html. Finished stages are reused on a "
                                   "re-run. " + UNITS)
    r.add_argument("--out", default="results", help="output folder (default ./results)")
    r.add_argument("--quick", action="store_true",
                   help="coarser tuned maps (4 x 4) and fewer starts: about a minute")
    r.add_argument("--seed", type=int, default=0, help="seed of the tuning starts (default 0)")
    _tuning_options(r)
    _config_option(r)
    _workers_option(r)
    _add_cluster_args(r)
    r.set_defaults(func=cmd_reproduce)
    an = sub.add_parser("analyze", help="stick-slip severity of a measured log",
                        description="Measure the stick-slip of a log: SSS, stick fraction, "
                                    "period (crossings and spectrum), mean speeds, WOB and "
                                    "torque. Needs a time and a bit_speed channel; uses "
                                    "top_speed (the SSS reference), wob and bit_torque when "
                                    "present. " + UNITS)
    _log_options(an)
    an.add_argument("--every", type=float, default=None, metavar="SECONDS",
                    help="also report the metrics on consecutive windows of SECONDS")
    an.add_argument("--json", action="store_true", help="print the metrics as JSON")
    an.add_argument("--plot", default=None, metavar="FILE.png",
                    help="write time series, severity over time and torque vs bit speed")
    an.add_argument("--csv", default=None, metavar="FILE.csv",
                    help="write the metrics (per window with --every) as CSV")
    an.set_defaults(func=cmd_analyze)

    ca = sub.add_parser("calibrate", help="fit the bit-rock law and the string to a log",
                        description="Fit the model to a log: the bit-rock law to torque on bit "
                                    "vs bit speed over the slip phases, the string by "
                                    "regression of the bit equation and by simulation "
                                    "matching of SSS and period. Needs time, bit_speed, "
                                    "bit_torque and wob (or --wob); uses top_speed. " + UNITS)
    _log_options(ca)
    ca.add_argument("--law", default="tanh_rational", help="tanh_rational (or tanh; default) or viscous")
    ca.add_argument("--wob", type=float, default=None,
                    help="weight-on-bit [kN] when the log has no wob channel")
    ca.add_argument("--out", default=None, metavar="FILE.toml",
                    help="write the calibrated parameters (a --config file)")
    ca.add_argument("--json", action="store_true", help="print the calibration as JSON")
    ca.add_argument("--plot", default=None, metavar="FILE.png",
                    help="write the fitted law over the data and the model beside the log")
    _config_option(ca)
    ca.set_defaults(func=cmd_calibrate)

    o = sub.add_parser("modes", help="natural frequencies and mode shapes of the string",
                       description="Natural frequencies and mode shapes of the undamped string "
                                   "(docs/model.md §13), from a [string] of [[string.section]] "
                                   "entries or the lumped form (one element). Frequencies in Hz "
                                   "and rad/s, impedance in N·m·s/rad, wave speed in m/s.")
    o.add_argument("--top", default="fixed",
                   help="fixed (default: node 0 held, as under imposed top-drive speed) or free "
                        "(node 0 with the top-drive inertia; the rigid-body mode left out)")
    o.add_argument("--count", type=int, default=None, help="modes to report (default 5, at most "
                   "the chain's degrees of freedom)")
    o.add_argument("--json", action="store_true",
                   help='print {"top", "elements", "frequencies_hz": [...], "sections": '
                        '[{"impedance", "wave_speed", ...}], "depth_m", "mode_shapes", ...}')
    o.add_argument("--plot", default=None, metavar="FILE.png", help="write the mode shapes vs depth")
    _config_option(o)
    o.set_defaults(func=cmd_modes)

    rf = sub.add_parser("reflection", help="the top-drive's reflection coefficient |R(f)| "
                        "under the field controllers",
                        description="|R(f)| = |(Z_TD - zeta)/(Z_TD + zeta)| (docs/model.md §14): "
                                    "the share of a torsional wave coming up the pipe that the "
                                    "top-drive reflects back down, for each field controller set "
                                    "by its tuning rule on the string. Frequencies in Hz, "
                                    "impedance in N·m·s/rad.")
    rf.add_argument("--strategies", default="pi,softtorque,ztorque",
                    help="comma-separated: pi, softtorque, ztorque (default all three)")
    rf.add_argument("--zeta", type=float, default=None,
                    help="the string's impedance [N·m·s/rad] (default: from the string)")
    rf.add_argument("--f-c", dest="f_c", type=float, default=None,
                    help="SoftTorque's tuning frequency [Hz] (default: the first fixed-top mode)")
    rf.add_argument("--json", action="store_true",
                    help='print {"zeta", "f_c", "frequencies_hz": [...], "reflection": '
                         '{NAME: [...]}}')
    rf.add_argument("--plot", default=None, metavar="FILE.png", help="write |R(f)| against f")
    _config_option(rf)
    rf.set_defaults(func=cmd_reflection)

    e = sub.add_parser("explore", help="interactive explorer in the browser (needs stickslip[app])",
                       description="Start a local web page over the Python API: move the "
                                   "operating point and see the response, compute or load a "
                                   "map and click its cells, load a measured log. " + UNITS)
    e.add_argument("--port", type=int, default=8050, help="port (default 8050)")
    e.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1, this machine only; any other "
                        "lets whoever reaches the port run simulations)")
    e.add_argument("--no-browser", action="store_true", help="do not open a browser")
    _config_option(e)
    e.set_defaults(func=cmd_explore)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    a = parser.parse_args(argv)
    with signals.terminate_as_interrupt():
        return _run(a)


def _run(a) -> int:
    try:
        return a.func(a)
    except v.InputError as e:
        sys.stderr.write(f"stickslip {a.command}: error: {v.one_line(e)}\n")
        return 2
    except BrokenPipeError:  # stdout closed early (e.g. piped into head): stop quietly
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except OSError as e:  # e.g. the disk filled up or the folder vanished while running
        where = f" {e.filename}" if getattr(e, "filename", None) else ""
        sys.stderr.write(f"stickslip {a.command}: error: {e.strerror or v.one_line(e)}{where}\n")
        return 1
    except MemoryError:
        sys.stderr.write(f"stickslip {a.command}: error: out of memory; use a smaller grid, "
                         "horizon or batch\n")
        return 1
    except KeyboardInterrupt:
        sys.stderr.write(f"stickslip {a.command}: interrupted\n")
        return exit_status()


def script():
    """The console script: :func:`main`, then exit at once with its status.

    The outputs are complete and on disk when main returns; Python's own shutdown then takes
    0.3-0.5 s (measured: thread pools, compiled libraries), with its signal handlers already
    reset, so a Ctrl-C or kill in that time exited 130/143 without a word: a finished run
    reported as killed. Nothing is left to do, so the process ends here."""
    status = main()
    signals.exit_on_late_interrupt(status)
    for f in (sys.stdout, sys.stderr):
        try:
            f.flush()
        except BrokenPipeError:  # stdout closed early (piped into head): as _run does
            status = status or 1
        except (OSError, ValueError):
            pass
    os._exit(status)


if __name__ == "__main__":
    script()
