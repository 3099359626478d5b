"""Registration transfers: a rigid upright ICP from many yaws (one scale per axis group for class transfer),
and a non-rigid CPD started from that alignment (paper Table I's baselines, made as strong as we can).

Frames. Both shapes are first put upright: a *canonical* frame has z along the up axis, z = 0 on the support
(the table, or the object's lowest point) and the origin above the shape's middle. In canonical frames the
pose from the request to the reference is A(q) = S^-1 Rz(-theta) (q - t), t = (tx, ty, 0): gravity leaves a
yaw, a horizontal shift and the scales S = diag(s_xy, s_xy, s_z). All arrays float64 metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from pipeline.nextview import turned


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
    def upright(cls, points: np.ndarray, up: np.ndarray, base: float | None = None,
                heading: np.ndarray | None = None) -> Frame:
        """z along ``up``; z = 0 at height ``base`` along up (default: the lowest point); origin above the
        middle of the points' horizontal bounding box. heading (3,): a direction whose horizontal part becomes
        +x (the camera's line of sight: the frame then turns with the scene, not with the robot's axes)."""
        R = rotation_to_z(up)
        if heading is not None:
            h = R @ np.asarray(heading, float)
            length = float(np.hypot(h[0], h[1]))
            if length > 1e-9:
                c, s = h[0] / length, h[1] / length
                R = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]]) @ R
        p = points @ R.T
        z0 = float(p[:, 2].min()) if base is None else float(base)
        mid = 0.5 * (p[:, :2].min(axis=0) + p[:, :2].max(axis=0))
        return cls(R, -np.array([mid[0], mid[1], z0]))


@dataclass
class Pose:
    """Request-canonical -> reference-canonical: A(q) = S^-1 Rz(-theta) (q - t).

    log_s = (log s_xy, log s_z).
    """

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

    def turned(self, centre: np.ndarray, degrees: float) -> Pose:
        """This pose followed by a turn of ``degrees`` anticlockwise about the vertical line through centre
        (2,) (request-canonical x, y)."""
        angle = np.radians(degrees)
        turn = self._rz(angle)[:2, :2]
        return Pose(self.theta + angle, centre + turn @ (self.t - centre), self.log_s.copy())


def turn_symmetric(points: np.ndarray, axis: np.ndarray, distance: float = 0.01, share: float = 0.01,
                   step: float = 10.0) -> bool:
    """Whether turning the surface points (K, 3) about the vertical line through axis (2,) by any multiple of
    ``step`` degrees leaves at most ``share`` of them further than ``distance`` metres from the surface: a
    cup or an apple (no yaw to tell apart), not a mug (its handle) or an oval bottle."""
    tree = cKDTree(points)
    centre, up = np.r_[axis, 0.0], np.array([0.0, 0.0, 1.0])
    for degrees in np.arange(step, 360.0, step):
        moved = centre + turned(points - centre, up, degrees)
        if (tree.query(moved, distance_upper_bound=distance)[0] > distance).mean() > share:
            return False
    return True


def body_axis(points: np.ndarray, keep: float = 0.8, rounds: int = 3) -> np.ndarray:
    """Where the vertical axis of an upright body crosses the horizontal plane (2,): the centre of the
    circle that best fits (algebraically) the ``keep`` share of the points (K, 3) nearest to it, refitted
    ``rounds`` times, so that a handle or a spout does not pull it off the body."""
    xy = points[:, :2]
    near = np.ones(len(xy), bool)
    centre = xy.mean(axis=0)
    for _ in range(rounds):
        A = np.c_[2.0 * xy[near], np.ones(int(near.sum()))]
        solution = np.linalg.lstsq(A, (xy[near] ** 2).sum(1), rcond=None)[0]
        centre = solution[:2]
        radius = np.sqrt(max(solution[2] + centre @ centre, 0.0))
        misfit = np.abs(np.linalg.norm(xy - centre, axis=1) - radius)
        near = misfit <= np.quantile(misfit, keep)
    return centre


@dataclass
class AlignParams:
    n_yaws: int = 36  # coarse starts in all, shared among the scale starts
    coarse_iterations: int = 8
    fine_iterations: int = 15
    n_keep: int = 4  # starts refined after the coarse pass
    n_coarse_points: int = 120
    n_fine_points: int = 600  # at most this many observed points in the fine stage
    trim: float = 0.015  # metres: pairs further apart do not pull (partial overlap, outliers)
    # metres: the score's cap per observed point, wider than trim so that a distinctive part the pose leaves
    # unexplained (a handle 3 cm away) costs more than one it nearly explains
    score_trim: float = 0.03
    # with a camera, the worst-explained observed points (this fraction) also pay, with this weight: a small
    # distinctive part the pose leaves out (a bottle's neck above a too-short reference, a handle) is not
    # outvoted by the body's fit. Without one the cloud may be anything (a cut, merged views) and its worst
    # points are as often where the data ends; measured, the term then only moves the pose by chance
    tail_fraction: float = 0.03
    tail_weight: float = 0.15
    reconstruction_weight: float = 0.1  # the reconstruction's unseen part is a guess: it pulls less
    log_scale_sigma: float = 0.7  # prior on log s around its start
    anisotropy_sigma: float = 0.5  # prior on log s_z - log s_xy
    anisotropic: bool = True  # False: one scale factor (the ICP baseline as the paper's study ran it)
    fixed_height: bool = False  # s_z stays at the observed height over the reference's (the top was seen)
    free_weight: float = 0.02  # metres of mean distance one unit of free-space fraction costs
    free_margin: float = 0.004


def _residuals(theta: np.ndarray, t: np.ndarray, log_s: np.ndarray, q: np.ndarray, ref_tree: cKDTree,
               ref_points: np.ndarray, ref_normals: np.ndarray, trim: float) -> tuple[np.ndarray, ...]:
    """For S poses at once (theta (S,), t (S, 2), log_s (S, 2)) and points q (Q, 3): the point-to-plane
    residuals n_p . (A(q) - p) (S, Q) against each point's nearest reference sample p, their Jacobian
    (S, Q, 5) over (theta, tx, ty, log s_xy, log s_z), and the mask (S, Q) of pairs closer than ``trim`` (the
    others have residual and Jacobian 0)."""
    c, si = np.cos(theta)[:, None], np.sin(theta)[:, None]
    s_xy, s_z = np.exp(log_s[:, :1]), np.exp(log_s[:, 1:])  # (S, 1) each
    u0, u1 = q[None, :, 0] - t[:, None, 0], q[None, :, 1] - t[:, None, 1]
    w0, w1 = (c * u0 + si * u1) / s_xy, (-si * u0 + c * u1) / s_xy  # S^-1 Rz(-theta) (q - t), per component
    w2 = np.broadcast_to(q[None, :, 2] / s_z, u0.shape)
    # pairs beyond trim do not pull, so the search may stop there (a miss: d = inf, j = len(ref_points))
    d, j = ref_tree.query(np.stack([w0, w1, w2], axis=-1).reshape(-1, 3), distance_upper_bound=trim)
    d, j = d.reshape(u0.shape), np.minimum(j, len(ref_points) - 1).reshape(u0.shape)
    p, n = ref_points[j], ref_normals[j]
    n0, n1, n2 = n[..., 0], n[..., 1], n[..., 2]
    # d w / d theta = (w1, -w0, 0); d w / d t = -S^-1 Rz(-theta) e_x, e_y
    J = np.stack([n0 * w1 - n1 * w0, -(n0 * c - n1 * si) / s_xy, -(n0 * si + n1 * c) / s_xy,
                  -(n0 * w0 + n1 * w1), -n2 * w2], axis=-1)
    r = n0 * (w0 - p[..., 0]) + n1 * (w1 - p[..., 1]) + n2 * (w2 - p[..., 2])
    keep = d < trim
    return r * keep, J * keep[..., None], keep


def icp(poses: list[Pose], observed: np.ndarray, reconstruction: np.ndarray, ref_tree: cKDTree,
        ref_points: np.ndarray, ref_normals: np.ndarray, iterations: int, params: AlignParams, scale: bool,
        log_s0: np.ndarray) -> list[Pose]:
    """Gauss-Newton point-to-plane ICP of the request's points (canonical) onto the reference samples, for
    several starting poses at once (one batched nearest-neighbour query per iteration).

    Observed points pull with weight 1, reconstruction vertices with ``reconstruction_weight``; pairs further
    apart than ``trim`` are dropped; the scales have a Gaussian prior around log_s0 (S, 2) and towards equal
    scales (anisotropy_sigma); without ``scale`` they stay fixed, with ``params.fixed_height`` s_z does.
    """
    n_obs, n_rec = len(observed), max(len(reconstruction), 1)
    points = np.vstack([observed, reconstruction])
    weights = np.concatenate([np.full(n_obs, 1.0 / n_obs),
                              np.full(len(reconstruction), params.reconstruction_weight / n_rec)])
    theta = np.array([p.theta for p in poses], float)
    t = np.array([p.t for p in poses], float)
    log_s = np.array([p.log_s for p in poses], float)
    log_s0 = np.broadcast_to(log_s0, log_s.shape)
    a = np.array([-1.0, 1.0])
    for it in range(iterations):
        trim = params.trim * (2.0 if it < iterations // 3 else 1.0)
        r, J, keep = _residuals(theta, t, log_s, points, ref_tree, ref_points, ref_normals, trim)
        wk = weights[None, :] * keep
        H = np.einsum("sqk,sql->skl", J * wk[..., None], J)
        g = np.einsum("sqk,sq->sk", J, wk * r)
        # Levenberg damping relative to the data; the floor keeps a start with no pair in reach solvable
        damping = np.maximum(np.trace(H, axis1=1, axis2=2) * 1e-3, 1e-9)
        H = H + damping[:, None, None] * np.eye(5)
        stiff = 1e9 * damping[:, None, None]  # pins what must not move, well above the data's curvature
        if scale:
            lam = wk.sum(1) * 1e-4  # prior strength in units of squared residuals of 1 cm
            prior = np.eye(2) / params.log_scale_sigma**2 + np.outer(a, a) / params.anisotropy_sigma**2
            H[:, 3:, 3:] += lam[:, None, None] * prior
            if not params.anisotropic:  # equal steps from equal starts keep s_xy = s_z
                H[:, 3:, 3:] += stiff * np.outer(a, a)
            g[:, 3:] += lam[:, None] * ((log_s - log_s0) / params.log_scale_sigma**2
                                        + np.outer(log_s @ a, a) / params.anisotropy_sigma**2)
            if params.fixed_height:
                H[:, 4, 4] += stiff[:, 0, 0]
        else:
            H[:, 3:, 3:] += stiff * np.eye(2)
        step = -np.linalg.solve(H, g[..., None])[..., 0]
        theta, t, log_s = theta + step[:, 0], t + step[:, 1:3], log_s + step[:, 3:]
    return [Pose(float(theta[i]), t[i].copy(), log_s[i].copy()) for i in range(len(poses))]


@dataclass
class Alignment:
    """The chosen pose, its consistency score (metres; lower is better) and the scored alternatives."""

    pose: Pose
    score: float
    terms: dict
    candidates: list[tuple[float, Pose]]


def score_pose(pose: Pose, observed: np.ndarray, ref_points: np.ndarray, rec_tree: cKDTree | None,
               free_clearance, params: AlignParams) -> tuple[float, dict]:
    """How well the posed reference explains the request (metres; lower is better).

    observed: mean distance of the observed points to the reference, capped at score_trim (with a camera,
    plus tail_weight times the mean of its worst tail_fraction); reconstruction:
    mean distance of the reference to the reconstruction, capped at trim (its unseen part is a guess, so it
    weighs less);
    free: the fraction of the reference that lies in space the camera saw empty (a handle turned to the
    camera's side would have been seen). free_clearance(X (q, 3) request-canonical) -> (q,) or None.
    """
    return score_points(pose.to_request(ref_points), observed, rec_tree, free_clearance, params)


def score_points(posed: np.ndarray, observed: np.ndarray, rec_tree: cKDTree | None, free_clearance,
                 params: AlignParams) -> tuple[float, dict]:
    """score_pose for reference samples already placed in the request's canonical frame (posed (P, 3))."""
    # distances are capped, so the searches may stop at the cap (a miss is inf, then capped)
    distance = np.minimum(cKDTree(posed).query(observed, distance_upper_bound=params.score_trim)[0],
                          params.score_trim)
    d_obs = distance.mean()
    worst = max(1, int(params.tail_fraction * len(distance)))
    d_tail = np.partition(distance, len(distance) - worst)[-worst:].mean()
    d_rec = 0.0 if rec_tree is None else np.minimum(
        rec_tree.query(posed, distance_upper_bound=params.trim)[0], params.trim).mean()
    free = 0.0 if free_clearance is None else float((free_clearance(posed) > params.free_margin).mean())
    tail_weight = 0.0 if free_clearance is None else params.tail_weight
    score = d_obs + tail_weight * d_tail + params.reconstruction_weight * d_rec + params.free_weight * free
    return float(score), {"observed": float(d_obs), "tail": float(d_tail), "reconstruction": float(d_rec),
                          "free": free}


def initial_log_scales(ref_points: np.ndarray, observed: np.ndarray, anisotropic: bool = True,
                       fixed_height: bool = False) -> list[np.ndarray]:
    """Starting (log s_xy, log s_z): the observed horizontal extent against the reference's, with the height
    ratio (when the top was seen) or without it (a view that misses the top says nothing of the height), or
    the height ratio for both. fixed_height (the top was seen, so s_z is the height ratio): the starts keep
    that s_z.

    The reconstruction is not used: a GP surface swells behind the seen part and would inflate the scale.
    """
    def extent(p: np.ndarray) -> float:
        return float(np.ptp(p[:, :2], axis=0).max())

    lo, hi = np.log(1 / 3), np.log(3)
    log_xy = float(np.clip(np.log(extent(observed) / extent(ref_points)), lo, hi))
    log_z = float(np.clip(np.log(observed[:, 2].max() / ref_points[:, 2].max()), lo, hi))
    if fixed_height and not anisotropic:
        return [np.full(2, log_z)]
    if abs(log_z - log_xy) < 0.05:
        return [np.array([log_xy, log_z])] if anisotropic else [np.full(2, 0.5 * (log_xy + log_z))]
    if fixed_height:
        return [np.array([log_xy, log_z]), np.array([log_z, log_z])]
    if not anisotropic:
        return [np.array([log_xy, log_xy]), np.array([log_z, log_z])]
    # a view of one side only (a slab) under-reports the width: the height ratio for both is the third start
    return [np.array([log_xy, log_z]), np.array([log_xy, log_xy]), np.array([log_z, log_z])]


def align(ref_points: np.ndarray, ref_normals: np.ndarray, observed: np.ndarray, reconstruction: np.ndarray,
          scale: bool, params: AlignParams | None = None, free_clearance=None,
          ref_tree: cKDTree | None = None) -> Alignment:
    """Upright multi-start ICP: every yaw start is refined coarsely, the best few finely, the most consistent
    (score_pose) wins. All point sets in canonical frames: ref_points, ref_normals (P, 3) reference samples;
    observed (N, 3) and reconstruction (M, 3) of the request. scale: estimate (s_xy, s_z) (class transfer)."""
    params = params or AlignParams()
    ref_tree = ref_tree or cKDTree(ref_points)
    rec_tree = cKDTree(reconstruction) if len(reconstruction) else None
    starts = ([np.zeros(2)] if not scale
              else initial_log_scales(ref_points, observed, params.anisotropic, params.fixed_height))
    rng = np.random.default_rng(0)
    sub_obs = observed[rng.permutation(len(observed))[:params.n_coarse_points]]
    sub_rec = reconstruction[rng.permutation(len(reconstruction))[:params.n_coarse_points]]
    ref_sub = ref_points[rng.permutation(len(ref_points))[:500]]
    centre = np.zeros(2)
    if len(reconstruction):  # the reconstruction's middle is nearer the object's axis than the visible side's
        centre = 0.5 * (reconstruction[:, :2].min(0) + reconstruction[:, :2].max(0))
    n_yaws = params.n_yaws // len(starts)  # the same budget whatever the number of scale starts
    yaws = np.arange(n_yaws) * 2 * np.pi / n_yaws
    poses = [Pose(float(th), centre.copy(), s0.copy()) for s0 in starts for th in yaws]
    priors = np.array([p.log_s for p in poses])
    poses = icp(poses, sub_obs, sub_rec, ref_tree, ref_points, ref_normals, params.coarse_iterations, params,
                scale, priors)
    scores = [score_pose(p, sub_obs, ref_sub, rec_tree, free_clearance, params)[0] for p in poses]
    best = np.argsort(scores)[:params.n_keep]
    fine_obs = observed[rng.permutation(len(observed))[:params.n_fine_points]]
    poses = icp([poses[i] for i in best], fine_obs, sub_rec, ref_tree, ref_points, ref_normals,
                params.fine_iterations, params, scale, priors[best])
    finals = [(*score_pose(p, observed, ref_points, rec_tree, free_clearance, params), p) for p in poses]
    finals = [(score, pose, terms) for score, terms, pose in finals]
    finals.sort(key=lambda c: c[0])
    best = finals[0]
    return Alignment(best[1], best[0], best[2], [(s, p) for s, p, _ in finals])


def cpd_deform(source: np.ndarray, target: np.ndarray, alpha: float = 2.0, beta: float = 0.3, w: float = 0.1,
               iterations: int = 30) -> np.ndarray:
    """Coherent Point Drift (pycpd, non-rigid) of source (M, 3) onto target (N, 3), both already aligned.

    Coordinates are scaled to unit RMS radius first, so ``beta`` (the width of the motion-coherence kernel) is
    a fraction of the object's size. Returns the deformed source (M, 3).
    """
    from pycpd import DeformableRegistration

    centre = target.mean(axis=0)
    size = float(np.sqrt(((target - centre) ** 2).sum(1).mean()))
    reg = DeformableRegistration(X=(target - centre) / size, Y=(source - centre) / size, alpha=alpha,
                                 beta=beta, w=w, max_iterations=iterations, tolerance=1e-5)
    deformed, _ = reg.register()
    return deformed * size + centre
