"""Gaussian-process implicit surface with the thin-plate kernel (paper II-B1, eq. 2).

h(x) ~ GP(0, k), k(r) = 2 r^3 - 3 R r^2 + R^3, r = |x - x'|, R = the largest distance between training points.
The kernel matrix is not positive definite in 3-D, so (K + S) is factorised once by LU, never by Cholesky.

Arrays: training points X (n, 3), labels y (n,), query points (q, 3), all in the same (normalised) units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import lu_factor, lu_solve

# Query points per kernel block: 4096 x n float64 stays within a few MB of cache-friendly memory.
_CHUNK = 4096


def thin_plate_kernel(r: np.ndarray, R: float) -> np.ndarray:
    """k(r) = 2 r^3 - 3 R r^2 + R^3, evaluated as (2r - 3R) r^2 + R^3. r: any shape, R: scalar > 0."""
    return (2.0 * r - 3.0 * R) * r * r + R**3


def pairwise_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distances (len(a), len(b)) between point sets a (p, 3) and b (q, 3)."""
    r2 = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * (a @ b.T)
    return np.sqrt(np.maximum(r2, 0.0))


@dataclass(frozen=True)
class GPIS:
    """A fitted GPIS. ``lu`` factorises K + diag(noise); ``alpha`` = (K + diag(noise))^-1 y, eq. (2)'s Σ Y."""

    X: np.ndarray  # (n, 3) training points
    R: float  # kernel range: max distance between training points
    lu: tuple[np.ndarray, np.ndarray]
    alpha: np.ndarray  # (n,)
    # mean = sum_i alpha_i k(|x - x_i|): the r^2 and constant parts of k sum to a quadratic in x, kept here
    _sum_alpha: float
    _sum_alpha_x: np.ndarray  # (3,)
    _sum_alpha_x2: float

    @classmethod
    def fit(cls, X: np.ndarray, y: np.ndarray, noise: np.ndarray | float) -> GPIS:
        """Fit to points X (n, 3) with labels y (n,) and noise variance per point (n,) or scalar."""
        X = np.ascontiguousarray(X, dtype=np.float64)
        D = pairwise_distances(X, X)
        R = float(D.max())
        K = thin_plate_kernel(D, R)
        K[np.diag_indices_from(K)] += noise
        lu = lu_factor(K, overwrite_a=True, check_finite=False)
        alpha = lu_solve(lu, np.asarray(y, np.float64), check_finite=False)
        return cls(X, R, lu, alpha, float(alpha.sum()), alpha @ X, float(alpha @ (X * X).sum(1)))

    def mean(self, Q: np.ndarray) -> np.ndarray:
        """Posterior mean h(x*) (q,) at query points Q (q, 3), eq. (2) first line."""
        Q = np.asarray(Q, np.float64)
        out = np.empty(len(Q))
        x2 = (self.X * self.X).sum(1)
        for s in range(0, len(Q), _CHUNK):
            q = Q[s: s + _CHUNK]
            q2 = (q * q).sum(1)
            r2 = q2[:, None] + x2[None, :] - 2.0 * (q @ self.X.T)
            np.maximum(r2, 0.0, out=r2)
            r3 = np.sqrt(r2)
            r3 *= r2
            sum_r2 = q2 * self._sum_alpha - 2.0 * (q @ self._sum_alpha_x) + self._sum_alpha_x2
            out[s: s + len(q)] = 2.0 * (r3 @ self.alpha) - 3.0 * self.R * sum_r2 + self.R**3 * self._sum_alpha
        return out

    def variance(self, Q: np.ndarray) -> np.ndarray:
        """Posterior variance V(x*) (q,) >= 0 at query points Q (q, 3), eq. (2) second line."""
        Q = np.asarray(Q, np.float64)
        out = np.empty(len(Q))
        for s in range(0, len(Q), _CHUNK):
            k = thin_plate_kernel(pairwise_distances(self.X, Q[s: s + _CHUNK]), self.R)  # (n, q)
            w = lu_solve(self.lu, k, check_finite=False)
            out[s: s + k.shape[1]] = self.R**3 - np.einsum("nq,nq->q", k, w)
        return np.maximum(out, 0.0)
