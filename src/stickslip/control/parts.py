"""Compiled parts of the field controllers and the observer, for the engine's ``_control``
(docs/model.md §14.7; the engine's controller interface, §14.10: controller kinds
dispatched by integer, parameters from the row's "ctrl" slice, states in ``z[2n:2n+ns]``,
derivatives into ``dz[2n:2n+ns]``).

Each torque function takes ``cp`` (that controller's parameters, a float array), the
reference ``wr`` and top-drive speed ``wtop`` [rad/s], the surface pipe torque ``tpipe``
[N·m] (element 0's torque on node 0), its states ``x`` and writes their derivatives to
``dx``; it returns the motor torque after the limit. :func:`pack` fills ``cp`` from a rule of
:mod:`stickslip.control.field`, :func:`pack_observer` from an :class:`~stickslip.control.observer.Observer`.

Parameter layouts (``cp``) and states (``x``):

- ``CTRL_PI``: [Kp, Ki, T_max]; x = [q], q' = e = wr − wtop; T = sat(Kp e + Ki q).
- ``CTRL_SOFTTORQUE``: [Kp, Ki, T_max, I_0, I_comp]; x = [q];
  T = sat((I_0 P − I_comp tpipe)/(I_0 − I_comp)), P = Kp e + Ki q: the feed-forward
  I_comp w_0' with w_0' = (T − tpipe)/I_0 solved exactly (I_0 the node-0 inertia; a node-0
  absolute damping d_0 belongs in ``tpipe`` as + d_0 w_0 here).
- ``CTRL_ZTORQUE``: [Kp, Ki, T_max, g/ζ, 1/T_hp, 1/T_lp, 1/T_w]; x = [q, w_f, y_lp, y_hp];
  e = wr − w_f − (g/ζ)(y_lp − y_hp), q' = e, w_f' = (wtop − w_f)/T_w,
  y_lp' = (tpipe − y_lp)/T_lp, y_hp' = (y_lp − y_hp)/T_hp; T = sat(Kp e + Ki q).
- observer: [F (m·m, row-major), B (m), L (m·2, row-major)]; x̂' = F x̂ + B u + L (wtop, tpipe).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ..core.spans import tail

# CTRL_PD = 0 is the engine's general PD law of S1–S4
CTRL_PI, CTRL_SOFTTORQUE, CTRL_ZTORQUE = 1, 2, 3
KINDS = {"pi": CTRL_PI, "softtorque": CTRL_SOFTTORQUE, "ztorque": CTRL_ZTORQUE}
#: parameters and states per kind
NCP = {CTRL_PI: 3, CTRL_SOFTTORQUE: 5, CTRL_ZTORQUE: 7}
NCS = {CTRL_PI: 1, CTRL_SOFTTORQUE: 1, CTRL_ZTORQUE: 4}


@njit(cache=True, inline="always")
def _sat(t, tmax):
    return min(max(t, -tmax), tmax)


@njit(cache=True, inline="always")
def pi_command(cp, co, wr, wtop, tpipe, x, xo):
    """The PI's torque command before the limit (linear in the state); its parameters from
    ``cp[co:]``, its states from ``x[xo:]`` (offsets, not slices: the IMEX step calls these
    at every stage)."""
    return cp[co] * (wr - wtop) + cp[co + 1] * x[xo]


@njit(cache=True, inline="always")
def pi_torque(cp, wr, wtop, tpipe, x, dx):
    dx[0] = wr - wtop
    return _sat(pi_command(cp, 0, wr, wtop, tpipe, x, 0), cp[2])


@njit(cache=True, inline="always")
def softtorque_command(cp, co, wr, wtop, tpipe, x, xo):
    p = cp[co] * (wr - wtop) + cp[co + 1] * x[xo]
    return (cp[co + 3] * p - cp[co + 4] * tpipe) / (cp[co + 3] - cp[co + 4])


@njit(cache=True, inline="always")
def softtorque_torque(cp, wr, wtop, tpipe, x, dx):
    dx[0] = wr - wtop
    return _sat(softtorque_command(cp, 0, wr, wtop, tpipe, x, 0), cp[2])


@njit(cache=True, inline="always")
def _ztorque_error(cp, co, wr, x, xo):
    return wr - x[xo + 1] - cp[co + 3] * (x[xo + 2] - x[xo + 3])


@njit(cache=True, inline="always")
def ztorque_command(cp, co, wr, wtop, tpipe, x, xo):
    return cp[co] * _ztorque_error(cp, co, wr, x, xo) + cp[co + 1] * x[xo]


@njit(cache=True, inline="always")
def ztorque_torque(cp, wr, wtop, tpipe, x, dx):
    wf = x[1]
    ylp = x[2]
    yhp = x[3]
    dx[0] = _ztorque_error(cp, 0, wr, x, 0)
    dx[1] = (wtop - wf) * cp[6]
    dx[2] = (tpipe - ylp) * cp[5]
    dx[3] = (ylp - yhp) * cp[4]
    return _sat(ztorque_command(cp, 0, wr, wtop, tpipe, x, 0), cp[2])


@njit(cache=True, inline="always")
def field_torque(kind, cp, wr, wtop, tpipe, x, dx):
    """Dispatch by kind (CTRL_PI, CTRL_SOFTTORQUE, CTRL_ZTORQUE); NaN for another kind."""
    if kind == CTRL_PI:
        return pi_torque(cp, wr, wtop, tpipe, x, dx)
    if kind == CTRL_SOFTTORQUE:
        return softtorque_torque(cp, wr, wtop, tpipe, x, dx)
    if kind == CTRL_ZTORQUE:
        return ztorque_torque(cp, wr, wtop, tpipe, x, dx)
    return np.nan


@njit(cache=True, inline="always")
def field_command(kind, cp, co, wr, wtop, tpipe, x, xo):
    """The torque command before the limit (what field_torque clips to ±T_max, cp[co + 2]),
    parameters at ``cp[co:]``, states at ``x[xo:]``."""
    if kind == CTRL_PI:
        return pi_command(cp, co, wr, wtop, tpipe, x, xo)
    if kind == CTRL_SOFTTORQUE:
        return softtorque_command(cp, co, wr, wtop, tpipe, x, xo)
    if kind == CTRL_ZTORQUE:
        return ztorque_command(cp, co, wr, wtop, tpipe, x, xo)
    return np.nan


@njit(cache=True, inline="always")
def field_control(kind, cp, wr, z, n, tpipe, dz):
    """The engine's view (docs/model.md §14.10): the controller's states are
    ``z[2n:2n+ns]``, their derivatives go to ``dz[2n:2n+ns]``, the top-drive speed is
    ``z[n]``; returns T_top."""
    return field_torque(kind, cp, wr, z[n], tpipe, tail(z, 2 * n), tail(dz, 2 * n))


@njit(cache=True, inline="always")
def observer_part(co, z, n, dz, u, tpipe):
    """The engine's view of the observer: its 2n states at ``z[2n:4n]``, derivatives into
    ``dz[2n:4n]``, measurements z[n] (top-drive speed) and ``tpipe``; ``u`` the motor
    torque (computed first, from the estimates: no algebraic loop)."""
    observer_update(co, 2 * n, tail(z, 2 * n), tail(dz, 2 * n), u, z[n], tpipe)


@njit(cache=True, inline="always")
def observer_update(co, m, xh, dxh, u, wtop, tpipe):
    """dx̂ = F x̂ + B u + L (wtop, tpipe), with ``co`` = [F (m·m), B (m), L (m·2)]."""
    b = m * m
    lo = b + m
    for i in range(m):
        s = co[b + i] * u + co[lo + 2 * i] * wtop + co[lo + 2 * i + 1] * tpipe
        row = i * m
        for j in range(m):
            s += co[row + j] * xh[j]
        dxh[i] = s


@njit(cache=True, inline="always")
def observed_bit_speed(xh, n):
    """ω̂ of the bottom node (the estimate's entry 2n − 2)."""
    return xh[2 * n - 2]


@njit(cache=True, inline="always")
def observed_bit_angle(phi0, xh, n):
    """The bottom node's deviation angle from node 0's (known) one minus the estimated
    twists: θ̂_N − w_ref t = φ_0 − Σ_e φ̂_e."""
    s = phi0
    for e in range(n - 1):
        s -= xh[e]
    return s


def pack(rule, node0_inertia=None) -> np.ndarray:
    """``cp`` of a rule (StiffPI, SoftTorque, ZTorque), in the layout above. SoftTorque's
    I_0 is ``node0_inertia`` [kg·m²], the inertia the engine integrates on node 0 (for a
    chain from geometry I_TD plus half the first element's: ``chain.inertia[0]``), by
    default the rule's ``inertia_top`` (the lumped string's node 0)."""
    from .field import SoftTorque, StiffPI, ZTorque
    if isinstance(rule, ZTorque):
        return np.array([rule.kp, rule.ki, rule.torque_limit,
                         rule.impedance_factor / rule.zeta, 1.0 / rule.high_pass,
                         1.0 / rule.low_pass, 1.0 / rule.speed_filter])
    if isinstance(rule, SoftTorque):
        i0 = rule.inertia_top if node0_inertia is None else float(node0_inertia)
        if not i0 > rule.inertia_comp:
            raise ValueError("node0_inertia must exceed the compensated inertia I_comp")
        return np.array([rule.kp, rule.ki, rule.torque_limit, i0, rule.inertia_comp])
    if isinstance(rule, StiffPI):
        return np.array([rule.kp, rule.ki, rule.torque_limit])
    raise TypeError(f"no compiled part for {type(rule).__name__}")


def kind_of(rule) -> int:
    return KINDS[rule.kind]


def n_states(rule) -> int:
    return NCS[kind_of(rule)]


def pack_observer(obs) -> np.ndarray:
    """[F row-major, B, L row-major] of an Observer (m = its state count)."""
    return np.concatenate([np.ascontiguousarray(obs.F).ravel(), obs.B,
                           np.ascontiguousarray(obs.L).ravel()]).astype(float)
