"""``stickslip analyze``: the stick-slip severity of a measured log."""
from __future__ import annotations

from . import common as c


def add(sub):
    an = sub.add_parser("analyze", help="stick-slip severity of a measured log",
                        description="Measure the stick-slip of a log: SSS, stick fraction, "
                                    "period (crossings and spectrum), mean speeds, WOB and "
                                    "torque. Needs a time and a bit_speed channel; uses "
                                    "top_speed (the SSS reference), wob and bit_torque when "
                                    "present. " + c.UNITS)
    c.log_options(an)
    an.add_argument("--every", type=float, default=None, metavar="SECONDS",
                    help="also report the metrics on consecutive windows of SECONDS")
    an.add_argument("--json", action="store_true", help="print the metrics as JSON")
    an.add_argument("--plot", default=None, metavar="FILE.png",
                    help="write time series, severity over time and torque vs bit speed")
    an.add_argument("--csv", default=None, metavar="FILE.csv",
                    help="write the metrics (per window with --every) as CSV")
    an.set_defaults(func=run)


def run(a) -> int:
    from ..analysis import analyze

    c.check_outputs((a.plot, "--plot"), (a.csv, "--csv"), inputs=[(a.file, "FILE")])
    log = c.load_log(a)
    r = analyze(log, a.window, every=a.every, despike_method=a.despike)
    c.print_mapping(log, a)
    if a.json:
        c.print_json(r.to_dict())
    else:
        _print_text(r)
    if a.csv:
        r.write_csv(a.csv)
    if a.plot:
        r.plot(a.plot)
    return 0


def _num(x, fmt) -> str:
    return "-" if x is None else format(x, fmt)


def _print_text(r):
    d = r.to_dict()
    print(f"window {d['t_start']:g} to {d['t_end']:g} s ({d['samples']} samples, "
          f"gaps {d['gap_s']:.3g} s); despike {d['despike']}: "
          + ", ".join(f"{k} {n}" for k, n in d["spikes_removed"].items()) + " replaced")
    print(f"SSS = {d['sss']:.4f} (reference {d['reference_rpm']:.2f} RPM, "
          f"{d['sss_reference']}), stick fraction {d['stick_fraction']:.3f}")
    print(f"period {_num(d['period_s'], '.3f')} s (crossings), "
          f"{_num(d['spectral_period_s'], '.3f')} s (spectrum)")
    print(f"bit speed mean {d['bit_rpm_mean']:.1f}, min {d['bit_rpm_min']:.1f}, "
          f"max {d['bit_rpm_max']:.1f} RPM")
    for w in r.windows:
        short = "  (fewer than two cycles in the window)" \
            if w["period_s"] is None and w["sss"] >= d["stable_tol"] else ""
        print(f"  {w['t_start']:9.2f}-{w['t_end']:9.2f} s  SSS {w['sss']:.4f}  stick "
              f"{w['stick_fraction']:.3f}  period {_num(w['period_s'], '.3f')} s{short}")
