"""``stickslip map``: a stability map over top-drive speed x weight-on-bit, nominal or
probabilistic (P(stick-slip) over sampled models)."""
from __future__ import annotations

import sys

import numpy as np

from .. import validation as v
from ..signals import exit_status
from . import common as c


def add(sub):
    m = sub.add_parser("map", help="stability map: SSS over top-drive speed x weight-on-bit",
                       description="Stability map over a grid of top-drive speed [RPM] x "
                                   "weight-on-bit [kN] (docs/model.md §6, §9). " + c.UNITS)
    m.add_argument("--strategy", default="imposed",
                   help=f"imposed (default) or {c.strategy_names()} (tuned per point, or "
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
                   help=f"fixed controller gains, e.g. kP=1e4,kD=100 ({c.gain_units()}); "
                        "required with --method linear")
    m.add_argument("--warm-start", action="store_true",
                   help="tuned maps: seed each point with its neighbour's optimum")
    m.add_argument("--seed", type=int, default=None,
                   help="seed of a tuned map's tuning and of --samples' draw (default 0)")
    _sampling_options(m)
    m.add_argument("--out", default=None, metavar="FILE.nc|STORE.zarr",
                   help="write the map as NetCDF (a checkpoint FILE.nc.ckpt beside it lets an "
                        "interrupted map resume: run the same command again), or as a Zarr "
                        "store: with --samples each finished chunk of samples is written into "
                        "it as it arrives (the store is the checkpoint, the client's memory "
                        "stays bounded, every sample is kept): for sweeps of 10^5 runs and more")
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
    c.run_options(m)
    c.bit_speed_option(m)
    c.tuning_options(m)
    c.config_option(m)
    c.workers_option(m)
    c.cluster_options(m)
    m.set_defaults(func=run)


def _sampling_options(m):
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
                        "default: only the per-point reductions (a Zarr store keeps them "
                        "always)")


def run(a) -> int:
    kw = _request(a)
    from ..sweeps.maps import MapInterrupted, run_map
    try:
        # the checkpoint goes beside --out (FILE.nc.ckpt); without --out there is none
        with c.sweep_executor(a) as executor:
            result = run_map(a.strategy, executor=executor, **kw)
    except MapInterrupted as e:
        sys.stderr.write(f"stickslip map: {e}\n")
        return exit_status()
    try:
        _report(result, a)
    except KeyboardInterrupt:  # the map itself is complete (and written, with --out)
        where = f"; it is written to {a.out}" if a.out else ""
        sys.stderr.write(f"stickslip map: stopped after the map was complete{where}\n")
        return exit_status()
    return 0


def _request(a) -> dict:
    """run_map's keyword arguments (all but the strategy and the executor), every option
    checked: the cheap checks first, so bad input is reported before the numerical stack
    is imported."""
    from ..control.controllers import STRATEGIES
    v.choice("--strategy", a.strategy, ("imposed", *STRATEGIES))
    a.strategy = c.apply_bit_speed(a)
    v.choice("--method", a.method, ("nonlinear", "linear"))
    v.choice("--init", a.init, ("rest", "steady"))
    rpm = v.grid_range("--rpm", a.rpm, unit="RPM", strictly_positive=True)
    wob = v.grid_range("--wob", a.wob, unit="kN", minimum=0.0)
    gains = c.parse_gains(a.gains)
    if a.strategy == "imposed" and gains:
        raise v.InputError("--gains is not allowed with --strategy imposed (it has no controller)")
    tuned = a.strategy != "imposed" and a.method == "nonlinear" and not gains
    _check_sampling_options(a, tuned)
    c.check_outputs((a.out, "--out"), (a.plot, "--plot"), inputs=[(a.config, "--config")])
    params = c.load_params(a.config)
    uncertainty = _uncertainty(a, params)
    bounds, mode = c.tuning_choices(a, a.strategy if a.strategy != "imposed" else None)
    if not tuned and not a.bounds:  # the config's bounds serve tuned maps only
        bounds = {}
    settings = c.sim_settings(a)
    workers = c.workers_arg(a)
    _local_if_linear(a)
    return {"rpm": rpm, "wob": wob, "init": a.init, "method": a.method, "params": params,
            "settings": settings, "gains": gains or None, "out": a.out,
            "restart": a.restart, "progress": False if a.json else None,
            "workers": workers, "warm_start": a.warm_start,
            "seed": 0 if a.seed is None else a.seed, "bounds": bounds or None,
            "wob_limit_mode": mode, "uncertainty": uncertainty, "samples": a.samples,
            "sampling": a.sampling if a.samples is not None else None,
            "keep_samples": a.keep_samples}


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
    from ..models.uncertainty import SAMPLERS
    v.integer("--samples", a.samples, minimum=1)
    if a.sampling is not None:
        v.choice("--sampling", a.sampling, SAMPLERS)
    if a.method == "linear":
        raise v.InputError("--samples needs --method nonlinear: the probabilistic map is of "
                           "the simulated SSS (a linear map per sample is not supported)")
    if a.config is None:
        raise v.InputError("--samples needs --config FILE with an [uncertainty] table")
    if a.keep_samples and a.out is None:
        raise v.InputError("--keep-samples needs --out FILE.nc or STORE.zarr (the samples are "
                           "kept there)")


def _uncertainty(a, params):
    """The config's [uncertainty] with --samples (None without)."""
    if a.samples is None:
        return None
    from ..models.uncertainty import from_toml
    uncertainty = from_toml(a.config, params)
    if uncertainty is None:
        raise v.InputError(f"--samples needs an [uncertainty] table in --config; "
                           f"{a.config} has none")
    return uncertainty


def _local_if_linear(a):
    """A linear map is eigenvalues, no simulations: nothing for a cluster to run (a bad
    --cluster value is still refused)."""
    if a.method != "linear":
        return
    from ..core.cluster import parse_cluster
    if a.cluster is not None:
        parse_cluster(a.cluster)
    a.scheduler = a.cluster = None


def _report(result, a):
    if a.plot:
        result.plot(a.plot)
    if a.json:
        c.print_json(result.to_json_dict())
        return
    (_print_probability_table if a.samples is not None else _print_map_table)(result)
    if a.out:
        print(f"wrote {a.out}")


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
        print(f"{w:>8.1f}" + "".join(f"{cell:>9}" for cell in cells))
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
        print(f"{w:>8.1f}" + "".join(f"{cell:>18}" for cell in cells))
