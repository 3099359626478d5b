"""A gravity-aware non-rigid refinement after the upright alignment (beyond the paper).

Objects of one class differ mostly along their axis: a bottle's shoulder sits higher, a cup flares more. The
posed reference is therefore warped as a generalised cylinder about the vertical axis through the pose's
centre:

    z' = z + sum_k a_k B_k(z / H),     rho' = rho (1 + sum_k b_k B_k(z / H))

with B_k hat functions over the normalised height (knots at k / K, k = 1..K, so the base stays on the
support), rho the horizontal offset from the axis and H the posed height. The 2K coefficients are linear in
the point-to-plane residuals of the observed points, so a few Gauss-Newton rounds with a smoothness prior fit
it. Everything is in the request's canonical frame (z up, z = 0 on the support), metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass
class WarpParams:
    n_knots: int = 6
    iterations: int = 8
    trim: float = 0.01  # metres: observed points further from the reference do not pull
    reconstruction_weight: float = 0.1
    sigma_height: float = 0.08  # prior scale of a_k, as a fraction of the height H
    sigma_radius: float = 0.15  # prior scale of b_k (relative radial change)
    smoothness: float = 4.0  # weight of the first differences of a and b relative to their size prior
    prior_weight: float = 2e-6  # m^2 per observed point that one prior sigma costs (~1.4 mm of misfit)


@dataclass
class CylinderWarp:
    """The fitted warp: axis (2,) horizontal centre, height H, coefficients a (K,) metres, b (K,)."""

    axis: np.ndarray
    height: float
    a: np.ndarray
    b: np.ndarray

    def basis(self, z: np.ndarray) -> np.ndarray:
        """Hat functions (n, K) of normalised height, knots at k / K; the last one stays 1 above the top."""
        K = len(self.a)
        u = np.clip(z / self.height, 0.0, None)[:, None] * K
        k = np.arange(1, K + 1)[None, :]
        B = np.maximum(0.0, 1.0 - np.abs(u - k))
        B[:, -1] = np.where(u[:, 0] >= K, 1.0, B[:, -1])
        return B

    def apply(self, q: np.ndarray) -> np.ndarray:
        """Warp points q (n, 3)."""
        B = self.basis(q[:, 2])
        out = q.copy()
        rho = q[:, :2] - self.axis
        out[:, :2] = self.axis + rho * (1.0 + B @ self.b)[:, None]
        out[:, 2] = q[:, 2] + B @ self.a
        return out

    def jacobian(self, q: np.ndarray, n: np.ndarray) -> np.ndarray:
        """d(n . q') / d(a, b): (n, 2K), at the unwarped points q with normals n (both (n, 3))."""
        B = self.basis(q[:, 2])
        rho = q[:, :2] - self.axis
        return np.hstack([n[:, 2:3] * B, (n[:, :2] * rho).sum(1)[:, None] * B])


def fit_warp(posed: np.ndarray, posed_normals: np.ndarray, axis: np.ndarray, observed: np.ndarray,
             reconstruction: np.ndarray, params: WarpParams | None = None) -> CylinderWarp:
    """Fit the warp of the posed reference samples (P, 3) with normals (P, 3) to the observed points (N, 3),
    the reconstruction vertices (M, 3) pulling weakly; axis (2,) is the pose's horizontal centre."""
    params = params or WarpParams()
    K = params.n_knots
    height = float(max(posed[:, 2].max(), 1e-3))
    warp = CylinderWarp(np.asarray(axis, float), height, np.zeros(K), np.zeros(K))
    D = np.diff(np.eye(K), axis=0)
    prior = np.zeros((2 * K, 2 * K))
    for block, sigma in ((slice(0, K), params.sigma_height * height), (slice(K, 2 * K), params.sigma_radius)):
        prior[block, block] = (np.eye(K) + params.smoothness * D.T @ D) / sigma**2
    n_obs = len(observed)
    w_rec = params.reconstruction_weight * n_obs / max(len(reconstruction), 1)
    rec_tree = cKDTree(reconstruction) if len(reconstruction) else None
    for _ in range(params.iterations):
        warped = warp.apply(posed)
        rows, res, wts = [], [], []
        d, j = cKDTree(warped).query(observed)
        keep = d < params.trim
        if keep.any():  # observed point o against its nearest warped sample: n . (q' - o)
            J = warp.jacobian(posed[j[keep]], posed_normals[j[keep]])
            rows.append(J)
            res.append(((warped[j[keep]] - observed[keep]) * posed_normals[j[keep]]).sum(1))
            wts.append(np.ones(int(keep.sum())))
        if rec_tree is not None:  # each warped sample against its nearest reconstruction vertex
            d, j = rec_tree.query(warped)
            keep = d < params.trim
            rows.append(warp.jacobian(posed[keep], posed_normals[keep]))
            res.append(((warped[keep] - reconstruction[j[keep]]) * posed_normals[keep]).sum(1))
            wts.append(np.full(int(keep.sum()), w_rec))
        if not rows:
            break
        J, r, w = np.vstack(rows), np.concatenate(res), np.concatenate(wts)
        x = np.concatenate([warp.a, warp.b])
        H = J.T @ (J * w[:, None]) + params.prior_weight * n_obs * prior
        g = J.T @ (w * r) + params.prior_weight * n_obs * prior @ x
        x = x - np.linalg.solve(H, g)
        warp = CylinderWarp(warp.axis, height, x[:K], x[K:])
    return warp
