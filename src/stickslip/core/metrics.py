"""Severity metrics (docs/model.md §6).

``SSS = (w_max - w_min) / (2 w_ref)`` over the steady-state window; the stick fraction is
the share of the window with ``|thb'| < stick_threshold * w_ref``; the period is the mean
interval between upward crossings of ``w_ref`` by the bit speed in the window, reported only
for a limit cycle (SSS at or above the stability tolerance). A run is ``stalled`` when the
bit's mean speed over the window is below the stick threshold (it hardly turns); its SSS
is small, but it is the worst case, not a stable one (:func:`is_stable`).

The engine computes these on the fly; the functions below compute them from a recorded time
series, for users' own data and as an independent check of the engine.
"""
from __future__ import annotations

import math

import numpy as np


def sss(t, w, w_ref, window_start):
    """Stick-slip severity of bit speeds ``w`` [rad/s] at times ``t`` [s]."""
    t = np.asarray(t)
    m = t >= window_start
    if not m.any():
        raise ValueError("window_start is after the last sample")
    ww = np.asarray(w)[m]
    return (ww.max() - ww.min()) / (2.0 * w_ref)


def stick_fraction(t, w, threshold, window_start):
    """Share of the window (by time) with ``|w|`` below ``threshold`` [rad/s]."""
    t = np.asarray(t)
    m = t >= window_start
    tt, ww = t[m], np.asarray(w)[m]
    stuck = (np.abs(ww[1:]) < threshold).astype(float)
    return float(np.sum(stuck * np.diff(tt)) / (tt[-1] - tt[0]))


def upward_crossings(t, w, level):
    """Times where ``w`` crosses ``level`` upwards (linear interpolation)."""
    t, w = np.asarray(t), np.asarray(w)
    i = np.nonzero((w[:-1] < level) & (w[1:] >= level))[0]
    return t[i] + (level - w[i]) / (w[i + 1] - w[i]) * (t[i + 1] - t[i])


def oscillation_period(t, w, w_ref, window_start):
    """Mean interval [s] between upward crossings of ``w_ref`` by ``w`` from
    ``window_start``; NaN with fewer than two."""
    tc = upward_crossings(t, w, w_ref)
    tc = tc[tc >= window_start]
    return float(np.mean(np.diff(tc))) if tc.size >= 2 else float("nan")


#: the statuses a run can end in (stickslip.engine.kernel's, as names)
STATUSES = ("ok", "settled", "periodic", "diverged", "exceeded", "stalled", "infeasible")


def summarize(out, status, w_ref, settings):
    """Per-case metrics from the engine's named outputs ``out`` and status names
    (arrays, SI except where named)."""
    status = np.asarray(status).astype(str)
    wmin, wmax = out["wmin"], out["wmax"]
    # an infeasible run (the weight-on-bit constraint broken) stopped early: no metrics
    ok = (status != "diverged") & (status != "infeasible")
    s = np.where(ok, (wmax - wmin) / (2.0 * w_ref), np.nan)
    window = out["window"]
    stick = np.where(ok & (window > 0), out["stick"] / np.where(window > 0, window, 1), np.nan)
    period = np.where(ok & (s >= settings.stable_tol), out["period"], np.nan)
    rms = np.where(ok, np.sqrt(out["e2"] / settings.duration), np.nan)
    return {
        "sss": s,
        "stick_fraction": stick,
        "period_s": period,
        "bit_rpm_min": np.where(ok, wmin / np.pi * 30.0, np.nan),
        "bit_rpm_max": np.where(ok, wmax / np.pi * 30.0, np.nan),
        "bit_rpm_mean": np.where(ok, out["wmean"] / np.pi * 30.0, np.nan),
        "rms_top_error": rms,            # rad/s, RMS of (w_ref - th0') over the horizon
        "bit_range": np.where(ok, wmax - wmin, np.nan),  # rad/s, over the window
        "wob_excursion": out["wob_excursion"],  # max |W - W_ref| / W_ref over the run
        **window_scores(out, ok),
        "status": status,
    }


#: the scoreboard's per-run numbers over the steady-state window (interface units), from
#: the engine's window functionals (stickslip.engine.kernel)
WINDOW_SCORES = ("peak_top_torque_knm", "rms_top_torque_knm", "mean_wob_kn",
                 "rms_speed_error_rpm")


def window_scores(out, ok) -> dict:
    """Over the steady-state window: the peak and RMS top-drive torque [kN·m], the mean
    weight-on-bit [kN] and the RMS top-drive speed error ``w_ref - th0'`` [RPM]; NaN for a
    run without metrics (``ok`` False) or without a window. The peak of a settled run is an
    upper bound (the settle test's linear bound); the RMS speed error is the window's, not
    the tuning cost's whole-run ``rms_top_error``."""
    window = out["window"]
    good = ok & (window > 0)
    span = np.where(good, window, 1.0)

    def where(x):
        return np.where(good, x, np.nan)

    return {"peak_top_torque_knm": where(out["peak_top_torque"] / 1e3),
            "rms_top_torque_knm": where(np.sqrt(out["top_torque2"] / span) / 1e3),
            "mean_wob_kn": where(out["wob_integral"] / span / 1e3),
            "rms_speed_error_rpm": where(np.sqrt(out["e2_window"] / span) * 30.0 / np.pi)}


def is_stable(sss, status, stable_tol):
    """Stable: SSS below ``stable_tol`` and the bit turning (not ``stalled``); NaN (diverged)
    and ``infeasible`` (weight-on-bit constraint broken) are not stable. Arrays of SSS and
    status names broadcast."""
    s = np.asarray(sss, dtype=float)
    st = np.asarray(status)
    return np.isfinite(s) & (s < stable_tol) & (st != "stalled") & (st != "infeasible")


def verdict(sss, status, stable_tol: float) -> str:
    """One run's verdict, a word: ``infeasible`` (the weight-on-bit constraint broken),
    ``stalled`` (a stalled bit is never called stable), ``undefined`` (diverged, or no SSS),
    else ``stable`` (SSS below ``stable_tol``) or ``stick-slip``."""
    if status in ("infeasible", "stalled"):
        return status
    if status == "diverged" or sss is None or not math.isfinite(sss):
        return "undefined"
    return "stable" if sss < stable_tol else "stick-slip"


def energy_terms(run, params) -> dict:
    """Energy budget [J] of a recorded run (Simpson sums over its samples):
    ``w_in`` work of the top-drive torque, ``d_c`` dissipated in the pipe damping, ``w_bit``
    work done against the rock, ``d_e`` change of kinetic + spring energy. They balance:
    ``w_in = d_c + w_bit + d_e`` to within integration error (see :func:`energy_residual`)."""
    from scipy.integrate import simpson

    if getattr(run, "node_speed", None) is not None and run.node_speed.shape[0] > 2:
        return _chain_energy_terms(run, params.chain())
    s = params.string
    t, S = run.t, run.series
    w0, wb, tw = S["top_speed"], S["bit_speed"], S["twist"]
    e = 0.5 * s.inertia_top * w0 ** 2 + 0.5 * s.inertia_bit * wb ** 2 + 0.5 * s.stiffness * tw ** 2
    return {"w_in": float(simpson(S["top_torque"] * w0, x=t)),
            "d_c": float(simpson(s.damping * (w0 - wb) ** 2, x=t)),
            "w_bit": float(-simpson(S["bit_torque"] * wb, x=t)),
            "d_e": float(e[-1] - e[0])}


def _chain_energy_terms(run, chain) -> dict:
    """:func:`energy_terms` of an N-node chain: kinetic energy of every node, spring energy
    of every element, dissipation in the element (relative) and absolute damping."""
    from scipy.integrate import simpson

    t, S = run.t, run.series
    w, tw = run.node_speed, run.element_twist
    e = 0.5 * (chain.inertia[:, None] * w ** 2).sum(axis=0) \
        + 0.5 * (chain.stiffness[:, None] * tw ** 2).sum(axis=0)
    diss = (chain.damping[:, None] * np.diff(w, axis=0) ** 2).sum(axis=0) \
        + (chain.absolute_damping[:, None] * w ** 2).sum(axis=0)
    return {"w_in": float(simpson(S["top_torque"] * w[0], x=t)),
            "d_c": float(simpson(diss, x=t)),
            "w_bit": float(-simpson(S["bit_torque"] * w[-1], x=t)),
            "d_e": float(e[-1] - e[0])}


def energy_residual(terms: dict) -> float:
    """``w_in - d_c - w_bit - d_e`` [J]: zero for an exact solution."""
    return terms["w_in"] - terms["d_c"] - terms["w_bit"] - terms["d_e"]
