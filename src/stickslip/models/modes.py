"""Natural frequencies and mode shapes of a torsional chain; the continuum references.

Lumped: K φ = ω² M φ (scipy.linalg.eigh, generalized symmetric; the frequencies alone from
the equivalent tridiagonal M^-1/2 K M^-1/2, scipy.linalg.eigh_tridiagonal) on the undamped chain,
with the top held (``top="fixed"``: node 0 removed, as under imposed top-drive speed) or free
(``top="free"``: node 0 with its inertia; the rigid-body mode ω = 0 is left out).
Continuum: the exact frequencies of the sections as continuous shafts (transfer matrices),
and the closed form of a uniform pipe with a tip inertia. docs/model.md §13.5.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.optimize

from .. import validation as v
from .strings import Chain, GeometryString

TOPS = ("fixed", "free")


@dataclass(frozen=True)
class ModalResult:
    """``omega`` [rad/s] ascending; ``shapes[:, j]`` mode j at every node (node 0 included,
    0 for a fixed top), scaled so its largest ``|value|`` is +1; ``damping_ratios``: φᵀCφ /
    (2 ω φᵀMφ) (exact for proportional damping, the decoupled estimate otherwise)."""

    top: str
    omega: np.ndarray
    shapes: np.ndarray
    damping_ratios: np.ndarray
    chain: Chain

    @property
    def frequencies_hz(self) -> np.ndarray:
        return self.omega / (2 * math.pi)

    def to_json_dict(self, sections=()) -> dict:
        """The ``stickslip modes --json`` object (``sections``: those of a GeometryString)."""
        return {"top": self.top, "elements": self.chain.elements,
                "frequencies_hz": self.frequencies_hz.tolist(),
                "omega_rad_s": self.omega.tolist(),
                "damping_ratios": self.damping_ratios.tolist(),
                "sections": [{"impedance": s.impedance, "wave_speed": s.wave_speed,
                              "length": s.length, "od": s.od, "id": s.id, "rigid": s.rigid}
                             for s in sections],
                "depth_m": self.chain.depth.tolist(),
                "mode_shapes": self.shapes.T.tolist()}


def _count(name, count, available):
    if count is None:
        return min(5, available)
    return v.integer(name, count, minimum=1, maximum=available)


def _reduced(chain: Chain, top: str):
    v.choice("top", top, TOPS)
    m, k, c = chain.matrices()
    if top == "fixed":
        return m[1:, 1:], k[1:, 1:], c[1:, 1:], 1, 0
    return m, k, c, 0, 1  # free: skip the rigid-body mode


def modes(chain: Chain, top: str = "fixed", count: int | None = None) -> ModalResult:
    """The ``count`` lowest modes (default 5, at most what the chain has)."""
    m, k, c, row0, skip = _reduced(chain, top)
    count = _count("count", count, m.shape[0] - skip)
    w2, phi = scipy.linalg.eigh(k, m, subset_by_index=[skip, skip + count - 1])
    omega = np.sqrt(np.clip(w2, 0.0, None))
    shapes = np.zeros((chain.elements + 1, count))
    shapes[row0:] = phi
    big = np.argmax(np.abs(shapes), axis=0)
    shapes /= shapes[big, np.arange(count)]
    modal_c = np.einsum("ij,ik,kj->j", phi, c, phi)
    modal_m = np.einsum("ij,ik,kj->j", phi, m, phi)
    return ModalResult(top=top, omega=omega, shapes=shapes,
                       damping_ratios=modal_c / (2 * omega * modal_m), chain=chain)


def natural_frequencies(chain: Chain, top: str = "fixed", count: int | None = None) -> np.ndarray:
    """The ``count`` lowest natural frequencies [rad/s] (eigenvalues only): those of the
    symmetric tridiagonal M^-1/2 K M^-1/2 (M the lumped inertias, diagonal), selected by
    index in O(N) per eigenvalue, where the dense pencil of :func:`modes` costs O(N³) (the
    two agree to rounding, tested)."""
    v.choice("top", top, TOPS)
    skip = 0 if top == "fixed" else 1
    size = chain.inertia.size - (1 if top == "fixed" else 0)
    count = _count("count", count, size - skip)
    return frequencies_by_index(chain, top, skip, skip + count - 1)


def frequencies_by_index(chain: Chain, top: str, lo: int, hi: int) -> np.ndarray:
    """Natural frequencies [rad/s] number lo..hi (from 0, ascending; with a free top number
    0 is the rigid-body mode) of the undamped chain, by the tridiagonal M^-1/2 K M^-1/2."""
    k = np.asarray(chain.stiffness, float)
    m = np.asarray(chain.inertia, float)
    diag = np.zeros(m.size)
    diag[:-1] += k
    diag[1:] += k
    off = -k
    if top == "fixed":
        diag, off, m = diag[1:], off[1:], m[1:]
    s = 1.0 / np.sqrt(m)
    diag = diag * s * s
    off = off * s[:-1] * s[1:]
    if diag.size == 1:
        w2 = diag[lo:hi + 1]
    else:
        w2 = scipy.linalg.eigh_tridiagonal(diag, off, eigvals_only=True, select="i",
                                           select_range=(lo, hi))
    return np.sqrt(np.clip(w2, 0.0, None))


# --- continuum references ----------------------------------------------------------------

def uniform_tip_frequencies(pipe_inertia: float, tip_inertia: float, length: float,
                            wave_speed: float, count: int) -> np.ndarray:
    """Closed form, fixed top: a uniform pipe (inertia ρJL, length L, wave speed c) with a tip
    inertia I_B at its foot. ω = x c / L with x tan x = I_pipe / I_B; root n lies in
    ((n−1)π, (n−½)π) [rad/s]."""
    r = pipe_inertia / tip_inertia
    f = lambda x: x * math.sin(x) - r * math.cos(x)  # noqa: E731  (x tan x − r, without poles)
    xs = [scipy.optimize.brentq(f, (n - 1) * math.pi, (n - 0.5) * math.pi, xtol=1e-15, rtol=1e-15)
          for n in range(1, count + 1)]
    return np.array(xs) * wave_speed / length


def _end_mismatch(s: GeometryString, top: str, omega: float) -> float:
    """Transfer (angle θ, torque T) from the top to the foot of the continuous sections;
    return the bottom boundary condition T(L) − ω² I_tip θ(L), zero at a natural frequency.

    Harmonic θ(x) e^{iωt} in a section: θ'' = −(ω/c)² θ, T = G J θ'; across length L,
    θ₂ = θ₁ cos κL + T₁ sin κL / (ωζ),  T₂ = −ωζ θ₁ sin κL + T₁ cos κL,
    with κ = ω/c and ζ = J√(Gρ).
    """
    theta, torque = (0.0, 1.0) if top == "fixed" else (1.0, -omega ** 2 * s.top_drive_inertia)
    tip = s.bit_inertia
    for sec in s.sections:
        if sec.rigid:
            tip += sec.inertia
            continue
        a = omega * sec.length / sec.wave_speed
        z = omega * sec.impedance
        theta, torque = (theta * math.cos(a) + torque * math.sin(a) / z,
                         -z * theta * math.sin(a) + torque * math.cos(a))
    return torque - omega ** 2 * tip * theta


def continuum_frequencies(s: GeometryString, top: str = "fixed", count: int = 5,
                          resolution: int = 64) -> np.ndarray:
    """Exact natural frequencies [rad/s] of the sections as continuous shafts, with the
    top-drive and bit inertias (and rigid sections) lumped: the limit the chain converges to.
    Roots are bracketed on a grid of ``resolution`` points per π/(L/c)-step and polished with
    brentq; the rigid-body root ω = 0 of a free top is left out."""
    v.choice("top", top, TOPS)
    travel = sum(sec.length / sec.wave_speed for sec in s.sections if not sec.rigid)
    step = math.pi / travel / resolution
    roots, w = [], step * 1e-3
    f_prev = _end_mismatch(s, top, w)
    while len(roots) < count:
        w_next = w + step
        f_next = _end_mismatch(s, top, w_next)
        if f_prev == 0.0 or f_prev * f_next < 0:
            roots.append(scipy.optimize.brentq(lambda x: _end_mismatch(s, top, x), w, w_next,
                                               xtol=1e-14, rtol=1e-15))
        w, f_prev = w_next, f_next
    return np.array(roots)
