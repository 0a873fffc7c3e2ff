"""Linear analysis about the steady rotation at ``w_ref`` (docs/model.md §6).

The Jacobian of any loop (the string, its bit law, the actuator, the controller, an
estimator) comes from one generic path: central differences of the loop's compiled
right-hand side with the bit law replaced by its tangent at the operating point
(:mod:`stickslip.engine.linearize`), in the coordinates of the loop's true states: the node
angles (deviations from ``w_ref t``), then the node speeds, then the controller's and the
estimator's states; node 0 dropped under imposed speed (it is held), the angles relative
to node 0's under a controller that reads no absolute angle (a rigid turn is free). For the
study's lumped string that is ``(thb - w_ref t, thb')`` under imposed speed and
``(th0 - w_ref t, thb - w_ref t, th0', thb')`` for the 2-DOF closed loop.
"""
from __future__ import annotations

import numpy as np

from .parameters import DrillString, Parameters

#: cases linearised at once: as many as fit in this many doubles of Jacobians
MAX_DOUBLES = 32 * 402 ** 2


def is_chain(params: Parameters) -> bool:
    """Whether ``params`` simulate on the N-node chain kernel (a string from geometry)."""
    return not isinstance(params.string, DrillString)


def as_shape(x, shape) -> np.ndarray:
    """``x`` as a float array of ``shape``: itself when it has that shape already, else a
    broadcast view."""
    a = np.asarray(x, dtype=float)
    return a if a.shape == tuple(shape) else np.broadcast_to(a, shape)


def _linear(params, control, w_ref, wob):
    from ..engine.linearize import Linear
    from ..engine.steppers.rk4 import RK4
    from ..engine.system import system_for
    return Linear(system_for(control, params, RK4()), w_ref, wob)


def _over_cases(fn, params, control, w_ref, wob, slope=None):
    """``fn(J)`` (a reduction over the last two axes) of every case's reduced Jacobian, in
    chunks of at most MAX_DOUBLES doubles."""
    w_ref, wob = np.broadcast_arrays(np.asarray(w_ref, float), np.asarray(wob, float))
    shape = w_ref.shape
    w, W = w_ref.ravel(), wob.ravel()
    sl = None if slope is None else as_shape(slope, shape).ravel()
    m = 2 * params.chain().inertia.size
    size = max(1, MAX_DOUBLES // (m * m))
    out = []
    for i in range(0, w.size, size):
        part = slice(i, i + size)
        sub = control.subset(np.arange(w.size)[part]) if hasattr(control, "subset") \
            and w.size > size else control
        lin = _linear(params, sub, w[part], W[part])
        J = lin.reduced(lin.jacobian(lin.guess(), None if sl is None else sl[part]))
        out.append(fn(J))
    return np.concatenate(out).reshape(shape + out[0].shape[1:]) if out else np.zeros(shape)


def jacobian_rows(params: Parameters, control, w_ref, wob, slope=None) -> np.ndarray:
    """Jacobian(s) (..., m, m) of the loop at the steady rotation for arrays of ``w_ref``
    [rad/s] and ``wob`` [kN] (module docstring's coordinates); ``control`` None (imposed
    speed), a ControlLaw, LawBatch or FieldLaw; ``slope`` overrides dT_bit/dw."""
    return _over_cases(lambda J: J, params, control, w_ref, wob, slope)


def max_real_eigenvalue(params: Parameters, control, w_ref, wob) -> np.ndarray:
    """Largest real part of the eigenvalues [1/s]; positive: the steady rotation is unstable."""
    return _over_cases(lambda J: np.linalg.eigvals(J).real.max(axis=-1), params, control,
                       w_ref, wob)


def settle_spectrum(params: Parameters, control, w_ref, wob, wn=None, stable_only=False):
    """``(max_real, kappa)``: the settle test's numbers (stickslip.engine.layout.spectrum)
    from ONE eigendecomposition per distinct Jacobian: the largest real part of the
    eigenvalues of ``D J D^-1`` (D the settle norm's scales: angles times ``wn``, default
    :func:`settle_frequency`, speeds, the controller's states by theirs), and ``kappa`` the
    condition number of its eigenvector matrix (:func:`transient_bound`). ``stable_only``:
    kappa only where the largest real part is negative (elsewhere inf). A loop above
    MAX_SETTLE_STATES states gets the eigenvalues only, ``kappa = inf``."""
    from ..engine.layout import tangent_spectrum
    w_ref, wob = np.broadcast_arrays(np.asarray(w_ref, float), np.asarray(wob, float))
    lin = _linear(params, control, w_ref.ravel(), wob.ravel())
    wn = settle_frequency(params) if wn is None else wn
    lam, kappa = tangent_spectrum(lin, np.ones(w_ref.size, dtype=bool), wn, stable_only)
    return lam.reshape(w_ref.shape), kappa.reshape(w_ref.shape)


def transient_bound(params: Parameters, control, w_ref, wob) -> np.ndarray:
    """Condition number of the eigenvector matrix of the Jacobian in the settle norm's
    coordinates: for the linearization, ``|d(t)| <= kappa |d(0)|`` for all t >= 0 when it
    is stable (the engine's settle criterion); inf where it is defective and for a loop
    above MAX_SETTLE_STATES states (:func:`settle_spectrum`)."""
    return settle_spectrum(params, control, w_ref, wob)[1]


def settle_frequency(params: Parameters) -> float:
    """The frequency [rad/s] that scales angles against speeds in the settle norm: the
    lumped string's ``natural_frequency``; for a chain its first fixed-top mode (the same
    quantity: for N = 1 it is sqrt(k / I_bit))."""
    if not is_chain(params):
        return params.string.natural_frequency
    from .modes import natural_frequencies
    return float(natural_frequencies(params.chain(), "fixed", 1)[0])
