"""The two models of the study and their initial states (spec §2, §5, §6).

* :class:`ImposedSpeed` — the top-drive holds ``w_ref`` exactly (1-DOF, "strategy 0").
* :class:`TwoDOF` — top-drive and bit inertias; the top-drive torque and the weight-on-bit
  come from a :class:`~stickslip.controllers.ControlLaw`.

A model knows its equilibrium (steady rotation at ``w_ref``), its initial states and how to
fill the engine's parameter rows; the engine itself is model-agnostic.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import engine as E
from . import validation as v
from .controllers import ControlLaw, LawBatch
from .linear import max_real_eigenvalue, spectral_radius_bound, transient_bound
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
        w_ref, wob = np.broadcast_arrays(np.asarray(w_ref, float), np.asarray(wob, float))
        tb = params.bit_rock.torque(w_ref, wob)
        z = np.zeros(w_ref.shape + (4,))
        z[..., 1] = tb / params.string.stiffness
        z[..., 2] = w_ref
        z[..., 3] = w_ref
        return z


@dataclass(frozen=True)
class TwoDOF:
    """Top-drive and bit on the spring-damper, driven by a control law."""

    control: ControlLaw = field(default_factory=ControlLaw)
    name = "two_dof"

    def __post_init__(self):
        if not isinstance(self.control, ControlLaw):
            raise v.InputError(f"control must be a ControlLaw, got {type(self.control).__name__}")

    def equilibrium(self, params: Parameters, w_ref, wob):
        """Both bodies at ``w_ref``; the proportional gains hold the top-drive's lag that
        delivers the torque balancing the bit. Raises if ``kP1 + kP2 == 0`` (none exists)."""
        law = self.control
        if law.proportional <= 0:
            raise v.NoEquilibriumError(
                "init=steady needs a proportional gain (kP, or kP1 + kP2 > 0): without one there "
                "is no steady rotation at w_ref")
        return two_dof_equilibrium(params, law, w_ref, wob)


def two_dof_equilibrium(params: Parameters, law, w_ref, wob) -> np.ndarray:
    """The closed loop's equilibrium for a ControlLaw or a LawBatch (one row per gain set,
    broadcast with ``w_ref``, ``wob``); NaN rows where ``kP1 + kP2 == 0`` (none exists)."""
    w_ref, wob, kp2, prop = np.broadcast_arrays(np.asarray(w_ref, float), np.asarray(wob, float),
                                                np.asarray(law.kP2, float),
                                                np.asarray(law.proportional, float))
    k = params.string.stiffness
    tau = -params.bit_rock.torque(w_ref, wob)
    with np.errstate(divide="ignore", invalid="ignore"):
        phi0 = np.where(prop > 0, -tau * (1.0 - kp2 / k) / prop, np.nan)
    z = np.zeros(w_ref.shape + (4,))
    z[..., 0] = phi0
    z[..., 1] = phi0 - tau / k
    z[..., 2] = w_ref
    z[..., 3] = w_ref
    return z


def initial_state(model, params: Parameters, w_ref, wob, init: str = "rest",
                  perturbation: float = 0.05) -> np.ndarray:
    """``rest``: all angles and speeds zero (the imposed top-drive turns at w_ref from t=0).
    ``steady``: the equilibrium with the bit speed raised by ``perturbation * w_ref``."""
    v.choice("init", init, INITS)
    w_ref, wob = np.broadcast_arrays(np.asarray(w_ref, float), np.asarray(wob, float))
    if init == "rest":
        z = np.zeros(w_ref.shape + (4,))
        if model.control is None:
            z[..., 2] = w_ref
        return z
    z = model.equilibrium(params, w_ref, wob)
    z[..., 3] *= 1.0 + perturbation
    return z


def initial_state_batch(params: Parameters, laws: LawBatch, w_ref, wob, init: str = "rest",
                        perturbation: float = 0.05) -> np.ndarray:
    """:func:`initial_state` of the 2-DOF loop for every gain set of a LawBatch."""
    v.choice("init", init, INITS)
    n = len(laws)
    w_ref = np.broadcast_to(np.asarray(w_ref, float), (n,))
    if init == "rest":
        return np.zeros((n, 4))
    z = two_dof_equilibrium(params, laws, w_ref, wob)
    if np.isnan(z[:, 0]).any():
        raise v.NoEquilibriumError(
            "init=steady needs a proportional gain (kP, or kP1 + kP2 > 0) in every case: "
            "without one there is no steady rotation at w_ref")
    z[:, 3] *= 1.0 + perturbation
    return z


def fill_rows(model, params: Parameters, w_ref, wob, settings):
    """Engine rows (fpar, ipar) for cases at ``w_ref`` [rad/s] and ``wob`` [kN]."""
    return _rows(model.control, params, w_ref, wob, settings)


def fill_rows_batch(params: Parameters, laws: LawBatch, w_ref, wob, settings):
    """Engine rows for a LawBatch: one case per gain set at ``w_ref`` [rad/s], ``wob`` [kN]
    (scalars or arrays of the batch's length). Vectorised: the rows equal those of
    :func:`fill_rows` case by case."""
    n = len(laws)
    w_ref = np.broadcast_to(np.asarray(w_ref, float), (n,))
    wob = np.broadcast_to(np.asarray(wob, float), (n,))
    return _rows(laws, params, w_ref, wob, settings)


def _rows(control, params: Parameters, w_ref, wob, settings):
    """Rows for ``control`` None (imposed speed), a ControlLaw or a LawBatch."""
    w_ref = np.atleast_1d(np.asarray(w_ref, float))
    wob = np.atleast_1d(np.asarray(wob, float))
    w_ref, wob = np.broadcast_arrays(w_ref, wob)
    n = w_ref.size
    s = params.string
    law = params.bit_rock
    c = ControlLaw() if control is None else control
    fp = np.zeros((n, E.NF))
    ip = np.zeros((n, E.NI), dtype=np.int64)
    fp[:, E.F_I], fp[:, E.F_I0], fp[:, E.F_K], fp[:, E.F_C] = (
        s.inertia_bit, s.inertia_top, s.stiffness, s.damping)
    fp[:, E.F_WREF] = w_ref
    fp[:, E.F_WOB] = wob * 1e3
    fp[:, E.F_KP1], fp[:, E.F_KP2], fp[:, E.F_KD1], fp[:, E.F_KD2] = c.kP1, c.kP2, c.kD1, c.kD2
    fp[:, E.F_KW] = c.kW * 1e3
    fp[:, E.F_WLIM] = c.wob_limit
    fp[:, E.F_COEF:E.F_COEF + len(law.coefficients())] = law.coefficients()
    fp[:, E.F_WN] = s.natural_frequency
    ip[:, E.I_MODEL] = E.MODEL_IMPOSED if control is None else E.MODEL_TWO_DOF
    ip[:, E.I_WSRC] = ("none", "top", "bit").index(c.wob_source)
    ip[:, E.I_WMODE] = E.WOB_LIMIT_MODES.index(c.wob_limit_mode)
    ip[:, E.I_LAW] = law.law_id

    settings.fill(fp, ip, w_ref)
    rho = spectral_radius_bound(params, control, w_ref, wob)
    fp[:, E.F_DT] = [E.stable_step(r, settings.dt_max, settings.courant) for r in rho]

    if control is None:
        has_eq = np.ones(n, dtype=bool)
        zeq = ImposedSpeed().equilibrium(params, w_ref, wob)
    else:
        has_eq = np.broadcast_to(np.asarray(c.proportional) > 0, (n,))
        if not has_eq.any():
            return fp, ip
        zeq = two_dof_equilibrium(params, c, w_ref, wob)
    fp[has_eq, E.F_ZEQ:E.F_ZEQ + 4] = zeq[has_eq]
    stable = max_real_eigenvalue(params, control, w_ref, wob) < 0
    kappa = transient_bound(params, control, w_ref, wob)
    fp[has_eq, E.F_KAPPA] = np.where(np.isfinite(kappa), kappa, 0.0)[has_eq]
    ip[:, E.I_SETTLE] = (stable & has_eq & np.isfinite(kappa)).astype(np.int64)
    return fp, ip
