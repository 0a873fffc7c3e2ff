"""Linear analysis about the steady rotation at ``w_ref`` (docs/model.md §6).

The Jacobian is analytic, in the engine's deviation coordinates: ``(thb - w_ref t, thb')`` for
the imposed-speed model and ``(th0 - w_ref t, thb - w_ref t, th0', thb')`` for the 2-DOF
closed loop. The bit torque enters through its tangent ``dT_bit/dw`` at ``w_ref`` and, with
weight-on-bit feedback, through ``dT_bit/dW`` times the feedback gain (the saturation is
inactive at the equilibrium unless its band is zero). Tests check it against finite
differences of the engine's own right-hand side.
"""
from __future__ import annotations

import numpy as np

from .parameters import DrillString, Parameters

#: cases whose chain Jacobians are built and factorised at once (bounds the memory of a
#: batch of long strings: CHUNK (2N+2)² doubles)
CHUNK = 32
#: above this many states (2 (N + 1)) the settle test is not armed for a chain: its
#: eigenvector condition number would cost a dense eigendecomposition per case
#: (docs/choices.md); such cases run to the horizon or to a periodic exit
MAX_SETTLE_STATES = 402


def is_chain(params: Parameters) -> bool:
    """Whether ``params`` simulate on the N-node chain kernel (a string from geometry)."""
    return not isinstance(params.string, DrillString)


def _gains(control, shape):
    names = ("kP1", "kP2", "kD1", "kD2")
    if control is None:
        return {g: np.zeros(shape) for g in names}
    return {g: np.broadcast_to(np.asarray(getattr(control, g), float), shape) for g in names}


def chain_jacobian(chain, control, slope, dtw, gains=None) -> np.ndarray:
    """Jacobian(s) of the N-node chain in the kernel's coordinates (deviation angles of the
    nodes, then their speeds; node 0 dropped under imposed speed), for arrays ``slope``
    (dT_bit/dw) and ``dtw`` (dT_bit/dW times the weight-on-bit loop gain); shape
    (..., m, m). Built from the chain's M, K, C: ``[[0, I], [-M⁻¹K, -M⁻¹C]]`` plus the bit's
    tangent on the bit node and the control law on node 0."""
    slope = np.asarray(slope, float)
    dtw = np.broadcast_to(np.asarray(dtw, float), slope.shape)
    n = chain.inertia.size
    nb = n - 1
    Mi, K, C = chain.matrices()
    inv = 1.0 / chain.inertia
    base = np.zeros((2 * n, 2 * n))
    base[:n, n:] = np.eye(n)
    base[n:, :n] = -inv[:, None] * K
    base[n:, n:] = -inv[:, None] * C
    J = np.broadcast_to(base, slope.shape + base.shape).copy()
    J[..., n + nb, n + nb] += slope * inv[nb]
    if control is None:
        keep = [i for i in range(2 * n) if i not in (0, n)]
        return J[..., keep, :][..., keep]
    g = _gains(control, slope.shape) if gains is None else gains
    src = {"top": 0, "bit": nb}.get(control.wob_source)
    if src is not None:
        J[..., n + nb, n + src] += dtw * inv[nb]
    J[..., n, 0] -= g["kP1"] * inv[0]
    J[..., n, nb] -= g["kP2"] * inv[0]
    J[..., n, n] -= g["kD1"] * inv[0]
    J[..., n, n + nb] -= g["kD2"] * inv[0]
    return J


def _over_cases(fn, params, control, w_ref, wob, slope=None, dtw=None):
    """``fn(J)`` (a reduction over the last two axes) of every case's Jacobian; a chain's
    in chunks of CHUNK cases."""
    if not is_chain(params):
        return fn(jacobian_rows(params, control, w_ref, wob, slope=slope, dtw=dtw))
    w_ref, wob = np.broadcast_arrays(np.asarray(w_ref, float), np.asarray(wob, float))
    shape = w_ref.shape
    sl, tw = _tangents(params, control, w_ref, wob, slope, dtw)
    g = {k: a.ravel() for k, a in _gains(control, shape).items()}
    sl, tw = sl.ravel(), tw.ravel()
    chain = params.chain()
    out = []
    for i in range(0, sl.size, CHUNK):
        part = slice(i, i + CHUNK)
        J = chain_jacobian(chain, control, sl[part], tw[part], {k: a[part] for k, a in g.items()})
        out.append(fn(J))
    return np.concatenate(out).reshape(shape) if out else np.zeros(shape)


def _tangents(params, control, w_ref, wob, slope, dtw):
    """(dT_bit/dw, dT_bit/dW * loop gain) at w_ref, or the given overrides (broadcast)."""
    law = params.bit_rock
    sl = law.slope(w_ref, wob) if slope is None else np.broadcast_to(slope, w_ref.shape)
    if control is None:
        return np.asarray(sl, float), np.zeros(w_ref.shape)
    kw = (control.kW if control.wob_limit > 0 or control.wob_limit_mode == "constrain"
          else 0.0)
    if dtw is None:
        dtw = law.dtorque_dwob(w_ref, wob) * kw
    return (np.asarray(sl, float) + np.zeros(w_ref.shape),
            np.broadcast_to(np.asarray(dtw, float), w_ref.shape))


def jacobian_rows(params: Parameters, control, w_ref, wob, slope=None, dtw=None) -> np.ndarray:
    """Jacobian(s) for arrays of ``w_ref`` [rad/s] and ``wob`` [kN]; shape (..., n, n).

    ``control`` is ``None`` for the imposed-speed model or a ControlLaw. ``slope`` overrides
    dT_bit/dw (used to bound the spectral radius over all bit speeds).
    """
    if is_chain(params):
        w_ref, wob = np.broadcast_arrays(np.asarray(w_ref, float), np.asarray(wob, float))
        sl, tw = _tangents(params, control, w_ref, wob, slope, dtw)
        return chain_jacobian(params.chain(), control, sl, tw)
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
    return _over_cases(_max_real, params, control, w_ref, wob)


def _max_real(J):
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
        r = _over_cases(lambda J: np.abs(np.linalg.eigvals(J)).max(axis=-1),
                        params, control, w_ref, wob, slope=sl, dtw=dtw)
        rho = np.maximum(rho, r)
    return rho


def transient_bound(params: Parameters, control, w_ref, wob) -> np.ndarray:
    """Condition number of the eigenvector matrix of the Jacobian in scaled coordinates
    ``(wn * angles, speeds)``: for the linearization, ``|d(t)| <= kappa |d(0)|`` for all t >= 0
    when it is stable (the engine's settle criterion). ``inf`` where it is defective."""
    wn = settle_frequency(params)

    def kappa_of(J):
        n = J.shape[-1]
        if is_chain(params) and n > MAX_SETTLE_STATES:
            return np.full(J.shape[:-2], np.inf)
        d = np.concatenate([np.full(n // 2, wn), np.ones(n // 2)])
        Js = J * d[:, None] / d[None, :]  # D J D^-1
        _, V = np.linalg.eig(Js)
        with np.errstate(all="ignore"):
            kappa = np.linalg.cond(V)
        return np.where(np.isfinite(kappa), kappa, np.inf)

    return _over_cases(kappa_of, params, control, w_ref, wob)


def settle_frequency(params: Parameters) -> float:
    """The frequency [rad/s] that scales angles against speeds in the settle norm: the
    lumped string's ``natural_frequency``; for a chain its first fixed-top mode (the same
    quantity: for N = 1 it is sqrt(k / I_bit))."""
    if not is_chain(params):
        return params.string.natural_frequency
    from .modes import natural_frequencies
    return float(natural_frequencies(params.chain(), "fixed", 1)[0])
