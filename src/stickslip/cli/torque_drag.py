"""``stickslip torque-drag``: hook load and surface torque of a string in a deviated well."""
from __future__ import annotations

from .. import validation as v
from . import common as c


def add(sub):
    o = sub.add_parser("torque-drag", help="hook load and surface torque in a deviated well "
                                          "(soft-string torque and drag)",
                       description="Torque and drag of the [string] in the [well] of --config "
                                   "(soft-string model, docs/model.md §17.2): hook load [kN] "
                                   "tripping in and out and rotating off and on bottom, "
                                   "surface torque [kN·m] rotating, and profiles of tension "
                                   "[kN], torque [kN·m] and normal force [kN/m] along "
                                   "measured depth [m].")
    o.add_argument("--config", required=True, metavar="FILE.toml",
                   help="a [string] of [[string.section]] entries, a [well] with its survey "
                        "and mud_density [kg/m³], and [contact] friction")
    o.add_argument("--wob", type=float, default=100.0,
                   help="weight-on-bit on bottom [kN] (default 100)")
    o.add_argument("--rpm", type=float, default=60.0,
                   help="top-drive speed on bottom [RPM] (default 60): the bit torque is the "
                        "[bit_rock] law's at this speed and --wob")
    o.add_argument("--json", action="store_true",
                   help='print {"rotating_off_bottom": {"surface_torque_knm", "hook_load_kn"}, '
                        '"rotating_on_bottom": {...}, "tripping_in": {"hook_load_kn"}, '
                        '"tripping_out": {...}, "profiles": {"md_m", "tension_kn", '
                        '"torque_knm", "normal_force_kn_per_m"}}')
    o.add_argument("--plot", default=None, metavar="FILE.png",
                   help="write tension, torque and normal force against measured depth")
    o.set_defaults(func=run)


def run(a) -> int:
    from pathlib import Path

    from ..models.parameters import Parameters, read_config
    from ..models.systems import RPM
    from ..models.strings import GeometryString
    from ..models.torque_drag import torque_drag
    from ..models.well import Well

    wob = v.positive("--wob", a.wob, unit="kN", allow_zero=True)
    rpm = v.positive("--rpm", a.rpm, unit="RPM")
    c.check_outputs((a.plot, "--plot"), inputs=[(a.config, "--config")])
    data, p = read_config(a.config)
    source = f"config {p.name}"
    well = Well.from_dict(data, source, folder=p.parent)
    params = Parameters.from_dict({k: x for k, x in data.items() if k not in ("well", "contact")},
                                  source)
    if not isinstance(params.string, GeometryString):
        raise v.ConfigError(f"{source}: torque-drag needs a [string] of [[string.section]] "
                            "entries (pipe geometry), not the lumped string")
    # the torque the bit takes from the string (the law's torque on the bit opposes rotation)
    tob = abs(float(params.bit_rock.torque(rpm * RPM, wob))) if wob > 0 else 0.0
    r = torque_drag(params.string, well, wob=wob, tob=tob)
    if a.json:
        c.print_json(r.to_json_dict())
    else:
        _print_text(r, Path(a.config).name)
    if a.plot:
        r.plot(a.plot)
    return 0


def _print_text(r, name):
    p = r.profiles
    print(f"{name}: soft-string torque and drag; on bottom WOB {r.wob:g} kN, bit torque "
          f"{r.tob / 1e3:.4g} kN·m")
    print(f"{'operation':<22}{'hook load kN':>14}{'surface torque kN·m':>22}")
    for op in ("tripping_out", "tripping_in", "rotating_off_bottom", "rotating_on_bottom"):
        torque = f"{p[op].surface_torque_knm:>22.4g}" if op.startswith("rotating") else ""
        print(f"{op.replace('_', ' '):<22}{p[op].hook_load_kn:>14.5g}{torque}")
