"""Registration transfers: a rigid upright ICP from many yaws (one scale per axis group for class transfer), and
a non-rigid CPD started from that alignment (paper Table I's baselines, made as strong as we can).

Frames. Both shapes are first put upright: a *canonical* frame has z along the up axis, z = 0 on the support
(the table, or the object's lowest point) and the origin above the shape's middle. In canonical frames the pose
from the request to the reference is A(q) = S^-1 Rz(-theta) (q - t), t = (tx, ty, 0): gravity leaves a yaw, a
horizontal shift and the scales S = diag(s_xy, s_xy, s_z). All arrays float64 metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree


def rotation_to_z(up: np.ndarray) -> np.ndarray:
    """The rotation R (3, 3) with R @ up = e_z (the shortest turn; a half turn about x for up = -z)."""
    u = np.asarray(up, float) / np.linalg.norm(up)
    v = np.cross(u, [0.0, 0.0, 1.0])
    c = float(u[2])
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


@dataclass(frozen=True)
class Frame:
    """A canonical frame: x_c = R x + t. R (3, 3), t (3,)."""

    R: np.ndarray
    t: np.ndarray

    def to_canonical(self, x: np.ndarray) -> np.ndarray:
        return x @ self.R.T + self.t

    def from_canonical(self, x: np.ndarray) -> np.ndarray:
        return (x - self.t) @ self.R

    @classmethod
    def upright(cls, points: np.ndarray, up: np.ndarray, base: float | None = None) -> Frame:
        """z along ``up``; z = 0 at height ``base`` along up (default: the lowest point); origin above the
        middle of the points' horizontal bounding box."""
        R = rotation_to_z(up)
        p = points @ R.T
        z0 = float(p[:, 2].min()) if base is None else float(base)
        mid = 0.5 * (p[:, :2].min(axis=0) + p[:, :2].max(axis=0))
        return cls(R, -np.array([mid[0], mid[1], z0]))


@dataclass
class Pose:
    """Request-canonical -> reference-canonical: A(q) = S^-1 Rz(-theta) (q - t). log_s = (log s_xy, log s_z)."""

    theta: float
    t: np.ndarray = field(default_factory=lambda: np.zeros(2))
    log_s: np.ndarray = field(default_factory=lambda: np.zeros(2))

    @property
    def scale(self) -> np.ndarray:
        s = np.exp(self.log_s)
        return np.array([s[0], s[0], s[1]])

    def _rz(self, theta: float) -> np.ndarray:
        c, s = np.cos(theta), np.sin(theta)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def to_reference(self, q: np.ndarray) -> np.ndarray:
        shifted = q - np.array([self.t[0], self.t[1], 0.0])
        return (shifted @ self._rz(self.theta)) / self.scale  # row-vector form of Rz(-theta) u

    def to_request(self, p: np.ndarray) -> np.ndarray:
        return (p * self.scale) @ self._rz(self.theta).T + np.array([self.t[0], self.t[1], 0.0])

    def normals_to_request(self, n: np.ndarray) -> np.ndarray:
        m = (n / self.scale) @ self._rz(self.theta).T  # normals transform by the inverse transpose
        return m / np.maximum(np.linalg.norm(m, axis=1, keepdims=True), 1e-12)


@dataclass
class AlignParams:
    n_yaws: int = 24
    coarse_iterations: int = 10
    fine_iterations: int = 20
    n_keep: int = 4  # starts refined after the coarse pass
    n_coarse_points: int = 200
    trim: float = 0.015  # metres: pairs further apart do not pull (partial overlap, outliers)
    reconstruction_weight: float = 0.1  # the reconstruction's unseen part is a guess: it pulls less
    log_scale_sigma: float = 0.7  # prior on log s around its start
    anisotropy_sigma: float = 0.5  # prior on log s_z - log s_xy
    free_weight: float = 0.02  # metres of mean distance one unit of free-space fraction costs
    free_margin: float = 0.004


def _pairs_point_to_plane(pose: Pose, q: np.ndarray, ref_tree: cKDTree, ref_points: np.ndarray,
                          ref_normals: np.ndarray, trim: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Residuals (n,) and Jacobian rows (n, 5) over (theta, tx, ty, log s_xy, log s_z) of n_p . (A(q) - p),
    for the points q (Q, 3) whose nearest reference sample lies within ``trim``: the mask (Q,) says which."""
    w = pose.to_reference(q)
    d, j = ref_tree.query(w)
    keep = d < trim
    w, p, n = w[keep], ref_points[j[keep]], ref_normals[j[keep]]
    s = pose.scale
    c, si = np.cos(pose.theta), np.sin(pose.theta)
    # dA/dtheta: derivative of Rz(-theta) u, divided by S; u = q - t
    u = q[keep] - np.array([pose.t[0], pose.t[1], 0.0])
    dv = np.stack([-si * u[:, 0] + c * u[:, 1], -c * u[:, 0] - si * u[:, 1], 0 * u[:, 0]], axis=1)
    d_theta = dv / s
    d_tx = -np.array([c, -si, 0.0]) / s
    d_ty = -np.array([si, c, 0.0]) / s
    d_sxy = -np.stack([w[:, 0], w[:, 1], 0 * w[:, 0]], axis=1)
    d_sz = -np.stack([0 * w[:, 0], 0 * w[:, 0], w[:, 2]], axis=1)
    J = np.stack([(n * d_theta).sum(1), n @ d_tx, n @ d_ty, (n * d_sxy).sum(1), (n * d_sz).sum(1)], axis=1)
    return ((w - p) * n).sum(1), J, keep


def icp(pose: Pose, observed: np.ndarray, reconstruction: np.ndarray, ref_tree: cKDTree, ref_points: np.ndarray,
        ref_normals: np.ndarray, iterations: int, params: AlignParams, scale: bool,
        log_s0: np.ndarray) -> Pose:
    """Gauss-Newton point-to-plane ICP of the request's points (canonical) onto the reference samples.

    Observed points pull with weight 1, reconstruction vertices with ``reconstruction_weight``; pairs further
    apart than ``trim`` are dropped; the scales have a Gaussian prior around ``log_s0``.
    """
    n_obs, n_rec = len(observed), max(len(reconstruction), 1)
    points = np.vstack([observed, reconstruction])
    weights = np.concatenate([np.full(n_obs, 1.0 / n_obs),
                              np.full(len(reconstruction), params.reconstruction_weight / n_rec)])
    for it in range(iterations):
        trim = params.trim * (2.0 if it < iterations // 3 else 1.0)
        r, J, keep = _pairs_point_to_plane(pose, points, ref_tree, ref_points, ref_normals, trim)
        wk = weights[keep]
        H = J.T @ (J * wk[:, None])
        g = J.T @ (wk * r)
        scale_h = max(float(np.trace(H)), 1e-12) * 1e-3  # Levenberg damping relative to the data term
        H = H + scale_h * np.eye(5)
        if scale:
            lam = float(wk.sum()) * 1e-4  # prior strength in the units of squared residuals (1 cm)
            ds = pose.log_s - log_s0
            H[3:, 3:] += lam * np.eye(2) / params.log_scale_sigma**2
            g[3:] += lam * ds / params.log_scale_sigma**2
            a = np.array([-1.0, 1.0])
            H[3:, 3:] += lam * np.outer(a, a) / params.anisotropy_sigma**2
            g[3:] += lam * a * (a @ pose.log_s) / params.anisotropy_sigma**2
        else:
            H[3:, 3:] += 1e12 * np.eye(2)
        step = -np.linalg.solve(H, g)
        pose = Pose(pose.theta + step[0], pose.t + step[1:3], pose.log_s + step[3:])
    return pose


@dataclass
class Alignment:
    """The chosen pose, its consistency score (metres; lower is better) and the scored alternatives."""

    pose: Pose
    score: float
    terms: dict
    candidates: list[tuple[float, Pose]]


def score_pose(pose: Pose, observed: np.ndarray, ref_tree: cKDTree, ref_points: np.ndarray,
               rec_tree: cKDTree | None, free_clearance, params: AlignParams) -> tuple[float, dict]:
    """How well the posed reference explains the request (metres; lower is better).

    observed: truncated mean distance of the observed points to the reference; reconstruction: truncated mean
    distance of the reference to the reconstruction (its unseen part is a guess, so it weighs less);
    free: the fraction of the reference that lies in space the camera saw empty (a handle turned to the
    camera's side would have been seen). free_clearance(X (q, 3) request-canonical) -> (q,) or None.
    """
    s = float(np.cbrt(np.prod(pose.scale)))
    d_obs = np.minimum(ref_tree.query(pose.to_reference(observed))[0] * s, params.trim).mean()
    posed = pose.to_request(ref_points)
    d_rec = 0.0 if rec_tree is None else np.minimum(rec_tree.query(posed)[0], params.trim).mean()
    free = 0.0 if free_clearance is None else float((free_clearance(posed) > params.free_margin).mean())
    score = d_obs + params.reconstruction_weight * d_rec + params.free_weight * free
    return float(score), {"observed": float(d_obs), "reconstruction": float(d_rec), "free": free}


def initial_log_scales(ref_points: np.ndarray, observed: np.ndarray) -> list[np.ndarray]:
    """Starting (log s_xy, log s_z): the observed horizontal extent against the reference's, with the height
    ratio (when the top was seen) or without it (a view that misses the top says nothing of the height).

    The reconstruction is not used: a GP surface swells behind the seen part and would inflate the scale.
    """
    def extent(p: np.ndarray) -> float:
        return float(np.ptp(p[:, :2], axis=0).max())

    lo, hi = np.log(1 / 3), np.log(3)
    log_xy = float(np.clip(np.log(extent(observed) / extent(ref_points)), lo, hi))
    log_z = float(np.clip(np.log(observed[:, 2].max() / ref_points[:, 2].max()), lo, hi))
    starts = [np.array([log_xy, log_z]), np.array([log_xy, log_xy])]
    return starts if abs(log_z - log_xy) > 0.05 else starts[:1]


def align(ref_points: np.ndarray, ref_normals: np.ndarray, observed: np.ndarray, reconstruction: np.ndarray,
          scale: bool, params: AlignParams | None = None, free_clearance=None,
          ref_tree: cKDTree | None = None) -> Alignment:
    """Upright multi-start ICP: every yaw start is refined coarsely, the best few finely, the most consistent
    (score_pose) wins. All point sets in canonical frames: ref_points, ref_normals (P, 3) reference samples;
    observed (N, 3) and reconstruction (M, 3) of the request. scale: estimate (s_xy, s_z) (class transfer)."""
    params = params or AlignParams()
    ref_tree = ref_tree or cKDTree(ref_points)
    rec_tree = cKDTree(reconstruction) if len(reconstruction) else None
    starts = initial_log_scales(ref_points, observed) if scale else [np.zeros(2)]
    rng = np.random.default_rng(0)
    sub_obs = observed[rng.permutation(len(observed))[:params.n_coarse_points]]
    sub_rec = reconstruction[rng.permutation(len(reconstruction))[:params.n_coarse_points]]
    ref_sub = ref_points[rng.permutation(len(ref_points))[:500]]
    centre = np.zeros(2)
    if len(reconstruction):  # the reconstruction's middle is nearer the object's axis than the visible side's
        centre = 0.5 * (reconstruction[:, :2].min(0) + reconstruction[:, :2].max(0))
    n_yaws = params.n_yaws // len(starts)  # the same budget whatever the number of scale starts
    scored = []
    for log_s0 in starts:
        for theta in np.arange(n_yaws) * 2 * np.pi / n_yaws:
            pose = Pose(float(theta), centre.copy(), log_s0.copy())
            pose = icp(pose, sub_obs, sub_rec, ref_tree, ref_points, ref_normals, params.coarse_iterations,
                       params, scale, log_s0)
            score = score_pose(pose, sub_obs, ref_tree, ref_sub, rec_tree, free_clearance, params)[0]
            scored.append((score, pose, log_s0))
    scored.sort(key=lambda c: c[0])
    finals = []
    for _, pose, log_s0 in scored[:params.n_keep]:
        pose = icp(pose, observed, sub_rec, ref_tree, ref_points, ref_normals, params.fine_iterations, params,
                   scale, log_s0)
        score, terms = score_pose(pose, observed, ref_tree, ref_sub, rec_tree, free_clearance, params)
        finals.append((score, pose, terms))
    finals.sort(key=lambda c: c[0])
    best = finals[0]
    return Alignment(best[1], best[0], best[2], [(s, p) for s, p, _ in finals])


def cpd_deform(source: np.ndarray, target: np.ndarray, alpha: float = 2.0, beta: float = 0.3, w: float = 0.1,
               iterations: int = 40) -> np.ndarray:
    """Coherent Point Drift (pycpd, non-rigid) of source (M, 3) onto target (N, 3), both already aligned.

    Coordinates are scaled to unit RMS radius first, so ``beta`` (the width of the motion-coherence kernel) is a
    fraction of the object's size. Returns the deformed source (M, 3).
    """
    from pycpd import DeformableRegistration

    centre = target.mean(axis=0)
    size = float(np.sqrt(((target - centre) ** 2).sum(1).mean()))
    reg = DeformableRegistration(X=(target - centre) / size, Y=(source - centre) / size, alpha=alpha, beta=beta,
                                 w=w, max_iterations=iterations, tolerance=1e-5)
    deformed, _ = reg.register()
    return deformed * size + centre
