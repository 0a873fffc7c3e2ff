"""``stickslip sensitivity``: Sobol' indices of SSS with respect to the uncertain
parameters of the config's [uncertainty] table."""
from __future__ import annotations

from .. import validation as v
from . import common as c


def add(sub):
    se = sub.add_parser("sensitivity", help="Sobol' indices of SSS with respect to the "
                                            "uncertain parameters",
                        description="Variance-based sensitivity (docs/model.md §16): the "
                                    "first-order and total Sobol' indices of SSS with respect "
                                    "to each parameter of the config's [uncertainty] table, at "
                                    "each operating point, by SALib (Saltelli's design, "
                                    "N (d + 2) runs per point for d parameters). " + c.UNITS)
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
                    help=f"imposed (default) or {c.strategy_names()} (s1-s4 need --gains)")
    se.add_argument("--gains", default=None,
                    help=f"controller gains, e.g. kP=1e4,kD=100 ({c.gain_units()})")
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
    c.run_options(se)
    c.bit_speed_option(se)
    c.config_option(se)
    c.workers_option(se)
    c.cluster_options(se)
    se.set_defaults(func=run)


def run(a) -> int:
    from ..sweeps.sensitivity import run_sensitivity

    control, rpm, wob, samples, seed = _request(a)
    params = c.load_params(a.config)
    unc = _uncertainty(a, params)
    settings = c.sim_settings(a)
    with c.sweep_executor(a) as executor:
        r = run_sensitivity(control, rpm, wob, params=params, uncertainty=unc,
                            samples=samples, seed=seed, settings=settings, init=a.init,
                            workers=c.workers_arg(a), executor=executor,
                            progress=False if a.json else None)
    r.strategy = a.strategy  # the name given (the API labels a law by its type)
    if a.out:
        r.save(a.out)
    if a.plot:
        r.plot(a.plot)
    if a.json:
        c.print_json(r.to_dict())
    else:
        _print_sensitivity(r)
        if a.out:
            print(f"wrote {a.out}")
    return 0


def _request(a) -> tuple:
    """(control, rpm, wob, samples, seed), every option checked: the cheap checks first, so
    bad input is reported before the numerical stack runs."""
    from ..sweeps.sensitivity import DEFAULT_SAMPLES, check_samples, require_salib

    require_salib()
    a.strategy = c.apply_bit_speed(a)
    control = c.control_from_args(a.strategy, a.gains)
    v.choice("--init", a.init, ("rest", "steady"))
    rpm = c.axis_arg("--rpm", a.rpm, unit="RPM", strictly_positive=True)
    wob = c.axis_arg("--wob", a.wob, unit="kN")
    samples = check_samples(DEFAULT_SAMPLES if a.samples is None else a.samples,
                            "--samples")
    seed = v.integer("--seed", a.seed, minimum=0)
    if a.config is None:
        raise v.InputError("--config FILE is required: the file's [uncertainty] table names "
                           "the uncertain parameters")
    c.check_outputs((a.out, "--out"), (a.plot, "--plot"), inputs=[(a.config, "--config")])
    _check_panels(a, rpm.size * wob.size)
    return control, rpm, wob, samples, seed


def _check_panels(a, points):
    """--plot draws a panel per point: refused before the runs, not after them."""
    if not a.plot:
        return
    from ..plotting.sobol import MAX_PANELS
    if points > MAX_PANELS:
        raise v.InputError(f"--plot draws a panel per point, at most {MAX_PANELS}; the grid "
                           f"has {points} (leave out --plot; --json and --out "
                           "hold every point)")


def _uncertainty(a, params):
    """The config's [uncertainty] table, checked for a sensitivity study."""
    from ..models.uncertainty import from_toml
    from ..sweeps.sensitivity import check_uncertainty
    unc = from_toml(a.config, params)
    if unc is None:
        raise v.InputError(f"--config {a.config} has no [uncertainty] table (the uncertain "
                           "parameters and their distributions)")
    check_uncertainty(unc)
    return unc


def _print_sensitivity(r):
    """Per grid point: each parameter's S1 and ST with their confidence half-widths."""
    conf = f"{100 * r.confidence:g} %"
    print(f"Sobol' indices of SSS, strategy {r.strategy}: N = {r.samples} base samples, "
          f"{r.runs_per_point} runs per point, seed {r.seed} (± {conf} bootstrap half-widths)")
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
