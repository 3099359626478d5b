"""Gaussian-process implicit surface with the thin-plate kernel (paper II-B1, eq. 2).

h(x) ~ GP(0, k), k(r) = 2 r^3 - 3 R r^2 + R^3, r = |x - x'|, R = the largest distance between training points.
The kernel matrix is not positive definite in 3-D, so K + S is factorised once as P (L D L^T) P^T
(Bunch-Kaufman, D with 1x1 and 2x2 blocks), never by Cholesky; the variance then needs one triangular solve
per query block, half of what LU needs.

Arrays: training points X (n, 3), labels y (n,), query points (q, 3), all in the same (normalised) units.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import cache

import numpy as np
from scipy.linalg import ldl, solve_triangular
from threadpoolctl import ThreadpoolController

# Query points per block: the mean's elementwise passes run fastest while a 512 x n float64 block is in cache;
# the variance's triangular solve (BLAS 3) prefers wider blocks.
_MEAN_CHUNK = 512
_VARIANCE_CHUNK = 1024


def thin_plate_kernel(r: np.ndarray, R: float) -> np.ndarray:
    """k(r) = 2 r^3 - 3 R r^2 + R^3, evaluated as (2r - 3R) r^2 + R^3. r: any shape, R: scalar > 0."""
    return (2.0 * r - 3.0 * R) * r * r + R**3


def pairwise_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distances (len(a), len(b)) between point sets a (p, 3) and b (q, 3)."""
    r2 = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * (a @ b.T)
    return np.sqrt(np.maximum(r2, 0.0))


@dataclass(frozen=True)
class GPIS:
    """A fitted GPIS: K + diag(noise) = P L D L^T P^T; ``alpha`` = (K + diag(noise))^-1 y, eq. (2)'s Σ Y."""

    X: np.ndarray  # (n, 3) training points
    R: float  # kernel range: max distance between training points
    L: np.ndarray  # (n, n) unit lower triangular, rows in ``perm`` order
    perm: np.ndarray  # (n,)
    d_inv: tuple[np.ndarray, np.ndarray]  # D^-1 as (diagonal (n,), first off-diagonal (n-1,))
    alpha: np.ndarray  # (n,)
    workers: int  # threads for evaluating query blocks
    # mean = sum_i alpha_i k(|x - x_i|): the r^2 and constant parts of k sum to a quadratic in x, kept here
    _sum_alpha: float
    _sum_alpha_x: np.ndarray  # (3,)
    _sum_alpha_x2: float

    @classmethod
    def fit(cls, X: np.ndarray, y: np.ndarray, noise: np.ndarray | float, workers: int | None = None) -> GPIS:
        """Fit to points X (n, 3) with labels y (n,) and noise variance per point (n,) or scalar.
        workers: threads for later evaluations (default: ``available_workers()``)."""
        X = np.ascontiguousarray(X, dtype=np.float64)
        D = pairwise_distances(X, X)
        R = float(D.max())
        K = thin_plate_kernel(D, R)
        K[np.diag_indices_from(K)] += noise
        workers = available_workers() if workers is None else max(1, workers)
        with one_blas_thread():
            lu, d, perm = ldl(K, lower=True, overwrite_a=True, check_finite=False)
        L = np.ascontiguousarray(lu[perm])
        d_inv = _block_diagonal_inverse(d)
        w = solve_triangular(L, np.asarray(y, np.float64)[perm], lower=True, unit_diagonal=True,
                             check_finite=False)
        alpha = np.empty(len(X))
        alpha[perm] = solve_triangular(L, _tridiagonal_dot(d_inv, w), lower=True, unit_diagonal=True,
                                       trans="T", check_finite=False)
        return cls(X, R, L, perm, d_inv, alpha, workers, float(alpha.sum()), alpha @ X,
                   float(alpha @ (X * X).sum(1)))

    def mean(self, Q: np.ndarray) -> np.ndarray:
        """Posterior mean h(x*) (q,) at query points Q (q, 3), eq. (2) first line."""
        return _map_blocks(self._mean_block, np.asarray(Q, np.float64), _MEAN_CHUNK, self.workers)

    def variance(self, Q: np.ndarray) -> np.ndarray:
        """Posterior variance V(x*) (q,) >= 0 at query points Q (q, 3), eq. (2) second line:
        k(x*, x*) - k*^T (K + S)^-1 k* = R^3 - w^T D^-1 w with w = L^-1 P^T k*."""
        Q = np.asarray(Q, np.float64)
        return np.maximum(_map_blocks(self._variance_block, Q, _VARIANCE_CHUNK, self.workers), 0.0)

    def _mean_block(self, q: np.ndarray) -> np.ndarray:
        q2 = (q * q).sum(1)
        r2 = q @ self.X.T
        r2 *= -2.0
        r2 += q2[:, None]
        r2 += (self.X * self.X).sum(1)[None, :]
        np.maximum(r2, 0.0, out=r2)
        r3 = np.sqrt(r2)
        r3 *= r2
        sum_r2 = q2 * self._sum_alpha - 2.0 * (q @ self._sum_alpha_x) + self._sum_alpha_x2
        return 2.0 * (r3 @ self.alpha) - 3.0 * self.R * sum_r2 + self.R**3 * self._sum_alpha

    def _variance_block(self, q: np.ndarray) -> np.ndarray:
        k = thin_plate_kernel(pairwise_distances(self.X[self.perm], q), self.R)  # (n, q)
        w = solve_triangular(self.L, k, lower=True, unit_diagonal=True, overwrite_b=True, check_finite=False)
        diag, off = self.d_inv
        quad = diag @ (w * w)  # w^T D^-1 w: the 1x1 blocks, then the few 2x2 blocks' cross terms
        blocks = np.flatnonzero(off)
        quad += 2.0 * off[blocks] @ (w[blocks] * w[blocks + 1])
        return self.R**3 - quad


@cache
def _thread_pools() -> ThreadpoolController:
    """The process's BLAS and OpenMP libraries, found once, at first use (after the pipeline's imports):
    threadpool_limits() would scan the loaded libraries again on every call, milliseconds each, several times
    per request."""
    return ThreadpoolController()


def one_blas_thread():
    """A context that holds BLAS to one thread: threaded BLAS stalls badly on a busy machine, and the callers
    spread their own work over the cores."""
    return _thread_pools().limit(limits=1, user_api="blas")


def available_workers() -> int:
    """Threads for block-parallel evaluation: as many as BLAS may use (so a worker process that pins BLAS to
    one thread stays on one core), at most the cores this process may run on."""
    blas = [info["num_threads"] for info in _thread_pools().info() if info["user_api"] == "blas"]
    return max(1, min(min(blas, default=1), len(os.sched_getaffinity(0))))


def _map_blocks(block_fn, Q: np.ndarray, chunk: int, workers: int) -> np.ndarray:
    """block_fn over row blocks of Q (q, 3) on ``workers`` threads (numpy's elementwise passes are
    single-threaded); BLAS is held to one thread meanwhile so the cores are not oversubscribed."""
    starts = range(0, len(Q), chunk)
    workers = min(workers, len(starts))
    if workers <= 1:
        parts = [block_fn(Q[s: s + chunk]) for s in starts]
    else:
        with one_blas_thread(), ThreadPoolExecutor(workers) as pool:
            parts = list(pool.map(lambda s: block_fn(Q[s: s + chunk]), starts))
    return np.concatenate(parts) if parts else np.empty(0)


def _block_diagonal_inverse(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of LDL^T's block-diagonal D (n, n), 1x1 and 2x2 blocks, as (diagonal, off-diagonal)."""
    a = np.diag(d).copy()
    b = np.diag(d, 1).copy()
    diag, off = 1.0 / a, np.zeros_like(b)
    i = np.flatnonzero(b != 0)  # a 2x2 block [[a_i, b_i], [b_i, a_i+1]] starts at each such i
    det = a[i] * a[i + 1] - b[i] ** 2
    diag[i], diag[i + 1], off[i] = a[i + 1] / det, a[i] / det, -b[i] / det
    return diag, off


def _tridiagonal_dot(t: tuple[np.ndarray, np.ndarray], w: np.ndarray) -> np.ndarray:
    """T @ w for a symmetric tridiagonal T = (diagonal (n,), off-diagonal (n-1,)) and a vector w (n,)."""
    diag, off = t
    out = diag * w
    out[:-1] += off * w[1:]
    out[1:] += off * w[:-1]
    return out
