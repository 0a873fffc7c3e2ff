"""The study's hand-written closed forms for the lumped string (two inertias, one spring-
damper), kept as test oracles: production code builds the equilibria and Jacobians from the
parts (the n = 2 chain, models.chain_equilibrium, linear.chain_jacobian), and the tests
check it against these (tests/test_chain_kernel.py)."""
import numpy as np


def imposed_equilibrium(params, w_ref, wob):
    """(phi0, phib, w0, wb) of the steady rotation under imposed speed: the pipe twisted to
    balance T_bit(w_ref)."""
    w_ref, wob = np.broadcast_arrays(np.asarray(w_ref, float), np.asarray(wob, float))
    tb = params.bit_rock.torque(w_ref, wob)
    z = np.zeros(w_ref.shape + (4,))
    z[..., 1] = tb / params.string.stiffness
    z[..., 2] = w_ref
    z[..., 3] = w_ref
    return z


def two_dof_equilibrium(params, law, w_ref, wob):
    """The closed loop's equilibrium for a ControlLaw or a LawBatch; NaN rows where
    ``kP1 + kP2 == 0`` (none exists)."""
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


def lumped_jacobian(params, control, w_ref, wob):
    """The 2 x 2 (imposed speed, (thb - w_ref t, thb')) or 4 x 4 (closed loop) Jacobian."""
    s = params.string
    law = params.bit_rock
    w_ref, wob = np.broadcast_arrays(np.asarray(w_ref, float), np.asarray(wob, float))
    sl = law.slope(w_ref, wob)
    i, k, c = s.inertia_bit, s.stiffness, s.damping
    if control is None:
        J = np.zeros(w_ref.shape + (2, 2))
        J[..., 0, 1] = 1.0
        J[..., 1, 0] = -k / i
        J[..., 1, 1] = (-c + sl) / i
        return J
    i0 = s.inertia_top
    kw = (control.kW if control.wob_limit > 0 or control.wob_limit_mode == "constrain"
          else 0.0)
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


def lumped_rows(fp, params, control, w_ref, wob):
    """The rows of the lumped string written from the closed forms (the two-inertia model's
    I0, I, k, c and its equilibrium) into the n = 2 chain block, in place of the builder's:
    what the former four-state kernel ran on."""
    from stickslip.core import engine as E

    s = params.string
    f = fp.copy()
    cols = E.chain_columns(2)
    f[:, cols["inv_inertia"]] = 1.0 / np.array([s.inertia_top, s.inertia_bit])
    f[:, cols["k"]] = s.stiffness
    f[:, cols["c"]] = s.damping
    f[:, cols["ca"]] = 0.0
    z = (imposed_equilibrium(params, w_ref, wob) if control is None
         else two_dof_equilibrium(params, control, w_ref, wob))
    has_eq = np.isfinite(z[..., 0])  # the builder leaves zeq 0 where none exists
    zeq = f[:, cols["zeq"]]
    zeq[has_eq] = z[has_eq]
    f[:, cols["zeq"]] = zeq
    return f
