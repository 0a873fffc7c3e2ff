"""Linear analysis about the steady rotation at ``w_ref`` (spec §6).

The Jacobian is analytic, in the engine's deviation coordinates: ``(thb - w_ref t, thb')`` for
the imposed-speed model and ``(th0 - w_ref t, thb - w_ref t, th0', thb')`` for the 2-DOF
closed loop. The bit torque enters through its tangent ``dT_bit/dw`` at ``w_ref`` and, with
weight-on-bit feedback, through ``dT_bit/dW`` times the feedback gain (the saturation is
inactive at the equilibrium unless its band is zero). Tests check it against finite
differences of the engine's own right-hand side.
"""
from __future__ import annotations

import numpy as np

from .parameters import Parameters


def jacobian_rows(params: Parameters, control, w_ref, wob, slope=None, dtw=None) -> np.ndarray:
    """Jacobian(s) for arrays of ``w_ref`` [rad/s] and ``wob`` [kN]; shape (..., n, n).

    ``control`` is ``None`` for the imposed-speed model or a ControlLaw. ``slope`` overrides
    dT_bit/dw (used to bound the spectral radius over all bit speeds).
    """
    s = params.string
    law = params.bit_rock
    w_ref = np.asarray(w_ref, dtype=float)
    wob = np.asarray(wob, dtype=float)
    w_ref, wob = np.broadcast_arrays(w_ref, wob)
    sl = law.slope(w_ref, wob) if slope is None else np.broadcast_to(slope, w_ref.shape)
    i, k, c = s.inertia_bit, s.stiffness, s.damping
    if control is None:
        J = np.zeros(w_ref.shape + (2, 2))
        J[..., 0, 1] = 1.0
        J[..., 1, 0] = -k / i
        J[..., 1, 1] = (-c + sl) / i
        return J
    i0 = s.inertia_top
    # saturating with a zero band cuts the loop; read as a constraint, nothing clips it
    kw = (control.kW if control.wob_limit > 0 or control.wob_limit_mode == "constrain"
          else 0.0)
    if dtw is None:  # N·m per rad/s of feedback speed (``dtw`` overrides, for bounds)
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


def max_real_eigenvalue(params: Parameters, control, w_ref, wob) -> np.ndarray:
    """Largest real part of the eigenvalues [1/s]; positive: the steady rotation is unstable."""
    J = jacobian_rows(params, control, w_ref, wob)
    return np.linalg.eigvals(J).real.max(axis=-1)


def spectral_radius_bound(params: Parameters, control, w_ref, wob) -> np.ndarray:
    """Largest |eigenvalue| [1/s] over the states a run can visit (step-size choice).

    The Jacobian is evaluated at every combination of bit-rock slope and weight-on-bit loop
    gain that can occur together: the steepest slope (at w = 0 for the laws here, with the
    weight-on-bit at its upper limit) with the loop saturated; the tangent at w_ref with the
    loop at its linear gain; and, for feedback from the bit speed, every bit speed inside the
    loop's unsaturated band ``|w - w_ref| < f W_ref / kW`` with slope and loop together (the
    loop is inactive outside that band). Feedback from the top-drive speed can be unsaturated
    whatever the bit does, so there the steepest slope meets the loop's largest gain.

    With the limit read as a constraint (``wob_limit_mode="constrain"``) nothing clips the
    command, but a run whose weight-on-bit leaves the band stops there (infeasible), so the
    states it integrates are those above, the loop linear over the whole band: the same
    cases bound them. (A recorded run goes on past the band; there the step is not covered.)
    """
    law = params.bit_rock
    w_ref = np.asarray(w_ref, dtype=float)
    wob = np.asarray(wob, dtype=float)
    w_ref, wob = np.broadcast_arrays(w_ref, wob)
    f = control.wob_limit if control is not None else 0.0
    wob_hi = wob * (1.0 + f)
    steep = -law.max_abs_slope(wob_hi)
    cases = [(steep, 0.0), (0.0, 0.0), (None, None)]  # (slope, loop gain dT/dw_src)
    kw = np.broadcast_to(np.asarray(control.kW if control is not None else 0.0, float), w_ref.shape)
    if control is not None and f > 0 and np.any(kw > 0):
        if control.wob_source == "top":
            tmax = law.max_abs_torque(1.0)
            if not np.isfinite(tmax):
                tmax = np.abs(law.torque(3.0 * w_ref, 1.0))
            cases.append((steep, -kw * tmax))
        else:
            with np.errstate(divide="ignore"):
                band = np.where(kw > 0, f * wob / np.where(kw > 0, kw, 1.0), 0.0)
            w = w_ref[..., None] + np.linspace(-1.0, 1.0, 65) * band[..., None]
            both = (law.slope(w, wob_hi[..., None])
                    + kw[..., None] * law.dtorque_dwob(w, wob_hi[..., None]))
            cases += [(both.min(axis=-1), 0.0), (both.max(axis=-1), 0.0)]
    rho = np.zeros(w_ref.shape)
    for sl, dtw in cases:
        J = jacobian_rows(params, control, w_ref, wob, slope=sl, dtw=dtw)
        rho = np.maximum(rho, np.abs(np.linalg.eigvals(J)).max(axis=-1))
    return rho


def transient_bound(params: Parameters, control, w_ref, wob) -> np.ndarray:
    """Condition number of the eigenvector matrix of the Jacobian in scaled coordinates
    ``(wn * angles, speeds)``: for the linearization, ``|d(t)| <= kappa |d(0)|`` for all t >= 0
    when it is stable (the engine's settle criterion). ``inf`` where it is defective."""
    J = jacobian_rows(params, control, w_ref, wob)
    n = J.shape[-1]
    wn = params.string.natural_frequency
    d = np.array([wn, 1.0]) if n == 2 else np.array([wn, wn, 1.0, 1.0])
    Js = J * d[:, None] / d[None, :]  # D J D^-1
    _, V = np.linalg.eig(Js)
    with np.errstate(all="ignore"):
        kappa = np.linalg.cond(V)
    return np.where(np.isfinite(kappa), kappa, np.inf)
