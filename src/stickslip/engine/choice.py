"""Which stepper each case runs on, and the batch of a law family built for it.

``SimSettings.integrator``: ``"rk4"``, ``"implicit"`` (RODAS3, a string from geometry),
``"imex"`` (a field controller's stiff loop implicit) or ``"auto"``: RODAS3 for a chain of
more than AUTO_MIN_NODES nodes under imposed speed or the general law (the lumped string,
2 nodes, keeps RK4 and its frozen numbers), IMEX for a field controller whose RK4 step is
more than STEP_COST times shorter than IMEX's, else RK4.
"""
from __future__ import annotations

import numpy as np

from .. import validation as v
from .run import prepare
from .steppers.rk4 import RK4
from .steppers.rodas3 import Rodas3
from .system import system_for

AUTO_MIN_NODES = 3
#: an IMEX step's cost in RK4 steps of the same case (benchmarks/bench_field.py)
STEP_COST = 2.4


def prepare_group(control, params, w_ref, wob, init, settings, lazy):
    """``[(case positions, Prepared), ...]`` of the cases of one law family (``control``
    None, a ControlLaw/LawBatch, or a FieldLaw) at ``w_ref`` [rad/s], ``wob`` [kN]: one
    entry per stepper used."""
    from ..models.linear import settle_frequency
    wn = settle_frequency(params)
    system = system_for(control, params)
    integrator = settings.integrator
    if getattr(system.top, "angle_free", False) and not system.held():
        return _field_group(control, params, system, w_ref, wob, init, settings, wn, lazy)
    system.stepper = _general_stepper(system, integrator)
    return [(np.arange(w_ref.size), prepare(system, w_ref, wob, settings, wn=wn, init=init,
                                            lazy=lazy))]


def _general_stepper(system, integrator):
    observed = system.estimator.feedback_estimated
    chain = system.string.name == "chain"
    if integrator == "imex":
        raise v.InputError("integrator: 'imex' integrates a field controller's states (pi, "
                           "softtorque, ztorque); use 'auto', 'rk4' or 'implicit'")
    if integrator == "implicit":
        if observed:
            raise v.InputError("integrator: 'implicit' has no observer states; with bit_speed "
                               "observed use 'rk4' (or 'auto')")
        if not chain:
            raise v.InputError("integrator: 'implicit' integrates a string from geometry (the "
                               "N-node chain); the lumped [string] runs on 'rk4' (or 'auto')")
        return Rodas3()
    if integrator == "auto" and chain and not observed and system.nodes > AUTO_MIN_NODES:
        return Rodas3()
    return RK4()


def _field_group(control, params, system, w_ref, wob, init, settings, wn, lazy):
    """A field controller's cases: RK4, IMEX, or ("auto") IMEX where RK4's stable step is
    more than STEP_COST times shorter than IMEX's (the stiff PI and ZTorque; SoftTorque's
    loop is not stiff): one group per stepper used."""
    from .linearize import Linear
    from .steppers.ars343 import Ars343
    from .steppers.rk4 import stable_step
    integrator = settings.integrator
    if integrator == "implicit":
        raise v.InputError(f"integrator: 'implicit' does not integrate the {system.top.name} "
                           "controller's states; use 'imex' (or 'auto') or 'rk4'")
    use = np.full(w_ref.size, integrator == "imex")
    if integrator == "auto":
        system.stepper = Ars343()
        rho, rho_e, _ = system.stepper.radius_bounds(Linear(system, w_ref, wob))
        step = stable_step(rho, settings.dt_max, settings.courant)
        wide = stable_step(rho_e, settings.dt_max, settings.courant)
        use = step * STEP_COST < wide
    out = []
    for stepper, which in ((RK4(), ~use), (Ars343(), use)):
        idx = np.nonzero(which)[0]
        if idx.size:
            law = control if idx.size == w_ref.size else control.subset(idx)
            sub = system_for(law, params, stepper)
            out.append((idx, prepare(sub, w_ref[idx], wob[idx], settings, wn=wn, init=init,
                                     lazy=lazy)))
    return out
