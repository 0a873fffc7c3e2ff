"""A law's compiled code, called from Python on arrays: its torque curve, the linearisation's
tangent at many operating points, the step bounds' slopes over a band (compiled once per law
and cached: the same numbers as in the kernel, whatever the size of the batch)."""
from __future__ import annotations

import numpy as np

from ...engine.cache import entry
from . import dtorque_dwob, slope, torque


@entry(nogil=True)
def _evaluate(rec, what, w, wob, out):
    for i in range(w.size):
        if what == 0:
            out[i] = torque(rec, w[i], wob[i])
        elif what == 1:
            out[i] = slope(rec, w[i], wob[i])
        else:
            out[i] = dtorque_dwob(rec, w[i], wob[i])


def evaluate(rec, what: int, w, wob) -> np.ndarray:
    """0: torque [N·m], 1: slope [N·m·s/rad], 2: ∂T/∂W [N·m/N] of the law record ``rec``
    at ``w`` [rad/s], ``wob`` [N] (1-d float arrays of one length)."""
    out = np.empty(w.size)
    _evaluate(rec, what, np.ascontiguousarray(w, dtype=float),
              np.ascontiguousarray(wob, dtype=float), out)
    return out
