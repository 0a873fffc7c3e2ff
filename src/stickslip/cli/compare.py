"""``stickslip compare``: strategies' maps side by side on one grid, and a scoreboard."""
from __future__ import annotations

import os
import sys

import numpy as np

from .. import validation as v
from ..signals import exit_status
from . import common as c


def add(sub):
    co = sub.add_parser("compare", help="strategies side by side on one grid: maps and a "
                                        "scoreboard",
                        description="Run every strategy's stability map on the same grid "
                                    "and string (tuned per point where it has free gains, "
                                    "by its rule otherwise; imposed: speed held) and score "
                                    "each: stable fraction, max and mean SSS, mean "
                                    "weight-on-bit, peak and RMS top-drive torque and RMS "
                                    "top-drive speed error over the steady-state window "
                                    "(docs/choices.md, compare). " + c.UNITS)
    co.add_argument("--strategies", required=True, metavar="NAME,NAME,...",
                    help=f"imposed or {c.strategy_names()}, separated by commas")
    co.add_argument("--rpm", default="40:160:10", metavar="START:STOP:N",
                    help="top-drive speeds [RPM] (default 40:160:10)")
    co.add_argument("--wob", default="100:300:10", metavar="START:STOP:N",
                    help="weights-on-bit [kN] (default 100:300:10)")
    co.add_argument("--gains", action="append", default=None,
                    metavar="STRATEGY:NAME=VALUE,...",
                    help="run STRATEGY at these gains instead of tuning it or its rule "
                         "(repeatable, one strategy each; e.g. --gains pi:Kp=3e4,Ki=1.5e4 "
                         "--gains s3:kP=1e4,kD=300,kW=1); units as in --help of simulate")
    co.add_argument("--warm-start", action="store_true",
                    help="tuned maps: seed each point with its neighbour's optimum")
    co.add_argument("--seed", type=int, default=0, help="tuning seed (default 0)")
    co.add_argument("--out", default=None, metavar="DIR",
                    help="write into folder DIR (created if missing): compare.png (the maps "
                         "side by side), compare.json and each map as map_NAME.nc")
    co.add_argument("--json", action="store_true",
                    help='print {"rpm": [...], "wob": [...], "strategies": {NAME: '
                         '{"stable_fraction", "stalled_fraction", "max_sss", "mean_sss", '
                         '"mean_wob_kn", '
                         '"peak_top_torque_knm", "rms_top_torque_knm", '
                         '"rms_speed_error_rpm", "sss": [[...]]}}}, sss[i][j] at wob[i], '
                         'rpm[j]')
    c.run_options(co)
    c.config_option(co)
    c.workers_option(co)
    c.cluster_options(co)
    co.set_defaults(func=run)


def run(a) -> int:
    from ..sweeps.compare import FIGURE_NAME, check_strategies

    # cheap checks first: bad input is reported before the numerical stack is imported
    names = check_strategies(a.strategies)
    gains = _given_gains(a.gains, names)
    v.choice("--init", a.init, ("rest", "steady"))
    rpm = v.grid_range("--rpm", a.rpm, unit="RPM", strictly_positive=True)
    wob = v.grid_range("--wob", a.wob, unit="kN", minimum=0.0)
    if a.out == "":
        raise v.InputError("--out must be a folder path, got ''")
    if a.out is not None and os.path.exists(a.out) and not os.path.isdir(a.out):
        raise v.InputError(f"--out must be a folder; {a.out} is not one")
    from ..models.parameters import tuning_from_toml
    from ..sweeps.compare import run_compare
    from ..sweeps.maps import MapInterrupted

    params = c.load_params(a.config)
    cfg = tuning_from_toml(a.config)  # the config's [tuning] serves the tuned maps
    settings = c.sim_settings(a)
    workers = c.workers_arg(a)
    try:
        with c.sweep_executor(a) as executor:
            result = run_compare(names, rpm, wob, params=params, settings=settings,
                                 init=a.init, out=a.out, workers=workers, seed=a.seed,
                                 warm_start=a.warm_start, bounds=cfg["bounds"] or None,
                                 wob_limit_mode=cfg["wob_limit"] or "saturate",
                                 gains=gains, progress=True, executor=executor)
    except MapInterrupted as e:
        sys.stderr.write(f"stickslip compare: {e}\n")
        return exit_status()
    if a.out is not None:
        result.plot(os.path.join(a.out, FIGURE_NAME))
    if a.json:
        c.print_json(result.to_json_dict())
    else:
        _print_scoreboard(result)
        if a.out is not None:
            print(f"wrote {a.out}")
    return 0


def _given_gains(items, names) -> dict:
    """``["pi:Kp=3e4,Ki=1.5e4", ...]`` (``--gains``) -> {"pi": {"Kp": 3e4, "Ki": 1.5e4}},
    each checked by its strategy."""
    from ..sweeps.compare import check_given_gains
    out = {}
    for item in items or []:
        name, sep, text = item.partition(":")
        name = name.strip()
        if not sep or not name:
            raise v.InputError(f"--gains must be STRATEGY:NAME=VALUE[,NAME=VALUE...], got "
                               f"{item!r}")
        if name in out:
            raise v.InputError(f"--gains: {name} is given twice")
        g = c.parse_gains(text)
        try:
            out.update(check_given_gains({name: g}, names))
        except v.InputError as e:
            raise v.InputError(f"--gains {name}: {e}") from None
    return out


def _print_scoreboard(result):
    """The compare's scoreboard as a table: one row per strategy."""
    from ..sweeps.compare import SCORE_KEYS
    heads = ("strategy", "stable", "stalled", "max SSS", "mean SSS", "mean WOB",
             "peak T_top", "RMS T_top", "RMS speed err")
    units = ("", "fraction", "fraction", "", "", "[kN]", "[kN m]", "[kN m]", "[RPM]")
    print("".join(f"{h:>14}" for h in heads))
    print("".join(f"{u:>14}" for u in units))
    for name, b in result.scoreboard().items():
        cells = [name] + ["-" if not np.isfinite(b[k]) else f"{b[k]:.4g}" for k in SCORE_KEYS]
        print("".join(f"{cell:>14}" for cell in cells))
    print(f"grid: {result.wob.size} wob x {result.rpm.size} rpm; over the steady-state window "
          "of every point, SSS over the points whose bit turns (docs/choices.md, compare)")
