"""The words of the reproduction report: every number in them is read from the run's data."""
from __future__ import annotations

import numpy as np

from .models import RPM
from .report import Figure, Heading, Para, Report, Table

LABELS = {"imposed": "Imposed speed, from rest", "imposed_steady": "Imposed speed, from steady",
          "linear": "Linearized, imposed speed", "s1": "S1, fixed initial guess",
          "s1_warm": "S1, warm start", "s2": "S2", "s3": "S3", "s4": "S4"}


def _fmt(x, nd=3):
    return "–" if x is None or not np.isfinite(x) else f"{x:.{nd}g}"


def _stable_speeds(m, stable):
    """Per weight-on-bit, the lowest stable top-drive speed (or None)."""
    out = []
    for i, W in enumerate(m.wob):
        j = np.nonzero(stable[i])[0]
        out.append((W, m.rpm[j[0]] if j.size else None))
    return out


def _map_paragraph(key, m, tol) -> str:
    n = m.sss.size if m.method != "linear" else m.max_real_eig.size
    stable = m.stable()
    frac = stable.mean()
    if m.method == "linear":
        e = m.max_real_eig
        i, j = np.unravel_index(np.nanargmax(e), e.shape)
        text = (f"{int(stable.sum())} of {n} grid points ({100 * frac:.0f} %) have every "
                f"eigenvalue of the linearization in the left half-plane. The largest real part, "
                f"{e[i, j]:.3g} 1/s, is at {m.rpm[j]:.4g} RPM and {m.wob[i]:.4g} kN.")
    else:
        s = m.sss
        i, j = np.unravel_index(np.nanargmax(s), s.shape)
        text = (f"{int(stable.sum())} of {n} grid points ({100 * frac:.0f} %) are stable "
                f"(SSS < {tol:g}, the bit turning); the largest severity, SSS = {s[i, j]:.3g}, "
                f"is at {m.rpm[j]:g} RPM and {m.wob[i]:g} kN.")
        stalled = int(np.sum(m.status == "stalled"))
        if stalled:
            text += (f" At {stalled} point(s) the bit stalled (mean speed over the window "
                     "below the stick threshold): not stable, the worst case.")
    lows = _stable_speeds(m, stable)
    parts = [f"{W:.4g} kN: {'none' if r is None else f'{r:.4g} RPM'}" for W, r in
             (lows[0], lows[len(lows) // 2], lows[-1])]
    text += " Lowest stable top-drive speed by weight-on-bit — " + "; ".join(parts) + "."
    if m.tuned:
        g = m.gains
        rng = ", ".join(f"{k} {np.nanmin(a):.3g}…{np.nanmax(a):.3g}" for k, a in g.items())
        text += (f" Tuned gains span {rng} (kP in N·m/rad, kD in N·m·s/rad, kW in kN·s/rad); "
                 f"the cost J ranges over {np.nanmin(m['cost']):.3g}…{np.nanmax(m['cost']):.3g} rad/s.")
        div = int(np.sum(m.status == "diverged"))
        if div:
            text += f" {div} tuned point(s) diverged."
    return text


def build_report(params, settings, plan, data, maps, summary, figures, prov) -> Report:
    s, law = params.string, params.bit_rock
    r = Report("Active control of torsional stick-slip in a drill-string: a reproduction")
    r.add(Para("This report is written by `stickslip reproduce`. It re-runs the study of "
               "Ritto & Ghandchi-Tehrani on a two-inertia model of a 5 km drill-string: the "
               "top-drive and the bottom-hole assembly joined by a torsional spring-damper, "
               "with a velocity-weakening bit-rock torque. Severity is the stick-slip severity "
               "factor SSS = (w_max − w_min)/(2 w_ref) of the bit speed over the second half "
               f"of a {settings.duration:g} s run; a point is stable when SSS < {settings.stable_tol:g}."))
    r.add(Heading("Model and parameters"))
    r.add(Para("Equations of motion: I0 th0'' + k (th0 − thb) + c (th0' − thb') = T_top and "
               "I thb'' + k (thb − th0) + c (thb' − th0') = T_bit, with "
               "T_bit = −b0 (W/W_cal)(tanh(b1 w) + b2 w/(1 + b3 w²)). Integration: classical "
               "RK4 at a fixed step chosen per case from the Jacobian's spectral radius "
               f"(at most {settings.dt_max:g} s), verified against scipy at tight tolerance."))
    r.add(Table(["parameter", "value", "unit"], [
        ["I (bit / BHA inertia)", f"{s.inertia_bit:g}", "kg·m²"],
        ["I0 (top-drive inertia)", f"{s.inertia_top:g}", "kg·m²"],
        ["k (pipe stiffness)", f"{s.stiffness:.5g}", "N·m/rad"],
        ["c (pipe damping)", f"{s.damping:.5g}", "N·m·s/rad"],
        ["wn, xi", f"{s.natural_frequency:.4g}, {s.damping_ratio:.4g}", "rad/s, –"],
        *[[k, f"{val:g}", u] for k, val, u in (
            ("b0", getattr(law, "b0", float("nan")), "N·m"), ("b1", getattr(law, "b1", float("nan")), "s"),
            ("b2", getattr(law, "b2", float("nan")), "s"), ("b3", getattr(law, "b3", float("nan")), "s²"),
            ("W_cal", law.wob_calibration, "kN"))]], caption="Parameters of this run"))

    r.add(Heading("1. Bit-rock interaction"))
    bt = data["bit_rock"]
    w = bt["bit_speed"].values
    t245 = -bt["bit_torque"].sel(wob=245.0).values
    k_peak = int(np.argmax(t245))
    r.add(Figure(figures["bit_rock"], "Figure 1. Bit-rock torque vs bit speed at several weights-on-bit."),
          Para(f"The torque rises steeply from zero to a peak of {t245[k_peak] / 1e3:.3g} kN·m at "
               f"{w[k_peak] / RPM:.3g} RPM (245 kN) and then falls with speed towards "
               f"{t245[-1] / 1e3:.3g} kN·m at {w[-1] / RPM:.0f} RPM: the velocity weakening that "
               "feeds stick-slip. It scales linearly with the weight-on-bit."))

    r.add(Heading("2. Bit speed under an imposed top-drive speed"))
    ts = data["time_series"]
    desc = "; ".join(f"{rp:g} RPM: SSS = {sv:.3g}" + (f", period {p:.3g} s" if np.isfinite(p) else "")
                     for rp, sv, p in zip(ts["rpm"].values, ts["sss"].values, ts["period_s"].values))
    r.add(Figure(figures["time_series"], "Figure 2. Bit speed vs time at 60, 100 and 140 RPM, 245 kN, from rest."),
          Para(f"From rest, with the top-drive speed held exactly ({desc}). A severity near 2 or "
               "more means the bit spends part of each cycle nearly stopped and then spins at "
               "several times the top-drive speed."))

    tol = settings.stable_tol
    fig_no = {"imposed": "3", "imposed_steady": "4", "linear": "5", "s1": "6a", "s1_warm": "6b",
              "s2": "7", "s3": "8", "s4": "9"}
    intro = {
        "imposed": "Stability map with the top-drive speed imposed, every run starting from rest (the study's worst case).",
        "imposed_steady": f"The same map started from the steady rotation with the bit speed raised by {100 * settings.perturbation:g} %: it shows local stability.",
        "linear": "Sign of the largest real part of the eigenvalues of the model linearized about the steady rotation.",
        "s1": "S1: PD control of the top-drive speed, gains tuned at every point from the fixed initial guess (kP, kD) = (1e4, 100) plus seeded starts.",
        "s1_warm": "S1 again, each point seeded with its neighbour's optimum (warm start).",
        "s2": "S2: S1 plus weight-on-bit feedback from the top-drive speed.",
        "s3": "S3: S1 plus weight-on-bit feedback from the bit speed.",
        "s4": "S4: PD on top-drive and bit angles and speeds plus S3's weight-on-bit law.",
    }
    r.add(Heading("3. Stability maps"))
    for key in ("imposed", "imposed_steady", "linear", "s1", "s1_warm", "s2", "s3", "s4"):
        if key not in maps:
            continue
        m = maps[key]
        r.add(Heading(f"Figure {fig_no[key]}: {LABELS[key]}", 3),
              Figure(figures[key], f"Figure {fig_no[key]}. {LABELS[key]}."),
              Para(intro[key] + " " + _map_paragraph(key, m, tol)))
    if "imposed_steady" in maps and "linear" in maps:
        a = maps["imposed_steady"].stable()
        b = maps["linear"].stable()
        if a.shape == b.shape:
            r.add(Para(f"The steady-start map and the linearized map agree on {100 * np.mean(a == b):.0f} % "
                       "of the grid points."))

    r.add(Heading("4. Summary"))
    rows = []
    for key in ("imposed", "imposed_steady", "linear", "s1", "s1_warm", "s2", "s3", "s4"):
        d = summary["strategies"].get(key)
        if d is None:
            continue
        gr = d.get("gain_ranges", {})
        rows.append([LABELS[key], _fmt(d.get("max_sss")), f"{100 * d['stable_fraction']:.0f} %",
                     "; ".join(f"{k}: {a:.3g}…{b:.3g}" for k, (a, b) in gr.items()) or "–"])
    r.add(Table(["map", "max SSS", "stable fraction", "tuned gain ranges"], rows,
                caption="Table 1. Per strategy: largest SSS over the map, stable fraction "
                        "(linear: all eigenvalues in the left half-plane), range of each tuned gain."))

    r.add(Heading("Provenance"))
    tm = prov["timings_s"]
    r.add(Para(f"stickslip {prov['version']}, Python {prov['python']} on {prov['machine']}; seed "
               f"{prov['seed']}; {'quick' if prov['quick'] else 'full'} run: imposed and linear maps "
               f"on a {len(plan.rpm)} × {len(plan.wob)} grid, tuned maps on "
               f"{len(plan.tuned_rpm)} × {len(plan.tuned_wob)} (RPM × kN). Parameters as in the table above; "
               f"horizon {settings.duration:g} s, window from {settings.window:g} s."),
          Table(["stage", "time [s]", "note"],
                [[k, f"{t:.1f}", "computed by an earlier run, reused" if k in prov["reused"] else ""]
                 for k, t in tm.items()] + [["total", f"{sum(tm.values()):.1f}", ""]],
                caption="Time taken per stage on this machine"))
    return r
