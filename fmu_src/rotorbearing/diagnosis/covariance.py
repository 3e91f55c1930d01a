"""Covariances of least-squares estimates where the data may not see every parameter.

The covariance of weighted least-squares estimates is ``(J^T J)^-1`` (J: the Jacobian of the weighted
residuals, or the weighted design matrix ``Aw`` of the linear parameters). Where ``J^T J`` is singular, a
parameter with a component along its null space (a column of zeros: an end pressure on a full film, a tilt
the data do not see to first order; or a combination of columns that cancels) is *not identified*: its
variance is unbounded. The pseudo-inverse would give it a variance of zero ("known exactly"), which a size test
reads as "any departure from neutral is significant". Here it gets ``inf``.

The convention of the matrices returned (:func:`parameter_covariance`, :func:`linear_covariance`):

- where ``J^T J`` is regular, exactly the matrix the fit took before (``np.linalg.inv`` for the nonlinear
  parameters, ``np.linalg.pinv`` for the linear ones): bit for bit;
- where it is singular (``np.linalg.inv`` fails or gives a variance <= 0; for the linear parameters, a singular
  value of ``J^T J`` at most :data:`RCOND` times the largest, the cut of ``np.linalg.pinv``), the decision is
  taken on the columns scaled to unit norm (scale-free: a parameter in Pa next to one in m is not singular
  for its units alone): a parameter whose component along a null direction exceeds
  :data:`NULL_COMPONENT` is unidentified: its variance is ``inf`` and its covariances with the others ``0``
  (the data give no covariance for it; 0 keeps a quadratic form ``g^T C g`` that touches it at ``+inf`` rather
  than nan, see :func:`variances_of`); the identified parameters keep the pseudo-inverse's block (of the scaled
  matrix, scaled back), which is their correct covariance (they are estimable: orthogonal to the null space;
  for a zero column it equals the covariance of the Jacobian without that column).

:func:`correlation` gives NaN in an unidentified parameter's row and column: the data fix no correlation for a
parameter they do not see (the limit of a regularised covariance depends on the regulariser), and NaN compares
False with every threshold, so such a parameter is never reported, nor tested, as collinear: the size test
rejects it instead (an unbounded standard error is never beyond neutral, :func:`.selection.beyond_neutral`).
"""
from __future__ import annotations

import numpy as np

__all__ = ["RCOND", "NULL_COMPONENT", "parameter_covariance", "linear_covariance", "identified", "correlation",
           "variances_of"]

#: relative cut of a singular value of J^T J (np.linalg.pinv's default rcond): a direction below it is one the
#: data do not see, the one the pseudo-inverse gave zero variance
RCOND = 1e-15
#: a parameter whose component along a null direction (unit vector) exceeds this is unidentified (sqrt of the
#: machine epsilon: above the round-off of an SVD's singular vectors, far below a real component)
NULL_COMPONENT = float(np.sqrt(np.finfo(float).eps))


def parameter_covariance(J) -> np.ndarray:
    """``(J^T J)^-1`` of the nonlinear parameters (``np.linalg.inv``, as the fit always took it) where it is
    regular: an inverse with a positive, finite diagonal; else :func:`_unbounded` (inf variance where the
    data do not see a parameter)."""
    H = J.T @ J
    try:
        C = np.linalg.inv(H)
    except np.linalg.LinAlgError:
        return _unbounded(H)
    d = np.diag(C)
    if np.all(np.isfinite(d)) and np.all(d > 0):
        return C
    return _unbounded(H)  # a numerically singular H: inv's round-off gave a variance <= 0


def linear_covariance(Aw) -> np.ndarray:
    """``pinv(Aw^T Aw)`` of the linear parameters (as the fit always took it) where no singular value of
    ``Aw^T Aw`` falls at or below the pseudo-inverse's cut (:data:`RCOND`): then it is the inverse; else
    :func:`_unbounded`."""
    H = Aw.T @ Aw
    if H.size:
        s = np.linalg.svd(H, compute_uv=False)
        if not np.all(s > RCOND * np.max(s)):
            return _unbounded(H)
    return np.linalg.pinv(H)


def _unbounded(H) -> np.ndarray:
    """The covariance of the module docstring for a singular ``H = J^T J``, decided on the columns scaled to unit
    norm (``Hs = S H S``, ``S = diag(1 / |J_j|)``, 1 for a zero column), so that parameters in different units
    (m, Pa) do not look singular for their scales alone: ``S pinv(Hs) S`` on the identified parameters; inf
    variance and zero covariances for a zero column and for a parameter with a component beyond
    :data:`NULL_COMPONENT` along a null direction of ``Hs`` (singular value <= :data:`RCOND` times the largest;
    every direction where H is zero)."""
    H = np.asarray(H, float)
    norm = np.sqrt(np.maximum(np.diag(H), 0.0))
    scale = 1.0 / np.where(norm > 0, norm, 1.0)
    Hs = H * np.outer(scale, scale)
    _, s, vt = np.linalg.svd(Hs)
    null = vt[s <= RCOND * np.max(s)] if np.max(s, initial=0.0) > 0 else vt
    C = np.linalg.pinv(Hs, rcond=RCOND) * np.outer(scale, scale)
    ok = (norm > 0) & (np.diag(C) > 0)  # a zero (or round-off negative) variance is never "known exactly" here
    if null.size:
        ok &= ~np.any(np.abs(null) > NULL_COMPONENT, axis=0)
    C[~ok, :] = 0.0
    C[:, ~ok] = 0.0
    C[~ok, ~ok] = np.inf
    return C


def identified(cov) -> np.ndarray:
    """Boolean array: which parameters of covariance ``cov`` (this module's convention) have a finite variance."""
    return np.isfinite(np.diag(np.asarray(cov, float)))


def correlation(cov) -> np.ndarray:
    """The correlation matrix ``C_ij / (sd_i sd_j)`` (sd = sqrt(max(C_ii, 1e-300)), as the selection always
    took it); NaN in the row and column of an unidentified parameter (the module docstring says why)."""
    cov = np.asarray(cov, float)
    ok = identified(cov)
    with np.errstate(invalid="ignore"):
        sd = np.sqrt(np.maximum(np.diag(cov), 1e-300))
        R = cov / np.outer(sd, sd)
    R[~ok, :] = np.nan
    R[:, ~ok] = np.nan
    return R


def variances_of(G, cov) -> np.ndarray:
    """The delta method's variances ``diag(G C G^T)`` of the linear functions (rows of ``G``) of parameters with
    covariance ``cov``: ``np.einsum("ij,jk,ik->i", G, C, G)`` where every parameter is identified (bit for bit
    the expression the half-widths always used); else ``inf`` for a row with a nonzero weight on an unidentified
    parameter and the identified block's quadratic form for the others (no 0 * inf = nan)."""
    G = np.atleast_2d(np.asarray(G, float))
    cov = np.asarray(cov, float)
    ok = identified(cov)
    if np.all(ok):
        return np.einsum("ij,jk,ik->i", G, cov, G)
    Gi = G[:, ok]
    var = np.einsum("ij,jk,ik->i", Gi, cov[np.ix_(ok, ok)], Gi)
    var[np.any(G[:, ~ok] != 0, axis=1)] = np.inf
    return var
