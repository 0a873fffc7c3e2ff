"""The two models of the study and their states (docs/model.md §2, §5, §6).

* :class:`ImposedSpeed` — the top-drive holds ``w_ref`` exactly (1-DOF, "strategy 0").
* :class:`TwoDOF` — top-drive and bit inertias; the top-drive torque and the weight-on-bit
  come from a :class:`~stickslip.control.controllers.ControlLaw`.

Every case runs as a chain of n nodes (:meth:`Parameters.chain`; the study's lumped string is
the chain of n = 2): its state is the node deviation angles, then the node speeds, then the
controller's states. A model knows its equilibrium (steady rotation at ``w_ref``) and its
initial states, both from the loop's linearisation (:mod:`stickslip.engine.linearize`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import validation as v
from ..control.controllers import ControlLaw
from .parameters import Parameters

INITS = ("rest", "steady")
RPM = np.pi / 30.0  # rad/s per RPM


@dataclass(frozen=True)
class ImposedSpeed:
    """Top-drive speed imposed exactly: ``th0 = w_ref t``."""

    name = "imposed"
    control = None

    def equilibrium(self, params: Parameters, w_ref, wob):
        """Deviation state of the steady rotation; the pipe twisted to balance T_bit(w_ref)."""
        return equilibrium(None, params, w_ref, wob)


@dataclass(frozen=True)
class TwoDOF:
    """Top-drive and bit on the spring-damper, driven by a control law."""

    control: ControlLaw = field(default_factory=ControlLaw)
    name = "two_dof"

    def __post_init__(self):
        from ..control.controllers import FieldLaw
        if not isinstance(self.control, (ControlLaw, FieldLaw)):
            raise v.InputError(f"control must be a ControlLaw, got {type(self.control).__name__}")

    def equilibrium(self, params: Parameters, w_ref, wob):
        """Every node at ``w_ref``; the proportional gains hold the top-drive's lag that
        delivers the torque balancing the bit. Raises if ``kP1 + kP2 == 0`` (none exists)."""
        _need_proportional(self.control)
        return equilibrium(self.control, params, w_ref, wob)


def _need_proportional(control):
    """The general law's check; a field controller's equilibrium says itself (NaN) when
    there is none."""
    if getattr(control, "proportional", None) is not None and \
            np.any(np.asarray(control.proportional) <= 0):
        raise v.NoEquilibriumError(
            "init=steady needs a proportional gain (kP, or kP1 + kP2 > 0): without one there "
            "is no steady rotation at w_ref")


def equilibrium(control, params: Parameters, w_ref, wob) -> np.ndarray:
    """The loop's steady rotation at ``w_ref`` [rad/s], ``wob`` [kN] (broadcast; then the
    loop's m states): every node at w_ref, each element twisted by the torque it carries,
    node 0's angle 0 under imposed speed or an angle-free controller, else the lag at which
    the proportional gains deliver the whole resisting torque; the controller's states at
    their steady values. NaN where there is none (no proportional or integral action, or a
    motor past its limit). From the loop's linearisation (stickslip.engine.linearize)."""
    from ..engine.linearize import Linear
    from ..engine.steppers.rk4 import RK4
    from ..engine.system import system_for
    w_ref, wob = np.broadcast_arrays(np.asarray(w_ref, float), np.asarray(wob, float))
    lin = Linear(system_for(control, params, RK4()), w_ref.ravel(), wob.ravel())
    z = lin.equilibrium()
    return z.reshape(w_ref.shape + z.shape[-1:])


def initial_states(control, params: Parameters, w_ref, wob, init: str = "rest",
                   perturbation: float = 0.05) -> np.ndarray:
    """Initial states of cases (``control`` None for imposed speed, a ControlLaw, LawBatch
    or FieldLaw), shape of ``w_ref``, ``wob`` broadcast, then the loop's states. ``rest``:
    every state zero (the imposed top-drive, node 0, turns at w_ref from t=0). ``steady``:
    the equilibrium with the bit speed raised by ``perturbation * w_ref``."""
    v.choice("init", init, INITS)
    w_ref, wob = np.broadcast_arrays(np.asarray(w_ref, float), np.asarray(wob, float))
    n = params.chain().inertia.size
    if init == "rest":
        from ..engine.system import system_for
        m = system_for(control, params).m
        z = np.zeros(w_ref.shape + (m,))
        if control is None:
            z[..., n] = w_ref
        return z
    _need_proportional(control)
    z = equilibrium(control, params, w_ref, wob)
    if not np.all(np.isfinite(z)):
        raise v.NoEquilibriumError(
            f"init=steady: {control.kind} has no steady rotation at some point (it needs "
            "integral action, Ki > 0, and the steady torque below torque_limit)")
    z[..., 2 * n - 1] *= 1.0 + perturbation
    return z


def initial_state(model, params: Parameters, w_ref, wob, init: str = "rest",
                  perturbation: float = 0.05) -> np.ndarray:
    """:func:`initial_states` of a model (ImposedSpeed or TwoDOF)."""
    return initial_states(model.control, params, w_ref, wob, init, perturbation)
