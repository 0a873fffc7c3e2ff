"""A long chain under imposed top-drive speed reduced to a short chain with the same bit
dynamics in a stated band (docs/model.md §13.8).

Under imposed speed the top-drive is held and the bit is the chain's only nonlinear node,
so what a run computes depends on the string through the bit's dynamics alone. The
reduction keeps them in two exact steps:

1. **Craig–Bampton**: the bit's angle stays a coordinate; the interior nodes 1…N−1 are its
   static shape ``ψ = −K_ii⁻¹ K_ib`` (the string's statics exactly) plus the fixed-interface
   modes of the interior (bit and top held) with ω below ``band · ω_1`` (ω_1 the chain's first
   fixed-top natural frequency): ``M_r = Tᵀ M T``, ``K_r = Tᵀ K T``, K + 1 coordinates.
2. **A chain again**: the reduced model's bit receptance ``Σ_j x_j² / (λ_j − ω²)`` (λ_j, x_j
   its eigenvalues and mass-normalised modes' bit entries) is the end receptance of exactly
   one fixed–free spring–mass chain of K + 1 masses (G. M. L. Gladwell, *Inverse Problems
   in Vibration*, 2nd ed., Kluwer 2004, ch. 4): the Lanczos process on ``diag(λ)`` started
   from ``x / |x|`` gives its Jacobi matrix J (an orthogonal similarity: the spectrum and
   the bit's weights exactly), and the masses follow from the rigid-rotation condition
   ``J m^½ ∝ e_fixed`` (J⁻¹ is positive, so they are), the bit's being ``1 / Σ x_j²``.

Proportional damping ``C = α M + β K`` (the string's ``modal_ratio`` and ``rayleigh``) is
carried through both steps unchanged, as ``β k_e`` on each element and ``α m_i`` on each
node. The short chain then runs on the engine as any chain does; its interior nodes are
coordinates of the reduction, not places along the string (a reduced run reports the top
and the bit alone).
"""
from __future__ import annotations

import functools
import math

import numpy as np
import scipy.linalg

from .. import validation as v
from .strings import Chain

#: SimSettings.reduce_band's default: interior modes below 100 ω_1 are kept (measured
#: SSS error against the full chain: docs/model.md §13.8)
BAND = 100.0
#: Lanczos stops where the remaining weight is below this share (a reduced mode the bit
#: does not see)
BREAKDOWN = 1e-13


class ReductionError(v.InputError):
    """A chain the reduction does not apply to."""


def proportional_damping(chain: Chain) -> tuple[float, float]:
    """``(α, β)`` with the chain's damping ``α M + β K`` on nodes 1…N; ReductionError when
    it is not of that form (``viscous_per_metre``)."""
    beta = chain.damping / chain.stiffness
    alpha = chain.absolute_damping[1:] / chain.inertia[1:]
    if np.ptp(beta) > 1e-9 * max(beta.max(), 1e-300) or \
            np.ptp(alpha) > 1e-9 * max(alpha.max(), 1e-300):
        raise ReductionError("reduce: the reduction needs damping proportional to the "
                             "string's stiffness and inertia (string.damping modal_ratio or "
                             "rayleigh); viscous_per_metre is not")
    return float(alpha.mean()), float(beta.mean())


def _interior(chain: Chain):
    """The interior's (nodes 1…N−1) tridiagonal M^-½ K M^-½ (diagonal, off-diagonal), the
    scale M^-½, and the bit's static shape ψ over the interior."""
    k, m = chain.stiffness, chain.inertia
    kd = k[:-1] + k[1:]               # node i in 1..N-1: elements i-1 and i
    s = 1.0 / np.sqrt(m[1:-1])
    diag = kd * s * s
    off = -k[1:-1] * s[:-1] * s[1:]
    # K_ii ψ = -K_ib: only node N-1 touches the bit (element N-1, stiffness k[-1])
    band = np.zeros((3, kd.size))
    band[0, 1:] = -k[1:-1]
    band[1] = kd
    band[2, :-1] = -k[1:-1]
    rhs = np.zeros(kd.size)
    rhs[-1] = k[-1]
    psi = scipy.linalg.solve_banded((1, 1), band, rhs)
    return diag, off, s, psi


def craig_bampton(chain: Chain, band: float, modes: int | None = None):
    """``(M_r, K_r)`` on (bit, modes): the bit's static shape and the interior's
    fixed-interface modes below ``band`` ω_1 (or the lowest ``modes``; mass-normalised)."""
    from .modes import natural_frequencies
    diag, off, s, psi = _interior(chain)
    if modes is None:
        w1 = float(natural_frequencies(chain, "fixed", 1)[0])
        lam, vec = scipy.linalg.eigh_tridiagonal(diag, off, select="v",
                                                 select_range=(-1.0, (band * w1) ** 2))
    else:
        lam, vec = scipy.linalg.eigh_tridiagonal(
            diag, off, select="i", select_range=(0, min(modes, diag.size) - 1))
    phi = vec * s[:, None]            # M_ii-normalised interior modes
    m_int = chain.inertia[1:-1]
    k_last = chain.stiffness[-1]
    kr = np.diag(np.concatenate([[k_last * (1.0 - psi[-1])], lam]))
    mr = np.eye(lam.size + 1)
    mr[0, 0] = chain.inertia[-1] + psi @ (m_int * psi)
    mr[0, 1:] = mr[1:, 0] = phi.T @ (m_int * psi)
    return mr, kr


def lanczos_chain(mr: np.ndarray, kr: np.ndarray):
    """The fixed–free spring–mass chain (masses from the bit up, the springs between
    them, the last one to the fixed end) whose end receptance is that of ``(M_r, K_r)`` at
    coordinate 0."""
    lam, x = scipy.linalg.eigh(kr, mr)
    weight = x[0] ** 2
    total = weight.sum()
    q = np.sqrt(weight / total)
    basis, a, b = [], [], []
    for _ in range(lam.size):
        basis.append(q)
        u = lam * q
        a.append(q @ u)
        for _pass in range(2):       # full reorthogonalisation (K is small)
            for p in basis:
                u = u - (p @ u) * p
        beta = float(np.linalg.norm(u))
        if beta <= BREAKDOWN * lam.max() or len(basis) == lam.size:
            break
        b.append(beta)
        q = u / beta
    jac = np.diag(a) - np.diag(b, 1) - np.diag(b, -1)
    fixed = np.zeros(len(a))
    fixed[-1] = 1.0
    r = np.linalg.solve(jac, fixed)   # ∝ m^½: the rigid rotation stretches the last spring only
    r *= 1.0 / (math.sqrt(total) * r[0])
    kc = np.outer(r, r) * jac
    return r * r, -np.diag(kc, 1), float(kc[-1].sum())


def reduced_size(chain: Chain, band: float) -> int:
    """The number of interior modes below ``band`` ω_1 (the reduction's chain has one node
    more, and the top-drive)."""
    from .modes import natural_frequencies
    if chain.elements <= 2:
        return chain.elements
    w1 = float(natural_frequencies(chain, "fixed", 1)[0])
    diag, off, _, _ = _interior(chain)
    lam = scipy.linalg.eigh_tridiagonal(diag, off, eigvals_only=True, select="v",
                                        select_range=(-1.0, (band * w1) ** 2))
    return int(lam.size)


def reduce_chain(chain: Chain, band: float = BAND, modes: int | None = None) -> Chain:
    """The short chain of ``chain`` held at its top (module docstring): node 0 the
    top-drive as it is, then K + 1 nodes ending at the bit, K the interior modes below
    ``band`` ω_1 (or ``modes`` of them, the lowest). The chain itself when that keeps as
    many nodes."""
    v.in_range("reduce_band", band, 1.0, 1e6)
    if chain.elements <= 2:
        return chain
    alpha, beta = proportional_damping(chain)
    return _reduce(chain, float(band), modes, alpha, beta)


@functools.lru_cache(maxsize=16)
def _reduce(chain, band, modes, alpha, beta):
    mr, kr = craig_bampton(chain, band, modes)
    if mr.shape[0] >= chain.elements:
        return chain
    mass, springs, ground = lanczos_chain(mr, kr)
    inertia = np.concatenate([[chain.inertia[0]], mass[::-1]])
    stiffness = np.concatenate([[ground], springs[::-1]])
    return Chain(inertia, stiffness, beta * stiffness, alpha * inertia,
                 np.full(stiffness.size, math.nan))
