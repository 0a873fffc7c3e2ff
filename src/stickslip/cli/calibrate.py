"""``stickslip calibrate``: the bit-rock law and the string fitted to a measured log."""
from __future__ import annotations

from . import common as c


def add(sub):
    ca = sub.add_parser("calibrate", help="fit the bit-rock law and the string to a log",
                        description="Fit the model to a log: the bit-rock law to torque on bit "
                                    "vs bit speed over the slip phases, the string by "
                                    "regression of the bit equation and by simulation "
                                    "matching of SSS and period. Needs time, bit_speed, "
                                    "bit_torque and wob (or --wob); uses top_speed. " + c.UNITS)
    c.log_options(ca)
    ca.add_argument("--law", default="tanh_rational", help="tanh_rational (or tanh; default) or viscous")
    ca.add_argument("--wob", type=float, default=None,
                    help="weight-on-bit [kN] when the log has no wob channel")
    ca.add_argument("--out", default=None, metavar="FILE.toml",
                    help="write the calibrated parameters (a --config file)")
    ca.add_argument("--json", action="store_true", help="print the calibration as JSON")
    ca.add_argument("--plot", default=None, metavar="FILE.png",
                    help="write the fitted law over the data and the model beside the log")
    c.config_option(ca)
    ca.set_defaults(func=run)


def run(a) -> int:
    from ..analysis import calibrate

    c.check_outputs((a.out, "--out"), (a.plot, "--plot"),
                    inputs=[(a.file, "FILE"), (a.config, "--config")])
    params = c.load_params(a.config)
    log = c.load_log(a)
    r = calibrate(log, a.window, law=a.law, wob=a.wob, params=params,
                  despike_method=a.despike)
    c.print_mapping(log, a)
    d = r.to_dict()
    if a.json:
        c.print_json(d)
    else:
        _print_text(d)
    if a.out:
        r.write_toml(a.out)
        if not a.json:
            print(f"wrote {a.out}")
    if a.plot:
        r.plot(a.plot)
    return 0


def _num(x) -> str:
    return "-" if x is None else f"{x:.4g}"


def _print_text(d):
    print(f"bit-rock law {d['bit_rock']['law']} at {d['wob_calibration_kn']:.4g} kN "
          f"(RMSE {d['fit']['rmse']:.4g} N·m, R² {d['fit']['r2']:.4f}, "
          f"{d['fit']['samples']} slip samples, {d['fit']['excluded']} stuck excluded):")
    for k, x in d["bit_rock"].items():
        if k != "law":
            err = "at its bound" if x["stderr"] is None else f"± {x['stderr']:.2g}"
            print(f"  {k} = {x['value']:.6g} {err}")
    s = d["string"]
    if s.get("geometry"):
        print(f"string from geometry ({s['elements']} elements): first mode (top held) "
              f"{s['natural_frequency']:.4g} rad/s, modal damping ratio "
              f"{s['modal_ratio']:.4g} fitted (from {s['start_modal_ratio']:.4g})")
    else:
        print(f"string: inertia {s['inertia_bit']:.4g} kg·m², natural frequency "
              f"{s['natural_frequency']:.4g} rad/s, damping ratio {s['damping_ratio']:.4g}")
    m = d["match"]
    print(f"match at {d['rpm']:.4g} RPM, {d['wob_kn']:.4g} kN: SSS {_num(m['sss_measured'])} "
          f"measured / {_num(m['sss_model'])} model; period {_num(m['period_measured_s'])} / "
          f"{_num(m['period_model_s'])} s ({m['candidates']} candidates simulated)")
    for n in d["notes"]:
        print(f"note: {n}")
    for n in d["warnings"]:
        print(f"warning: {n}")
