"""The one builder of a case's engine record (docs/model.md §6, §13.7).

Every case is a chain of n nodes (:meth:`Parameters.chain`; the study's lumped string is the
chain of n = 2, :meth:`Chain.from_lumped`). Its ``fp`` row is the NF scalar fields of
:mod:`stickslip.core.engine` followed by the chain block whose slices come only from
``engine.chain_columns(n)``; its ``ip`` row the I_* fields. Every path (``simulate``,
``simulate_batch``, maps, tuning) builds its rows here: :func:`rows` for the case itself,
:func:`set_cutoff` for the tuner's cost cutoff, :func:`recording` for a recorded run's grid.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from . import engine as E
from ..control import field_linear as FL
from ..control.controllers import ControlLaw, FieldLaw
from .integrators import implicit_step, method_id
from .imex import STEP_COST
from ..models.linear import (
    as_shape, is_chain, settle_frequency, settle_spectrum, spectral_radius_bound)
from ..models.systems import chain_equilibrium
from ..models.parameters import Parameters


class Cutoff(NamedTuple):
    """The tuner's cost cutoff: a case stops (``exceeded``) once ``sqrt(e2 / T) +
    bit_weight * (bit-speed range so far)`` passes ``cost`` (one per case; inf: no cutoff)."""

    cost: np.ndarray
    bit_weight: float


def width(params: Parameters, ns: int = 0) -> int:
    """Floats of a case's ``fp`` row for ``params``' string (``ns`` controller states)."""
    return E.NF + E.chain_width(params.chain().inertia.size, ns)


def observed(control) -> bool:
    """Whether ``control`` runs on the bit-speed observer (CTRL_OBSERVED)."""
    return control is not None and getattr(control, "bit_speed", "measured") == "observed"


def n_states(control, params: Parameters) -> int:
    """ns, the controller states of a case: the observer's 2n, a field controller's own, or
    none (None and the general law)."""
    if observed(control):
        return 2 * params.chain().inertia.size
    return control.n_states if isinstance(control, FieldLaw) else 0


def rows(control, params: Parameters, w_ref, wob, settings, lazy=False):
    """Engine rows ``(fp, ip)`` for cases at ``w_ref`` [rad/s] and ``wob`` [kN] (broadcast);
    ``control`` None (imposed speed), a ControlLaw or a LawBatch (one gain set per case).
    ``lazy``: a long chain's settle test may be left pending (:func:`_settle`)."""
    w_ref = np.atleast_1d(np.asarray(w_ref, float))
    wob = np.atleast_1d(np.asarray(wob, float))
    w_ref, wob = np.broadcast_arrays(w_ref, wob)
    n = w_ref.size
    ns = n_states(control, params)
    fp = np.zeros((n, width(params, ns)))
    ip = np.zeros((n, E.NI), dtype=np.int64)
    _string(fp, params, ns)
    _operating_point(fp, w_ref, wob)
    _bit_law(fp, ip, params)
    _settings(fp, ip, settings, w_ref)
    if isinstance(control, FieldLaw):
        _field(fp, ip, control, params, w_ref, wob, settings)
        return fp, ip
    _control(fp, ip, control)
    if observed(control):
        _observed(fp, ip, control, params, w_ref, wob, settings, ns)
        return fp, ip
    _step(fp, ip, control, params, w_ref, wob, settings)
    _settle(fp, ip, control, params, w_ref, wob, lazy)
    return fp, ip


def resolve_pending(fp, ip, eager_rows):
    """Arm the deferred settle tests of rows ``fp, ip`` (in place) from ``eager_rows() ->
    (fp, ip)``, the same batch's rows built with the eigendecomposition."""
    fe, ie = eager_rows()
    todo = ip[:, E.I_SETTLE] == E.SETTLE_PENDING
    fp[todo, E.F_KAPPA] = fe[todo, E.F_KAPPA]
    ip[todo, E.I_SETTLE] = ie[todo, E.I_SETTLE]


def _observed(fp, ip, control, params, w_ref, wob, settings, ns):
    """CTRL_OBSERVED (docs/model.md §14.6): the observer designed on the case's string and
    packed into the "ctrl" slice; RK4's step, the equilibrium (estimate = truth) and the
    settle test from the closed-loop Jacobian including the observer's states."""
    from ..control import observer as ob
    from ..control.parts import pack_observer
    from ..validation import InputError
    if settings.integrator == "implicit":
        raise InputError("integrator: 'implicit' has no observer states; with bit_speed "
                         "observed use 'rk4' (or 'auto')")
    chain = params.chain()
    n = chain.inertia.size
    obs = ob.engine_observer(chain)
    cols = E.chain_columns(n, ns)
    ip[:, E.I_CTRL] = E.CTRL_OBSERVED
    ip[:, E.I_NCS] = ns
    ip[:, E.I_METHOD] = E.METHOD_RK4
    co = pack_observer(obs)
    fp[:, cols["ctrl"].start:cols["ctrl"].start + co.size] = co
    jac = observed_jacobians(chain, obs, params, control, w_ref, wob)
    rho = np.abs(np.linalg.eigvals(jac["bound"])).max(axis=(-1, -2))
    fp[:, E.F_DT] = [E.stable_step(r, settings.dt_max, settings.courant) for r in rho]
    has_eq = np.broadcast_to(np.asarray(control.proportional) > 0, w_ref.shape)
    if not has_eq.any():
        return
    zeq = chain_equilibrium(chain, params, control, w_ref, wob)
    xeq = ob.observer_equilibrium(zeq, params.bit_rock.torque(w_ref, wob), obs)
    fp[has_eq, cols["zeq"]] = np.concatenate([zeq, xeq], axis=-1)[has_eq]
    j = jac["tangent"]
    stable = np.linalg.eigvals(j).real.max(axis=-1) < 0
    d = np.concatenate([np.full(n, settle_frequency(params)), np.ones(n + ns)])
    from ..models.linear import MAX_SETTLE_STATES
    kappa = (np.full(j.shape[0], np.inf) if n + n + ns > MAX_SETTLE_STATES  # as for a chain
             else np.array([_cond_of_eigvecs(x * d[:, None] / d[None, :]) for x in j]))
    fp[has_eq, E.F_KAPPA] = np.where(np.isfinite(kappa), kappa, 0.0)[has_eq]
    ip[:, E.I_SETTLE] = (stable & has_eq & np.isfinite(kappa)).astype(np.int64)


def _cond_of_eigvecs(j):
    _, v = np.linalg.eig(j)
    with np.errstate(all="ignore"):
        k = np.linalg.cond(v)
    return k if np.isfinite(k) else np.inf


def observed_jacobians(chain, obs, params, control, w_ref, wob) -> dict:
    """Closed-loop Jacobians with the observer (observer.observed_pd_jacobian, which is
    affine in the gains, the bit's slope and its weight-on-bit loop gain: built from its
    parts once, then for every case at once). ``"tangent"``: at the steady rotation (cases,
    m, m); ``"bound"``: (cases, k, m, m) at the slopes and loop gains a run can meet (the
    steepest slope, zero, the tangent; the loop off, linear, or at its largest gain: the
    estimate, not the bit, sets whether it saturates), for the RK4 step."""
    from ..control.observer import observed_pd_jacobian
    law = params.bit_rock
    c = control
    src = c.wob_source
    base = observed_pd_jacobian(chain, obs, wob_source=src)
    unit = {k: observed_pd_jacobian(chain, obs, wob_source=src, **{k: 1.0}) - base
            for k in ("kP1", "kP2", "kD1", "kD2", "bit_slope")}
    unit["loop"] = observed_pd_jacobian(chain, obs, wob_source=src, kW=1.0,
                                        bit_dwob=1.0) - base
    shape = w_ref.shape
    g = {k: as_shape(getattr(c, k), shape)
         for k in ("kP1", "kP2", "kD1", "kD2", "kW")}
    kw = g["kW"] if (c.wob_limit > 0 or c.wob_limit_mode == "constrain") else np.zeros(shape)
    if src == "none":
        kw = np.zeros(shape)

    def at(slope, loop):
        j = base + sum(g[k][:, None, None] * unit[k] for k in ("kP1", "kP2", "kD1", "kD2"))
        return j + slope[:, None, None] * unit["bit_slope"] + loop[:, None, None] * unit["loop"]

    slope = law.slope(w_ref, wob) + np.zeros(shape)
    loop = law.dtorque_dwob(w_ref, wob) * kw
    f = c.wob_limit
    steep = -law.max_abs_slope(wob * (1.0 + f)) + np.zeros(shape)
    tmax = law.max_abs_torque(1.0)
    if not np.isfinite(tmax):
        tmax = np.abs(law.torque(3.0 * w_ref, 1.0))
    big = -kw * tmax
    bound = np.stack([at(s, lp) for s in (steep, np.zeros(shape), slope)
                      for lp in (np.zeros(shape), loop, big)], axis=1)
    return {"tangent": at(slope, loop), "bound": bound}


def observed_max_real_eigenvalue(params: Parameters, control, w_ref, wob) -> np.ndarray:
    """Largest real part of the closed loop's eigenvalues with the observer [1/s] (the linear
    map of a strategy on the observed bit speed)."""
    from ..control import observer as ob
    w_ref, wob = np.broadcast_arrays(np.asarray(w_ref, float), np.asarray(wob, float))
    chain = params.chain()
    j = observed_jacobians(chain, ob.engine_observer(chain), params, control, w_ref.ravel(),
                           wob.ravel())["tangent"]
    return np.linalg.eigvals(j).real.max(axis=-1).reshape(w_ref.shape)


def controller_states(control, params: Parameters, w_ref, wob, init: str) -> np.ndarray:
    """Initial controller states (cases, ns): the observer's at rest (zero: it knows
    nothing) or, for ``init="steady"``, at the steady rotation (estimate = truth, the bit's
    kick unseen); (cases, 0) without controller states."""
    w_ref, wob = np.broadcast_arrays(np.asarray(w_ref, float), np.asarray(wob, float))
    ns = n_states(control, params)
    if ns == 0 or init == "rest" or not observed(control):
        return np.zeros(w_ref.shape + (ns,))
    from ..control import observer as ob
    chain = params.chain()
    zeq = chain_equilibrium(chain, params, control, w_ref, wob)
    return ob.observer_equilibrium(zeq, params.bit_rock.torque(w_ref, wob),
                                   ob.engine_observer(chain))


def _field(fp, ip, law, params, w_ref, wob, settings):
    """A field controller's rows (docs/model.md §14.8): its kind, states and packed
    parameters (control_parts.pack) and their scales in the settle norm; the step from the
    loop Jacobian's spectral radius; the equilibrium with the controller's steady states,
    kappa and the settle test's arming from the loop Jacobian without the rigid turn
    (field_linear). SoftTorque's f_c must lie below the Nyquist frequency of the step."""
    from ..control import parts as CP
    chain = params.chain()
    n = chain.inertia.size
    ns = law.n_states
    cols = E.chain_columns(n, ns)
    rules = law.rules(params)
    ip[:, E.I_MODEL] = E.MODEL_TWO_DOF
    ip[:, E.I_CTRL] = CP.KINDS[law.kind]
    ip[:, E.I_NCS] = ns
    fp[:, E.F_WLIM] = law.wob_limit
    ip[:, E.I_WMODE] = E.WOB_LIMIT_MODES.index(law.wob_limit_mode)
    c0 = cols["ctrl"].start
    for i in range(fp.shape[0]):
        cp = CP.pack(rules[i if len(rules) > 1 else 0], chain.inertia[0])
        fp[i, c0:c0 + cp.size] = cp
    sc = FL.state_scales(law, params)
    fp[:, c0 + E.CTRL_SCALE:c0 + E.CTRL_SCALE + ns] = sc
    # the step: RK4's, or IMEX's with the stiff loop implicit (docs/model.md §14.11); the
    # implicit method's stage solves know the chain's Jacobian, not the controller's
    if settings.integrator == "implicit":
        from ..validation import InputError
        raise InputError(f"integrator: 'implicit' does not integrate the {law.kind} "
                         "controller's states; use 'imex' (or 'auto') or 'rk4'")
    def steps(rho):
        return np.array([E.stable_step(r, settings.dt_max, settings.courant) for r in rho])

    ip[:, E.I_METHOD] = E.METHOD_RK4
    if settings.integrator == "rk4":
        fp[:, E.F_DT] = steps(FL.spectral_radius_bound(law, params, rules, w_ref, wob))
    else:
        rho, rho_e, block = FL.radius_bounds(law, params, rules, w_ref, wob)
        step, wide = steps(rho), steps(rho_e)
        _imex_block(fp, c0 + E.CTRL_SCALE + ns, params, block)
        # "auto": IMEX where it is the cheaper (imex.STEP_COST: an IMEX step in RK4 steps)
        use = (np.ones(wide.size, dtype=bool) if settings.integrator == "imex"
               else step * STEP_COST < wide)
        ip[use, E.I_METHOD] = E.METHOD_IMEX
        fp[:, E.F_DT] = np.where(use, wide, step)
    if law.kind == "softtorque":
        from ..control.field import check_tuning_frequency
        check_tuning_frequency(rules[0].f_c, float(fp[:, E.F_DT].max()))
    zeq = FL.equilibrium(law, params, rules, w_ref, wob)
    has_eq = np.all(np.isfinite(zeq), axis=1)
    fp[:, cols["zeq"]] = np.where(has_eq[:, None], zeq, 0.0)
    stable = FL.max_real_eigenvalue(law, params, rules, w_ref, wob) < 0
    kappa = FL.transient_bound(law, params, rules, w_ref, wob)
    fp[:, E.F_KAPPA] = np.where(has_eq & np.isfinite(kappa), kappa, 0.0)
    ip[:, E.I_SETTLE] = (stable & has_eq & np.isfinite(kappa)).astype(np.int64)


def _imex_block(fp, off, params, block):
    """The IMEX step's implicit block (imex.py) into the rows from column ``off``: the
    block L row-major (field_linear.stiff_block, one per case), then its saturated L_00,
    the top-drive's own damping -(c_0 + d_0) / I_0 (the controller's torque a constant at
    the limit)."""
    chain = params.chain()
    p = block.shape[-1]
    fp[:, off:off + p * p] = block.reshape(block.shape[0], p * p)
    fp[:, off + p * p] = -(chain.damping[0] + chain.absolute_damping[0]) / chain.inertia[0]


def _step(fp, ip, control, params, w_ref, wob, settings):
    """The integrator (SimSettings.integrator) and its step: RK4's from the spectral radius
    bound, the implicit method's from the highest natural frequency (docs/model.md §13.7)."""
    chain = params.chain() if is_chain(params) else None
    method = method_id(settings.integrator, chain)
    ip[:, E.I_METHOD] = method
    if method == E.METHOD_IMPLICIT:
        fp[:, E.F_DT] = implicit_step(chain, control, settings.dt_max)
        return
    rho = spectral_radius_bound(params, control, w_ref, wob)
    fp[:, E.F_DT] = [E.stable_step(r, settings.dt_max, settings.courant) for r in rho]


def _string(fp, params, ns=0):
    """The chain: 1/inertia, element stiffness and damping, absolute damping; the scalar
    F_I, F_I0 (bit and top node) for reference; F_K, F_C are per element (NaN here)."""
    chain = params.chain()
    cols = E.chain_columns(chain.inertia.size, ns)
    fp[:, E.F_I], fp[:, E.F_I0] = chain.inertia[-1], chain.inertia[0]
    fp[:, E.F_K], fp[:, E.F_C] = np.nan, np.nan
    fp[:, cols["inv_inertia"]] = 1.0 / chain.inertia
    fp[:, cols["k"]] = chain.stiffness
    fp[:, cols["c"]] = chain.damping
    fp[:, cols["ca"]] = chain.absolute_damping
    fp[:, E.F_WN] = settle_frequency(params)


def _operating_point(fp, w_ref, wob):
    fp[:, E.F_WREF] = w_ref
    fp[:, E.F_WOB] = wob * 1e3


def _control(fp, ip, control):
    c = ControlLaw() if control is None else control
    fp[:, E.F_KP1], fp[:, E.F_KP2], fp[:, E.F_KD1], fp[:, E.F_KD2] = c.kP1, c.kP2, c.kD1, c.kD2
    fp[:, E.F_KW] = c.kW * 1e3
    fp[:, E.F_WLIM] = c.wob_limit
    ip[:, E.I_MODEL] = E.MODEL_IMPOSED if control is None else E.MODEL_TWO_DOF
    ip[:, E.I_WSRC] = ("none", "top", "bit").index(c.wob_source)
    ip[:, E.I_WMODE] = E.WOB_LIMIT_MODES.index(c.wob_limit_mode)


def _bit_law(fp, ip, params):
    law = params.bit_rock
    fp[:, E.F_COEF:E.F_COEF + len(law.coefficients())] = law.coefficients()
    ip[:, E.I_LAW] = law.law_id


def _settings(fp, ip, settings, w_ref):
    """Horizon, window, stick threshold and early exits (:class:`SimSettings`)."""
    fp[:, E.F_T] = settings.duration
    fp[:, E.F_TWIN] = settings.window
    fp[:, E.F_STICK] = settings.stick_threshold * w_ref
    ip[:, E.I_EXIT] = (E.EXIT_SETTLE | E.EXIT_CYCLE) if settings.early_exit else 0


#: a chain of at least this many states defers its settle test's eigendecomposition when
#: the caller can run a case again (``rows(..., lazy=True)``): a 100-element string's takes
#: ~9 ms, a quarter of its stick-slip run, which never comes near its equilibrium
LAZY_SETTLE_STATES = 64


def _settle(fp, ip, control, params, w_ref, wob, lazy=False):
    """The equilibrium, its eigenvector condition number kappa and whether the settle test
    is armed (a linearly stable equilibrium with a finite kappa). ``lazy`` (a chain of
    LAZY_SETTLE_STATES states or more): kappa and the stability are left for later
    (:func:`resolve_pending`); the test is armed with kappa = 1 and a case that passes it
    stops as pending (engine.ST_PENDING)."""
    n = fp.shape[0]
    if control is None:
        has_eq = np.ones(n, dtype=bool)
    else:
        has_eq = np.broadcast_to(np.asarray(control.proportional) > 0, (n,))
        if not has_eq.any():
            return
    chain = params.chain()
    zeq = chain_equilibrium(chain, params, control, w_ref, wob)
    fp[has_eq, E.chain_columns(chain.inertia.size)["zeq"]] = zeq[has_eq]
    if lazy and 2 * chain.inertia.size >= LAZY_SETTLE_STATES:
        fp[has_eq, E.F_KAPPA] = 1.0
        ip[:, E.I_SETTLE] = np.where(has_eq, E.SETTLE_PENDING, 0)
        return
    lam, kappa = settle_spectrum(params, control, w_ref, wob, fp[0, E.F_WN] if n else None,
                                 stable_only=True)
    stable = lam < 0
    fp[has_eq, E.F_KAPPA] = np.where(np.isfinite(kappa), kappa, 0.0)[has_eq]
    ip[:, E.I_SETTLE] = (stable & has_eq & np.isfinite(kappa)).astype(np.int64)


def set_cutoff(fp, ip, cutoff: Cutoff | None):
    """The tuner's cost cutoff into the rows (in place); None leaves them without one."""
    if cutoff is None:
        return
    c = np.broadcast_to(np.asarray(cutoff.cost, float), (fp.shape[0],))
    ip[:, E.I_CUT] = np.isfinite(c)
    fp[:, E.F_JCUT] = np.where(np.isfinite(c), c, 0.0)
    fp[:, E.F_JBIT] = cutoff.bit_weight


def recording(fp, ip, duration: float, sample_interval: float):
    """Rows of the recorded run: copies whose steps divide a common sample grid. Returns
    ``(fp, ip, t)``; the engine records every ``ip[:, I_REC]``-th step."""
    fp, ip = fp.copy(), ip.copy()
    ns = int(np.ceil(duration / sample_interval - 1e-9))
    dt_sample = duration / ns
    m = np.maximum(1, np.ceil(dt_sample / fp[:, E.F_DT] - 1e-9)).astype(np.int64)
    fp[:, E.F_DT] = dt_sample / m
    ip[:, E.I_REC] = m
    return fp, ip, np.linspace(0.0, duration, ns + 1)
