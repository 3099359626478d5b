"""Point clouds in: validate, and check the scene they show (the readers of every format are in
``pipeline.cloud_formats``, the cleaning in ``pipeline.cloud_clean``).

All arrays are float64 metres unless stated. A cloud is ``points`` (N, 3), optionally with ``normals`` (N, 3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from pipeline.errors import PipelineError
from pipeline.voxels import voxel_centroids

MIN_POINTS = 50
MAX_POINTS = 200_000
MAX_CLOUD_SIZE = 10.0  # metres across: a depth camera's range; a cloud in millimetres is far larger
# metres from the cloud frame's origin: a robot's own frames (base, camera, map) are nearer; beyond, float
# rounding in the reconstruction starts to move the surface (about 1 mm at 10 km)
MAX_CLOUD_DISTANCE = 1e4
# metres: the object stands on the support plane (the reconstruction closes on it, the transfer stands the
# reference on it); its lowest seen point may float above it by this much or by its own seen height (the
# foot hidden behind something), not more
MAX_HOVER = 0.05
# metres: points this close above the support plane are the table's, not the object's; more, up to
# MAX_TABLE_BAND, when the cloud shows the table itself and its depth noise (table_band)
TABLE_BAND = 3e-3
MAX_TABLE_BAND = 0.015
TABLE_SHARE = 0.05  # of a cloud's points below its support plane: the table's noise, not a few stray points
# metres: two groups of points with this much empty space between them are two objects, when the smaller holds
# at least OBJECT_SHARE of the points (a stray speck or a glimpse of a neighbour is left to the outlier test)
OBJECT_GAP = 0.03
OBJECT_SHARE = 0.1
# ... or this many point spacings, when more: a sparse view (a few hundred points) of an open vessel joins
# its near wall to the far inside wall by a rim with holes 6-8 spacings wide (procedural mugs and cups, 100 to
# 500 random points of a rendered view)
OBJECT_GAP_SPACINGS = 12.0


class CloudError(PipelineError):
    """A cloud that cannot be used; the message says what to fix. ``code`` is a stable snake_case name."""

    default_code = "invalid_cloud"


@dataclass(frozen=True)
class Cloud:
    """points: (N, 3) float64 metres; normals: (N, 3) unit vectors or None."""

    points: np.ndarray
    normals: np.ndarray | None = None


def validate_cloud(cloud: Cloud) -> Cloud:
    """Check that a cloud can be reconstructed: finite, 50 to 200,000 points, spread in at least 2-D.

    Raises CloudError with ``code`` in {too_few_points, too_many_points, non_finite_points, degenerate_cloud,
    invalid_cloud_shape, invalid_normals}.
    """
    points = cloud.points
    if points.ndim != 2 or points.shape[1] != 3:
        raise CloudError(f"points must be N x 3, got {points.shape}", "invalid_cloud_shape")
    n = len(points)
    if n < MIN_POINTS:
        raise CloudError(f"the cloud has {n} points; send at least {MIN_POINTS}", "too_few_points",
                         {"n_points": n, "min": MIN_POINTS})
    if n > MAX_POINTS:
        raise CloudError(f"the cloud has {n} points; send at most {MAX_POINTS} (downsample it first)",
                         "too_many_points", {"n_points": n, "max": MAX_POINTS})
    bad = ~np.isfinite(points).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise CloudError(f"{int(bad.sum())} points are NaN or infinite (first at index {first}); drop them",
                         "non_finite_points", {"index": first, "count": int(bad.sum())})
    if cloud.normals is not None:
        if cloud.normals.shape != points.shape:
            raise CloudError(f"normals must be N x 3 like points, got {cloud.normals.shape}",
                             "invalid_cloud_shape")
        if not np.isfinite(cloud.normals).all():
            raise CloudError("normals contain NaN or infinite values", "non_finite_points")
        check_normal_lengths(cloud.normals)
    spread = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    if spread[0] < 1e-6 or spread[1] < 1e-3 * spread[0]:
        raise CloudError("all points lie on a line (or one spot): the cloud does not show a surface",
                         "degenerate_cloud")
    return cloud


# Given normals are directions: scaled alike they are normalised later, but their lengths may differ from the
# median by this much (float32 rounding, a sensor's own normalisation) in at most this share of the non-zero
# ones. Columns 4-6 whose lengths spread wider are colours or intensities, not normals.
LENGTH_TOLERANCE, MAX_LENGTH_SPREAD = 0.05, 0.05


def check_normal_lengths(normals: np.ndarray) -> None:
    """Raise CloudError ``invalid_normals`` unless the non-zero normals (N, 3) share one length (zero ones
    are estimated later): an N x 6 array or six-column text is read as xyz + normals, and xyz + RGB is not
    that."""
    length = np.linalg.norm(normals, axis=1)
    given = length[length > 1e-9]
    if not len(given):
        return
    spread = float((np.abs(given / np.median(given) - 1.0) > LENGTH_TOLERANCE).mean())
    if spread > MAX_LENGTH_SPREAD:
        raise CloudError(
            f"the cloud's normals are not directions of one length ({100 * spread:.0f} % of them differ from "
            f"the median length {np.median(given):.3g} by over {100 * LENGTH_TOLERANCE:g} %): an N x 6 cloud "
            "is xyz and normals; if the last three columns are colours or intensities, send the points alone "
            "(N x 3)", "invalid_normals", {"spread_fraction": round(spread, 3)})


def check_view(points: np.ndarray, support_plane: np.ndarray | None = None,
               viewpoint: np.ndarray | None = None) -> None:
    """Check a request's geometry before any work: points (N, 3) finite metres (``validate_cloud``),
    support_plane (4,) [nx, ny, nz, d] with n up, viewpoint (3,) the camera position, both in the cloud's
    frame.

    The cloud must span less than 10 m (else ``implausible_size``: millimetres sent as metres) and lie
    within 10 km of its frame's origin (else ``implausible_position``). Enough points must lie above the
    plane (else ``too_few_points``: a flipped normal, a wrong offset, or a cloud of the table alone), they
    must show one object (else ``several_objects``: check_one_object) that stands on the plane (else
    ``implausible_support_plane``: check_resting), and the camera must be above the plane and outside the
    cloud, at least 1 cm from every point (else ``invalid_viewpoint``). Raises CloudError saying which
    value to fix.
    """
    plane = unit_plane(support_plane)
    check_scene(points, plane)
    if viewpoint is None:
        return
    camera = np.asarray(viewpoint, float)
    if plane is not None and camera @ plane[:3] + plane[3] < 0:
        raise CloudError(f"the viewpoint {camera.tolist()} is below the support plane: give the camera's "
                         "position in the cloud's frame (it sees the object from above the table)",
                         "invalid_viewpoint", {"viewpoint": camera.tolist()})
    rays = points - camera
    distance = np.linalg.norm(rays, axis=1)
    if distance.min() < 0.01:
        raise CloudError(f"the viewpoint {camera.tolist()} is {1000 * distance.min():.1f} mm from a point of "
                         "the cloud: give the camera's position in the cloud's frame (metres), which sees "
                         "the surface from a distance", "invalid_viewpoint", {"viewpoint": camera.tolist()})
    rays /= distance[:, None]
    axis = rays.mean(axis=0)
    behind = float((rays @ axis <= 0).mean()) if np.linalg.norm(axis) > 1e-9 else 1.0
    if behind > 0.05:  # a camera sees everything within less than a half-space in front of it
        raise CloudError(f"the viewpoint {camera.tolist()} is surrounded by the cloud ({100 * behind:.0f} % "
                         "of the points lie behind it): give the camera's position in the cloud's frame",
                         "invalid_viewpoint", {"viewpoint": camera.tolist()})


def unit_vector(vector) -> np.ndarray:
    """A non-zero finite vector (3,) scaled to unit length; the largest component is divided out first, since
    the norm of huge components (1e200) is past float range."""
    vector = np.asarray(vector, float)
    vector = vector / np.abs(vector).max()
    return vector / np.linalg.norm(vector)


def unit_plane(support_plane) -> np.ndarray | None:
    """support_plane [nx, ny, nz, d] scaled to a unit normal (4,), or None (the normal's largest component
    divided out first, as in unit_vector)."""
    if support_plane is None:
        return None
    plane = np.asarray(support_plane, float)
    plane = plane / np.abs(plane[:3]).max()
    return plane / np.linalg.norm(plane[:3])


def separate_groups(points: np.ndarray, gap: float = OBJECT_GAP) -> list[np.ndarray]:
    """The groups of points (N, 3) that no chain of points less than about ``gap`` metres apart joins, as
    index arrays, largest first. Judged on voxels of gap / 2 (their centroids joined within gap), so a cloud
    of any density costs one pass."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    inverse, centroids = voxel_centroids(points, 0.5 * gap)
    pairs = cKDTree(centroids).query_pairs(gap, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(centroids),) * 2)
    _, label = connected_components(graph, directed=False)
    point_label = label[inverse]
    groups = np.split(np.argsort(point_label, kind="stable"), np.cumsum(np.bincount(point_label))[:-1])
    return sorted(groups, key=len, reverse=True)


def point_spacing(points: np.ndarray, sample: int = 20_000) -> float:
    """The typical spacing (metres) of points (N, 3), a cloud or a mesh's vertices: the median distance from
    a point (of at most ``sample`` drawn evenly) to its nearest other point, coincident copies skipped; 0
    under 2 distinct points. On a mesh whose triangles are long and thin this is the short side: a lower
    bound on the resolution."""
    points = np.asarray(points, float).reshape(-1, 3)
    if len(points) < 2:
        return 0.0
    drawn = points[:: max(1, len(points) // sample)]
    distance, _ = cKDTree(points).query(drawn, k=min(8, len(points)))
    distance = np.where(distance > 0.0, distance, np.inf).min(axis=1)  # the nearest point not a copy
    distance = distance[np.isfinite(distance)]
    if len(distance) < len(drawn) // 2:  # a triangle soup: every vertex has many copies
        unique = np.unique(points, axis=0)
        if len(unique) < 2:
            return 0.0
        distance = cKDTree(unique).query(unique[:: max(1, len(unique) // sample)], k=2)[0][:, 1]
    return float(np.median(distance))


def separate_objects(points: np.ndarray, gap: float, share: float = OBJECT_SHARE) -> list[np.ndarray]:
    """The groups of points (N, 3) that separate_groups finds ``gap`` metres apart and that hold at least
    ``share`` of them (index arrays, largest first): separate objects when there are two or more. Smaller
    groups (specks, or a glimpse of a neighbour, which the outlier test takes) are left out."""
    groups = [g for g in separate_groups(points, gap) if len(g) >= share * len(points)]
    # separate_groups links voxels, so groups a little nearer than gap can come apart: those are one
    merged = True
    while merged and len(groups) > 1:
        tree = cKDTree(points[groups[0]])
        near = [k for k in range(1, len(groups)) if tree.query(points[groups[k]])[0].min() < gap]
        merged = bool(near)
        groups = [np.concatenate([groups[0], *(groups[k] for k in near)]),
                  *(g for k, g in enumerate(groups) if k and k not in near)]
    return groups


def gap_between(points: np.ndarray, first: np.ndarray, second: np.ndarray) -> float:
    """The distance (metres) between two groups of points (N, 3), given as index arrays."""
    return float(cKDTree(points[first]).query(points[second])[0].min())


def check_one_object(points: np.ndarray) -> None:
    """Raise CloudError ``several_objects`` when the points (N, 3, the table's already dropped) fall into two
    or more groups OBJECT_GAP apart of which the second holds at least OBJECT_SHARE of them: the transfer
    would take the neighbour for part of the object. The gap widens to OBJECT_GAP_SPACINGS point spacings
    in a sparse cloud, where holes that wide are sampling, not space."""
    groups = separate_objects(points, max(OBJECT_GAP, OBJECT_GAP_SPACINGS * point_spacing(points, 2000)))
    if len(groups) < 2:
        return
    apart = gap_between(points, groups[0], groups[1])
    sizes = [len(g) for g in groups]
    raise CloudError(f"the cloud holds {len(sizes)} separate objects ({', '.join(map(str, sizes))} points; "
                     f"the two largest {100 * apart:.1f} cm apart): send the points of one object (segment "
                     "it from its neighbours, or crop the cloud closer around it)", "several_objects",
                     {"points_per_object": sizes, "gap_m": apart})


def table_band(heights: np.ndarray, depth: float = 0.02, tail: float = 4.0) -> float:
    """Metres above the support plane up to which points belong to the table, from the points' heights (N,)
    above it. A cloud that shows the table around the object (cropped, not segmented) has the table's points
    on both sides of its plane, as its depth noise puts them: those below (down to ``depth``; further down
    the plane is wrong, not noisy) give the noise's RMS, and the band is ``tail`` times it (4: 3e-5 of the
    table's points stay above), between TABLE_BAND and MAX_TABLE_BAND. The object's own points below the
    plane (its foot's depth noise, a sensor's spikes, a plane given a little high) are a few per cent of the
    cloud at most: below TABLE_SHARE, or MIN_POINTS, the band is TABLE_BAND."""
    below = heights[(heights < 0.0) & (heights > -depth)]
    if len(below) < max(MIN_POINTS, TABLE_SHARE * len(heights)):
        return TABLE_BAND
    return float(np.clip(tail * np.sqrt(np.mean(below**2)), TABLE_BAND, MAX_TABLE_BAND))


def check_scene(points: np.ndarray, plane: np.ndarray | None) -> np.ndarray | None:
    """Check where the points (N, 3, finite metres) are: less than 10 m across (``implausible_size``), near
    their frame's origin (``implausible_position``), one object (check_one_object) standing on the unit
    support plane (check_resting). Returns the mask (N,) of the points above the table's band, None without
    a plane."""
    size = float(np.hypot.reduce(np.ptp(points, axis=0)))  # hypot: no overflow for a cloud x 1e160
    if size > MAX_CLOUD_SIZE:
        raise CloudError(f"the cloud spans {size:.4g} m (bounding-box diagonal), more than "
                         f"{MAX_CLOUD_SIZE:g} m: send metres (a cloud in millimetres? divide it by 1000)",
                         "implausible_size",
                         {"size_m": size, "max_m": MAX_CLOUD_SIZE})
    distance = float(np.hypot.reduce(points.mean(axis=0)))
    if distance > MAX_CLOUD_DISTANCE:
        raise CloudError(f"the cloud lies {distance / 1000:.4g} km from its frame's origin, more than "
                         f"{MAX_CLOUD_DISTANCE / 1000:g} km: send it in a frame near the robot (its base or "
                         "its camera)", "implausible_position",
                         {"distance_m": distance, "max_m": MAX_CLOUD_DISTANCE})
    if plane is None:
        check_one_object(points)
        return None
    above = above_support(points, plane)
    check_one_object(points[above])
    check_resting(points[above], plane)
    return above


def check_resting(points: np.ndarray, plane: np.ndarray) -> None:
    """Raise CloudError ``implausible_support_plane`` when the points (N, 3, the table's already dropped)
    float above the unit support plane [nx, ny, nz, d] by more than MAX_HOVER and more than their own
    height: the plane is not the one the object stands on (most often a wrong offset d)."""
    heights = points @ plane[:3] + plane[3]
    lowest, tall = float(heights.min()), float(np.ptp(heights))
    if lowest > max(MAX_HOVER, tall):
        raise CloudError(f"the cloud's lowest point is {100 * lowest:.1f} cm above the support plane "
                         f"{np.round(plane, 4).tolist()}, more than the object's own height "
                         f"({100 * tall:.1f} cm): the object must stand on the plane; check its offset d "
                         "(a table at height h, normal n up, has d = -h)", "implausible_support_plane",
                         {"lowest_m": lowest, "height_m": tall})


def above_support(points: np.ndarray, plane: np.ndarray) -> np.ndarray:
    """(N,) bool: the points (N, 3) above the unit support plane [nx, ny, nz, d] by more than the table's band
    (table_band: 3 mm, more for a cloud that shows a noisy table); the rest belong to the table. Raises
    CloudError ``too_few_points`` when fewer than MIN_POINTS are."""
    heights = points @ plane[:3] + plane[3]
    band = table_band(heights)
    above = heights > band
    n_above = int(above.sum())
    if n_above < MIN_POINTS:
        raise CloudError(
            f"only {n_above} of {len(points)} points lie more than {1000 * band:.0f} mm above the support "
            f"plane {np.round(plane, 4).tolist()}: its normal must point up (towards the object and the "
            "camera) with n.x + d = 0 on the table; check its sign and offset, or whether the cloud "
            "shows only the table", "too_few_points",
            {"n_points": int(len(points)), "n_above": n_above, "min": MIN_POINTS})
    return above
