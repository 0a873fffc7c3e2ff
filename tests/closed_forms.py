"""The study's hand-written closed forms for the lumped string (two inertias, one spring-
damper), kept as test oracles: production code builds the equilibria and Jacobians from the
parts (the n = 2 chain, models.chain_equilibrium, linear.chain_jacobian), and the tests
check it against these (tests/test_chain_kernel.py)."""
import numpy as np


def imposed_equilibrium(params, w_ref, wob):
    """(phi0, phib, w0, wb) of the steady rotation under imposed speed: the pipe twisted to
    balance T_bit(w_ref)."""
    w_ref, wob = np.broadcast_arrays(np.asarray(w_ref, float), np.asarray(wob, float))
    tb = params.bit_rock.torque(w_ref, wob)
    z = np.zeros(w_ref.shape + (4,))
    z[..., 1] = tb / params.string.stiffness
    z[..., 2] = w_ref
    z[..., 3] = w_ref
    return z


def two_dof_equilibrium(params, law, w_ref, wob):
    """The closed loop's equilibrium for a ControlLaw or a LawBatch; NaN rows where
    ``kP1 + kP2 == 0`` (none exists)."""
    w_ref, wob, kp2, prop = np.broadcast_arrays(np.asarray(w_ref, float), np.asarray(wob, float),
                                                np.asarray(law.kP2, float),
                                                np.asarray(law.proportional, float))
    k = params.string.stiffness
    tau = -params.bit_rock.torque(w_ref, wob)
    with np.errstate(divide="ignore", invalid="ignore"):
        phi0 = np.where(prop > 0, -tau * (1.0 - kp2 / k) / prop, np.nan)
    z = np.zeros(w_ref.shape + (4,))
    z[..., 0] = phi0
    z[..., 1] = phi0 - tau / k
    z[..., 2] = w_ref
    z[..., 3] = w_ref
    return z


def lumped_jacobian(params, control, w_ref, wob):
    """The 2 x 2 (imposed speed, (thb - w_ref t, thb')) or 4 x 4 (closed loop) Jacobian."""
    s = params.string
    law = params.bit_rock
    w_ref, wob = np.broadcast_arrays(np.asarray(w_ref, float), np.asarray(wob, float))
    sl = law.slope(w_ref, wob)
    i, k, c = s.inertia_bit, s.stiffness, s.damping
    if control is None:
        J = np.zeros(w_ref.shape + (2, 2))
        J[..., 0, 1] = 1.0
        J[..., 1, 0] = -k / i
        J[..., 1, 1] = (-c + sl) / i
        return J
    i0 = s.inertia_top
    kw = (control.kW if control.wob_limit > 0 or control.wob_limit_mode == "constrain"
          else 0.0)
    dtw = law.dtorque_dwob(w_ref, wob) * kw
    J = np.zeros(w_ref.shape + (4, 4))
    J[..., 0, 2] = 1.0
    J[..., 1, 3] = 1.0
    J[..., 2, 0] = (-control.kP1 - k) / i0
    J[..., 2, 1] = (-control.kP2 + k) / i0
    J[..., 2, 2] = (-control.kD1 - c) / i0
    J[..., 2, 3] = (-control.kD2 + c) / i0
    J[..., 3, 0] = k / i
    J[..., 3, 1] = -k / i
    J[..., 3, 2] = (c + (dtw if control.wob_source == "top" else 0.0)) / i
    J[..., 3, 3] = (-c + sl + (dtw if control.wob_source == "bit" else 0.0)) / i
    return J


def lumped_rows(fp, params, control, w_ref, wob):
    """The rows of the lumped string written from the closed forms (the two-inertia model's
    I0, I, k, c and its equilibrium) into the n = 2 chain block, in place of the builder's:
    what the former four-state kernel ran on."""
    from stickslip.core import engine as E

    s = params.string
    f = fp.copy()
    cols = E.chain_columns(2)
    f[:, cols["inv_inertia"]] = 1.0 / np.array([s.inertia_top, s.inertia_bit])
    f[:, cols["k"]] = s.stiffness
    f[:, cols["c"]] = s.damping
    f[:, cols["ca"]] = 0.0
    z = (imposed_equilibrium(params, w_ref, wob) if control is None
         else two_dof_equilibrium(params, control, w_ref, wob))
    has_eq = np.isfinite(z[..., 0])  # the builder leaves zeq 0 where none exists
    zeq = f[:, cols["zeq"]]
    zeq[has_eq] = z[has_eq]
    f[:, cols["zeq"]] = zeq
    return f


# --- the field controllers (docs/model.md §14.8): formerly control.field.steady_states and
# control.field.loop_jacobian, and control.observer.observed_pd_jacobian (the package builds
# both from the loop's compiled right-hand side now, stickslip.engine.linearize) -----------
def field_steady_states(rule, steady_torque):
    """The controller's states at the steady rotation, where the motor gives
    ``steady_torque`` [N·m] (the bit's resisting torque plus the chain's absolute drag):
    e = 0, so Ki ∫e = T (PI, SoftTorque: the compensation's feed-forward is zero at constant
    speed); ZTorque also has w_f = w_ref and y_lp = y_hp = T. Refused (NoEquilibriumError)
    without integral action or with T at or past the torque limit (``w_f`` is returned as
    0: its deviation, w_f − w_ref; the engine's w_f state is absolute)."""
    from stickslip.validation import NoEquilibriumError
    t = float(steady_torque)
    if rule.ki == 0:
        raise NoEquilibriumError("ki: a steady rotation needs integral action (ki > 0)")
    if abs(t) >= rule.torque_limit:
        raise NoEquilibriumError(f"torque_limit: the steady torque {t:g} N·m needs the motor "
                                 f"at or past its limit {rule.torque_limit:g} N·m")
    q = t / rule.ki
    if rule.kind == "ztorque":
        return np.array([q, 0.0, t, t])
    return np.array([q])


def field_equilibrium(chain, rule, bit_torque, w_ref):
    """The engine's steady rotation of ``chain`` under the field controller ``rule`` (its
    state: deviation angles with node 0's 0, node speeds, the controller's states with
    ZTorque's w_f absolute), the bit torque ``bit_torque`` [N·m] at ``w_ref`` [rad/s]:
    element e carries the bit's resisting torque plus the absolute drag of the nodes below
    it, the motor the whole."""
    n = chain.inertia.size
    ca = chain.absolute_damping
    tau = -float(bit_torque)
    carried = np.array([tau + w_ref * ca[e + 1:].sum() for e in range(n - 1)])
    z = np.zeros(2 * n)
    z[1:n] = -np.cumsum(carried / chain.stiffness)
    z[n:] = w_ref
    motor = tau + w_ref * ca.sum()
    x = field_steady_states(rule, motor)
    if rule.kind == "ztorque":
        x = np.array([x[0], w_ref, carried[0], carried[0]])
    return np.concatenate([z, x])


def field_loop_jacobian(chain, rule, bit_slope, node0_inertia=None):
    """Jacobian of the chain under a field controller at its steady rotation (motor
    unsaturated), in the coordinates (twists φ_e (N), node speeds (N+1), controller states):
    the absolute angle does not enter these controllers, so it is left out (it would only
    add the eigenvalue 0 of a rigid turn). ``bit_slope`` = ∂T_bit/∂w at w_ref [N·m·s/rad].
    SoftTorque's feed-forward solves node 0's balance with ``node0_inertia`` (default the
    rule's I_TD, the lumped string's node 0; the engine's is ``chain.inertia[0]``) and the
    load the string puts on node 0, its pipe torque and node 0's absolute damping."""
    n = chain.inertia.size
    ne = n - 1
    ns = {"pi": 1, "softtorque": 1, "ztorque": 4}[rule.kind]
    m = ne + n + ns
    d = np.zeros((ne, n))
    d[np.arange(ne), np.arange(ne)] = 1.0
    d[np.arange(ne), np.arange(1, n)] = -1.0
    minv = 1.0 / chain.inertia
    j = np.zeros((m, m))
    sw, sc = slice(ne, ne + n), slice(ne + n, m)
    j[:ne, sw] = d
    j[sw, :ne] = -(minv[:, None] * (d.T @ np.diag(chain.stiffness)))
    j[sw, sw] = -(minv[:, None] * (d.T @ np.diag(chain.damping) @ d
                                   + np.diag(chain.absolute_damping)))
    j[ne + n - 1, ne + n - 1] += bit_slope * minv[-1]
    # the pipe torque on node 0 and the speed error, as rows over the state
    tpipe = np.zeros(m)
    tpipe[0] = chain.stiffness[0]
    tpipe[ne] += chain.damping[0]
    tpipe[ne + 1] -= chain.damping[0]
    e = np.zeros(m)
    ctrl = np.zeros((ns, m))
    if rule.kind == "ztorque":
        q, wf, ylp, yhp = range(ne + n, m)
        g = rule.impedance_factor / rule.zeta
        e[wf], e[ylp], e[yhp] = -1.0, -g, g
        ctrl[0] = e
        ctrl[1, ne], ctrl[1, wf] = 1 / rule.speed_filter, -1 / rule.speed_filter
        ctrl[2] = tpipe / rule.low_pass
        ctrl[2, ylp] -= 1 / rule.low_pass
        ctrl[3, ylp], ctrl[3, yhp] = 1 / rule.high_pass, -1 / rule.high_pass
        torque = rule.kp * e
        torque[q] += rule.ki
    else:
        e[ne] = -1.0
        ctrl[0] = e
        p = rule.kp * e
        p[ne + n] += rule.ki
        ic = getattr(rule, "inertia_comp", 0.0)
        i0 = rule.inertia_top if node0_inertia is None else float(node0_inertia)
        load = tpipe.copy()
        load[ne] += chain.absolute_damping[0]
        torque = (i0 * p - ic * load) / (i0 - ic)
    j[ne] += torque * minv[0]
    j[sc] = ctrl
    return j


def twist_coordinates(n, ns):
    """``T`` with ``x_twists = T x_generic``: from the generic reduced coordinates of an
    angle-free loop (angles relative to node 0's, ψ_i = θ_i − θ_0, i = 1..n−1; speeds;
    states) to :func:`field_loop_jacobian`'s (twists φ_e = θ_e − θ_{e+1} = ψ_e − ψ_{e+1},
    ψ_0 = 0; speeds; states). A Jacobian maps as ``T J T⁻¹``."""
    ne = n - 1
    t = np.eye(ne + n + ns)
    a = np.zeros((ne, ne))
    for e in range(ne):
        if e >= 1:
            a[e, e - 1] = 1.0
        a[e, e] = -1.0
    t[:ne, :ne] = a
    return t


def observed_pd_jacobian(chain, obs, *, kP1=0.0, kP2=0.0, kD1=0.0, kD2=0.0, kW=0.0,
                         wob_source="none", bit_slope=0.0, bit_dwob=0.0):
    """Jacobian at the steady rotation of the chain under the general PD law (docs/model.md
    §7) with the bit's angle and speed replaced by the observer's estimates, in
    (deviation angles (n), speeds (n), observer states (2n)) (docs/model.md §14.6):

        T = −kP1 φ_0 − kP2 (φ_0 − Σ φ̂_e) − kD1 δw_0 − kD2 δŵ_N
        δT_bit = bit_slope δw_N + bit_dwob kW δw_src,   w_src = w_0 ("top") or ŵ_N ("bit")
        δx̂' = F δx̂ + B δT + L (δw_0, δT_0)

    (the weight-on-bit unsaturated, as at the equilibrium; ``bit_dwob`` = ∂T_bit/∂W in N·m/kN,
    kW in kN·s/rad). ``obs`` a control.observer.Observer, designed or in the engine's
    scaling (observer.engine_observer)."""
    assert wob_source in ("none", "top", "bit")
    n = chain.inertia.size
    m = obs.F.shape[0]
    assert m == 2 * n, f"observer: {m} states, the chain needs {2 * n}"
    size = 2 * n + m
    _, kk, cc = chain.matrices()
    minv = 1.0 / chain.inertia
    j = np.zeros((size, size))
    j[:n, n:2 * n] = np.eye(n)
    j[n:2 * n, :n] = -(minv[:, None] * kk)
    j[n:2 * n, n:2 * n] = -(minv[:, None] * cc)
    xo = 2 * n                  # first observer state
    bit_hat = xo + 2 * n - 2    # ŵ_N
    torque = np.zeros(size)
    torque[0] = -kP1 - kP2
    torque[xo:xo + n - 1] = kP2
    torque[n] = -kD1
    torque[bit_hat] += -kD2
    j[n] += torque * minv[0]
    bit = np.zeros(size)
    bit[2 * n - 1] = bit_slope
    if wob_source == "top":
        bit[n] += bit_dwob * kW
    elif wob_source == "bit":
        bit[bit_hat] += bit_dwob * kW
    j[2 * n - 1] += bit * minv[-1]
    y = np.zeros((2, size))     # (δw_0, δT_0) over the state
    y[0, n] = 1.0
    y[1, 0], y[1, 1] = chain.stiffness[0], -chain.stiffness[0]
    y[1, n], y[1, n + 1] = chain.damping[0], -chain.damping[0]
    j[xo:] = obs.B[:, None] * torque[None, :] + obs.L @ y
    j[xo:, xo:] += obs.F
    return j


def observed_pd_equilibrium(params, law, w_ref, wob, torque_scale=1.0):
    """The lumped string's steady rotation under the PD law ``law`` on the observer's
    estimates (estimate = truth): :func:`two_dof_equilibrium`, then the observer's states:
    the twist, the two speeds and the bit torque [N·m] over ``torque_scale`` (1 for a
    designed observer; the engine's scaling, control.observer.torque_scale, for
    observer.engine_observer's)."""
    z = two_dof_equilibrium(params, law, w_ref, wob)
    tb = params.bit_rock.torque(np.asarray(w_ref, float), np.asarray(wob, float))
    x = np.stack([z[..., 0] - z[..., 1], z[..., 2], z[..., 3],
                  tb / torque_scale + 0.0 * z[..., 0]], axis=-1)
    return np.concatenate([z, x], axis=-1)


# --- the N-node chain's Jacobian (formerly models.linear.chain_jacobian) and the lumped
# string's record written from the closed forms (formerly lumped_rows, the row protocol's):
# the package builds both from the parts now (stickslip.engine.linearize, parts.strings) ---
def _chain_gains(control, shape):
    names = ("kP1", "kP2", "kD1", "kD2")
    if control is None:
        return {g: np.zeros(shape) for g in names}
    return {g: np.broadcast_to(np.asarray(getattr(control, g), float), shape) for g in names}


def chain_jacobian(chain, control, slope, dtw, gains=None):
    """Jacobian(s) of the N-node chain in the engine's coordinates (deviation angles of the
    nodes, then their speeds; node 0 dropped under imposed speed), for arrays ``slope``
    (dT_bit/dw) and ``dtw`` (dT_bit/dW times the weight-on-bit loop gain); shape
    (..., m, m). Built from the chain's M, K, C: ``[[0, I], M⁻¹ [-K, -C]]`` plus the bit's
    tangent on the bit node and the general control law (docs/model.md §7) on node 0. Each
    row's torques are summed before the division by the node's inertia: for the lumped
    string (N = 1) that is :func:`lumped_jacobian` operation for operation."""
    slope = np.asarray(slope, float)
    dtw = np.broadcast_to(np.asarray(dtw, float), slope.shape)
    n = chain.inertia.size
    nb = n - 1
    _, K, C = chain.matrices()
    torque = np.empty(slope.shape + (n, 2 * n))  # d(torque on node i)/dz
    torque[...] = np.concatenate([-K, -C], axis=1)
    torque[..., nb, n + nb] += slope
    J = np.zeros(slope.shape + (2 * n, 2 * n))
    J[..., :n, n:] = np.eye(n)
    if control is None:
        J[..., n:, :] = torque / chain.inertia[:, None]
        keep = [i for i in range(2 * n) if i not in (0, n)]
        return J[..., keep, :][..., keep]
    g = _chain_gains(control, slope.shape) if gains is None else gains
    src = {"top": 0, "bit": nb}.get(control.wob_source)
    if src is not None:
        torque[..., nb, n + src] += dtw
    torque[..., 0, 0] -= g["kP1"]
    torque[..., 0, nb] -= g["kP2"]
    torque[..., 0, n] -= g["kD1"]
    torque[..., 0, n + nb] -= g["kD2"]
    J[..., n:, :] = torque / chain.inertia[:, None]
    return J


def lumped_record_values(params):
    """The lumped string's record (stickslip.parts.strings.lumped.Lumped.Record) written from
    the two-inertia model's I0, I, k, c."""
    s = params.string
    return {"inv_top": 1.0 / s.inertia_top, "inv_bit": 1.0 / s.inertia_bit,
            "k": s.stiffness, "c": s.damping}


def lumped_prepared(prep, params, control, init, perturbation=0.05):
    """A copy of the engine's prepared batch ``prep`` (stickslip.engine.run.Prepared) of the
    lumped string whose string record and equilibrium (the settle test's, and the initial
    state of ``init="steady"``) are written from the closed forms, in place of the
    builder's: what the former four-state kernel ran on."""
    import copy
    import dataclasses

    from stickslip.parts.base import batch_record
    from stickslip.parts.strings.lumped import Lumped

    lin = copy.copy(prep.lin)
    lin.records = dict(lin.records, string=batch_record(Lumped.Record, prep.cases,
                                                        lumped_record_values(params)))
    z = (imposed_equilibrium(params, prep.w_ref, prep.wob) if control is None
         else two_dof_equilibrium(params, control, prep.w_ref, prep.wob))
    has_eq = np.isfinite(z[..., 0])  # the builder leaves zeq 0 where none exists
    z0 = prep.z0.copy()
    if init == "steady":
        z0 = z.copy()
        z0[:, 3] *= 1.0 + perturbation
    return dataclasses.replace(prep.with_case(zeq=np.where(has_eq[:, None], z, 0.0)),
                               lin=lin, z0=z0)
