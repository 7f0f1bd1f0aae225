"""Floquet multipliers from central finite differences of the flow map.

The monodromy matrix is the derivative of the period map P(z) = z(nT). It is built column by
column from (P(z + h_i e_i) - P(z - h_i e_i)) / 2h_i, with h_i the coordinate's own scale
(``flow.FD_LENGTH_M`` and ``FD_RATE_M_S``). Differencing the *map* rather than integrating
variational equations keeps it right where the vector field is not smooth: a perturbed
trajectory crosses a backlash edge or a clutch switch a little earlier or later, and that
shift (the saltation effect) is in the difference. Variational equations would need a
saltation matrix at every such crossing, and the kernel does not locate crossings.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .flow import FlowMap, FlowResult


@dataclass
class Linearisation:
    """Everything one FD sweep around (z, λ) gives: the base flow, monodromy and dP/dλ."""
    base: FlowResult
    monodromy: np.ndarray
    d_lambda: np.ndarray | None      # dP/dμ for the continuation variable μ, if asked


def monodromy(flow: FlowMap, z: np.ndarray, lam: float, record: bool = True,
              mu_step: tuple[float, float] | None = None) -> Linearisation:
    """Monodromy at (z, λ) by central differences; optionally dP/dμ too.

    ``mu_step = (λ-, λ+)`` are the parameter values at μ ∓ δμ; the derivative is returned per
    unit μ with δμ = 1 (the caller divides). 2·dim + 1 flows, + 2 with ``mu_step``.
    """
    z = np.asarray(z, dtype=float)
    h = flow.chart.fd_scale
    d = len(z)
    base = flow.flow(z, lam, record=record)
    m = np.empty((d, d))
    for i in range(d):
        e = np.zeros(d)
        e[i] = h[i]
        m[:, i] = (flow.flow(z + e, lam).z - flow.flow(z - e, lam).z) / (2 * h[i])
    dl = None
    if mu_step is not None:
        lo, hi = mu_step
        dl = flow.flow(z, hi).z - flow.flow(z, lo).z
    return Linearisation(base, m, dl)


def multipliers(m: np.ndarray) -> np.ndarray:
    """Eigenvalues of the monodromy, largest modulus first (ties: larger real part first)."""
    mu = np.linalg.eigvals(m)
    order = np.lexsort((-mu.real, -np.abs(mu)))
    return mu[order]


def free_rotation_multiplier(flow: FlowMap, z: np.ndarray, lam: float) -> float | None:
    """d(free angle after nT)/d(free angle at 0), by a central difference; None if no free angle.

    It is 1 for any orbit: turning the whole train changes nothing the forces see. It is
    computed rather than asserted so that a chart that leaked the free angle into the dynamics
    would show here. (Its rate forms a Jordan block with it, a double multiplier 1; the rate's
    own entry is 1 for the same reason.)
    """
    if not flow.chart.has_free_rotation:
        return None
    h = flow.chart.free_fd_scale
    plus = flow.chart.rigid(flow.flow(z, lam, rigid=(h, 0.0)).y_end)[0]
    minus = flow.chart.rigid(flow.flow(z, lam, rigid=(-h, 0.0)).y_end)[0]
    return (plus - minus) / (2 * h)


def is_stable(mu: np.ndarray) -> bool:
    """Asymptotically stable: every multiplier of the dynamic coordinates inside |μ| = 1."""
    return bool(np.max(np.abs(mu)) < 1.0)


# --- test functions whose sign changes mark bifurcations along a branch ---

def fold_test(mu: np.ndarray) -> float:
    """det(M - I) = Π(μ - 1): changes sign when a real multiplier passes +1."""
    return float(np.real(np.prod(mu - 1.0)))


def period_doubling_test(mu: np.ndarray) -> float:
    """det(M + I) = Π(μ + 1): changes sign when a real multiplier passes -1."""
    return float(np.real(np.prod(mu + 1.0)))


def neimark_sacker_test(mu: np.ndarray) -> float:
    """Π over pairs i<j of (μ_i μ_j - 1): zero when a complex pair has |μ| = 1.

    It is also zero for a real pair with μ_i μ_j = 1 (a neutral saddle), so a sign change is
    accepted as Neimark-Sacker only if the located point has a complex pair on the circle.
    """
    out = 1.0 + 0.0j
    for i in range(len(mu)):
        for j in range(i + 1, len(mu)):
            out *= mu[i] * mu[j] - 1.0
    return float(out.real)


def complex_pair_on_circle(mu: np.ndarray, tol: float = 1e-3) -> bool:
    return bool(np.any((np.abs(mu.imag) > 1e-9) & (np.abs(np.abs(mu) - 1.0) < tol)))


def eigenvector(m: np.ndarray, target: complex) -> tuple[complex, np.ndarray]:
    """The eigenpair of m whose eigenvalue is nearest ``target``; the vector made real if it can be."""
    w, v = np.linalg.eig(m)
    i = int(np.argmin(np.abs(w - target)))
    vec = v[:, i]
    if abs(w[i].imag) < 1e-12:
        vec = vec.real
    return w[i], vec / np.linalg.norm(vec)
