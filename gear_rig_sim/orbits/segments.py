"""
Multiple shooting: the period map as a composition of m pieces, each with its own unknown.

With excitation the forcing period is Z/gcd(Z, p) mesh periods (50 at the defaults). Over 50
mesh periods a stable orbit's multipliers are ~0.6⁵⁰ ≈ 1e-12, far below what a difference of
the whole map resolves, and an unstable one's are ~1e+10, so that a perturbation of one FD step
leaves the linear range before the period ends. Both make single shooting ill-conditioned. Here
the orbit is m states Z_k on the sections at mesh phase φ0 + k·(nT/m), and the residual is

    r_k = P_k(Z_k) - Z_{k+1}        (k = 0 … m-1, Z_m ≡ Z_0)

with P_k the flow over one piece (``FlowMap.segment``, the period map's own steps, so the pieces
compose to it exactly). Each piece's Jacobian M_k (central differences, as
``floquet.monodromy``) is well-conditioned; the monodromy is the product M_{m-1}···M_0. With
m = 1 this is single shooting: r = P(z) - z and the Jacobian M - I.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csc_matrix
from scipy.sparse.linalg import splu

from ..model import kernel as K
from .flow import FlowMap, FlowResult


@dataclass
class SegmentLinearisation:
    """One FD sweep over all pieces: the base flows, each piece's Jacobian, and dP_k/dμ."""

    bases: list[FlowResult]
    jacobians: list[np.ndarray]            # M_k
    d_lambda: list[np.ndarray] | None      # P_k(λ+) - P_k(λ-), per unit of the caller's δ
    monodromy: np.ndarray                  # M_{m-1} ··· M_0
    base: FlowResult                       # the whole period: end state, DTE, sums


def auto_segments(flow: FlowMap) -> int:
    """
    Return the number of pieces (segments) the n·T map is cut into.

    1 without excitation (one mesh period: nothing to gain); otherwise one piece per mesh
    period of the n·T map.
    """
    if flow.mesh_cycles == 1:
        return 1
    return flow.mesh_cycles * flow.period_multiple


def _combine(bases: list[FlowResult]) -> FlowResult:
    """
    Combine the pieces' flows into one flow over the period.

    The DTE is concatenated, the counters are summed.
    """
    last = bases[-1]
    if bases[0].dte is None:
        return FlowResult(last.z, last.y_end)
    dte = np.concatenate([b.dte for b in bases])
    acc = np.zeros(K.A_SIZE)
    for i in (K.A_N, K.A_BACKSIDE, K.A_SEPARATED, K.A_IN_DISENGAGED, K.A_OUT_DISENGAGED,
              K.A_IN_EVENTS, K.A_OUT_EVENTS):
        acc[i] = sum(b.acc[i] for b in bases)
    acc[K.A_MIN] = min(b.acc[K.A_MIN] for b in bases)
    acc[K.A_MAX] = max(b.acc[K.A_MAX] for b in bases)
    return FlowResult(last.z, last.y_end, dte, acc)


#: above this many unknowns the (block-cyclic, bordered) systems are solved as sparse: a dense
#: LAPACK solve of 100-300 unknowns is slow on a shared machine (OpenBLAS threads that wait for
#: busy cores), and SuperLU on the ~10 nonzeros a row is fast and single-threaded
SPARSE_ABOVE = 16


def solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """
    Solve a x = b: dense LAPACK for a small system, SuperLU (partial pivoting) for a large one.

    Raise ``np.linalg.LinAlgError`` if a is singular either way.
    """
    if a.shape[0] <= SPARSE_ABOVE:
        return np.linalg.solve(a, b)
    try:
        return splu(csc_matrix(a)).solve(np.asarray(b, dtype=float))
    except RuntimeError as exc:              # SuperLU: "Factor is exactly singular"
        raise np.linalg.LinAlgError(str(exc)) from None


def factor(a: np.ndarray):
    """Return a solver for a x = b with a factored once (chord iterations): a callable b -> x."""
    if a.shape[0] <= SPARSE_ABOVE:
        inv = np.linalg.inv(a)
        return lambda b: inv @ b
    try:
        lu = splu(csc_matrix(a))
    except RuntimeError as exc:
        raise np.linalg.LinAlgError(str(exc)) from None
    return lambda b: lu.solve(np.asarray(b, dtype=float))


def propagate(v: np.ndarray, jacobians: list[np.ndarray]) -> np.ndarray:
    """(m, d): a tangent vector v at section 0 carried to each section by the pieces' M_k."""
    out = np.empty((len(jacobians), len(v)))
    for k, mk in enumerate(jacobians):
        out[k] = v
        v = mk @ v
    return out


class Segments:
    """The n·T map of ``flow`` cut into ``m`` equal pieces (m divides the step count)."""

    def __init__(self, flow: FlowMap, m: int):
        steps = flow.steps
        if m < 1 or steps % m:
            raise ValueError(f'{m} pieces do not divide {steps} steps')
        self.flow = flow
        self.m = int(m)
        self.steps = steps // m
        self.cycles = flow.mesh_cycles * flow.period_multiple / m
        self.teeth = float(flow.values['gear1_teeth'])
        self.d = flow.chart.dim

    def phase(self, k: int) -> float:
        return (self.flow.phase + k * self.cycles) % self.teeth

    def piece(self, z: np.ndarray, lam: float, k: int, record: bool = False) -> FlowResult:
        return self.flow.segment(z, lam, self.phase(k), self.steps, record)

    def chain(self, z0: np.ndarray, lam: float) -> np.ndarray:
        """(m, d) states on the m sections of the trajectory from z0: a guess for Z."""
        out = np.empty((self.m, self.d))
        z = np.asarray(z0, dtype=float)
        for k in range(self.m):
            out[k] = z
            z = self.piece(z, lam, k).z
        return out

    def linearise(self, zs: np.ndarray, lam: float, record: bool = True,
                  mu_step: tuple[float, float] | None = None) -> SegmentLinearisation:
        h = self.flow.chart.fd_scale
        d = self.d
        bases, jacs, dls = [], [], []
        mono = np.eye(d)
        for k in range(self.m):
            z = zs[k]
            bases.append(self.piece(z, lam, k, record))
            mk = np.empty((d, d))
            for i in range(d):
                e = np.zeros(d)
                e[i] = h[i]
                mk[:, i] = (self.piece(z + e, lam, k).z - self.piece(z - e, lam, k).z) / (2 * h[i])
            jacs.append(mk)
            mono = mk @ mono
            if mu_step is not None:
                lo, hi = mu_step
                dls.append(self.piece(z, hi, k).z - self.piece(z, lo, k).z)
        return SegmentLinearisation(bases, jacs, dls if mu_step is not None else None, mono,
                                    _combine(bases))

    def residual(self, zs: np.ndarray, lin: SegmentLinearisation) -> np.ndarray:
        """(m·d,) residual P_k(Z_k) - Z_{k+1}, in FD steps."""
        h = self.flow.chart.fd_scale
        ends = np.array([b.z for b in lin.bases])
        return ((ends - np.roll(zs, -1, axis=0)) / h).ravel()

    def jacobian(self, lin: SegmentLinearisation, unit: np.ndarray,
                 d_mu: float | None = None) -> np.ndarray:
        """
        Return d residual / d(Z / unit) (m·d square), and the column d/dμ when ``d_mu`` is given.

        ``unit`` is the per-coordinate scale of the unknowns (d values, the same at every
        section).
        """
        h = self.flow.chart.fd_scale
        d, m = self.d, self.m
        scale = unit[None, :] / h[:, None]
        jac = np.zeros((m * d, m * d))
        for k in range(m):
            r = slice(k * d, (k + 1) * d)
            jac[r, r] += lin.jacobians[k] * scale
            nxt = (k + 1) % m
            c = slice(nxt * d, (nxt + 1) * d)
            jac[r, c] -= np.eye(d) * scale
        if d_mu is None:
            return jac
        col = np.concatenate([dl / (2 * d_mu) / h for dl in lin.d_lambda])
        return np.column_stack([jac, col])
