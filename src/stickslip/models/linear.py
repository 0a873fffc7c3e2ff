"""Linear analysis about the steady rotation at ``w_ref`` (docs/model.md §6).

The Jacobian is analytic, built from the parts of the case: the chain's M, K, C
(:func:`chain_jacobian`; the lumped string is the chain of one element), the bit's tangent
and the control law, in the engine's deviation coordinates (node angles, then node speeds;
node 0 dropped under imposed speed): for the lumped string ``(thb - w_ref t, thb')`` for the
imposed-speed model and ``(th0 - w_ref t, thb - w_ref t, th0', thb')`` for the 2-DOF closed
loop. The bit torque enters through its tangent ``dT_bit/dw`` at ``w_ref`` and, with
weight-on-bit feedback, through ``dT_bit/dW`` times the feedback gain (the saturation is
inactive at the equilibrium unless its band is zero). Tests check it against finite
differences of the engine's own right-hand side.
"""
from __future__ import annotations

import numpy as np

from .parameters import DrillString, Parameters

#: cases whose Jacobians are built and factorised at once: at least CHUNK, and as many as
#: fit in MAX_DOUBLES doubles (bounds the memory of a batch of long strings; 40 MB)
CHUNK = 32
#: above this many states (2 (N + 1)) the settle test is not armed for a chain: its
#: eigenvector condition number would cost a dense eigendecomposition per case
#: (docs/choices.md); such cases run to the horizon or to a periodic exit
MAX_SETTLE_STATES = 402
MAX_DOUBLES = CHUNK * MAX_SETTLE_STATES ** 2


def is_chain(params: Parameters) -> bool:
    """Whether ``params`` simulate on the N-node chain kernel (a string from geometry)."""
    return not isinstance(params.string, DrillString)


def as_shape(x, shape) -> np.ndarray:
    """``x`` as a float array of ``shape``: itself when it has that shape already, else a
    broadcast view (np.broadcast_to costs ~8 µs a call; the tuner builds rows for hundreds
    of small batches)."""
    a = np.asarray(x, dtype=float)
    return a if a.shape == tuple(shape) else np.broadcast_to(a, shape)


def _gains(control, shape):
    names = ("kP1", "kP2", "kD1", "kD2")
    if control is None:
        return {g: np.zeros(shape) for g in names}
    return {g: as_shape(getattr(control, g), shape) for g in names}


def chain_jacobian(chain, control, slope, dtw, gains=None) -> np.ndarray:
    """Jacobian(s) of the N-node chain in the kernel's coordinates (deviation angles of the
    nodes, then their speeds; node 0 dropped under imposed speed), for arrays ``slope``
    (dT_bit/dw) and ``dtw`` (dT_bit/dW times the weight-on-bit loop gain); shape
    (..., m, m). Built from the chain's M, K, C: ``[[0, I], M⁻¹ [-K, -C]]`` plus the bit's
    tangent on the bit node and the control law on node 0. Each row's torques are summed
    before the division by the node's inertia: for the lumped string (N = 1) that is the
    study's closed form operation for operation (tests/test_chain_kernel.py)."""
    slope = np.asarray(slope, float)
    dtw = as_shape(dtw, slope.shape)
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
    g = _gains(control, slope.shape) if gains is None else gains
    src = {"top": 0, "bit": nb}.get(control.wob_source)
    if src is not None:
        torque[..., nb, n + src] += dtw
    torque[..., 0, 0] -= g["kP1"]
    torque[..., 0, nb] -= g["kP2"]
    torque[..., 0, n] -= g["kD1"]
    torque[..., 0, n + nb] -= g["kD2"]
    J[..., n:, :] = torque / chain.inertia[:, None]
    return J


def _over_cases(fn, params, control, w_ref, wob, slope=None, dtw=None):
    """``fn(J)`` (a reduction over the last two axes) of every case's Jacobian, in chunks of
    at most MAX_DOUBLES doubles of Jacobians (a batch of long strings; the study's whole
    batch is one chunk)."""
    w_ref, wob = np.broadcast_arrays(np.asarray(w_ref, float), np.asarray(wob, float))
    shape = w_ref.shape
    sl, tw = _tangents(params, control, w_ref, wob, slope, dtw)
    g = {k: a.ravel() for k, a in _gains(control, shape).items()}
    sl, tw = sl.ravel(), tw.ravel()
    chain = params.chain()
    size = max(CHUNK, MAX_DOUBLES // (2 * chain.inertia.size) ** 2)
    out = []
    for i in range(0, sl.size, size):
        part = slice(i, i + size)
        J = chain_jacobian(chain, control, sl[part], tw[part], {k: a[part] for k, a in g.items()})
        out.append(fn(J))
    return np.concatenate(out).reshape(shape) if out else np.zeros(shape)


def _tangents(params, control, w_ref, wob, slope, dtw):
    """(dT_bit/dw, dT_bit/dW * loop gain) at w_ref, or the given overrides (broadcast)."""
    law = params.bit_rock
    sl = law.slope(w_ref, wob) if slope is None else as_shape(slope, w_ref.shape)
    if control is None:
        return np.asarray(sl, float), np.zeros(w_ref.shape)
    # saturating with a zero band cuts the loop; read as a constraint, nothing clips it
    kw = (control.kW if control.wob_limit > 0 or control.wob_limit_mode == "constrain"
          else 0.0)
    if dtw is None:  # N·m per rad/s of feedback speed (``dtw`` overrides, for bounds)
        dtw = law.dtorque_dwob(w_ref, wob) * kw
    return (np.asarray(sl, float) + np.zeros(w_ref.shape),
            as_shape(dtw, w_ref.shape))


def jacobian_rows(params: Parameters, control, w_ref, wob, slope=None, dtw=None) -> np.ndarray:
    """Jacobian(s) for arrays of ``w_ref`` [rad/s] and ``wob`` [kN]; shape (..., m, m), the
    chain's (:func:`chain_jacobian`; for the lumped string the 2 x 2 imposed-speed and 4 x 4
    closed-loop matrices of the study).

    ``control`` is ``None`` for the imposed-speed model or a ControlLaw. ``slope`` overrides
    dT_bit/dw (used to bound the spectral radius over all bit speeds).
    """
    w_ref, wob = np.broadcast_arrays(np.asarray(w_ref, float), np.asarray(wob, float))
    sl, tw = _tangents(params, control, w_ref, wob, slope, dtw)
    return chain_jacobian(params.chain(), control, sl, tw)


def max_real_eigenvalue(params: Parameters, control, w_ref, wob) -> np.ndarray:
    """Largest real part of the eigenvalues [1/s]; positive: the steady rotation is unstable.
    A field controller (controllers.FieldLaw): of the loop with its states, the rigid turn
    left out (stickslip.control.field_linear)."""
    from ..control.controllers import FieldLaw
    if isinstance(control, FieldLaw):
        from ..control import field_linear
        w_ref, wob = np.broadcast_arrays(np.asarray(w_ref, float), np.asarray(wob, float))
        return field_linear.max_real_eigenvalue(control, params, control.rules(params),
                                                w_ref.ravel(), wob.ravel()).reshape(w_ref.shape)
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
    kw = as_shape(control.kW if control is not None else 0.0, w_ref.shape)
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
    # every combination's Jacobians in one stack (one call: a tuner's batches are small)
    sl0, tw0 = _tangents(params, control, w_ref, wob, None, None)
    shape = (len(cases),) + w_ref.shape
    slopes = np.empty(shape)
    tws = np.empty(shape)
    for i, (sl, dtw) in enumerate(cases):
        slopes[i] = sl0 if sl is None else sl
        tws[i] = tw0 if dtw is None else dtw
    r = _over_cases(lambda J: np.abs(np.linalg.eigvals(J)).max(axis=-1), params, control,
                    np.broadcast_to(w_ref, shape), np.broadcast_to(wob, shape),
                    slope=slopes, dtw=tws)
    return np.maximum(0.0, r.max(axis=0))


def settle_spectrum(params: Parameters, control, w_ref, wob, wn=None, stable_only=False):
    """``(max_real, kappa)``: :func:`max_real_eigenvalue` and :func:`transient_bound` from
    ONE eigendecomposition per distinct Jacobian (the settle test's inputs, cases._settle).
    The largest real part is read from the eigenvalues of the scaled matrix ``D J D^-1``
    (similar to J: the same eigenvalues up to rounding); cases whose Jacobians are equal
    (the same bit tangent and gains: a map's cases share the string) are decomposed once.
    A chain above MAX_SETTLE_STATES states gets eigenvalues only and ``kappa = inf``.
    ``wn``: the settle frequency if the caller has it (else :func:`settle_frequency`);
    ``stable_only``: kappa (its SVD) only where the largest real part is negative, the only
    cases whose settle test it arms (elsewhere ``kappa = inf``)."""
    w_ref, wob = np.broadcast_arrays(np.asarray(w_ref, float), np.asarray(wob, float))
    shape = w_ref.shape
    sl, tw = _tangents(params, control, w_ref, wob, None, None)
    g = _gains(control, shape)
    key = np.stack([as_shape(a, shape).ravel() for a in
                    (sl, tw, g["kP1"], g["kP2"], g["kD1"], g["kD2"])], axis=1)
    uniq, inverse = np.unique(key, axis=0, return_inverse=True)
    inverse = np.asarray(inverse).ravel()
    ug = {k: uniq[:, 2 + i] for i, k in enumerate(("kP1", "kP2", "kD1", "kD2"))}
    wn = settle_frequency(params) if wn is None else wn
    chain = params.chain()
    size = max(CHUNK, MAX_DOUBLES // (2 * chain.inertia.size) ** 2)
    lam = np.empty(uniq.shape[0])
    kappa = np.empty(uniq.shape[0])
    for i in range(0, uniq.shape[0], size):
        part = slice(i, i + size)
        J = chain_jacobian(chain, control, uniq[part, 0], uniq[part, 1],
                           {k: a[part] for k, a in ug.items()})
        lam[part], kappa[part] = _spectrum(J, wn, is_chain(params), stable_only)
    return lam[inverse].reshape(shape), kappa[inverse].reshape(shape)


def _spectrum(J, wn, chain, stable_only):
    """(largest real part, kappa) of a stack of Jacobians (see :func:`settle_spectrum`)."""
    n = J.shape[-1]
    if chain and n > MAX_SETTLE_STATES:
        return _max_real(J), np.full(J.shape[:-2], np.inf)
    d = np.concatenate([np.full(n // 2, wn), np.ones(n // 2)])
    lam, V = np.linalg.eig(J * d[:, None] / d[None, :])  # D J D^-1
    top = lam.real.max(axis=-1)
    kappa = np.full(top.shape, np.inf)
    want = top < 0 if stable_only else np.ones(top.shape, dtype=bool)
    if not want.any():
        return top, kappa
    lam, V = lam[want], V[want]
    # J is real: its complex eigenvectors come in conjugate pairs (v, v̄), and
    # [v, v̄] = sqrt(2) [Re v, Im v] U with U = [[1, 1], [i, -i]] / sqrt(2) unitary, so V
    # has the singular values of a REAL matrix (each pair's columns sqrt(2) Re v and
    # sqrt(2) Im v): the same kappa to rounding, a real SVD at about half the cost
    im = lam.imag[..., None, :]
    W = np.where(im > 0, np.sqrt(2.0) * V.real, np.where(im < 0, np.sqrt(2.0) * V.imag, V.real))
    with np.errstate(all="ignore"):
        k = np.linalg.cond(W)
    kappa[want] = np.where(np.isfinite(k), k, np.inf)
    return top, kappa


def transient_bound(params: Parameters, control, w_ref, wob) -> np.ndarray:
    """Condition number of the eigenvector matrix of the Jacobian in scaled coordinates
    ``(wn * angles, speeds)``: for the linearization, ``|d(t)| <= kappa |d(0)|`` for all t >= 0
    when it is stable (the engine's settle criterion). ``inf`` where it is defective, and for
    a chain above MAX_SETTLE_STATES states (:func:`settle_spectrum`, which gives it with the
    largest real part from the same decomposition)."""
    return settle_spectrum(params, control, w_ref, wob)[1]


def settle_frequency(params: Parameters) -> float:
    """The frequency [rad/s] that scales angles against speeds in the settle norm: the
    lumped string's ``natural_frequency``; for a chain its first fixed-top mode (the same
    quantity: for N = 1 it is sqrt(k / I_bit))."""
    if not is_chain(params):
        return params.string.natural_frequency
    from .modes import natural_frequencies
    return float(natural_frequencies(params.chain(), "fixed", 1)[0])
