"""The compiled batch engine: many small drill-string ODEs, integrated in parallel.

Every case runs on ONE compiled kernel (:func:`_run_case`, docs/model.md §13.7): a chain of
n node inertias (node 0 the top-drive, node n-1 the bit) joined by n - 1 spring-dampers. The
study's lumped string is the chain of n = 2 nodes (``strings.Chain.from_lumped``), the
imposed-speed model the same chain with node 0 held at (0, w_ref). The state of a case is
one vector ``z`` of m = 2n + ns entries: the nodes' deviation angles ``th_i - w_ref t``
(``z[0:n]``), which make the closed loop autonomous, their speeds (``z[n:2n]``) and the
controller's states (``z[2n:2n+ns]``; ns = 0 for the PD law of S1-S4). For n = 2, ns = 0
that is the lumped layout ``(phi0, phib, w0, wb)``.

The right-hand side is composed of parts, module-level compiled functions chosen by integer
kinds in the case's row (closures and function objects are not cacheable in numba):

* plant (:func:`_plant`): the chain's elastic and damping torques, O(n);
* actuator (:func:`_chain_wob`): the weight-on-bit command, saturated or constrained;
* bit law: ``bitrock.compiled_torque(law_id, ...)``;
* controller (:func:`_control`, kind ``I_CTRL``): the top-drive torque, its states' rates
  (CTRL_PD: S1-S4's law; CTRL_OBSERVED: that law on the bit-speed observer's estimates, the
  observer's states in ``z[2n:4n]``, docs/model.md §14.9);
* cost: the e2 quadrature of ``(w_ref - w0)^2`` from the RK4 stages (:func:`_chain_rk4`).

The step (:func:`_step`, method ``I_METHOD``) is the classical fourth-order Runge-Kutta
method at a fixed step chosen per case from the system's own time scales (see
:func:`stable_step`); a step in which the weight-on-bit command enters or leaves its
saturation is split into ``N_SUB`` substeps, since that kink would otherwise make it first
order. The study's cases (n = 2, ns = 0) run on a specialisation of the same kernel whose
state size is a compile-time constant (the "size token" of :func:`run_arrays`), so its loops
over the state unroll; any other size runs on the general specialisation. Per case the
kernel accumulates the steady-state window's bit-speed extremes, stick time, the top-drive
speed error's integral of squares and the period; it can record a time series; and it ends
a case early once it has provably settled:

* ``settled``: at a linearly stable equilibrium with ``kappa * |d| <= settle_tol`` (held for
  ``settle_hold`` seconds, default 0), where ``d`` is the deviation in scaled coordinates
  (node angles times wn, node speeds) / w_ref and ``kappa`` the condition number of the
  Jacobian's eigenvector matrix in those coordinates. For the linearization,
  ``|d(t)| <= kappa |d(t_exit)|`` for all later t, so the window's bit-speed extremes lie
  within ``w_ref * settle_tol`` of ``w_ref``: they are widened by that bound.
* ``periodic``: two successive returns to the Poincaré section ``thb' = w_ref`` (upward) agree
  with the previous one to ``cycle_tol`` in period and, in state, relative to the cycle's
  bit-speed range. Whole periods are then skipped
  by advancing the clock, adding each skipped cycle's accumulated quantities, and the run
  continues to the exact end of the horizon; nothing is extrapolated beyond whole cycles.
* ``diverged``: the state became non-finite or absurdly large; the batch goes on.
* ``exceeded`` (only when a case has a cost cutoff, ``I_CUT = 1``; used by the tuner): the
  tuning cost's running lower bound ``sqrt(e2(t) / T) + F_JBIT * (bit range so far in the
  window)`` passed ``F_JCUT``. Both terms only grow with t, so the finished run's cost would
  exceed the cutoff too; the case stops, its other outputs are partial.
* ``stalled``: a run that ended ``ok`` or ``periodic`` whose bit's mean speed over the
  steady-state window is below the stick threshold (``F_STICK``): the bit hardly turns. The
  mean is exact from the bit's deviation angle, ``w_ref + (z[n-1](T) - z[n-1](t_w)) /
  (T - t_w)``, with ``t_w`` the window's first step point; a skipped whole period returns the
  angle to its value (the section test compares it), so skips add time but no angle.
* ``infeasible`` (only with ``I_WMODE = WMODE_CONSTRAIN``, the weight-on-bit limit read as
  a constraint, and not recording): the command left ``(1 +- f) W_ref``. That is final once
  seen, so the run stops there; its other outputs are partial.

Per case the engine also reports ``wob_excursion`` (``O_WEXC``), the largest
``|W - W_ref| / W_ref`` over the whole run: the maximum over the integrator's step points
(the states the run computes; a peak between two of them is not bounded), from t = 0. A
periodic exit skips only repeats of the last full cycle, whose step points were seen, so it
is exact there; after a settled exit the rest of the run is within ``kW * dev * w_ref`` of
``W_ref`` (the linearization's bound above), which is added: an upper bound. For an
``infeasible`` run it is the first excursion seen above ``f`` (a lower bound of the run's).

Over the steady-state window (the steps that ``O_WINDOW`` counts) the engine also reports
the scoreboard's functionals of the top-drive torque T_top (under imposed speed: the torque
that holds w_ref) and the weight-on-bit W: ``O_TPEAK``, the largest ``|T_top|`` at the step
points; ``O_T2`` and ``O_WINT``, the integrals of ``T_top^2`` and ``W`` (trapezoidal over the
step points); ``O_E2W``, the window's share of e2 (the same RK4-stage quadrature). A periodic
exit adds each skipped whole cycle's share of the integrals (accumulated per cycle, as
e2 and the stick time, but between the interpolated section crossings, the crossing step
split linearly, so that a cycle spans exactly one period); the peak needs nothing, since
the skipped cycles repeat one whose step points were seen in the window (or, skipped up
to the window's start, are seen again after it). A settled exit adds the rest of the window at the equilibrium's T_top and W
(its speed error is 0), and raises the peak to ``|T_eq| + G * dev * w_ref``, ``G`` the
Euclidean norm of T_top's gradient in the settle test's scaled coordinates (central
differences at the equilibrium): by the linear bound above, an upper bound of the rest.

The step is RK4 or, by the row's ``I_METHOD``, the linearly implicit RODAS3 step of
:mod:`stickslip.core.integrators` (one O(N) tridiagonal solve per stage).

Everything here is SI: rad, rad/s, N·m, N, kg·m².
"""
from __future__ import annotations

import math

import numba
import numpy as np
from numba import njit, prange

from ..control import parts as _cp
from ..models.bitrock import N_COEF, compiled_torque
from .spans import ABS_MASK, INF_BITS, bit_span, keep, span, stack_like, tail

# --- layout of the per-case parameter rows ------------------------------------------------
F_I, F_I0, F_K, F_C, F_WREF, F_WOB, F_KP1, F_KP2, F_KD1, F_KD2, F_KW, F_WLIM = range(12)
F_DT, F_T, F_TWIN, F_STICK, F_WN = range(12, 17)
F_COEF = 17
F_ZEQ = F_COEF + N_COEF
F_KAPPA = F_ZEQ + 4  # eigenvector condition number of the scaled Jacobian at equilibrium
# cost cutoff (used when I_CUT = 1): stop once sqrt(e2 / T) + F_JBIT * bit range > F_JCUT
F_JCUT = F_KAPPA + 1
F_JBIT = F_KAPPA + 2
NF = F_KAPPA + 3

I_MODEL, I_WSRC, I_LAW, I_SETTLE, I_EXIT, I_REC, I_CUT = range(7)
I_WMODE = 7  # how the weight-on-bit limit is read: WMODE_SATURATE or WMODE_CONSTRAIN
I_CTRL = 8  # controller kind of a controlled top-drive (CTRL_PD)
I_NCS = 9  # ns: the number of controller states, z[2n:2n+ns]
I_METHOD = 10  # integrator: METHOD_RK4 or METHOD_IMPLICIT
NI = 11

#: controller kinds (ip[I_CTRL]): the general PD law of S1-S4 from F_KP1..F_KD2, no states;
#: the field's PI, SoftTorque and ZTorque (control_parts, docs/model.md §14), with states
CTRL_PD = 0
CTRL_PI, CTRL_SOFTTORQUE, CTRL_ZTORQUE = _cp.CTRL_PI, _cp.CTRL_SOFTTORQUE, _cp.CTRL_ZTORQUE
#: kinds whose torque does not read a node's absolute angle (only twists, speeds and their
#: own states): the closed loop is invariant under a rigid turn, so the settle test measures
#: the node angles relative to node 0's (see _chain_settle_dev)
CTRL_ANGLE_FREE = (CTRL_PI, CTRL_SOFTTORQUE, CTRL_ZTORQUE)
#: the controller states' scales in the settle norm and the section difference sit in the
#: "ctrl" slice from this offset (ns floats; cases._field_scales): a state in rad (an
#: integral of the speed error) times wn like the angles, one in rad/s (a filtered speed)
#: times 1, one in N·m (a filtered torque) divided by the impedance zeta
CTRL_SCALE = 8
#: CTRL_OBSERVED: the PD law of S1-S4 on the bit-speed observer's estimates (docs/model.md
#: §14.6); its 2n states x̂ = (twists, node speeds, bit torque) at z[2n:4n], its matrices
#: [F, B, L] (control_parts.pack_observer) in the row's "ctrl" slice
CTRL_OBSERVED = 4
CTRL_KINDS = (CTRL_PD, CTRL_PI, CTRL_SOFTTORQUE, CTRL_ZTORQUE, CTRL_OBSERVED)
NCP = 16  # floats of controller parameters in a chain row's "ctrl" slice
#: controller state counts ns for which the study's chain (n = 2) runs on a sized kernel
SIZED_STATES = (0, 1, 4)

MODEL_IMPOSED, MODEL_TWO_DOF = 0, 1
EXIT_SETTLE, EXIT_CYCLE = 1, 2
#: ``wob_limit_mode`` "saturate": the command is clipped to (1 +- f) W_ref (an actuator limit);
#: "constrain": no clipping (only at W = 0: the bit cannot pull), and a run whose command
#: leaves (1 +- f) W_ref is infeasible (a constraint of the tuning, docs/model.md §7)
WMODE_SATURATE, WMODE_CONSTRAIN = 0, 1
WOB_LIMIT_MODES = ("saturate", "constrain")
#: ``I_METHOD``: classical RK4 (the explicit step below, N_SUB substeps across a saturation
#: switch); RODAS3, the linearly implicit step of stickslip.core.integrators (docs/model.md
#: §13.7); or ARS(3,4,3), the IMEX step of the field controllers (stickslip.core.imex, §14.11)
METHOD_RK4, METHOD_IMPLICIT, METHOD_IMEX = 0, 1, 2

# --- outputs ---------------------------------------------------------------------------------
O_WMIN, O_WMAX, O_STICK, O_WINDOW, O_E2, O_PERIOD, O_TSTOP, O_STEPS, O_BITRANGE_T = range(9)
O_WMEAN = 9  # mean bit speed over the steady-state window [rad/s]
O_WEXC = 10  # wob_excursion: largest |W - W_ref| / W_ref over the run (see _excursion)
# the scoreboard's window functionals (see _window_sums): over the steady-state window,
O_TPEAK = 11  # the largest |T_top| [N·m] (a settled run: an upper bound)
O_T2 = 12     # the integral of T_top^2 [N^2·m^2·s]
O_WINT = 13   # the integral of the weight-on-bit W [N·s]
O_E2W = 14    # the integral of (w_ref - th0')^2 [rad^2/s]
NO = 15
ST_OK, ST_SETTLED, ST_PERIODIC, ST_DIVERGED, ST_EXCEEDED, ST_STALLED = 0, 1, 2, 3, 4, 5
ST_INFEASIBLE = 6  # constraint reading: the weight-on-bit left the band (tuning: infeasible)
STATUS_NAMES = ("ok", "settled", "periodic", "diverged", "exceeded", "stalled", "infeasible")
#: internal, never reported: a case whose settle test is deferred (ip[I_SETTLE] ==
#: SETTLE_PENDING, kappa 1, the least a condition number can be) came within settle_tol of its
#: equilibrium; its kappa is computed and it is run again (simulation.run_rows)
ST_PENDING = 7
SETTLE_PENDING = 2

#: recorded channels: top-drive speed, bit speed [rad/s], twist th0 - thb [rad],
#: top-drive torque [N·m], weight-on-bit [N], bit torque [N·m]
CHANNELS = ("top_speed", "bit_speed", "twist", "top_torque", "wob", "bit_torque")
NCH = len(CHANNELS)


# --- the chain's rows ------------------------------------------------------------------------
# A case's row is self-contained: after the NF scalar fields come its equilibrium (m), then
# the chain: 1/inertia (n), element stiffness (n - 1, padded to n), element damping (n - 1,
# padded), absolute damping (n), then NCP floats of controller parameters. Python code reads
# the slices from chain_columns only.

def ctrl_width(n_ctrl: int = 0) -> int:
    """Floats of the row's "ctrl" slice: NCP, or, for a controller with ``n_ctrl`` states,
    room for an observer of that many states (F, B and L: n_ctrl (n_ctrl + 3) floats) and
    for a field controller's IMEX block after its states' scales (imex.block_floats), so
    the width follows from the state count alone, whatever the kind."""
    return max(NCP, n_ctrl * (n_ctrl + 3),
               CTRL_SCALE + n_ctrl + (n_ctrl + 1) ** 2 + 1)  # + the IMEX block (imex.py)


def chain_width(n_nodes: int, n_ctrl: int = 0) -> int:
    """Floats of a chain case's row after the NF scalar fields (``n_ctrl``: controller
    states)."""
    return 6 * n_nodes + n_ctrl + ctrl_width(n_ctrl)


def chain_columns(n_nodes: int, n_ctrl: int = 0) -> dict:
    """Column slices of a chain case's row: zeq, inv_inertia, k, c, ca, ctrl."""
    n = n_nodes
    b = NF + 2 * n + n_ctrl
    return {"zeq": slice(NF, b), "inv_inertia": slice(b, b + n),
            "k": slice(b + n, b + 2 * n - 1), "c": slice(b + 2 * n, b + 3 * n - 1),
            "ca": slice(b + 3 * n, b + 4 * n),
            "ctrl": slice(b + 4 * n, b + 4 * n + ctrl_width(n_ctrl))}


@njit(cache=True, inline="always")
def _hermite(y0, f0, y1, f1, h, s):
    s2 = s * s
    s3 = s2 * s
    return ((2 * s3 - 3 * s2 + 1) * y0 + (s3 - 2 * s2 + s) * h * f0
            + (-2 * s3 + 3 * s2) * y1 + (s3 - s2) * h * f1)

# --- exit criteria and output functionals (each unit-tested: tests/test_exit_functions.py) ---

@njit(cache=True, inline="always")
def _in_window(t_new, t_win, dt):
    """Whether the step ending at ``t_new`` lies in the steady-state window."""
    return t_new >= t_win - 1e-9 * dt


@njit(cache=True, inline="always")
def _mean_period(t_first_win, t_last_win, n_cross_win):
    """Mean interval between the window's upward crossings (NaN below two crossings)."""
    if n_cross_win < 2:
        return np.nan
    return (t_last_win - t_first_win) / (n_cross_win - 1)


@njit(cache=True, inline="always")
def _cycles_agree(n_agree, diff, period, p_prev_period, cycle_tol):
    """Successive agreeing returns to the Poincaré section: state within ``cycle_tol`` (of
    the cycle's bit-speed range) and the same period; 0 when they disagree."""
    same_period = p_prev_period > 0 and abs(period - p_prev_period) <= cycle_tol * period
    if diff <= cycle_tol and same_period:
        return n_agree + 1
    return 0


@njit(cache=True, inline="always")
def _whole_periods(t_until, t_new, period):
    """Whole periods that fit between ``t_new`` and ``t_until`` (never past it)."""
    return math.floor((t_until - t_new) / period)


@njit(cache=True, inline="always")
def _skip_periods(t_prev_cross, t_win, t_end, t_new, period, cyc_e2, cyc_stick, cyc_t,
                  e2, window, stick, t_last_win, n_cross_win):
    """The last cycle repeats: skip whole periods by advancing the clock (to the window's
    start, or to the horizon's end once the cycle lies in the window), adding each skipped
    cycle's accumulated quantities. Returns the updated ``(e2, window, stick, t_last_win,
    n_cross_win, t_new, jump)``; ``jump`` > 0 iff periods were skipped."""
    in_win = t_prev_cross >= t_win
    n_skip = _whole_periods(t_end if in_win else t_win, t_new, period)
    if n_skip <= 0:
        return e2, window, stick, t_last_win, n_cross_win, t_new, 0.0
    jump = n_skip * period
    e2 += cyc_e2 / cyc_t * jump
    if in_win:
        window += jump
        stick += cyc_stick / cyc_t * jump
        # the skipped upward crossings, for the mean period
        t_last_win += jump
        n_cross_win += n_skip
    return e2, window, stick, t_last_win, n_cross_win, t_new + jump, jump


@njit(cache=True, inline="always")
def _skip_window_sums(in_win, jump, period, cyc_e2, cyc_t2, cyc_w, e2w, t2, wint):
    """The window integrals after :func:`_skip_periods` skipped ``jump`` seconds of whole
    cycles (``in_win``: the repeated cycle lies in the window): each skipped cycle adds the
    last cycle's integrals (taken between its two section crossings, so over exactly one
    ``period``), ``jump / period`` of them. Returns ``(e2w, t2, wint)``."""
    if in_win and jump > 0.0:
        f = jump / period
        e2w += cyc_e2 * f
        t2 += cyc_t2 * f
        wint += cyc_w * f
    return e2w, t2, wint


@njit(cache=True)
def _settled_torque(fp, ip, coef, n, zq, q, nd, te, wn, wr):
    """``(T_eq, W_eq, G)`` of a settled run: the top-drive torque and weight-on-bit at the
    equilibrium ``zq`` and the Euclidean norm ``G`` of T_top's gradient in the settle
    test's scaled coordinates (angles times wn, speeds, controller states), by central
    differences (exact for the PD law, which is linear). Under imposed speed node 0 is held,
    so its coordinates are left out. (Not inlined: once per settled run.)"""
    m = q.size
    imposed = ip[I_MODEL] == MODEL_IMPOSED
    for i in range(m):
        q[i] = zq[i]
    if imposed:
        q[0], q[n] = 0.0, wr
    t_eq, w_eq, _ = _rhs_call(fp, ip, coef, n, q, nd, te)
    g2 = 0.0
    for i in range(m):
        if imposed and (i == 0 or i == n):
            continue
        scale = wn if i < n else 1.0   # scaled coordinate = scale * (z_i - zq_i)
        eps = 1e-3 * max(wr, 1e-9) / scale
        x = q[i]
        q[i] = x + eps
        tp, _, _ = _rhs_call(fp, ip, coef, n, q, nd, te)
        q[i] = x - eps
        tm, _, _ = _rhs_call(fp, ip, coef, n, q, nd, te)
        q[i] = x
        g2 += ((tp - tm) / (2.0 * eps) / scale) ** 2
    return t_eq, w_eq, math.sqrt(g2)


@njit(cache=True, inline="always")
def _settled_extremes(t, t_win, wmin, wmax, wr, dev):
    """Bit-speed extremes of a settled run: widened by the linear bound ``dev * w_ref`` when
    the window has not started yet or holds no sample."""
    if t < t_win or wmin > wmax:
        wmin = min(wmin, wr - dev * wr)
        wmax = max(wmax, wr + dev * wr)
    return wmin, wmax


@njit(cache=True, inline="always")
def _exceeds_cutoff(e2, t_end, wmin, wmax, jbit, jcut):
    """The tuning cost's running lower bound passed the cutoff (both terms only grow)."""
    rng = jbit * (wmax - wmin) if wmax >= wmin else 0.0
    if math.sqrt(e2 / t_end) + rng > jcut:
        return True
    return False


@njit(cache=True, inline="always")
def _wob_switches(fp, wsrc, wmode, z2, z3, y2, y3):
    """Whether the unsaturated weight-on-bit command crosses a saturation bound between the
    step's start (z) and end (y); ``wsrc`` 1: top-drive speed feedback, 2: bit speed. Read as
    a constraint (``wmode``), the only kink is at W = 0."""
    wr = fp[F_WREF]
    u0 = fp[F_KW] * ((z2 if wsrc == 1 else z3) - wr)
    u1 = fp[F_KW] * ((y2 if wsrc == 1 else y3) - wr)
    if wmode == WMODE_CONSTRAIN:
        w0 = fp[F_WOB]
        return (u0 + w0) * (u1 + w0) < 0.0
    band = fp[F_WLIM] * fp[F_WOB]
    return (u0 - band) * (u1 - band) < 0.0 or (u0 + band) * (u1 + band) < 0.0


@njit(cache=True, inline="always")
def _excursion(fp, ip, z2, z3):
    """``|W - W_ref| / W_ref`` of the weight-on-bit at one state: of the clipped command
    when saturating (so at most f), of the unclipped command when the limit is a constraint
    (its clip at W = 0 lies beyond any band f <= 1). 0 without feedback; inf for W_ref = 0
    with a non-zero command."""
    src = ip[I_WSRC]
    if src == 0 or fp[F_KW] == 0.0:
        return 0.0
    u = fp[F_KW] * ((z2 if src == 1 else z3) - fp[F_WREF])
    if ip[I_WMODE] != WMODE_CONSTRAIN:
        band = fp[F_WLIM] * fp[F_WOB]
        u = min(max(u, -band), band)
    if u == 0.0:
        return 0.0
    return abs(u) / fp[F_WOB] if fp[F_WOB] > 0 else np.inf

@njit(cache=True, inline="always")
def _chain_wob(fp, ip, wtop, wbit):
    """The actuator: the weight-on-bit command [N], the reference plus the feedback from
    the top-drive (``I_WSRC`` 1) or bit speed (2), clipped or floored (``I_WMODE``)."""
    wr = fp[F_WREF]
    wob = fp[F_WOB]
    src = ip[I_WSRC]
    if src == 1:
        wob = wob + fp[F_KW] * (wtop - wr)
    elif src == 2:
        wob = wob + fp[F_KW] * (wbit - wr)
    if ip[I_WMODE] == WMODE_CONSTRAIN:
        return max(wob, 0.0)  # the bit cannot pull; the band is a constraint, not a clip
    lo = (1.0 - fp[F_WLIM]) * fp[F_WOB]
    hi = (1.0 + fp[F_WLIM]) * fp[F_WOB]
    return min(max(wob, lo), hi)  # actuator saturation (docs/model.md §7)

# --- the parts of the right-hand side ---------------------------------------------------------

@njit(cache=True, inline="always")
def _plant(fp, n, inv, z, dz, te):
    """The chain's elastic and damping torques, O(n): the element torques first (into the
    scratch ``te``, n - 1 entries; ``te[0]`` is the surface pipe torque), then each node's
    balance of the elements above and below (``inv``: the row's offset of 1/inertia). The end
    nodes' sums are left undivided: they get the external torques. Both loops are free of
    dependences between iterations, so the compiler can vectorise them; they index views by
    the loop counter alone (an index ``offset + i`` with an offset of unknown sign gets
    numba's negative-index wraparound select on every access, about 3x the loops' time)."""
    im = span(fp, inv, n)
    kv = span(fp, inv + n, n)
    cv = span(fp, inv + 2 * n, n)
    av = span(fp, inv + 3 * n, n)
    ph = span(z, 0, n)
    w = span(z, n, n)
    dw = span(dz, n, n)
    wr = fp[F_WREF]
    for e in range(n - 1):
        te[e] = kv[e] * (ph[e] - ph[e + 1]) + cv[e] * (w[e] - w[e + 1])
    for i in range(n):
        dz[i] = w[i] - wr
    dw[0] = 0.0 - te[0] - av[0] * w[0]
    for i in range(1, n - 1):
        dw[i] = (te[i - 1] - te[i] - av[i] * w[i]) * im[i]
    dw[n - 1] = te[n - 2] - 0.0 - av[n - 1] * w[n - 1]



@njit(cache=True, inline="always")
def _control(fp, ip, wr, z, n, tpipe, dz):
    """Top-drive torque [N·m] of a controlled top-drive, of kind ``ip[I_CTRL]``; a kind with
    states reads them from ``z[2n:2n+ns]`` and writes their rates to ``dz[2n:2n+ns]``, its
    parameters from the row's "ctrl" slice; ``tpipe`` is the surface pipe torque. CTRL_PD:
    the general PD law of S1-S4 (docs/model.md §4), no states. CTRL_OBSERVED: that law on
    the observer's estimates (:func:`_observed_pd`). The field controllers: control_parts."""
    kind = ip[I_CTRL]
    if kind == CTRL_PD:
        return (-fp[F_KP1] * z[0] - fp[F_KP2] * z[n - 1] + fp[F_KD1] * (wr - z[n])
                + fp[F_KD2] * (wr - z[2 * n - 1]))
    if z.size > 2 * n and kind == CTRL_OBSERVED:  # (z.size folds for a sized case)
        return _observed_pd(fp, ip, wr, z, n, tpipe, dz)
    inv = NF + 2 * n + ip[I_NCS]
    cp = span(fp, inv + 4 * n, NCP)
    if kind == CTRL_SOFTTORQUE:
        # the inertia compensation solves node 0's acceleration exactly: node 0's absolute
        # damping belongs with the pipe torque there (control_parts' docstring)
        tpipe = tpipe + fp[inv + 3 * n] * z[n]
    return _cp.field_control(kind, cp, wr, z, n, tpipe, dz)


@njit(cache=True, inline="always")
def _observed_pd(fp, ip, wr, z, n, tpipe, dz):
    """CTRL_OBSERVED: the PD law with the bit's deviation angle and speed replaced by the
    observer's estimates (φ_0 − Σ φ̂_e and ŵ_N); then the observer's update from the surface
    signals only, the top-drive speed z[n] and the pipe torque ``tpipe``, with the motor
    torque just computed as its input u (docs/model.md §14.6)."""
    xo = 2 * n
    co = tail(fp, NF + 2 * n + ip[I_NCS] + 4 * n)
    xh = tail(z, xo)
    wb_hat = _cp.observed_bit_speed(xh, n)
    thb_hat = _cp.observed_bit_angle(z[0], xh, n)
    u = (-fp[F_KP1] * z[0] - fp[F_KP2] * thb_hat + fp[F_KD1] * (wr - z[n])
         + fp[F_KD2] * (wr - wb_hat))
    _cp.observer_update(co, 2 * n, xh, tail(dz, xo), u, z[n], tpipe)
    return u


@njit(cache=True, inline="always")
def _wob_bit_speed(ip, n, z):
    """The bit speed the weight-on-bit feedback sees: the observer's estimate under
    CTRL_OBSERVED (the field has no bit speed), else the bit's own."""
    if z.size > 2 * n and ip[I_CTRL] == CTRL_OBSERVED:
        return z[4 * n - 2]
    return z[2 * n - 1]


@njit(cache=True, inline="always")
def _bit_load(fp, ip, coef, n, z):
    """(W, T_bit) at ``z``: the actuator's weight-on-bit command and the bit law's torque."""
    wtop = z[n]
    wbit = z[2 * n - 1]
    wob = _chain_wob(fp, ip, wtop, _wob_bit_speed(ip, n, z))
    tb = compiled_torque(ip[I_LAW], coef, wbit, wob)
    return wob, tb


@njit(cache=True, inline="always")
def _chain_rhs(fp, ip, coef, n, z, dz, te):
    """Derivatives of the state ``z`` into ``dz``; returns (T_top, W, T_bit): the parts
    composed. Under imposed speed node 0 is held: its rates are 0 and T_top is the torque the
    motor must give to hold w_ref exactly."""
    inv = NF + 2 * n + ip[I_NCS]
    _plant(fp, n, inv, z, dz, te)
    wob, tb = _bit_load(fp, ip, coef, n, z)
    dz[2 * n - 1] = (dz[2 * n - 1] + tb) * fp[inv + n - 1]
    if ip[I_MODEL] == MODEL_IMPOSED:
        ttop = -dz[n]
        dz[0] = 0.0
        dz[n] = 0.0
    else:
        # products with reciprocals keep the divisions off the chain of stages (see bitrock)
        ttop = _control(fp, ip, fp[F_WREF], z, n, te[0], dz)
        dz[n] = (dz[n] + ttop) * fp[inv]
    return ttop, wob, tb


@njit(cache=True, inline="always")
def _element_torque(fp, inv, n, z, e):
    """Element ``e``'s torque alone, as :func:`_plant`'s first loop computes it."""
    return fp[inv + n + e] * (z[e] - z[e + 1]) + fp[inv + 2 * n + e] * (z[n + e] - z[n + e + 1])


@njit(cache=True, inline="always")
def _bit_rate(fp, ip, coef, n, z):
    """Row 2n - 1 of :func:`_chain_rhs` alone, O(1): the bit's acceleration at ``z`` (the
    last element's torque, the bit's absolute damping and the bit law, the same operations
    in the same order, so the same number), then (W, T_bit)."""
    inv = NF + 2 * n + ip[I_NCS]
    tel = _element_torque(fp, inv, n, z, n - 2)
    wob, tb = _bit_load(fp, ip, coef, n, z)
    return (tel - 0.0 - fp[inv + 4 * n - 1] * z[2 * n - 1] + tb) * fp[inv + n - 1], wob, tb


@njit(cache=True, inline="always")
def _chain_ends(fp, ip, coef, n, z, dz):
    """What :func:`_chain_rhs` returns, (T_top, W, T_bit), and the bit's speed row of ``dz``,
    O(1), for a case without controller states (imposed speed or CTRL_PD: the implicit
    method's cases, whose step gives the other rows, :func:`_step`)."""
    dz[2 * n - 1], wob, tb = _bit_rate(fp, ip, coef, n, z)
    inv = NF + 2 * n + ip[I_NCS]
    te0 = _element_torque(fp, inv, n, z, 0)
    if ip[I_MODEL] == MODEL_IMPOSED:
        return -(0.0 - te0 - fp[inv + 3 * n] * z[n]), wob, tb  # -dz[n] of _chain_rhs
    return _control(fp, ip, fp[F_WREF], z, n, te0, dz), wob, tb


@njit(cache=True)
def chain_rhs_point(fp, ip, z):
    """The right-hand side at one state of a chain row, then (T_top, W, T_bit)."""
    m = z.size
    n = (m - ip[I_NCS]) // 2
    coef = fp[F_COEF:F_COEF + N_COEF]
    out = np.empty(m + 3)
    ttop, wob, tb = _rhs_call(fp, ip, coef, n, z, out[:m], np.empty(n))
    out[m], out[m + 1], out[m + 2] = ttop, wob, tb
    return out


def rhs_point(fp, ip, z):
    """The right-hand side at one state, then (T_top, W, T_bit) (for tests and linear
    analysis from Python); under imposed speed node 0 is held at (0, w_ref), as in a run."""
    fp = np.asarray(fp, dtype=np.float64)
    ip = np.asarray(ip, dtype=np.int64)
    z = np.array(z, dtype=np.float64)
    if ip[I_MODEL] == MODEL_IMPOSED:
        n = (z.size - ip[I_NCS]) // 2
        z[0], z[n] = 0.0, fp[F_WREF]
    return chain_rhs_point(fp, ip, z)



# --- the step ------------------------------------------------------------------------------

N_SUB = 32  # RK4 substeps of a step in which the weight-on-bit saturation switches
#: the bits of 1e9, the node speed [rad/s] above which a run counts as diverged
#: (_chain_finite_long)
_WMAX_BITS = np.float64(1e9).view(np.int64)


@njit(cache=True, inline="always")
def _chain_rk4(fp, ip, coef, n, z, d, h, y, a, b, c, tmp, te):
    """One classical RK4 step from ``z`` (first stage ``d``) into ``y``; returns the step's
    integral of (w_ref - th0')² from the same stages (a fourth-order quadrature for free)."""
    wr = fp[F_WREF]
    m = z.size
    e1 = wr - z[n]
    for i in range(m):
        tmp[i] = z[i] + 0.5 * h * d[i]
    _chain_rhs(fp, ip, coef, n, tmp, a, te)
    e2s = wr - tmp[n]
    for i in range(m):
        tmp[i] = z[i] + 0.5 * h * a[i]
    _chain_rhs(fp, ip, coef, n, tmp, b, te)
    e3s = wr - tmp[n]
    for i in range(m):
        tmp[i] = z[i] + h * b[i]
    _chain_rhs(fp, ip, coef, n, tmp, c, te)
    e4s = wr - tmp[n]
    for i in range(m):
        y[i] = z[i] + h / 6.0 * (d[i] + 2 * a[i] + 2 * b[i] + c[i])
    return h / 6.0 * (e1 * e1 + 2 * e2s * e2s + 2 * e3s * e3s + e4s * e4s)


@njit(cache=True, inline="always")
def _chain_step(fp, ip, coef, n, z, d, h, wsrc, wmode, y, a, b, c, tmp, ys, ds, te):
    """One RK4 step of ``h`` from ``z`` (``d = f(z)``) into ``y``; returns its e2 increment.
    When the weight-on-bit command hits or leaves its saturation inside the step (or the
    constraint reading's W = 0), the kink (near a jump when the feedback speed sweeps the
    narrow unsaturated band within the step) drops a single RK4 step to first order, so the
    step is resolved with N_SUB substeps; only the steps containing a switch pay for them."""
    de2 = _chain_rk4(fp, ip, coef, n, z, d, h, y, a, b, c, tmp, te)
    if wsrc != 0 and _wob_switches(fp, wsrc, wmode, z[n], _wob_bit_speed(ip, n, z), y[n],
                                   _wob_bit_speed(ip, n, y)):
        de2 = _substeps(fp, ip, coef, n, z, h, y, a, b, c, tmp, ys, ds, te)
    return de2


@njit(cache=True)
def _substeps(fp, ip, coef, n, z, h, y, a, b, c, tmp, ys, ds, te):
    """N_SUB RK4 substeps of ``h`` from ``z`` into ``y``; returns their e2 increment. (Not
    inlined: rare, and a second inlined copy of the stages would double the compile time.)"""
    hs = h / N_SUB
    ys[:] = z
    de2 = 0.0
    for _ in range(N_SUB):
        _chain_rhs(fp, ip, coef, n, ys, ds, te)
        de2 += _chain_rk4(fp, ip, coef, n, ys, ds, hs, y, a, b, c, tmp, te)
        ys[:] = y
    return de2


@njit(cache=True)
def _rhs_call(fp, ip, coef, n, z, dz, te):
    """:func:`_chain_rhs` as a call (for the places run once per case)."""
    return _chain_rhs(fp, ip, coef, n, z, dz, te)


@njit(cache=True, inline="always")
def _step(fp, ip, coef, n, z, d, h, wsrc, wmode, y, nd, a, b, c, tmp, ys, ds, te, wk, tok):
    """The one dispatch point on the integrator ``ip[I_METHOD]``: ``d = f(z)`` on entry;
    the new state into ``y`` and ``f(y)`` into ``nd``; returns the step's e2 increment and
    (T_top, W, T_bit) at ``y``. METHOD_RK4 is :func:`_chain_step`; METHOD_IMPLICIT the RODAS3
    step of :mod:`stickslip.core.integrators` (``wk`` its work array), which gives ``f(y)``
    from its stages but on the bit's speed row (:func:`_chain_ends`); METHOD_IMEX the
    ARS(3,4,3) step of :mod:`stickslip.core.imex`, compiled for the size token ``tok``
    (_run_case). The others evaluate ``f(y)`` (:func:`_chain_rhs`)."""
    if ip[I_METHOD] == METHOD_IMPLICIT:
        de2 = _integrators.chain_implicit_step(fp, ip, coef, n, z, d, h, wsrc, wmode, y,
                                               a, b, c, nd, ds, te, wk)
        ttop, wob, tb = _chain_ends(fp, ip, coef, n, y, nd)
        return de2, ttop, wob, tb
    if ip[I_METHOD] == METHOD_IMEX:
        de2 = _imex.chain_imex_step(fp, ip, coef, n, z, d, h, wsrc, wmode, y, a, b, c, tmp,
                                    ys, ds, te, wk, tok)
    else:
        de2 = _chain_step(fp, ip, coef, n, z, d, h, wsrc, wmode, y, a, b, c, tmp, ys, ds, te)
    ttop, wob, tb = _chain_rhs(fp, ip, coef, n, y, nd, te)
    return de2, ttop, wob, tb



@njit(cache=True, inline="always")
def _chain_finite(y, n):
    """The state is finite and no node speed absurdly large (|w| <= 1e9; else: diverged).
    (A sized case's state, a few numbers that stay in registers.)"""
    for i in range(y.size):
        if not math.isfinite(y[i]):
            return False
    for i in range(n, 2 * n):
        if abs(y[i]) > 1e9:
            return False
    return True


@njit(cache=True, inline="always")
def _chain_finite_long(y, n):
    """:func:`_chain_finite` for a long state: as integer maxima of the bit patterns with
    the sign cleared (spans.bit_span: the order of non-negative doubles, inf above them,
    NaN above inf), in one pass with no early exit: those loops vectorise, where float
    comparisons with an exit do not (a 101-node chain: 0.19 → 0.025 µs a step)."""
    b = bit_span(y, 0, y.size)
    ma = 0
    ms = 0
    for i in range(n):
        ma = max(ma, b[i] & ABS_MASK)
        ms = max(ms, b[n + i] & ABS_MASK)
    for i in range(2 * n, y.size):
        ma = max(ma, b[i] & ABS_MASK)
    return ma < INF_BITS and ms <= _WMAX_BITS


@njit(cache=True, inline="always")
def _chain_section_diff(q, pc, n, wn, skip, sc):
    """Largest scaled state difference between two section crossings (angles times wn,
    controller state j times ``sc[j]``), leaving out component ``skip`` (the bit speed, on
    the section by construction)."""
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


@njit(cache=True, inline="always")
def _chain_settle_dev(z, zq, n, wn, wr, kappa, sc, rel):
    """``kappa |d| / w_ref``, ``d`` the scaled deviation from the equilibrium: controller
    states (state j times ``sc[j]``), node speeds, then angles times wn, bottom node first
    (the order of summation of the study's frozen numbers). ``rel`` (an angle-free
    controller, CTRL_ANGLE_FREE): the angles are node i's relative to node 0's, i >= 1 (a
    rigid turn is no deviation: the loop is invariant under it)."""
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


@njit(cache=True, fastmath={"reassoc"})
def _chain_settle_far(z, zq, n, wn, wr, kappa, sc, rel, tol):
    """True when :func:`_chain_settle_dev` is surely above ``tol``: the same sum of squares
    in any order (reassociated, so it vectorises, where the ordered sum is a serial chain
    of additions: ~6 % of a 101-node chain's kernel), compared with a margin of 1e-9 that
    is far above the two sums' difference: the same terms (not contracted), all
    non-negative, so at most ~2 m eps relative, and both sums are 0 only together. A long
    case far from its equilibrium, the usual step, then skips the ordered sum; one that may
    be within ``tol`` gets it, so the test's outcome and ``dev`` are unchanged. (Not
    inlined: an inlined function is compiled with its caller's flags, without reassoc;
    its loops index spans from 0, so that no index gets numba's wraparound select.)"""
    ns = z.size - 2 * n
    zc = span(z, 2 * n, ns)
    qc = span(zq, 2 * n, ns)
    w = span(z, n, n)
    s = 0.0
    for i in range(ns):
        s += ((zc[i] - qc[i]) * sc[i]) ** 2
    for i in range(n):
        s += (w[i] - wr) ** 2
    if rel:
        a = span(z, 1, n - 1)
        b = span(zq, 1, n - 1)
        d0 = z[0]
        q0 = zq[0]
        for i in range(n - 1):
            s += ((a[i] - d0 - (b[i] - q0)) * wn) ** 2
    else:
        for i in range(n):
            s += ((z[i] - zq[i]) * wn) ** 2
    return kappa / wr * math.sqrt(s) > tol * (1.0 + 1e-9)


@njit(cache=True, inline="always")
def _chain_record(rec, j, z, n, ttop, wob, tb):
    rec[j, 0] = z[n]
    rec[j, 1] = z[2 * n - 1]
    rec[j, 2] = z[0] - z[n - 1]
    rec[j, 3] = ttop
    rec[j, 4] = wob
    rec[j, 5] = tb
    if rec.shape[1] >= NCH + 2 * n:
        for i in range(n):
            rec[j, NCH + i] = z[n + i]      # node speeds
            rec[j, NCH + n + i] = z[i]      # node deviation angles
    if rec.shape[1] >= z.size + NCH:
        for i in range(2 * n, z.size):
            rec[j, NCH + i] = z[i]          # controller states

# --- the kernel ------------------------------------------------------------------------------

@njit(cache=True, inline="always")
def _buffer(tok, own, k, m):
    """Work vector k of the state's size m: on the caller's stack for a sized case (``tok``
    of length m; inlined, so the stack is _run_case's), else a span of the heap block
    ``own`` (room for k + 1 vectors at least). Either way a view with no owner's reference:
    the inlined parts bind it without reference counting (spans.py)."""
    if len(tok) > 0:
        return numba.carray(stack_like(tok), len(tok))
    return span(own, k * m, m)


@njit(cache=True)
def _run_case(fp, ip, z_init, tok, settle_tol, settle_hold, cycle_tol, out, rec):
    """One case from ``z_init`` to the horizon or an early exit (the module's docstring);
    returns its status, writes its outputs into ``out`` and its series into ``rec``.

    ``tok`` is the size token: a tuple of length m for a state size known when the kernel
    is compiled (numba specialises on the tuple's type and folds ``len(tok)``, so the loops
    over the state have constant trip counts and unroll; only the study's chain, n = 2, with
    ns = m - 4 controller states), or ``()`` for a size read from ``z_init``."""
    if len(tok) > 0:
        m = len(tok)
        n = 2  # sized for the study's chain only (run_arrays): n = 2, m = 2n + ns
    else:
        m = z_init.size
        n = (m - ip[I_NCS]) // 2
    # the rows as spans too (the caller holds them): see _buffer
    fp = span(fp, 0, fp.size)
    ip = span(ip, 0, ip.size)
    coef = span(fp, F_COEF, N_COEF)
    wr = fp[F_WREF]
    dt = fp[F_DT]
    t_end = fp[F_T]
    t_win = fp[F_TWIN]
    thr = fp[F_STICK]
    wn = fp[F_WN]
    imposed = ip[I_MODEL] == MODEL_IMPOSED
    can_settle = ip[I_SETTLE] >= 1 and (ip[I_EXIT] & EXIT_SETTLE) != 0
    pending = ip[I_SETTLE] == SETTLE_PENDING
    can_cycle = (ip[I_EXIT] & EXIT_CYCLE) != 0
    rec_every = ip[I_REC]
    wsrc = ip[I_WSRC] if fp[F_KW] > 0 and fp[F_WLIM] > 0 and fp[F_WOB] > 0 else 0
    cut = ip[I_CUT] == 1 and rec_every == 0
    jcut, jbit = fp[F_JCUT], fp[F_JBIT]
    wmode = ip[I_WMODE]
    wstop = wmode == WMODE_CONSTRAIN and rec_every == 0
    wlim = fp[F_WLIM]
    ib = 2 * n - 1  # the bit speed's index
    zq = span(fp, NF, m)
    kappa = fp[F_KAPPA]
    c0 = NF + 6 * n + (m - 2 * n) + CTRL_SCALE  # the controller states' scales (ns)
    sc = span(fp, c0, m - 2 * n)
    rel = False
    for k in CTRL_ANGLE_FREE:
        if ip[I_MODEL] != MODEL_IMPOSED and ip[I_CTRL] == k:
            rel = True

    # the work vectors' memory: the stack (a sized case) or ``own``, and ``own_wk`` (kept to
    # the case's end: keep() below)
    own = np.empty(0 if len(tok) > 0 else 13 * m)
    own_wk = np.zeros(_integrators.work_size(n) if ip[I_METHOD] == METHOD_IMPLICIT else
                      _imex.work_size(m - 2 * n) if ip[I_METHOD] == METHOD_IMEX else 0)
    wk = span(own_wk, 0, own_wk.size)
    z = _buffer(tok, own, 0, m)
    for i in range(m):
        z[i] = z_init[i]
    if imposed:
        z[0], z[n] = 0.0, wr
    d = _buffer(tok, own, 1, m)
    nd = _buffer(tok, own, 2, m)
    y = _buffer(tok, own, 3, m)
    a = _buffer(tok, own, 4, m)
    b = _buffer(tok, own, 5, m)
    c = _buffer(tok, own, 6, m)
    tmp = _buffer(tok, own, 7, m)
    ys = _buffer(tok, own, 8, m)
    ds = _buffer(tok, own, 9, m)
    q = _buffer(tok, own, 10, m)
    pc = _buffer(tok, own, 11, m)
    pc[:] = 0.0
    te = _buffer(tok, own, 12, m)  # the element torques (n - 1 <= m)

    wmin, wmax = np.inf, -np.inf
    stick = 0.0
    window = 0.0
    e2 = 0.0
    status = ST_OK
    n_cross_win = 0
    t_first_win = 0.0
    t_last_win = 0.0
    have_prev = False
    p_prev_period, t_prev_cross = -1.0, -1.0
    n_agree = 0
    cyc_e2, cyc_stick, cyc_t = 0.0, 0.0, 0.0
    cyc_lo, cyc_hi = np.inf, -np.inf
    t_settled = -1.0
    have_w, zw1, tw = False, 0.0, 0.0
    tpeak, t2, wint, e2w = 0.0, 0.0, 0.0, 0.0
    cyc_t2, cyc_w, cyc_e2w = 0.0, 0.0, 0.0  # (these cycles end exactly at the crossings)

    t = 0.0
    step = 0
    ttop, wob, tb = _rhs_call(fp, ip, coef, n, z, d, te)
    wexc = _excursion(fp, ip, z[n], _wob_bit_speed(ip, n, z))
    if rec_every > 0:
        _chain_record(rec, 0, z, n, ttop, wob, tb)
    if t >= t_win:
        wmin = min(wmin, z[ib])
        wmax = max(wmax, z[ib])
        have_w, zw1, tw = True, z[n - 1], t
        tpeak = abs(ttop)
    while t < t_end - 1e-9 * dt:
        h = min(dt, t_end - t)
        ttop0, wob0 = ttop, wob
        de2, ttop, wob, tb = _step(fp, ip, coef, n, z, d, h, wsrc, wmode, y, nd, a, b, c, tmp,
                                   ys, ds, te, wk, tok)
        if not (_chain_finite(y, n) if len(tok) > 0 else _chain_finite_long(y, n)):
            status = ST_DIVERGED
            break
        t_new = t + h
        step += 1
        e2 += de2
        dt2 = 0.5 * h * (ttop0 * ttop0 + ttop * ttop)  # trapezoids of the window integrals
        dw = 0.5 * h * (wob0 + wob)
        wexc = max(wexc, _excursion(fp, ip, y[n], _wob_bit_speed(ip, n, y)))
        y3 = y[ib]
        z3 = z[ib]

        in_win = _in_window(t_new, t_win, dt)
        stuck = abs(y3) < thr
        if in_win:
            if y3 < wmin:
                wmin = y3
            if y3 > wmax:
                wmax = y3
            window += h
            if stuck:
                stick += h
            tpeak = max(tpeak, abs(ttop))
            t2 += dt2
            wint += dw
            e2w += de2
            if not have_w:
                have_w, zw1, tw = True, y[n - 1], t_new
        cyc_e2 += de2
        cyc_t += h
        cyc_t2 += dt2
        cyc_w += dw
        cyc_e2w += de2
        if stuck:
            cyc_stick += h
        cyc_lo = min(cyc_lo, y3)
        cyc_hi = max(cyc_hi, y3)

        if z3 < wr <= y3:
            s = (wr - z3) / (y3 - z3)
            k13, nd3 = d[ib], nd[ib]
            for _ in range(4):
                p = _hermite(z3, k13, y3, nd3, h, s) - wr
                dp = ((6 * s * s - 6 * s) * z3 + (3 * s * s - 4 * s + 1) * h * k13
                      + (-6 * s * s + 6 * s) * y3 + (3 * s * s - 2 * s) * h * nd3)
                if dp == 0.0:
                    break
                s_new = s - p / dp
                s = min(max(s_new, 0.0), 1.0)
            tc = t + s * h
            for i in range(m):
                q[i] = _hermite(z[i], d[i], y[i], nd[i], h, s)
            if tc >= t_win:
                if n_cross_win == 0:
                    t_first_win = tc
                t_last_win = tc
                n_cross_win += 1
            shift = 0.0
            if have_prev:
                period = tc - t_prev_cross
                scale = cyc_hi - cyc_lo
                diff = _chain_section_diff(q, pc, n, wn, ib, sc) / scale
                n_agree = _cycles_agree(n_agree, diff, period, p_prev_period, cycle_tol)
                if can_cycle and n_agree >= 1 and rec_every == 0:
                    e2, window, stick, t_last_win, n_cross_win, t_new, shift = _skip_periods(
                        t_prev_cross, t_win, t_end, t_new, period, cyc_e2, cyc_stick, cyc_t,
                        e2, window, stick, t_last_win, n_cross_win)
                    e2w, t2, wint = _skip_window_sums(
                        t_prev_cross >= t_win, shift, period, cyc_e2w - (1.0 - s) * de2,
                        cyc_t2 - (1.0 - s) * dt2, cyc_w - (1.0 - s) * dw, e2w, t2, wint)
                    if shift > 0.0:
                        status = ST_PERIODIC
                p_prev_period = period
            cyc_e2, cyc_stick, cyc_t = 0.0, 0.0, 0.0
            # the crossing step's part after tc opens the next cycle (linear split)
            cyc_t2, cyc_w, cyc_e2w = (1.0 - s) * dt2, (1.0 - s) * dw, (1.0 - s) * de2
            cyc_lo, cyc_hi = np.inf, -np.inf
            for i in range(m):
                pc[i] = q[i]
            t_prev_cross = tc + shift  # the same phase, after the skipped periods
            have_prev = True

        if len(tok) > 0:  # copies: a sized case's buffers stay in registers
            for i in range(m):
                z[i] = y[i]
                d[i] = nd[i]
        else:  # swaps: spans of the case's memory block, no pass over the state
            z, y = y, z
            d, nd = nd, d
        t = t_new
        if rec_every > 0 and step % rec_every == 0:
            j = step // rec_every
            if j < rec.shape[0]:
                _chain_record(rec, j, z, n, ttop, wob, tb)

        if can_settle and rec_every == 0:
            if len(tok) == 0 and _chain_settle_far(z, zq, n, wn, wr, kappa, sc, rel,
                                                   settle_tol):
                dev = np.inf   # (a long state: the ordered sum only near the equilibrium)
            else:
                dev = _chain_settle_dev(z, zq, n, wn, wr, kappa, sc, rel)
            if dev <= settle_tol and pending:
                # kappa >= 1: no earlier step passed the test the true kappa would have
                status = ST_PENDING
                break
            if dev <= settle_tol:
                if t_settled < 0:
                    t_settled = t
                elif t - t_settled >= settle_hold:
                    wmin, wmax = _settled_extremes(t, t_win, wmin, wmax, wr, dev)
                    # the rest of the window at the equilibrium (bound of the peak: above);
                    # the integrals then span the window's full length, as ``window`` does
                    t_eq, w_eq, g = _settled_torque(fp, ip, coef, n, zq, q, nd, te, wn, wr)
                    rest = max(t_end - t_win, 0.0) - window
                    window = max(t_end - t_win, 0.0)
                    t2 += t_eq * t_eq * rest
                    wint += w_eq * rest
                    tpeak = max(tpeak, abs(t_eq) + g * dev * wr)
                    if ip[I_WSRC] != 0 and fp[F_KW] > 0:
                        du = fp[F_KW] * dev * wr
                        if wmode != WMODE_CONSTRAIN:
                            du = min(du, wlim * fp[F_WOB])
                        if du > 0.0:
                            wexc = max(wexc, du / fp[F_WOB] if fp[F_WOB] > 0 else np.inf)
                    status = ST_SETTLED
                    break
            else:
                t_settled = -1.0

        if wstop and wexc > wlim:
            status = ST_INFEASIBLE
            break

        if cut and _exceeds_cutoff(e2, t_end, wmin, wmax, jbit, jcut):
            status = ST_EXCEEDED
            break

    t_stop = t_end if status == ST_SETTLED else t
    if not have_w:
        wmean = wr if status == ST_SETTLED else np.nan
    elif t_stop > tw:
        wmean = wr + (z[n - 1] - zw1) / (t_stop - tw)
    else:
        wmean = z[ib]
    if (status == ST_OK or status == ST_PERIODIC) and wmean < thr:
        status = ST_STALLED
    out[O_WMEAN] = wmean
    out[O_WEXC] = wexc
    out[O_TPEAK] = tpeak
    out[O_T2] = t2
    out[O_WINT] = wint
    out[O_E2W] = e2w
    out[O_WMIN] = wmin
    out[O_WMAX] = wmax
    out[O_STICK] = stick
    out[O_WINDOW] = window
    out[O_E2] = e2
    out[O_PERIOD] = _mean_period(t_first_win, t_last_win, n_cross_win)
    out[O_TSTOP] = t
    out[O_STEPS] = step
    out[O_BITRANGE_T] = t_end - t_win
    keep(own, own_wk)
    return status


@njit(cache=True, parallel=True)
def _run_batch(fpar, ipar, z0, tok, settle_tol, settle_hold, cycle_tol, out, status, rec):
    n = fpar.shape[0]
    for i in prange(n):
        status[i] = _run_case(fpar[i], ipar[i], z0[i], tok, settle_tol, settle_hold,
                              cycle_tol, out[i], rec[i])

def stable_step(jacobian_radius: float, dt_max: float, courant: float) -> float:
    """Fixed RK4 step from the fastest time scale: ``min(dt_max, courant / rho)``.

    ``rho`` bounds the spectral radius of the Jacobian over every state the run can visit
    (steepest bit-rock slope, controller gains); RK4 is stable for |lambda h| up to ~2.8,
    and ``courant = 1.5`` keeps the stiff, strongly damped stick phase accurate too.
    """
    if not np.isfinite(jacobian_radius) or jacobian_radius <= 0:
        return dt_max
    return min(dt_max, courant / jacobian_radius)


def _resolve_workers(workers):
    if workers is None or workers == -1:
        return numba.config.NUMBA_NUM_THREADS
    return max(1, min(int(workers), numba.config.NUMBA_NUM_THREADS))

def run_arrays(fpar, ipar, z0, *, settle_tol=1e-6, settle_hold=0.0, cycle_tol=1e-5,
               n_record=0, workers=None):
    """Run a prepared batch. Returns ``(out[n, NO], status[n], rec[n, n_record, width])``.

    Every row is a chain's (:func:`chain_columns`; the lumped string's is its n = 2 chain,
    built by ``stickslip.core.cases``); a case records ``NCH + 2n + ns`` channels: the NCH
    channels, then the node speeds and angles, then the controller states.
    ``workers`` threads share the batch inside this process (all cores by default). To run
    on an executor (threads, processes, a dask cluster) use
    :func:`stickslip.core.simulation.run_rows`, which sends chunks of the batch here.
    """
    n = fpar.shape[0]
    out = np.full((n, NO), np.nan)
    status = np.zeros(n, dtype=np.int64)
    nodes, ns = _batch_sizes(fpar, ipar, z0)
    width = NCH + 2 * nodes + ns
    rec = np.full((n, max(n_record, 1), width), np.nan)  # one unused slot per case if not recording
    if n == 0:
        return out, status, rec[:0]
    # the study's chain is compiled with its state size as a constant (see _run_case): under
    # S1-S4 (ns = 0) and under the field controllers (ns = 1: PI, SoftTorque; 4: ZTorque)
    tok = (0.0,) * (2 * nodes + ns) if nodes == 2 and ns in SIZED_STATES else ()
    nthreads = _resolve_workers(workers)
    old = numba.get_num_threads()
    numba.set_num_threads(nthreads)
    try:
        # cases end early at different times: hand them out one by one
        with numba.parallel_chunksize(1):
            _run_batch(np.ascontiguousarray(fpar, dtype=np.float64),
                       np.ascontiguousarray(ipar, dtype=np.int64),
                       np.ascontiguousarray(z0, dtype=np.float64), tok,
                       settle_tol, settle_hold, cycle_tol, out, status, rec)
    finally:
        numba.set_num_threads(old)
    return out, status, (rec if n_record else rec[:0])


def _batch_sizes(fpar, ipar, z0):
    """``(n, ns)`` of a batch: one chain and one controller size for all its rows, the
    state's width 2n + ns and the rows' width NF + chain_width(n, ns); known kinds only."""
    m = z0.shape[1]
    ns = int(ipar[0, I_NCS]) if ipar.shape[0] else 0
    if ipar.shape[0] and np.any(ipar[:, I_NCS] != ns):
        raise ValueError("ip[I_NCS] must be the same for every case of a batch")
    nodes = (m - ns) // 2
    if nodes < 2 or 2 * nodes + ns != m or fpar.shape[1] != NF + chain_width(nodes, ns):
        raise ValueError(f"rows of width {fpar.shape[1]} and states of width {m} (ns = {ns}) "
                         f"are not a chain's: want 2n + ns states and NF + chain_width(n, ns) "
                         "floats per row")
    controlled = ipar[:, I_MODEL] != MODEL_IMPOSED
    if np.any(~np.isin(ipar[controlled, I_CTRL], CTRL_KINDS)):
        raise ValueError(f"ip[I_CTRL] must be one of {CTRL_KINDS}")
    observed = controlled & (ipar[:, I_CTRL] == CTRL_OBSERVED)
    if np.any(observed) and (ns != 2 * nodes or np.any(ipar[observed, I_METHOD] != METHOD_RK4)):
        raise ValueError("CTRL_OBSERVED needs ns = 2n observer states and METHOD_RK4")
    imex = ipar[:, I_METHOD] == METHOD_IMEX
    if np.any(imex) and (ns == 0 or np.any(~controlled[imex])
                         or np.any(~np.isin(ipar[imex, I_CTRL], CTRL_ANGLE_FREE))):
        raise ValueError("METHOD_IMEX integrates a field controller (CTRL_PI, CTRL_SOFTTORQUE, "
                         "CTRL_ZTORQUE) with its states")
    return nodes, ns


# the other integrators (they read this module's parts: imported last)
from . import imex as _imex  # noqa: E402
from . import integrators as _integrators  # noqa: E402
