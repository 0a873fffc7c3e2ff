"""The two models of the study and their states (docs/model.md §2, §5, §6).

* :class:`ImposedSpeed` — the top-drive holds ``w_ref`` exactly (1-DOF, "strategy 0").
* :class:`TwoDOF` — top-drive and bit inertias; the top-drive torque and the weight-on-bit
  come from a :class:`~stickslip.control.controllers.ControlLaw`.

Every case runs as a chain of n nodes (:meth:`Parameters.chain`; the study's lumped string is
the chain of n = 2): its state is sized by the case, ``2n`` entries (node deviation angles,
then node speeds; no controller states yet). A model knows its equilibrium (steady rotation
at ``w_ref``) and its initial states; the engine rows are built in :mod:`stickslip.core.cases`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import validation as v
from ..control.controllers import ControlLaw
from .parameters import Parameters
from .linear import as_shape

INITS = ("rest", "steady")
RPM = np.pi / 30.0  # rad/s per RPM


@dataclass(frozen=True)
class ImposedSpeed:
    """Top-drive speed imposed exactly: ``th0 = w_ref t``."""

    name = "imposed"
    control = None

    def equilibrium(self, params: Parameters, w_ref, wob):
        """Deviation state of the steady rotation; the pipe twisted to balance T_bit(w_ref)."""
        return chain_equilibrium(params.chain(), params, None, w_ref, wob)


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
        return chain_equilibrium(params.chain(), params, self.control, w_ref, wob)


def _need_proportional(control):
    if control is not None and np.any(np.asarray(control.proportional) <= 0):
        raise v.NoEquilibriumError(
            "init=steady needs a proportional gain (kP, or kP1 + kP2 > 0): without one there "
            "is no steady rotation at w_ref")


def chain_equilibrium(chain, params: Parameters, control, w_ref, wob) -> np.ndarray:
    """The chain's steady rotation at ``w_ref`` (shape of ``w_ref``, ``wob`` broadcast, then
    2n): every node at w_ref, each element twisted by the torque it carries (the bit's plus
    the absolute-damping drag of the nodes below, :meth:`Chain.steady_twist`); node 0's angle
    0 under imposed speed, or the lag at which the proportional gains deliver the whole
    resisting torque (NaN where ``kP1 + kP2 == 0``). ``control`` None, a ControlLaw or a
    LawBatch (one gain set per case)."""
    w_ref, wob = np.broadcast_arrays(np.asarray(w_ref, float), np.asarray(wob, float))
    shape = w_ref.shape
    w_ref, wob = w_ref.ravel(), wob.ravel()
    n = chain.inertia.size
    tau = -params.bit_rock.torque(w_ref, wob)
    ca = chain.absolute_damping
    below = np.cumsum(ca[::-1])[::-1][1:]          # absolute damping of the nodes below e
    load = tau[:, None] + w_ref[:, None] * below   # torque each element carries
    twist = load / chain.stiffness
    z = np.zeros((w_ref.size, 2 * n))
    z[:, n:] = w_ref[:, None]
    if control is not None:
        kp2 = as_shape(control.kP2, shape).ravel()
        prop = as_shape(control.proportional, shape).ravel()
        total = tau + w_ref * ca.sum()  # the top-drive's torque at the steady rotation
        with np.errstate(divide="ignore", invalid="ignore"):
            # (kP2 * sum(twist) - total) / prop, written as -total (1 - kP2 sum(load / total
            # / k)) / prop: for the lumped string (one element, no absolute damping) this is
            # the study's closed form -tau (1 - kP2 / k) / prop operation for operation
            frac = (kp2[:, None] * (load / total[:, None]) / chain.stiffness).sum(axis=1)
            lag = np.where(total != 0, -total * (1.0 - frac) / prop,
                           (kp2 * twist.sum(axis=1) - total) / prop)
            z[:, 0] = np.where(prop > 0, lag, np.nan)
    z[:, 1:n] = z[:, :1] - np.cumsum(twist, axis=1)
    return z.reshape(shape + (2 * n,))


def initial_states(control, params: Parameters, w_ref, wob, init: str = "rest",
                   perturbation: float = 0.05) -> np.ndarray:
    """Initial states of cases (``control`` None for imposed speed, a ControlLaw or a
    LawBatch), shape of ``w_ref``, ``wob`` broadcast, then 2n. ``rest``: all angles and
    speeds zero (the imposed top-drive, node 0, turns at w_ref from t=0). ``steady``: the
    equilibrium with the bit speed raised by ``perturbation * w_ref``."""
    v.choice("init", init, INITS)
    w_ref, wob = np.broadcast_arrays(np.asarray(w_ref, float), np.asarray(wob, float))
    chain = params.chain()
    n = chain.inertia.size
    from ..control.controllers import FieldLaw
    if isinstance(control, FieldLaw):
        return _field_initial(control, params, w_ref, wob, init, perturbation)
    if init == "rest":
        z = np.zeros(w_ref.shape + (2 * n,))
        if control is None:
            z[..., n] = w_ref
        return z
    _need_proportional(control)
    z = chain_equilibrium(chain, params, control, w_ref, wob)
    z[..., 2 * n - 1] *= 1.0 + perturbation
    return z


def _field_initial(law, params, w_ref, wob, init, perturbation):
    """A field controller's initial states (2n + ns): ``rest`` all zero (node 0 at rest,
    the controller's states 0, as for S1-S4); ``steady`` its equilibrium
    (field_linear.equilibrium) with the bit kick."""
    from ..control import field_linear
    n = params.chain().inertia.size
    shape = w_ref.shape
    if init == "rest":
        return np.zeros(shape + (2 * n + law.n_states,))
    wr, w = w_ref.ravel(), wob.ravel()
    z = field_linear.equilibrium(law, params, law.rules(params), wr, w)
    if not np.all(np.isfinite(z)):
        raise v.NoEquilibriumError(
            f"init=steady: {law.kind} has no steady rotation at some point (it needs "
            "integral action, Ki > 0, and the steady torque below torque_limit)")
    z[:, 2 * n - 1] *= 1.0 + perturbation
    return z.reshape(shape + (z.shape[-1],))


def initial_state(model, params: Parameters, w_ref, wob, init: str = "rest",
                  perturbation: float = 0.05) -> np.ndarray:
    """:func:`initial_states` of a model (ImposedSpeed or TwoDOF)."""
    return initial_states(model.control, params, w_ref, wob, init, perturbation)
