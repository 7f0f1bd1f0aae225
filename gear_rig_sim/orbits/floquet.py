"""
Floquet multipliers from central finite differences of the flow map.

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
    """
    Monodromy at (z, λ) by central differences; optionally dP/dμ too.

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


def product_multipliers(jacobians: list[np.ndarray], sweeps: int = 6) -> np.ndarray:
    """
    Eigenvalues of M_{m-1}···M_0 without forming the product (periodic QR).

    Over 50 mesh periods the multipliers span 1e-30 to 1e+20; the product's eigenvalues by
    ``eigvals`` are then accurate only to ε·|M| ≈ 1e4 absolute, and the small ones (and so the
    signs of det(M ∓ I)) are noise. Here M_k Q_k = Q_{k+1} R_k round the orbit, repeated until
    the basis comes back to itself (simultaneous iteration: each sweep shrinks the coupling by
    the ratio of neighbouring moduli). Then Q_0ᵀ M Q_0 = (Q_0ᵀ Q_m) R, R = Π R_k upper
    triangular with each entry of relative accuracy, and the eigenvalues are those of its
    diagonal blocks (1×1 for a real multiplier, 2×2 for a complex pair or a pair of equal
    modulus that has not separated in ``sweeps``), each from its own blocks of Q_0ᵀ Q_m and R:
    the entries coupling it to the blocks above are rounding in Q times R's large upper
    entries. Largest modulus first, as :func:`multipliers`.
    """
    d = jacobians[0].shape[0]
    q = np.eye(d)
    for _ in range(sweeps):
        q0 = q
        r_all = np.eye(d)
        for mk in jacobians:
            q, r = np.linalg.qr(mk @ q)
            sg = np.where(np.diag(r) < 0, -1.0, 1.0)
            q = q * sg
            r = sg[:, None] * r
            r_all = r @ r_all
        s = q0.T @ q
        if np.max(np.tril(np.abs(s), -1), initial=0.0) < 1e-15:
            break
    mu = []
    i = 0
    while i < d:
        j = i + 1
        # grow the block while anything below it still couples to it
        while j < d and np.max(np.abs(s[j:, i:j])) > 1e-12:
            j += 1
        # the block of S·R from the blocks alone: what couples it to the blocks above is
        # rounding in S times R's (possibly huge) upper entries, not part of the product
        blk = s[i:j, i:j] @ r_all[i:j, i:j]
        mu.extend(np.linalg.eigvals(blk) if j - i > 1 else [blk[0, 0]])
        i = j
    mu = np.array(mu, dtype=complex)
    order = np.lexsort((-mu.real, -np.abs(mu)))
    return mu[order]


def free_rotation_multiplier(flow: FlowMap, z: np.ndarray, lam: float) -> float | None:
    """
    d(free angle after nT)/d(free angle at 0), by a central difference; None if no free angle.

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
    """
    Π over pairs i<j of (μ_i μ_j - 1): zero when a complex pair has |μ| = 1.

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
    """
    Return the eigenpair of m whose eigenvalue is nearest ``target``.

    The vector is made real if it can be.
    """
    w, v = np.linalg.eig(m)
    i = int(np.argmin(np.abs(w - target)))
    vec = v[:, i]
    if abs(w[i].imag) < 1e-12:
        vec = vec.real
    return w[i], vec / np.linalg.norm(vec)
