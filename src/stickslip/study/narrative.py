"""The words of the reproduction report: every number in them is read from the run's data."""
from __future__ import annotations

import numpy as np

from ..models.systems import RPM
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
        from ..control.controllers import parameter
        g = m.gains
        rng = ", ".join(f"{k} {np.nanmin(a):.3g}…{np.nanmax(a):.3g} {parameter(k).unit}"
                        for k, a in g.items())
        text += (f" Tuned gains span {rng}; "
                 f"the cost J ranges over {np.nanmin(m['cost']):.3g}…{np.nanmax(m['cost']):.3g} rad/s.")
        div = int(np.sum(m.status == "diverged"))
        if div:
            text += f" {div} tuned point(s) diverged."
    return text


def _law_rows(law) -> list:
    return [[k, f"{val:g}", u] for k, val, u in (
        ("b0", getattr(law, "b0", float("nan")), "N·m"), ("b1", getattr(law, "b1", float("nan")), "s"),
        ("b2", getattr(law, "b2", float("nan")), "s"), ("b3", getattr(law, "b3", float("nan")), "s²"),
        ("W_cal", law.wob_calibration, "kN"))]


def _lumped_model(r: Report, params, settings):
    """The study's two-inertia string: its equations and parameters (docs/model.md §2, §4)."""
    s = params.string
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
        *_law_rows(params.bit_rock)], caption="Parameters of this run"))


def _geometry_model(r: Report, params, settings):
    """A string from geometry: the chain it is discretised into (docs/model.md §13)."""
    from ..models.modes import modes
    s = params.string
    chain = s.chain()
    m = modes(chain, "fixed", 1)
    damp = s.damping
    dval = ", ".join(f"{x:g}" for x in damp.value)
    r.add(Para(f"The string of this run is given by its geometry (docs/model.md §13): "
               f"{len(s.sections)} section(s), {s.flexible_length:g} m of flexible pipe, "
               f"discretised into a chain of {chain.elements} elements ({chain.elements + 1} "
               "lumped inertias: node 0 the top-drive, the bottom node the bit) joined by "
               "torsional spring-dampers, element stiffness GJ/L and half of each element's "
               "ρJL on each of its nodes; the bit-rock torque "
               "T_bit = −b0 (W/W_cal)(tanh(b1 w) + b2 w/(1 + b3 w²)) acts on the bottom node. "
               "The study's two-inertia figures are read on this string: the maps, the tuned "
               "gains and the linearization (the chain's Jacobian, §6.1) are of the chain. "
               "Integration: classical RK4 at a fixed step chosen per case from the chain's "
               f"highest natural frequency and the bit law's slope (at most {settings.dt_max:g} s)."))
    rows = [[f"section {i + 1}: length, OD, ID", f"{x.length:g}, {x.od:.5g}, {x.id:.5g}"
             + (" (rigid)" if x.rigid else ""), "m"] for i, x in enumerate(s.sections)]
    rows += [["top-drive inertia", f"{s.top_drive_inertia:g}", "kg·m²"],
             ["bit inertia (extra)", f"{s.bit_inertia:g}", "kg·m²"],
             ["elements", f"{chain.elements}", "–"],
             [f"damping ({damp.kind})", dval, {"modal_ratio": "–", "rayleigh": "1/s, s",
                                               "viscous_per_metre": "N·m·s/rad per m"}[damp.kind]],
             ["first mode (top held): frequency, damping ratio",
              f"{m.omega[0]:.4g}, {m.damping_ratios[0]:.4g}", "rad/s, –"],
             *_law_rows(params.bit_rock)]
    r.add(Table(["parameter", "value", "unit"], rows, caption="Parameters of this run"))


def build_report(params, settings, plan, data, maps, summary, figures, prov) -> Report:
    from ..models.parameters import DrillString
    lumped = isinstance(params.string, DrillString)
    r = Report("Active control of torsional stick-slip in a drill-string: a reproduction")
    model = ("on a two-inertia model of a 5 km drill-string: the top-drive and the "
             "bottom-hole assembly joined by a torsional spring-damper"
             if lumped else "on the string of this run's configuration, given by its pipe "
             "sections and discretised into a torsional chain")
    r.add(Para("This report is written by `stickslip reproduce`. It re-runs the study of "
               f"Ritto & Ghandchi-Tehrani {model}, "
               "with a velocity-weakening bit-rock torque. Severity is the stick-slip severity "
               "factor SSS = (w_max − w_min)/(2 w_ref) of the bit speed over the second half "
               f"of a {settings.duration:g} s run; a point is stable when SSS < {settings.stable_tol:g}."))
    r.add(Heading("Model and parameters"))
    (_lumped_model if lumped else _geometry_model)(r, params, settings)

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

    if "sensitivity" in data:
        _sensitivity_section(r, data["sensitivity"], figures["sensitivity"], tol)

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


def _sensitivity_section(r: Report, ds, figure, tol):
    """Section 5: S2 and S3 against the kW bound under both readings of the limit."""
    kws = ds["kw_bound"].values
    strats = [str(x) for x in ds["strategy"].values]
    modes = [str(x) for x in ds["wob_limit_mode"].values]
    frac, mx, kwm = (ds[k].values for k in ("stable_fraction", "max_sss", "max_tuned_kw"))
    f = 100 * ds.attrs["wob_limit"]
    n = ds["rpm"].size * ds["wob"].size
    rows = []
    for si, name in enumerate(strats):
        for mi, mode in enumerate(modes):
            for q, kw in enumerate(kws):
                rows.append([name.upper(), mode, f"{kw:g}", f"{100 * frac[si, mi, q]:.0f} %",
                             _fmt(mx[si, mi, q]), _fmt(kwm[si, mi, q])])
    r.add(Heading("5. The study's unstated choices: the kW bound and the weight-on-bit limit"))
    r.add(Para(f"The study bounds kP and kD, but says of kW only that it \"is limited so that "
               f"the actual weight-on-bit variations are smaller than 20 %\". This project reads "
               f"that by default as a saturation of the commanded weight-on-bit at ±{f:g} % of "
               f"W_ref with kW ≤ 1e3 kN·s/rad (docs/model.md §7). Below, S2 and S3 are tuned "
               f"again on every other speed and weight-on-bit of the tuned grid ({n} points) for "
               f"kW upper bounds {', '.join(f'{x:g}' for x in kws)} kN·s/rad, under that "
               f"reading (saturate) and under the other one (constrain: no clipping, a gain set "
               f"whose weight-on-bit leaves ±{f:g} % at any time of the run is infeasible)."),
          Figure(figure, "Figure 10. Stable fraction and largest SSS of tuned S2 and S3 against "
                         "the kW bound, both readings of the weight-on-bit limit; grey: S1 on "
                         "the same points."),
          Table(["strategy", "reading", "kW bound [kN·s/rad]", "stable fraction", "max SSS",
                 "largest tuned kW [kN·s/rad]"], rows,
                caption=f"Table 2. Sensitivity of S2 and S3 to the kW bound and the reading of "
                        f"the limit ({n} points; stable: SSS < {tol:g})."),
          Para(_sensitivity_paragraph(ds)))


def _sensitivity_paragraph(ds) -> str:
    """What the measured numbers mean for the study's S2-vs-S3 comparison (every number
    read from the data; the wording follows what the numbers show)."""
    kws = ds["kw_bound"].values
    frac = ds["stable_fraction"].values
    kwm = ds["max_tuned_kw"].values
    strats = [str(x) for x in ds["strategy"].values]
    modes = [str(x) for x in ds["wob_limit_mode"].values]
    s1 = ds.attrs["s1_stable_fraction"]
    i2, i3 = strats.index("s2"), strats.index("s3")
    ms, mc = modes.index("saturate"), modes.index("constrain")
    pc = lambda x: f"{100 * x:.0f} %"  # noqa: E731
    seq = lambda si, mi: " → ".join(pc(x) for x in frac[si, mi])  # noqa: E731
    text = (f"With the limit saturated, S2's stable fraction goes {seq(i2, ms)} as the kW bound "
            f"rises from {kws[0]:g} to {kws[-1]:g} kN·s/rad (S1 on the same points: {pc(s1)}), "
            f"S3's {seq(i3, ms)}. Read as a constraint, S2 gives {seq(i2, mc)} and S3 "
            f"{seq(i3, mc)}; the tuned kW then never exceeds {np.nanmax(kwm[:, mc]):.3g} "
            "kN·s/rad whatever the bound. ")
    # from rest the feedback speed starts at zero: the command starts at W_ref − kW w_ref,
    # so a feasible kW is at most f W_ref / w_ref, whose largest value on the grid is this
    f_lim = ds.attrs["wob_limit"]
    start_cap = f_lim * float(ds["wob"].max()) / (float(ds["rpm"].min()) * RPM)
    if np.nanmax(kwm[:, mc]) <= start_cap * (1 + 1e-9):
        text += (f"That is the start from rest: the feedback speed starts at zero, so the "
                 f"command starts at W_ref − kW w_ref, and kW w_ref ≤ {100 * f_lim:g} % of W_ref "
                 f"allows at most {start_cap:.3g} kN·s/rad on this grid. ")
    s2_gain = frac[i2, ms, -1] - frac[i2, ms, 0]
    s2_con = np.nanmax(frac[i2, mc]) - s1
    if s2_gain > 0.1 and s2_con <= 0.05:
        text += ("S2's advantage over S1 is therefore a product of the reading: it exists only "
                 "when a large kW is allowed and the weight-on-bit is clipped, i.e. when the "
                 "feedback acts as a bang-bang switch of ±20 % of the weight-on-bit. ")
    elif s2_gain > 0.1:
        text += "S2 gains from a larger kW bound under both readings. "
    else:
        text += "S2 hardly depends on the kW bound. "
    best3 = np.nanmin(frac[i3] - frac[i2])  # S3's smallest lead over S2, cell by cell
    if np.all(frac[i3] >= frac[i2] - 1e-12):
        text += ("S3 stabilises at least as many points as S2 at every bound under both "
                 "readings, so the study's ranking of S3 above S2 does not rest on the "
                 "unstated choices")
        text += (f" (its smallest lead, at equal bound and reading, is {100 * best3:.0f} "
                 "percentage points)."
                 if best3 > 0 else "; how far ahead it is does.")
    else:
        worse = [f"{kws[q]:g} ({modes[mi]})" for mi in range(len(modes))
                 for q in range(len(kws)) if frac[i3, mi, q] < frac[i2, mi, q]]
        text += ("S3 is behind S2 at kW bound(s) " + ", ".join(worse) + ", so the ranking of "
                 "the two strategies depends on the unstated choices.")
    return text
