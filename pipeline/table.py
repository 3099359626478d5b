"""The table under the object, for a cloud sent without ``support_plane`` that still holds the table's points:
a robot that cropped its scene around the object without segmenting it.

Without the plane every table point would be taken for the object: the reconstruction becomes a slab, the
transfer aligns the reference to it and the grasps land outside the task's part. A plane is taken for the
table only when it looks like one (is_table): it holds a good share of the points, on a flat surface, the rest
stand on one side of it (the camera's side, when the camera is known), and it spreads around them. An
object's own flat face or rim covers no more than the object does, and a band across a curved side is not
flat, so a cloud of the object alone keeps planning without a plane.

Arrays: points (N, 3) metres in the cloud's frame; a plane is [nx, ny, nz, d] with n . x + d = 0 and n
pointing to the object, unit n.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from pipeline.cloud import CloudError
from pipeline.cloud_clean import estimate_normals
from pipeline.freespace import table_axes

HYPOTHESES = 300
CANDIDATES = 4  # planes tried, largest first
SAMPLE = 4000
TOLERANCE = 0.005  # metres: a point this close to a plane hypothesis is one of its inliers
MAX_BAND = 0.015  # metres: the widest band a noisy table's points are counted in
MIN_SHARE = 0.1  # of the points on the plane
MIN_ABOVE = 50  # points standing on it
MAX_BELOW = 0.05  # of the points off the plane: the rest may not straddle it
SECTORS = 8
MIN_SURROUNDED = 6  # sectors (of SECTORS) where the plane reaches beyond the rest: one may be in its shadow
REACH = 0.005  # metres beyond the rest's outermost point that the plane's points must reach in a sector
MIN_BEYOND = 3  # points of the plane that do so: a stray point is not a table
FLAT_SAMPLE = 2000
FLAT_ANGLE = 20.0  # degrees
MIN_FLAT = 0.7
MIN_AREA_RATIO = 2.0  # the plane's points spread over at least this times the rest's area (both projected)
MAX_CAMERA_DROP = 0.1  # metres a camera may lie below the cloud's lowest point along the +z taken for up


def find_table(points: np.ndarray, viewpoint: np.ndarray | None = None,
               seed: int = 0) -> np.ndarray | None:
    """The support plane (4,) of a cloud (N, 3) that holds its table, or None when it does not.

    viewpoint (3,): the camera position, when known; a table then faces it. Planes are found one after the
    other (RANSAC, refined by least squares on their inliers), each next one among the points the earlier
    ones leave, since an object's flat side can hold more points than a tightly cropped table; the first
    that passes as a table (is_table) is the answer.
    """
    points = np.asarray(points, float)
    rng = np.random.default_rng(seed)
    left = points
    for _ in range(CANDIDATES):
        if len(left) < 2 * MIN_ABOVE:
            return None
        plane = _ransac(left, rng)
        if plane is None:
            return None
        plane = _refined(points, plane)
        if plane is None:
            return None
        table = is_table(points, plane, viewpoint)
        if table is not None:
            return table
        left = left[np.abs(left @ plane[:3] + plane[3]) >= TOLERANCE]
    return None


def _refined(points: np.ndarray, plane: np.ndarray) -> np.ndarray | None:
    """The plane (4,) refitted by least squares to the points within TOLERANCE of it, twice."""
    for _ in range(2):
        inliers = points[np.abs(points @ plane[:3] + plane[3]) < TOLERANCE]
        if len(inliers) < 3:
            return None
        centre = inliers.mean(axis=0)
        normal = np.linalg.svd(inliers - centre, full_matrices=False)[2][2]
        plane = np.r_[normal, -normal @ centre]
    return plane


def is_table(points: np.ndarray, plane: np.ndarray, viewpoint: np.ndarray | None = None) -> np.ndarray | None:
    """The plane (4,) turned to face the rest of the points (N, 3) when it passes as their table, else None.

    Its band is 4 times the robust spread of the points near it (at least TOLERANCE, at most MAX_BAND), since
    depth noise grows with range. It must hold MIN_SHARE of the points, the rest standing on one side of it
    (the camera's, when viewpoint (3,) is given), lie on a flat surface (_flat), spread wider than the rest
    (_spans_wider) and reach beyond it in MIN_SURROUNDED directions.
    """
    height = points @ plane[:3] + plane[3]
    near = np.abs(height) < TOLERANCE
    spread = 1.4826 * np.median(np.abs(height[near] - np.median(height[near])))
    band = float(np.clip(4.0 * spread, TOLERANCE, MAX_BAND))
    on_plane = np.abs(height) < band
    above, below = height >= band, height <= -band
    if below.sum() > above.sum():
        plane, above, below = -plane, below, above
    if on_plane.mean() < MIN_SHARE or above.sum() < MIN_ABOVE or below.sum() > MAX_BELOW * (~on_plane).sum():
        return None
    if viewpoint is not None and np.asarray(viewpoint, float) @ plane[:3] + plane[3] <= 0.0:
        return None  # the camera looks at this plane from the object's far side: a face of the object
    table = points[on_plane]
    if not _flat(table, plane[:3]) or not _spans_wider(table, points[above], plane[:3]) \
            or _surrounded_sectors(table, points[above], plane[:3]) < MIN_SURROUNDED:
        return None
    return plane


def _ransac(points: np.ndarray, rng: np.random.Generator) -> np.ndarray | None:
    """The plane hypothesis (4,) through three points of a sample that most sample points lie near."""
    sample = points[rng.permutation(len(points))[:SAMPLE]]
    corners = sample[rng.integers(0, len(sample), (HYPOTHESES, 3))]
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    length = np.linalg.norm(normals, axis=1)
    keep = length > 1e-12
    if not keep.any():
        return None
    normals = normals[keep] / length[keep, None]
    offsets = -np.einsum("hi,hi->h", normals, corners[keep, 0])
    support = (np.abs(sample @ normals.T + offsets) < TOLERANCE).sum(axis=0)
    best = int(np.argmax(support))
    return np.r_[normals[best], offsets[best]]


def _flat(table: np.ndarray, normal: np.ndarray) -> bool:
    """Whether the surface the plane's points (T, 3) lie on is flat: at least MIN_FLAT of them have a local
    normal (PCA of neighbours, on up to FLAT_SAMPLE of them) within FLAT_ANGLE of the plane's (3,). A band of
    the plane's width across a curved surface (a fruit's side) holds as many points, but tilted ones."""
    sample = table[np.random.default_rng(0).permutation(len(table))[:FLAT_SAMPLE]]
    local = estimate_normals(sample)
    return float((np.abs(local @ normal) > np.cos(np.radians(FLAT_ANGLE))).mean()) >= MIN_FLAT


def _spans_wider(table: np.ndarray, rest: np.ndarray, normal: np.ndarray) -> bool:
    """Whether the plane's points (T, 3), projected on it, cover MIN_AREA_RATIO times the area of the rest's
    (R, 3) projection (convex hulls): a table spreads around what stands on it, while an object's flat side
    or rim, or a band across its curved surface, covers about as much as the object or less."""
    basis = table_axes(normal)[:2].T
    try:
        return ConvexHull(table @ basis).volume >= MIN_AREA_RATIO * ConvexHull(rest @ basis).volume
    except QhullError:  # points on a line: no area
        return False


def _surrounded_sectors(table: np.ndarray, rest: np.ndarray, normal: np.ndarray) -> int:
    """In how many of SECTORS directions about the rest's centre (both sets projected on the plane) at least
    MIN_BEYOND of the plane's points (T, 3) reach REACH beyond the rest's (R, 3) outermost point."""
    basis = table_axes(normal)[:2].T
    centre = rest.mean(axis=0) @ basis

    def polar(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        flat = p @ basis - centre
        sector = ((np.arctan2(flat[:, 1], flat[:, 0]) + np.pi) / (2 * np.pi) * SECTORS).astype(int)
        return np.minimum(sector, SECTORS - 1), np.linalg.norm(flat, axis=1)

    rest_sector, rest_radius = polar(rest)
    table_sector, table_radius = polar(table)
    outermost = np.zeros(SECTORS)
    np.maximum.at(outermost, rest_sector, rest_radius)
    beyond = table_radius > outermost[table_sector] + REACH
    return int((np.bincount(table_sector[beyond], minlength=SECTORS) >= MIN_BEYOND).sum())


def check_up(points: np.ndarray, cameras: list[np.ndarray]) -> None:
    """For a cloud planned without a support plane, whose up is then its frame's +z (REP 103: a robot's base
    frame has z up): raises CloudError ``implausible_up`` when a camera (3,) lies more than MAX_CAMERA_DROP
    below the lowest of the points (N, 3) along +z. The object stands on something at or below its lowest
    point, and no camera sees it from under that: such a frame's z is not up, as in a camera's optical frame,
    which looks along +z. Planned as it is, the reference would be stood on its side and the grasps would
    miss the task's part."""
    if not cameras:
        return
    lowest = float(np.asarray(points, float)[:, 2].min())
    camera = min(cameras, key=lambda c: float(c[2]))
    drop = lowest - float(camera[2])
    if drop > MAX_CAMERA_DROP:
        raise CloudError(
            "no support_plane was sent and no table was found in the cloud, so the cloud frame's +z is "
            f"taken as up; but the camera at {np.round(camera, 3).tolist()} lies {drop:.2f} m below the "
            "cloud's lowest point along +z, under anything the object could stand on: this frame's z is not "
            "up (a camera's optical frame looks along +z). Send support_plane, the table as [nx, ny, nz, d] "
            "in the cloud's frame, or the cloud in a frame whose z points up", "implausible_up",
            {"viewpoint": np.asarray(camera, float).tolist(), "camera_below_m": drop})


def resting_plane(points: np.ndarray, up: np.ndarray) -> np.ndarray:
    """The plane [nx, ny, nz, d] (n = up, unit (3,)) through the lowest of the points (N, 3) along up: what
    an object standing on something rests on, when neither a support plane nor a table in the cloud says
    where that is. A segmented view has lost its table's points, and a hand that ignores the table reaches
    under the object into it. Seen from above, the lowest point of a round object lies above its contact,
    so the plane errs upwards, where it costs grasps rather than a collision."""
    up = np.asarray(up, float)
    return np.append(up, -float((np.asarray(points, float) @ up).min()))
