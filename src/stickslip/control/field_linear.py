"""Linear analysis and engine rows of the field controllers (docs/model.md §14.8).

A case under a field controller (controllers.FieldLaw) runs on the engine with the
controller's states in ``z[2n:2n+ns]``. These controllers read no absolute angle, only the
twists, speeds and their own states, so the closed loop is invariant under a rigid turn of
every node: its Jacobian in the engine's coordinates has the eigenvalue 0 of that turn,
which is no instability. Stability, the step's spectral radius bound and the settle test's
kappa are therefore taken from the Jacobian without it, ``field_control.loop_jacobian``
(twists, node speeds, controller states; tests/test_field_engine.py checks it against
finite differences of the engine's right-hand side), and the settle test measures the node
angles relative to node 0's (engine._chain_settle_dev).

The settle norm's coordinates (engine.CTRL_SCALE): relative angles times wn, node speeds,
controller state j times its scale (:func:`state_scales`).
"""
from __future__ import annotations

import numpy as np

from . import field as fc


def _chain_tau(params, w_ref, wob):
    """(motor torque, pipe torque on node 0) at the steady rotation [N·m], per case."""
    chain = params.chain()
    tau = -params.bit_rock.torque(w_ref, wob)
    ca = chain.absolute_damping
    return tau + w_ref * ca.sum(), tau + w_ref * ca[1:].sum()


def state_scales(law, params) -> np.ndarray:
    """Scale of each controller state in the settle norm (to rad/s, like the node speeds):
    an integral of the speed error [rad] times wn (as the node angles), a filtered speed
    [rad/s] times 1, a filtered torque [N·m] divided by the string's impedance zeta (the
    torque of a wave of that speed: ZTorque's own conversion)."""
    from ..models.linear import settle_frequency
    wn = settle_frequency(params)
    if law.kind == "ztorque":
        zeta = law.impedance(params).zeta
        return np.array([wn, 1.0, 1.0 / zeta, 1.0 / zeta])
    return np.array([wn])


def equilibrium(law, params, rules, w_ref, wob) -> np.ndarray:
    """(cases, 2n + ns): every node at w_ref, node 0's angle 0 (a rigid turn is free; the
    relative angles are the twists'), the controller at its steady states
    (field_control.steady_states; ZTorque's filtered speed at w_ref, its filtered torques at
    the pipe torque); NaN where there is none (no integral action, or the motor past its
    limit)."""
    from ..models.systems import chain_equilibrium
    chain = params.chain()
    n = chain.inertia.size
    z = chain_equilibrium(chain, params, None, w_ref, wob)
    motor, pipe = _chain_tau(params, w_ref, wob)
    out = np.full((w_ref.size, 2 * n + law.n_states), np.nan)
    out[:, :2 * n] = z
    for i in range(w_ref.size):
        r = rules[i if len(rules) > 1 else 0]
        if r.ki <= 0 or not abs(motor[i]) < r.torque_limit:
            continue
        x = fc.steady_states(r, motor[i])
        if r.kind == "ztorque":
            x = np.array([x[0], w_ref[i], pipe[i], pipe[i]])
        out[i, 2 * n:] = x
    return out


def jacobians(law, params, rules, w_ref, wob, slope=None) -> np.ndarray:
    """(cases, m', m') loop Jacobians (field_control.loop_jacobian, coordinates twists,
    speeds, states; node 0's absolute damping added to SoftTorque's pipe torque as the
    engine does), at the bit's tangent at w_ref or ``slope`` [N·m·s/rad] (broadcast)."""
    chain = params.chain()
    sl = params.bit_rock.slope(w_ref, wob) if slope is None else \
        np.broadcast_to(np.asarray(slope, float), w_ref.shape)
    base = {}
    out = []
    for i in range(w_ref.size):
        j = i if len(rules) > 1 else 0
        if j not in base:
            base[j] = (fc.loop_jacobian(chain, rules[j], 0.0),
                       fc.loop_jacobian(chain, rules[j], 1.0))
        j0, j1 = base[j]
        out.append(j0 + (j1 - j0) * sl[i])  # linear in the slope
    return np.array(out)


def max_real_eigenvalue(law, params, rules, w_ref, wob) -> np.ndarray:
    return np.linalg.eigvals(jacobians(law, params, rules, w_ref, wob)).real.max(axis=-1)


def spectral_radius_bound(law, params, rules, w_ref, wob) -> np.ndarray:
    """Largest |eigenvalue| [1/s] over the bit slopes a run meets: the steepest (at w = 0),
    none and the tangent at w_ref (no weight-on-bit feedback: W = W_ref). The motor
    unsaturated: saturation removes the controller's gains from the loop."""
    steep = -params.bit_rock.max_abs_slope(wob)
    rho = np.zeros(w_ref.shape)
    for sl in (steep, 0.0, None):
        J = jacobians(law, params, rules, w_ref, wob, sl)
        rho = np.maximum(rho, np.abs(np.linalg.eigvals(J)).max(axis=-1))
    return rho


def stiff_indices(n: int, ns: int) -> np.ndarray:
    """The IMEX step's implicit block in the loop coordinates of :func:`jacobians`: the
    top-drive speed (node 0) and the controller's states; in the engine's state the same
    variables are ``z[n]`` and ``z[2n:2n+ns]``, in the same order."""
    ne = n - 1
    return np.concatenate([[ne], np.arange(ne + n, ne + n + ns)])


def stiff_block(law, params, rules, w_ref, wob) -> np.ndarray:
    """(cases, p, p), p = 1 + ns: the loop Jacobian's block over the top-drive speed and the
    controller's states, motor unsaturated (docs/model.md §14.11). The controller is linear
    there, so this block does not depend on the state or the bit slope (its rows hold the
    stiff loop: a stiff PI's ``-(Kp + c_0 + d_0) / I_0``, ZTorque's inner loop through the
    filtered speed)."""
    n = params.chain().inertia.size
    s = stiff_indices(n, law.n_states)
    return jacobians(law, params, rules, w_ref, wob, 0.0)[:, s][:, :, s]


def radius_bounds(law, params, rules, w_ref, wob):
    """``(rho, rho_explicit, block)``: :func:`spectral_radius_bound` (RK4's step), the same
    bound of the IMEX step's explicit part (the loop Jacobian minus the implicit block), and
    that block (:func:`stiff_block`), from one set of Jacobians at the bit slopes of
    :func:`spectral_radius_bound`. With the motor saturated the controller's torque leaves
    both the Jacobian and the block, so the explicit part's bound is the same."""
    n = params.chain().inertia.size
    s = stiff_indices(n, law.n_states)
    steep = -params.bit_rock.max_abs_slope(wob)
    block = stiff_block(law, params, rules, w_ref, wob)
    rho = np.zeros(w_ref.shape)
    rho_e = np.zeros(w_ref.shape)
    for sl in (steep, 0.0, None):
        J = jacobians(law, params, rules, w_ref, wob, sl)
        rho = np.maximum(rho, np.abs(np.linalg.eigvals(J)).max(axis=-1))
        J[np.ix_(np.arange(J.shape[0]), s, s)] -= block
        rho_e = np.maximum(rho_e, np.abs(np.linalg.eigvals(J)).max(axis=-1))
    return rho, rho_e, block


def transient_bound(law, params, rules, w_ref, wob) -> np.ndarray:
    """kappa: condition number of the eigenvector matrix in the settle norm's coordinates
    (node i's angle relative to node 0's times wn, i >= 1; speeds; scaled states)."""
    from ..models.linear import settle_frequency
    chain = params.chain()
    n = chain.inertia.size
    ne = n - 1
    wn = settle_frequency(params)
    sc = state_scales(law, params)
    # r_i = th_i - th_0 = -(phi_0 + ... + phi_{i-1})
    T = np.zeros((ne + n + sc.size,) * 2)
    T[:ne, :ne] = -wn * np.tril(np.ones((ne, ne)))
    T[ne:ne + n, ne:ne + n] = np.eye(n)
    T[ne + n:, ne + n:] = np.diag(sc)
    Ti = np.linalg.inv(T)
    J = T @ jacobians(law, params, rules, w_ref, wob) @ Ti
    _, V = np.linalg.eig(J)
    with np.errstate(all="ignore"):
        kappa = np.linalg.cond(V)
    return np.where(np.isfinite(kappa), kappa, np.inf)
