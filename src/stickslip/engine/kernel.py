"""The time loop: one case from its initial state to its horizon or an early exit
(docs/model.md §13.7), and the batch entry point that runs a range of cases.

Per case the loop accumulates, over the steady-state window, the bit speed's extremes,
the stick time, the mean bit speed and the scoreboard's functionals of the top-drive torque
and the weight-on-bit (:class:`Window`); over the whole run the tuning cost's integral
``e2`` of ``(w_ref - th0')^2`` and the weight-on-bit's largest excursion; the period from
the upward crossings of ``w_ref`` by the bit speed (:class:`Section`). It ends a case early:

* ``settled``: at a linearly stable equilibrium, ``kappa |d| <= settle_tol`` (held for
  ``settle_hold`` s), ``d`` the deviation in scaled coordinates over w_ref, ``kappa`` the
  condition number of the Jacobian's eigenvectors there: for the linearisation ``|d(t)| <=
  kappa |d(t_exit)|`` later, so the window's extremes lie within ``w_ref settle_tol`` of
  ``w_ref``; they are widened by that bound, and the rest of the window is added at the
  equilibrium's torque and weight-on-bit (the peak torque raised by its linear bound).
* ``periodic``: two successive returns to the section ``thb' = w_ref`` agree with the
  previous one to ``cycle_tol`` in period and state: whole periods are skipped by advancing
  the clock and adding each skipped cycle's sums; the run continues to the exact horizon.
* ``diverged``: the state became non-finite or a node's speed exceeded 1e9 rad/s.
* ``exceeded``: (tuning's cost cutoff) the cost's running lower bound passed the cutoff.
* ``stalled``: an ``ok`` or ``periodic`` run whose bit's mean speed over the window is
  below the stick threshold.
* ``infeasible``: (the weight-on-bit limit read as a constraint) the command left the band.
* ``pending``: (internal) a case whose settle test was deferred came within the tolerance;
  it runs again with its true kappa (:mod:`stickslip.engine.run`).

Everything is SI. The layout of the outputs (:data:`OUT`) is this package's own.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from ..parts.base import HOT, deref, ref, take
from ..parts.controllers import angle_free, held
from ..parts.strings import nodes
from ..parts.wob import excursion, infeasible_above, settled_excursion
from .loop import rhs, signals
from .cache import entry
from .steppers import adaptive, begin, step, taken

#: outputs per case, by name (their order in the kernel's output rows)
OUT = ("wmin", "wmax", "stick", "window", "e2", "period", "t_stop", "steps", "bit_range_t",
       "wmean", "wob_excursion", "peak_top_torque", "top_torque2", "wob_integral",
       "e2_window")
(O_WMIN, O_WMAX, O_STICK, O_WINDOW, O_E2, O_PERIOD, O_TSTOP, O_STEPS, O_BITRANGE_T,
 O_WMEAN, O_WEXC, O_TPEAK, O_T2, O_WINT, O_E2W) = range(len(OUT))
STATUS = ("ok", "settled", "periodic", "diverged", "exceeded", "stalled", "infeasible",
          "pending")
ST_OK, ST_SETTLED, ST_PERIODIC, ST_DIVERGED, ST_EXCEEDED, ST_STALLED, ST_INFEASIBLE, \
    ST_PENDING = range(len(STATUS))
#: Case.exits bits; Case.settle: 0 off, 1 armed, 2 deferred (kappa 1 until resolved)
EXIT_SETTLE, EXIT_CYCLE = 1, 2
SETTLE_PENDING = 2
#: a node speed beyond this [rad/s] is a diverged run (so no SSS beyond it / w_ref)
DIVERGED_SPEED = 1e9
#: recorded channels (then every node's speed and angle, then the controller's states)
CHANNELS = ("top_speed", "bit_speed", "twist", "top_torque", "wob", "bit_torque")
NCH = len(CHANNELS)


class Window(NamedTuple):
    """The steady-state window's functionals so far (a step counts when it ends in it)."""

    wmin: float     # bit speed extremes [rad/s]
    wmax: float
    span: float     # its length so far [s]
    stick: float    # time with |bit speed| below the threshold [s]
    tpeak: float    # largest |T_top| at the step points [N·m]
    t2: float       # integral of T_top^2 (trapezoids)
    wint: float     # integral of W
    e2w: float      # the window's share of e2
    started: bool   # whether a step point lies in it yet
    angle1: float   # the bit's deviation angle at the first one [rad]
    t1: float       # its time [s]


class Cycle(NamedTuple):
    """The sums since the last return to the section (a cycle's, once it closes)."""

    e2: float
    stick: float
    t: float
    lo: float       # bit speed range over the cycle
    hi: float
    t2: float       # these three from the interpolated crossing (over exactly a period)
    w: float
    e2w: float


class Section(NamedTuple):
    """The returns to the Poincaré section ``thb' = w_ref`` (upward)."""

    n_win: int       # crossings in the window
    t_first: float   # the window's first and last crossing [s]
    t_last: float
    have_prev: bool
    prev_period: float
    t_prev: float    # the last crossing (after skipped periods: the same phase)
    n_agree: int     # successive agreeing returns


# --- exit criteria and functionals (each unit-tested: tests/test_exit_functions.py) ----------

@njit(**HOT)
def hermite(y0, f0, y1, f1, h, s):
    s2 = s * s
    s3 = s2 * s
    return ((2 * s3 - 3 * s2 + 1) * y0 + (s3 - 2 * s2 + s) * h * f0
            + (-2 * s3 + 3 * s2) * y1 + (s3 - s2) * h * f1)


@njit(**HOT)
def in_window(t_new, t_win, dt):
    """Whether the step ending at ``t_new`` lies in the steady-state window."""
    return t_new >= t_win - 1e-9 * dt


@njit(**HOT)
def mean_period(t_first_win, t_last_win, n_cross_win):
    """Mean interval between the window's upward crossings (NaN below two crossings)."""
    if n_cross_win < 2:
        return np.nan
    return (t_last_win - t_first_win) / (n_cross_win - 1)


@njit(**HOT)
def cycles_agree(n_agree, diff, period, p_prev_period, cycle_tol):
    """Successive agreeing returns to the section: state within ``cycle_tol`` (of the
    cycle's bit-speed range) and the same period; 0 when they disagree."""
    same_period = p_prev_period > 0 and abs(period - p_prev_period) <= cycle_tol * period
    if diff <= cycle_tol and same_period:
        return n_agree + 1
    return 0


@njit(**HOT)
def whole_periods(t_until, t_new, period):
    """Whole periods that fit between ``t_new`` and ``t_until`` (never past it)."""
    return math.floor((t_until - t_new) / period)


@njit(**HOT)
def skip_periods(t_prev_cross, t_win, t_end, t_new, period, cyc_e2, cyc_stick, cyc_t,
                 e2, window, stick, t_last_win, n_cross_win):
    """The last cycle repeats: skip whole periods by advancing the clock (to the window's
    start, or to the horizon's end once the cycle lies in the window), adding each skipped
    cycle's accumulated quantities. Returns the updated ``(e2, window, stick, t_last_win,
    n_cross_win, t_new, jump)``; ``jump`` > 0 iff periods were skipped."""
    in_win = t_prev_cross >= t_win
    n_skip = whole_periods(t_end if in_win else t_win, t_new, period)
    if n_skip <= 0:
        return e2, window, stick, t_last_win, n_cross_win, t_new, 0.0
    jump = n_skip * period
    e2 += cyc_e2 / cyc_t * jump
    if in_win:
        window += jump
        stick += cyc_stick / cyc_t * jump
        t_last_win += jump
        n_cross_win += n_skip
    return e2, window, stick, t_last_win, n_cross_win, t_new + jump, jump


@njit(**HOT)
def skip_window_sums(in_win, jump, period, cyc_e2, cyc_t2, cyc_w, e2w, t2, wint):
    """The window integrals after :func:`skip_periods` skipped ``jump`` seconds of whole
    cycles (``in_win``: the repeated cycle lies in the window): ``jump / period`` times
    the last cycle's integrals (taken between its crossings). Returns ``(e2w, t2, wint)``."""
    if in_win and jump > 0.0:
        f = jump / period
        e2w += cyc_e2 * f
        t2 += cyc_t2 * f
        wint += cyc_w * f
    return e2w, t2, wint


@njit(**HOT)
def settled_extremes(t, t_win, wmin, wmax, wr, dev):
    """Bit-speed extremes of a settled run: widened by the linear bound ``dev * w_ref``
    when the window has not started yet or holds no sample."""
    if t < t_win or wmin > wmax:
        wmin = min(wmin, wr - dev * wr)
        wmax = max(wmax, wr + dev * wr)
    return wmin, wmax


@njit(**HOT)
def exceeds_cutoff(e2, t_end, wmin, wmax, jbit, jcut):
    """The tuning cost's running lower bound passed the cutoff (both terms only grow)."""
    rng = jbit * (wmax - wmin) if wmax >= wmin else 0.0
    return math.sqrt(e2 / t_end) + rng > jcut


# --- per step ----------------------------------------------------------------------------------

@njit(fastmath={"reassoc", "nsz"}, **HOT)
def finite(y, n):
    """The state is finite and no node speed absurdly large (|w| <= DIVERGED_SPEED). Two
    passes without an early exit, so that they vectorise: the sum of the state is finite
    iff every entry is (NaN and inf carry through a sum; a finite state's sum overflows
    only far beyond the speed bound), then the largest speed."""
    s = 0.0
    for i in range(y.size):
        s += y[i]
    if not math.isfinite(s):
        return False
    top = 0.0
    for i in range(n, 2 * n):
        a = abs(y[i])
        top = a if a > top else top
    return top <= DIVERGED_SPEED


@njit(**HOT)
def window_step(win, t_win, dt, t_new, h, lo, hi, stuck, ttop, dt2, dw, de2, bit_angle):
    """:class:`Window` after the step ending at ``t_new`` (the bit speed's extremes over
    it ``lo``, ``hi``; ``stuck`` seconds of it stuck)."""
    if not in_window(t_new, t_win, dt):
        return win
    started, a1, t1 = win.started, win.angle1, win.t1
    if not started:
        started, a1, t1 = True, bit_angle, t_new
    return Window(lo if lo < win.wmin else win.wmin, hi if hi > win.wmax else win.wmax,
                  win.span + h, win.stick + stuck,
                  max(win.tpeak, abs(ttop)), win.t2 + dt2, win.wint + dw, win.e2w + de2,
                  started, a1, t1)


@njit(**HOT)
def window_after(ad, t, win, c, t_new, h, lo, hi, stuck, wb, ttop, dt2, dw, de2, angle):
    """:func:`window_step` after the step from ``t``; an adaptive stepper's step that ends
    where the window starts (they end there: :func:`longest_step`) lies before it, and
    gives the window its end point alone."""
    if ad and t < c.t_win:
        return window_step(win, c.t_win, c.dt, t_new, 0.0, wb, wb, 0.0, ttop, 0.0, 0.0, 0.0,
                           angle)
    return window_step(win, c.t_win, c.dt, t_new, h, lo, hi, stuck, ttop, dt2, dw, de2, angle)


@njit(**HOT)
def cycle_step(cy, h, lo, hi, stuck, dt2, dw, de2):
    return Cycle(cy.e2 + de2, cy.stick + stuck, cy.t + h,
                 min(cy.lo, lo), max(cy.hi, hi), cy.t2 + dt2, cy.w + dw, cy.e2w + de2)


@njit(**HOT)
def hermite_extremes(y0, f0, y1, f1, h):
    """The extremes over the step of the cubic Hermite interpolant of a signal (values
    ``y0``, ``y1`` and rates ``f0``, ``f1`` at its ends): its ends and the roots in (0, 1)
    of its derivative ``A s² + B s + C``."""
    lo, hi = min(y0, y1), max(y0, y1)
    a = 6.0 * (y0 - y1) + 3.0 * h * (f0 + f1)
    b = 6.0 * (y1 - y0) - h * (4.0 * f0 + 2.0 * f1)
    c = h * f0
    if a == 0.0:
        roots = (-c / b if b != 0.0 else -1.0, -1.0)
    else:
        disc = b * b - 4.0 * a * c
        if disc < 0.0:
            return lo, hi
        q = -0.5 * (b + math.copysign(math.sqrt(disc), b))   # (no cancellation)
        roots = (q / a, c / q if q != 0.0 else -1.0)
    for s in roots:
        if 0.0 < s < 1.0:
            v = hermite(y0, f0, y1, f1, h, s)
            lo, hi = min(lo, v), max(hi, v)
    return lo, hi


@njit(**HOT)
def step_range(ad, z3, d3, y3, nd3, h, thr):
    """``(lo, hi, stuck)``: the bit speed's extremes over the step and its time stuck
    (``|w| < thr``). A fixed step's are its end point's (and the whole step stuck or not);
    an adaptive stepper's long steps (``ad``) take them from the Hermite interpolant: its
    interior extremes, and the time of the crossing of the stick band when the step enters
    or leaves it."""
    stuck1 = abs(y3) < thr
    if not ad:
        return y3, y3, h if stuck1 else 0.0
    lo, hi = hermite_extremes(z3, d3, y3, nd3, h)
    stuck0 = abs(z3) < thr
    if stuck0 == stuck1:
        return lo, hi, h if stuck1 else 0.0
    edge = math.copysign(thr, y3 if stuck0 else z3)   # the band's edge crossed
    s = crossing_time(z3, d3, y3, nd3, edge, h)
    return lo, hi, s * h if stuck0 else (1.0 - s) * h


@njit(**HOT)
def crossing_time(z3, d3, y3, nd3, wr, h):
    """The fraction s of the step where the bit speed crosses ``wr`` upwards: the root of
    the cubic Hermite interpolant (Newton from the linear estimate, kept in [0, 1])."""
    s = (wr - z3) / (y3 - z3)
    for _ in range(4):
        p = hermite(z3, d3, y3, nd3, h, s) - wr
        dp = ((6 * s * s - 6 * s) * z3 + (3 * s * s - 4 * s + 1) * h * d3
              + (-6 * s * s + 6 * s) * y3 + (3 * s * s - 2 * s) * h * nd3)
        if dp == 0.0:
            break
        s = min(max(s - p / dp, 0.0), 1.0)
    return s


@njit(**HOT)
def section_diff(q, pc, n, wn, skip, sc):
    """Largest scaled state difference between two section crossings (angles times wn,
    the controller's states times their scales ``sc``), leaving out component ``skip``
    (the bit speed, on the section by construction)."""
    diff = 0.0
    for i in range(2 * n):
        if i == skip:
            continue
        x = abs(q[i] - pc[i]) * (wn if i < n else 1.0)
        if x > diff:
            diff = x
    for i in range(2 * n, q.size):
        x = abs(q[i] - pc[i]) * sc[i - 2 * n]
        if x > diff:
            diff = x
    return diff


@njit(**HOT)
def crossing(c, sec, cy, win, z, d, y, nd, q, pc, t, h, t_new, de2, dt2, dw, e2, n,
             cycle_tol):
    """An upward crossing of the section in the step from ``z`` to ``y``: the crossing's
    time and state (Hermite interpolation), the window's crossings, and, when the last
    cycles agree, whole periods skipped. Returns ``(sec, cy, win, e2, t_new, skipped)``."""
    ib = 2 * n - 1
    s = crossing_time(z[ib], d[ib], y[ib], nd[ib], c.w_ref, h)
    tc = t + s * h
    for i in range(z.size):
        q[i] = hermite(z[i], d[i], y[i], nd[i], h, s)
    n_win, t_first, t_last = sec.n_win, sec.t_first, sec.t_last
    if tc >= c.t_win:
        if n_win == 0:
            t_first = tc
        t_last = tc
        n_win += 1
    shift = 0.0
    n_agree, prev_period = sec.n_agree, sec.prev_period
    span, stick, e2w, t2, wint = win.span, win.stick, win.e2w, win.t2, win.wint
    if sec.have_prev:
        period = tc - sec.t_prev
        diff = section_diff(q, pc, n, c.wn, ib, c.scale) / (cy.hi - cy.lo)
        n_agree = cycles_agree(n_agree, diff, period, prev_period, cycle_tol)
        if (c.exits & EXIT_CYCLE) != 0 and n_agree >= 1 and c.rec_every == 0:
            e2, span, stick, t_last, n_win, t_new, shift = skip_periods(
                sec.t_prev, c.t_win, c.t_end, t_new, period, cy.e2, cy.stick, cy.t, e2,
                span, stick, t_last, n_win)
            # the crossing step's part after tc belongs to the next cycle (linear split)
            e2w, t2, wint = skip_window_sums(
                sec.t_prev >= c.t_win, shift, period, cy.e2w - (1.0 - s) * de2,
                cy.t2 - (1.0 - s) * dt2, cy.w - (1.0 - s) * dw, e2w, t2, wint)
        prev_period = period
    for i in range(z.size):
        pc[i] = q[i]
    sec = Section(n_win, t_first, t_last, True, prev_period, tc + shift, n_agree)
    cy = Cycle(0.0, 0.0, 0.0, np.inf, -np.inf, (1.0 - s) * dt2, (1.0 - s) * dw,
               (1.0 - s) * de2)
    win = Window(win.wmin, win.wmax, span, stick, win.tpeak, t2, wint, e2w, win.started,
                 win.angle1, win.t1)
    return sec, cy, win, e2, t_new, shift > 0.0


@njit(**HOT)
def settle_dev(z, zq, n, wn, wr, kappa, sc, rel):
    """``kappa |d| / w_ref``, ``d`` the scaled deviation from the equilibrium: the
    controller's states (state j times ``sc[j]``), node speeds, then angles times wn,
    bottom node first (the order of summation of the study's frozen numbers). ``rel``
    (an angle-free controller): node i's angle relative to node 0's, i >= 1 (a rigid turn
    is no deviation: the loop is invariant under it)."""
    s = 0.0
    for i in range(z.size - 1, 2 * n - 1, -1):
        s += ((z[i] - zq[i]) * sc[i - 2 * n]) ** 2
    for i in range(2 * n - 1, n - 1, -1):
        s += (z[i] - wr) ** 2
    if rel:
        for i in range(n - 1, 0, -1):
            s += ((z[i] - z[0] - (zq[i] - zq[0])) * wn) ** 2
    else:
        for i in range(n - 1, -1, -1):
            s += ((z[i] - zq[i]) * wn) ** 2
    return kappa * math.sqrt(s) / wr


@njit(**HOT)
def settled_window(lp, win, wexc, dev, t, n, q, nd, te):
    """The window and excursion of a run that settled at ``t`` with deviation ``dev``:
    the extremes widened by the linear bound, the rest of the window at the equilibrium's
    torque and weight-on-bit, the peak torque and the excursion raised by their bounds.
    The peak's bound: the Euclidean norm G of T_top's gradient in the settle test's scaled
    coordinates, by central differences at the equilibrium (exact for a linear
    controller); under imposed speed node 0's coordinates are no state and are left out."""
    sys = deref(lp)
    c = sys.case
    wr = c.w_ref
    imposed = held(sys.top)
    for i in range(q.size):
        q[i] = c.zeq[i]
    if imposed:
        q[0], q[n] = 0.0, wr
    t_eq, w_eq, _ = rhs(lp, q, nd, te)
    g2 = 0.0
    for i in range(q.size):
        if imposed and (i == 0 or i == n):
            continue
        scale = c.wn if i < n else 1.0   # scaled coordinate = scale * (z_i - zq_i)
        eps = 1e-3 * max(wr, 1e-9) / scale
        x = q[i]
        q[i] = x + eps
        tp = rhs(lp, q, nd, te)[0]
        q[i] = x - eps
        tm = rhs(lp, q, nd, te)[0]
        q[i] = x
        g2 += ((tp - tm) / (2.0 * eps) / scale) ** 2
    wmin, wmax = settled_extremes(t, c.t_win, win.wmin, win.wmax, wr, dev)
    full = max(c.t_end - c.t_win, 0.0)
    rest = full - win.span
    win = Window(wmin, wmax, full, win.stick, max(win.tpeak, abs(t_eq) + math.sqrt(g2) * dev * wr),
                 win.t2 + t_eq * t_eq * rest, win.wint + w_eq * rest, win.e2w, win.started,
                 win.angle1, win.t1)
    return win, max(wexc, settled_excursion(sys.wob, dev, wr))


@njit(**HOT)
def record(rec, j, z, n, ttop, wob, tb):
    """Sample ``j`` of the recorded channels (CHANNELS, then node speeds and angles, then
    the controller's states, as far as ``rec`` is wide)."""
    if j >= rec.shape[0]:
        return
    rec[j, 0] = z[n]
    rec[j, 1] = z[2 * n - 1]
    rec[j, 2] = z[0] - z[n - 1]
    rec[j, 3] = ttop
    rec[j, 4] = wob
    rec[j, 5] = tb
    if rec.shape[1] >= NCH + 2 * n:
        for i in range(n):
            rec[j, NCH + i] = z[n + i]
            rec[j, NCH + n + i] = z[i]
    if rec.shape[1] >= z.size + NCH:
        for i in range(2 * n, z.size):
            rec[j, NCH + i] = z[i]


@njit(**HOT)
def longest_step(c, ad, t, k_rec):
    """The step to ask the stepper for at ``t``: the case's step, to the horizon; an
    adaptive stepper's (``ad``: its longest) also ending on the sample grid of a recorded
    run (sample ``k_rec`` next) and where the window starts."""
    h = min(c.dt, c.t_end - t)
    if ad and c.rec_every > 0:
        h = min(h, k_rec * c.dt * c.rec_every - t)
    if ad and t < c.t_win:
        h = min(h, c.t_win - t)
    return h


@njit(**HOT)
def sample(c, ad, t, steps, k_rec, rec, z, n, ttop, wob, tb):
    """Record the state after a step when it ends on the sample grid: every rec_every-th
    fixed step, or an adaptive stepper's step reaching sample ``k_rec``'s time. Returns the
    next sample of an adaptive stepper."""
    if c.rec_every > 0 and ad and t >= k_rec * c.dt * c.rec_every - 1e-9 * c.dt:
        record(rec, k_rec, z, n, ttop, wob, tb)
        return k_rec + 1
    if c.rec_every > 0 and not ad and steps % c.rec_every == 0:
        record(rec, steps // c.rec_every, z, n, ttop, wob, tb)
    return k_rec


@njit(**HOT)
def finish(c, status, z, n, t, steps, e2, win, sec, wexc, out):
    """The case's outputs into ``out`` (OUT); returns the final status (``stalled`` when
    the bit's mean speed over the window is below the stick threshold)."""
    t_stop = c.t_end if status == ST_SETTLED else t
    if not win.started:
        wmean = c.w_ref if status == ST_SETTLED else np.nan
    elif t_stop > win.t1:
        wmean = c.w_ref + (z[n - 1] - win.angle1) / (t_stop - win.t1)
    else:
        wmean = z[2 * n - 1]
    if (status == ST_OK or status == ST_PERIODIC) and wmean < c.stick:
        status = ST_STALLED
    out[O_WMIN] = win.wmin
    out[O_WMAX] = win.wmax
    out[O_STICK] = win.stick
    out[O_WINDOW] = win.span
    out[O_E2] = e2
    out[O_PERIOD] = mean_period(sec.t_first, sec.t_last, sec.n_win)
    out[O_TSTOP] = t
    out[O_STEPS] = steps
    out[O_BITRANGE_T] = c.t_end - c.t_win
    out[O_WMEAN] = wmean
    out[O_WEXC] = wexc
    out[O_TPEAK] = win.tpeak
    out[O_T2] = win.t2
    out[O_WINT] = win.wint
    out[O_E2W] = win.e2w
    return status


@njit(**HOT)
def start(lp, z, z_init, d, pc, te, rec, n):
    """The initial state (node 0 at the reference when held), its rates, the first sample
    and the window's start when it opens at t = 0; returns (T_top, W, window, excursion)."""
    sys = deref(lp)
    c = sys.case
    for i in range(z.size):
        z[i] = z_init[i]
        pc[i] = 0.0
    if held(sys.top):
        z[0], z[n] = 0.0, c.w_ref
    ttop, wob, tb = rhs(lp, z, d, te)
    wexc = excursion(sys.wob, signals(lp, z))
    if c.rec_every > 0:
        record(rec, c.rec_every * 0, z, n, ttop, wob, tb)  # (the first sample, as an int64)
    win = Window(np.inf, -np.inf, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False, 0.0, 0.0)
    if 0.0 >= c.t_win:
        wb = z[2 * n - 1]
        win = Window(wb, wb, 0.0, 0.0, abs(ttop), 0.0, 0.0, 0.0, True, z[n - 1], 0.0)
    return ttop, wob, win, wexc


@njit(**HOT)
def settle_check(cp, z, n, t, t_settled, rel, settle_tol, settle_hold):
    """The settle test after a step: ``(status, t_settled, dev)``, the status ST_OK (go
    on), ST_PENDING (a deferred test came due) or ST_SETTLED. ``cp``: the case record by
    reference."""
    c = deref(cp)
    dev = settle_dev(z, c.zeq, n, c.wn, c.w_ref, c.kappa, c.scale, rel)
    if dev <= settle_tol and c.settle == SETTLE_PENDING:
        return ST_PENDING, t_settled, dev  # kappa >= 1: no earlier step passed the test
    if dev > settle_tol:
        return ST_OK, -1.0, dev
    if t_settled < 0:
        return ST_OK, t, dev
    if t - t_settled >= settle_hold:
        return ST_SETTLED, t_settled, dev
    return ST_OK, t_settled, dev


#: the jobs of the compiled entry: integrate cases, or evaluate the loop's rates at states
JOB_RUN, JOB_RATES = 0, 1


#: steps between two reads of the stop flag (a read costs a load; 256 steps of the longest
#: string measured are milliseconds)
STOP_EVERY = 256


def run_cases(batch, z0, tol, out, status, rec, idx, lo, hi, buf, work, stop=None):
    """Integrate cases ``idx[lo:hi]`` of a batch (a :class:`~stickslip.engine.loop.Loop`
    of batch records) from their initial states ``z0``: status and outputs (:data:`OUT`)
    in rows lo..hi-1 of ``status``, ``out`` (and records, if ``rec`` has room). ``buf``:
    (7, m) work vectors, ``work``: the stepper's work arrays (reused case after case).
    ``stop``: an int64 array whose ``stop[0]`` set non-zero (by another thread) ends the
    call within STOP_EVERY steps, the cases not finished left as they are."""
    if stop is None:
        stop = np.zeros(1, dtype=np.int64)
    _entry(batch, JOB_RUN, z0, tol, out, status, rec, idx, lo, hi, buf, work, stop)


def rates(batch, z, idx, out, buf, work):
    """The loop's rates at states ``z`` (rows) of cases ``idx`` into ``out`` (rows of
    m + 3: the rates, then T_top, W, T_bit)."""
    status = np.zeros(z.shape[0], dtype=np.int64)
    rec = np.zeros((z.shape[0], 1, 1))
    _entry(batch, JOB_RATES, z, (0.0, 0.0, 0.0), out, status, rec, idx, 0, z.shape[0], buf,
           work, np.zeros(1, dtype=np.int64))


@entry(nogil=True, _nrt=False)
def _entry(batch, job, z0, tol, out, status, rec, idx, lo, hi, buf, work, stop):
    """The composition's one compiled entry point: :func:`run_cases` (``job`` JOB_RUN) or
    :func:`rates` (JOB_RATES). One, so that the loop's code is compiled once (a function's
    compilation covers everything it calls). The time loop of a case is here, in the
    entry itself (one level of the whole kernel, not two)."""
    if job == JOB_RATES:
        m = z0.shape[1]
        for r in range(lo, hi):
            tt, w, tb = rhs(ref(take(batch, idx[r])), z0[r], out[r, :m], buf[0])
            out[r, m], out[r, m + 1], out[r, m + 2] = tt, w, tb
        return
    settle_tol, settle_hold, cycle_tol = tol
    wp = ref(work)
    for j in range(lo, hi):
        if stop[0] != 0:
            return
        sys = take(batch, idx[j])
        lp = ref(sys)
        c = sys.case
        cp = ref(c)
        n = nodes(sys.string)
        ib = 2 * n - 1
        z, d, y, nd, q, pc, te = buf[0], buf[1], buf[2], buf[3], buf[4], buf[5], buf[6]
        begin(sys.stepper, wp)
        ttop, wob, win, wexc = start(lp, z, z0[idx[j]], d, pc, te, rec[j], n)
        can_settle = c.settle >= 1 and (c.exits & EXIT_SETTLE) != 0 and c.rec_every == 0
        rel = angle_free(sys.top) and not held(sys.top)
        wstop = infeasible_above(sys.wob) if c.rec_every == 0 else np.inf
        t, steps, st, e2, t_settled = 0.0, 0, ST_OK, 0.0, -1.0
        sec = Section(0, 0.0, 0.0, False, -1.0, -1.0, 0)
        cy = Cycle(0.0, 0.0, 0.0, np.inf, -np.inf, 0.0, 0.0, 0.0)
        ad = adaptive(sys.stepper)
        k_rec = 1   # (an adaptive stepper's) next sample, at k_rec * dt * rec_every
        while t < c.t_end - 1e-9 * c.dt:
            h = longest_step(c, ad, t, k_rec)
            ttop0, wob0 = ttop, wob
            de2, ttop, wob, tb = step(sys.stepper, lp, z, d, h, y, nd, wp)
            h = taken(sys.stepper, h, wp)
            if not finite(y, n):
                st = ST_DIVERGED
                break
            t_new = t + h
            steps += 1
            e2 += de2
            dt2 = 0.5 * h * (ttop0 * ttop0 + ttop * ttop)  # trapezoids of the window integrals
            dw = 0.5 * h * (wob0 + wob)
            wexc = max(wexc, excursion(sys.wob, signals(lp, y)))
            wb = y[ib]
            lo, hi, stuck = step_range(ad, z[ib], d[ib], wb, nd[ib], h, c.stick)
            cy = cycle_step(cy, h, lo, hi, stuck, dt2, dw, de2)
            win = window_after(ad, t, win, c, t_new, h, lo, hi, stuck, wb, ttop, dt2, dw, de2,
                               y[n - 1])
            if z[ib] < c.w_ref <= wb:
                sec, cy, win, e2, t_new, skipped = crossing(
                    c, sec, cy, win, z, d, y, nd, q, pc, t, h, t_new, de2, dt2, dw, e2, n,
                    cycle_tol)
                if skipped:
                    st = ST_PERIODIC
            z, y = y, z
            d, nd = nd, d
            t = t_new
            k_rec = sample(c, ad, t, steps, k_rec, rec[j], z, n, ttop, wob, tb)
            if can_settle:
                done, t_settled, dev = settle_check(cp, z, n, t, t_settled, rel, settle_tol,
                                                    settle_hold)
                if done == ST_SETTLED:
                    win, wexc = settled_window(lp, win, wexc, dev, t, n, q, nd, te)
                if done != ST_OK:
                    st = done
                    break
            if wexc > wstop:
                st = ST_INFEASIBLE
                break
            if c.cut == 1 and c.rec_every == 0 and exceeds_cutoff(e2, c.t_end, win.wmin,
                                                                    win.wmax, c.jbit, c.jcut):
                st = ST_EXCEEDED
                break
            if steps % STOP_EVERY == 0 and stop[0] != 0:
                return  # asked to stop: this case's row stays unfinished
        status[j] = finish(c, st, z, n, t, steps, e2, win, sec, wexc, out[j])
