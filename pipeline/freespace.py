"""What a single depth view says about empty space, and the symmetric completion it makes possible.

The camera saw the observed points first along each ray: every point between the camera and the observed
surface is free, and so is every point whose ray misses the object altogether (it reached the table or the
background). Only the camera position is known (no intrinsics), so the view is rebuilt as a pinhole image on
a plane facing the cloud, with pixels as large as the cloud's point spacing.

Arrays: points (N, 3) metres in the cloud frame; viewpoint (3,) the camera position in that frame.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree

if TYPE_CHECKING:
    from pipeline.baselines import Frame


@dataclass(frozen=True)
class FreeSpace:
    """A depth image of the observed points seen from ``viewpoint``; ``depth`` is inf where no ray hit."""

    viewpoint: np.ndarray  # (3,)
    axes: np.ndarray  # (3, 3) rows: optical axis e0, image axes e1, e2
    origin: np.ndarray  # (2,) image-plane coordinates of pixel (0, 0)
    pixel: float  # pixel size on the plane at unit depth
    depth: np.ndarray  # (H, W) nearest observed depth along e0 per pixel

    @classmethod
    def from_view(cls, points: np.ndarray, viewpoint: np.ndarray,
                  pixels_per_spacing: float = 1.0) -> FreeSpace:
        """Build the depth image. Each point is splatted on its pixel and the 8 around it, so the silhouette
        is grown by one pixel: free space is only claimed where the view leaves no doubt."""
        c = np.asarray(viewpoint, np.float64)
        e0 = points.mean(axis=0) - c
        e0 /= np.linalg.norm(e0)
        helper = np.eye(3)[np.argmin(np.abs(e0))]
        e1 = np.cross(e0, helper)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(e0, e1)
        axes = np.stack([e0, e1, e2])
        t, uv = _project(points, c, axes)
        spacing, _ = cKDTree(points).query(points, k=2)
        pixel = float(np.median(spacing[:, 1] / t)) * pixels_per_spacing
        origin = uv.min(axis=0) - 2 * pixel
        shape = tuple(np.ceil((uv.max(axis=0) + 2 * pixel - origin) / pixel).astype(int) + 1)
        depth = np.full(shape, np.inf)
        ij = np.floor((uv - origin) / pixel).astype(int)
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                np.minimum.at(depth, (ij[:, 0] + di, ij[:, 1] + dj), t)
        return cls(c, axes, origin, pixel, depth)

    def clearance(self, X: np.ndarray) -> np.ndarray:
        """How far (metres along the optical axis) each point X (q, 3) lies in front of the observed surface
        on its ray: > 0 is seen-free space, <= 0 is on or behind the surface (unknown). Rays that miss the
        object give +inf; points behind the camera give -inf."""
        t, uv = _project(X, self.viewpoint, self.axes)
        ij = np.floor((uv - self.origin) / self.pixel).astype(int)
        inside = (ij >= 0).all(axis=1) & (ij < np.array(self.depth.shape)).all(axis=1)
        observed = np.full(len(X), np.inf)
        observed[inside] = self.depth[ij[inside, 0], ij[inside, 1]]
        out = observed - t
        out[t <= 0] = -np.inf
        return out

    @property
    def cameras(self) -> np.ndarray:
        """The camera positions (1, 3)."""
        return self.viewpoint[None]

    def to_frame(self, frame: Frame) -> FreeSpace:
        """The same view in a frame rigidly moved from this one (baselines.Frame: x' = R x + t): depths and
        image coordinates do not change, the camera and its axes move."""
        camera = frame.to_canonical(self.viewpoint[None])[0]
        return replace(self, viewpoint=camera, axes=self.axes @ frame.R.T)


@dataclass(frozen=True)
class SeenSpace:
    """What several depth views of one scene saw empty: the union of their free space (FreeSpace each, in
    one frame). A point is free when one of the views saw through it."""

    views: tuple[FreeSpace, ...]

    @property
    def cameras(self) -> np.ndarray:
        """The camera positions (V, 3), in the order of the views."""
        return np.stack([v.viewpoint for v in self.views])

    def clearance(self, X: np.ndarray) -> np.ndarray:
        """The largest FreeSpace.clearance over the views (q,): > 0 where some view saw X (q, 3) empty."""
        return np.max([v.clearance(X) for v in self.views], axis=0)

    def to_frame(self, frame: Frame) -> SeenSpace:
        return SeenSpace(tuple(v.to_frame(frame) for v in self.views))


def _project(X: np.ndarray, c: np.ndarray, axes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Depth t (q,) along the optical axis and image-plane coordinates (q, 2) at unit depth."""
    d = (X - c) @ axes.T
    t = d[:, 0]
    safe = np.where(np.abs(t) > 1e-9, t, 1e-9)
    return t, d[:, 1:] / safe[:, None]


@dataclass(frozen=True)
class Symmetry:
    """A 180-degree turn about the vertical axis through ``centre`` (3,); ``up`` (3,) is its direction."""

    centre: np.ndarray
    up: np.ndarray
    violations: float  # fraction of turned points that landed in seen-free space

    def apply(self, X: np.ndarray) -> np.ndarray:
        """Turn points X (q, 3): x' = x + 2 P_h (c - x), P_h the projection onto the horizontal plane."""
        d = self.centre - X
        d -= np.outer(d @ self.up, self.up)
        return X + 2.0 * d

    def apply_vectors(self, V: np.ndarray) -> np.ndarray:
        """Turn directions V (q, 3): the horizontal part flips, the vertical part stays."""
        vertical = np.outer(V @ self.up, self.up)
        return 2.0 * vertical - V


def table_axes(up: np.ndarray) -> np.ndarray:
    """Rows h1, h2, up (3, 3): an orthonormal right-handed frame whose third axis is the unit ``up``."""
    up = up / np.linalg.norm(up)
    h1 = np.cross(up, np.eye(3)[np.argmin(np.abs(up))])
    h1 /= np.linalg.norm(h1)
    return np.stack([h1, np.cross(up, h1), up])


# When the centres consistent with free space spread over more than this fraction of the cloud's extent, the
# view does not fix the axis (a camera near the table's height sees no top to bound the depth): the normals
# decide among them.
UNDETERMINED_SPREAD = 0.15
# A body of revolution (cup, mug, round fruit, can) shows itself by normals that meet on one vertical line, to
# within this fraction of the cloud's extent (trimmed mean; measured on the dataset's views: at most 0.0095 on
# such objects, from 0.013 up on a lemon on its side, oblong bottles and boxes). That line is then the axis,
# whatever a handle's turned twin does in seen-free space: the twin's violations pull the free-space optimum
# off the body's axis (5 mm on the pitcher's view 0, more on a mug seen across its rim); it can look sharp.
REVOLUTION_FIT = 0.011
NORMAL_TOLERANCE = 0.0005  # metres: centres this close to the best normal-line distance tie


def find_symmetry(points: np.ndarray, up: np.ndarray, free: FreeSpace | SeenSpace, margin: float,
                  normals: np.ndarray | None = None, steps: int = 25, n_search: int = 250) -> Symmetry:
    """The vertical axis whose 180-degree turn of the observed points (N, 3) puts the fewest of them in
    seen-free space (more than ``margin`` metres in front of the surface, or off the silhouette).

    A coarse grid over the horizontal plane, then a finer one around the best cell; among the candidates
    within a small tolerance of the fewest violations the centre of mass is taken, so a flat optimum gives
    its middle.
    With the outward normals (N, 3), a body of revolution needs no search: the lines its horizontal normals
    draw all pass through its axis, so where they meet on one (REVOLUTION_FIT) that is the axis. Otherwise,
    where the free-space optimum is wide (UNDETERMINED_SPREAD), the candidates are first narrowed to those
    nearest the lines (normal_line_distance).
    The search scores an evenly strided subset of ``n_search`` points; the reported fraction uses all.
    """
    up = up / np.linalg.norm(up)
    plane = table_axes(up)[:2]
    coords = points @ plane.T
    lo, hi = coords.min(axis=0), coords.max(axis=0)
    span = float((hi - lo).max())
    centre_2d = 0.5 * (lo + hi)
    half = 0.75 * span
    best = centre_2d
    subset = slice(None, None, max(1, len(points) // n_search))
    lines = None if normals is None else _normal_lines(coords[subset], normals[subset] @ plane.T)
    if lines is not None:
        meeting, distance = normal_lines_meeting(*lines)
        if distance < REVOLUTION_FIT * span:
            return _symmetry_at(meeting, points, coords, plane, up, free, margin)
    use_normals = False
    for coarse in (True, False):
        offsets = np.linspace(-half, half, steps)
        grid = best + np.stack(np.meshgrid(offsets, offsets, indexing="ij"), axis=-1).reshape(-1, 2)
        counts = _violations(points[subset], coords[subset], grid, plane, free, margin)
        tolerance = counts.min() + max(1, 0.01 * len(coords[subset]))
        chosen = grid[counts <= tolerance]
        if coarse:
            spread = float(np.ptp(chosen, axis=0).max()) if len(chosen) > 1 else 0.0
            use_normals = lines is not None and spread > UNDETERMINED_SPREAD * span
        if use_normals:
            distance = normal_line_distance(chosen, *lines)
            chosen = chosen[distance <= distance.min() + NORMAL_TOLERANCE]
        best = chosen.mean(axis=0)
        half = 2.0 * (offsets[1] - offsets[0])
    return _symmetry_at(best, points, coords, plane, up, free, margin)


def _symmetry_at(centre_2d: np.ndarray, points: np.ndarray, coords: np.ndarray, plane: np.ndarray,
                 up: np.ndarray, free: FreeSpace | SeenSpace, margin: float) -> Symmetry:
    """The Symmetry about the vertical axis through plane coordinates centre_2d (2,), with the fraction of
    all the points (N, 3; coords (N, 2) in the plane) that its turn puts in seen-free space."""
    centre = centre_2d @ plane + (points.mean(axis=0) @ up) * up
    count = _violations(points, coords, centre_2d[None], plane, free, margin)[0]
    return Symmetry(centre, up, float(count) / len(points))


def _normal_lines(coords: np.ndarray, horizontal_normals: np.ndarray,
                  min_lines: int = 10) -> tuple[np.ndarray, np.ndarray] | None:
    """The lines (through coords (k, 2), along unit directions (k, 2)) of the normals that are mostly
    horizontal (the horizontal part at least half their length); None when fewer than ``min_lines``."""
    length = np.linalg.norm(horizontal_normals, axis=1)
    keep = length > 0.5
    if keep.sum() < min_lines:
        return None
    return coords[keep], horizontal_normals[keep] / length[keep, None]


def normal_lines_meeting(through: np.ndarray, directions: np.ndarray, keep: float = 0.5,
                         rounds: int = 4) -> tuple[np.ndarray, float]:
    """The point (2,) nearest the normal lines (through (k, 2), unit directions (k, 2)) in least squares,
    refitted to the nearest ``keep`` fraction of them; and its trimmed mean distance to them (metres)."""
    use = np.ones(len(through), bool)
    for _ in range(rounds):
        projector = np.eye(2)[None] - directions[use, :, None] * directions[use, None, :]  # (k, 2, 2)
        point = np.linalg.solve(projector.sum(0), np.einsum("kij,kj->i", projector, through[use]))
        distance = _line_distance(point[None], through, directions)[0]
        use = distance <= np.quantile(distance, keep)
    return point, float(distance[use].mean())


def normal_line_distance(centres: np.ndarray, through: np.ndarray, directions: np.ndarray,
                         keep: float = 0.5) -> np.ndarray:
    """For each candidate centre (g, 2), the mean distance (metres) to the nearest ``keep`` fraction of the
    normal lines (through (k, 2), unit directions (k, 2)): trimmed, so that a handle's or a flat side's
    normals, which miss the axis, do not pull it."""
    distance = _line_distance(centres, through, directions)
    k = max(1, int(keep * distance.shape[1]))
    return np.partition(distance, k - 1, axis=1)[:, :k].mean(axis=1)


def _line_distance(centres: np.ndarray, through: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Distances (g, k), metres, from each point centres (g, 2) to each line (through (k, 2), unit
    directions (k, 2)): the 2-D cross product of the offset with the direction."""
    rel = centres[:, None, :] - through[None, :, :]
    return np.abs(rel[..., 0] * directions[None, :, 1] - rel[..., 1] * directions[None, :, 0])


def _violations(points: np.ndarray, coords: np.ndarray, grid: np.ndarray, plane: np.ndarray,
                free: FreeSpace | SeenSpace, margin: float) -> np.ndarray:
    """For each candidate centre (g, 2) in plane coordinates, how many turned points land in seen-free
    space."""
    shift = 2.0 * (grid[:, None, :] - coords[None, :, :])  # (g, N, 2) horizontal displacement per point
    turned = points[None, :, :] + shift @ plane  # (g, N, 3)
    clear = free.clearance(turned.reshape(-1, 3)).reshape(len(grid), len(points))
    return (clear > margin).sum(axis=1)
