"""Linear complementarity problems of the Reynolds cavitation condition (paper eqs. 4-7).

We solve the *nodal* (weak-residual) form on the free nodes,

    0 <= P  ⊥  w = A P - b >= 0,

with A the symmetric positive definite Poiseuille matrix (Dirichlet ends make it
definite).  A is then a P-matrix, so the LCP has exactly one solution for every
b, and principal pivoting with Murty's fallback terminates in finitely many steps.
The paper's form 0 <= P ⊥ N^-1 (A P - b) >= 0 is *not* used: see
``docs/lcp_formulation.md`` and :func:`lumped_mass_form_is_p_matrix` for why
(the Q8 element's lumped mass has negative corner entries, so the lumped form's
matrix has negative diagonal entries and is not a P-matrix).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.linalg import lapack

__all__ = ["LCPResult", "solve_lcp", "block_principal_pivoting", "projected_gauss_seidel"]


@dataclass
class LCPResult:
    """Result of an LCP solve, in the spirit of scipy.optimize.OptimizeResult.

    pressure: P on the free nodes; residual: w = A P - b; active_set: boolean mask of
    the free nodes that carry pressure (w = 0 there, the rest is cavitated);
    iterations: pivoting steps (solves); murty_steps: of these, single-pivot steps.
    """

    pressure: np.ndarray
    residual: np.ndarray
    active_set: np.ndarray
    iterations: int
    success: bool
    message: str
    murty_steps: int = 0
    method: str = "bpp"
    factor: object = field(default=None, repr=False)  # SubsetFactor of A_FF of the final set

    def complementarity_error(self) -> float:
        return float(np.max(np.abs(self.pressure * self.residual), initial=0.0))


class SubsetFactor:
    """Factor of the principal submatrix A[idx, idx]: dense Cholesky, or sparse LU for big meshes."""

    def __init__(self, A, idx):
        self.sparse = sp.issparse(A)
        if self.sparse:
            self._lu = spla.splu(A[idx][:, idx].tocsc())
        else:
            c, info = lapack.dpotrf(A[np.ix_(idx, idx)], lower=1, clean=0, overwrite_a=0)
            if info != 0:
                raise np.linalg.LinAlgError(f"Poiseuille matrix not positive definite (dpotrf info={info})")
            self._c = c

    def solve(self, rhs):
        if self.sparse:
            return self._lu.solve(np.asarray(rhs, dtype=float))
        x, info = lapack.dpotrs(self._c, rhs, lower=1)
        if info != 0:
            raise np.linalg.LinAlgError(f"dpotrs failed (info={info})")
        return x


def block_principal_pivoting(A, b, active_set=None, max_iter=None, max_full_swaps=3, murty_only=False) -> LCPResult:
    """Block principal pivoting (Judice & Pires 1994) with Murty's single-pivot fallback.

    Solves 0 <= P ⊥ A P - b >= 0 for symmetric positive definite A.  Each step solves
    A_FF P_F = b_F on the current set F and exchanges every infeasible index (P_i < 0
    in F, w_i < 0 outside F).  If the number of infeasibilities fails to drop for
    ``max_full_swaps`` steps, Murty's rule (exchange only the largest infeasible
    index) takes over until it drops again; Murty's rule is finite for P-matrices,
    which guarantees termination.  ``active_set`` warm-starts F; ``murty_only`` uses
    single pivots throughout (for tests of the fallback).
    """
    n = b.shape[0]
    max_iter = (10 * n + 50) * (20 if murty_only else 1) if max_iter is None else max_iter
    F = np.zeros(n, bool) if active_set is None else np.array(active_set, dtype=bool, copy=True)
    if F.shape != (n,):
        raise ValueError(f"warm-start active set has shape {F.shape}, expected ({n},)")
    scale_b = max(float(np.max(np.abs(b), initial=0.0)), 1e-300)
    best_infeasible = n + 1
    swaps_left = max_full_swaps
    murty = 0
    P = np.zeros(n)
    chol = None
    for it in range(1, max_iter + 1):
        P[:] = 0.0
        if F.any():
            idx = np.flatnonzero(F)
            chol = SubsetFactor(A, idx)
            P[idx] = chol.solve(b[idx])
        else:
            chol = None
        w = A @ P - b
        scale_p = max(float(np.max(np.abs(P), initial=0.0)), 1e-300)
        bad = (F & (P < -1e-13 * scale_p)) | (~F & (w < -1e-12 * scale_b))
        n_bad = int(bad.sum())
        if n_bad == 0:
            P[~F] = 0.0
            w[F] = 0.0
            np.maximum(P, 0.0, out=P)
            return LCPResult(P, w, F, it, True, "converged", murty, "bpp", chol)
        if n_bad < best_infeasible and not murty_only:
            best_infeasible = n_bad
            swaps_left = max_full_swaps
            F ^= bad
        elif swaps_left > 0 and not murty_only:
            swaps_left -= 1
            F ^= bad
        else:  # Murty's least-index rule on the largest index, as in Judice & Pires
            murty += 1
            k = np.flatnonzero(bad)[-1]
            F[k] = ~F[k]
    return LCPResult(P, A @ P - b, F, max_iter, False, f"no convergence in {max_iter} pivoting steps", murty, "bpp")


def projected_gauss_seidel(A, b, x0=None, tol=1e-13, max_iter=200000, omega=1.0) -> LCPResult:
    """Projected Gauss-Seidel / SOR for 0 <= P ⊥ A P - b >= 0 (A symmetric positive definite).

    An independent, slow, iterative method kept for tests.
    """
    n = b.shape[0]
    P = np.zeros(n) if x0 is None else np.array(x0, dtype=float)
    A = A.toarray() if sp.issparse(A) else A
    diag = np.diag(A).copy()
    scale = max(float(np.max(np.abs(b))), 1e-300)
    for it in range(1, max_iter + 1):
        change = 0.0
        for i in range(n):
            new = max(0.0, P[i] - omega * (A[i] @ P - b[i]) / diag[i])
            change = max(change, abs(new - P[i]) * diag[i])
            P[i] = new
        if change < tol * scale:
            w = A @ P - b
            return LCPResult(P, w, P > 0, it, True, "converged", 0, "pgs")
    w = A @ P - b
    return LCPResult(P, w, P > 0, max_iter, False, f"no convergence in {max_iter} sweeps", 0, "pgs")


def solve_lcp(A, b, method="bpp", **options) -> LCPResult:
    """Solve 0 <= P ⊥ A P - b >= 0 by ``method``: 'bpp' (default, exact) or 'pgs' (iterative)."""
    methods = {"bpp": block_principal_pivoting, "pgs": projected_gauss_seidel}
    if method not in methods:
        raise ValueError(f"unknown LCP method {method!r}; choose one of {sorted(methods)}")
    A = A if sp.issparse(A) else np.asarray(A, float)
    return methods[method](A, np.asarray(b, float), **options)


def lumped_mass_form_is_p_matrix(A, N) -> tuple[bool, np.ndarray]:
    """Check the paper's form with a row-sum lumped mass: is diag(N_lumped)^-1 A a P-matrix?

    Returns (False, offending indices) when some diagonal entry is negative: then the
    1x1 principal minor is negative and the LCP can have several or no solutions.
    """
    lumped = np.asarray(N.sum(axis=1)).ravel()
    diag = np.asarray(A.diagonal()).ravel()
    negative = np.flatnonzero(diag / lumped <= 0)
    return negative.size == 0, negative
