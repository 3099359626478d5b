"""Point clouds in: validate, clean (the readers of every format are in ``pipeline.cloud_formats``).

All arrays are float64 metres unless stated. A cloud is ``points`` (N, 3), optionally with ``normals`` (N, 3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from pipeline.baselines import Frame
from pipeline.errors import PipelineError
from pipeline.voxels import voxel_centroids, voxel_downsample, voxel_for_count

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


# ----------------------------------------------------------------------------------------------------------
# validation and cleaning
# ----------------------------------------------------------------------------------------------------------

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


def check_one_object(points: np.ndarray) -> None:
    """Raise CloudError ``several_objects`` when the points (N, 3, the table's already dropped) fall into two
    or more groups OBJECT_GAP apart of which the second holds at least OBJECT_SHARE of them: the transfer
    would take the neighbour for part of the object. The gap widens to OBJECT_GAP_SPACINGS point spacings
    in a sparse cloud, where holes that wide are sampling, not space."""
    groups = separate_groups(points, max(OBJECT_GAP, OBJECT_GAP_SPACINGS * point_spacing(points, 2000)))
    if len(groups) < 2 or len(groups[1]) < OBJECT_SHARE * len(points):
        return
    apart = float(cKDTree(points[groups[0]]).query(points[groups[1]])[0].min())
    sizes = [len(g) for g in groups if len(g) >= OBJECT_SHARE * len(points)]
    raise CloudError(f"the cloud holds {len(sizes)} separate objects ({', '.join(map(str, sizes))} points; "
                     f"the two largest {100 * apart:.0f} cm apart): send the points of one object (segment "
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


def isolated_points(points: np.ndarray, radius_spacings: float = 4.0, min_neighbours: int = 3,
                    max_sample: int = 20000) -> np.ndarray:
    """(N,) bool, True where a point of the raw cloud (N, 3) has fewer than ``min_neighbours`` others within
    ``radius_spacings`` times the cloud's median point spacing: a depth sensor's flying pixels (a wrong depth
    at a pixel, or one mixing the object's depth edge with what lies behind it) land off the surface, alone.
    Judged before any thinning, which would keep them: a voxel grid keeps one point per occupied cell, so a
    few per cent of spikes scattered through the object's inside become a large share of a thinned cloud.
    The spacing is read at an evenly strided sample of at most ``max_sample`` points."""
    tree = cKDTree(points)
    sample = points[:: max(1, len(points) // max_sample)]
    radius = radius_spacings * float(np.median(tree.query(sample, k=2)[0][:, 1]))
    distance, _ = tree.query(points, k=min_neighbours + 1, distance_upper_bound=radius)
    return ~np.isfinite(distance[:, -1])


def remove_outliers(points: np.ndarray, k: int = 16, std_ratio: float = 2.5) -> np.ndarray:
    """Statistical outlier mask. points: (N, 3). Returns (N,) bool, True = keep.

    A point is an outlier when its mean distance to its k nearest neighbours exceeds the cloud's mean of that
    quantity by ``std_ratio`` standard deviations.
    """
    k = min(k, len(points) - 1)
    distances, _ = cKDTree(points).query(points, k=k + 1)
    mean_d = distances[:, 1:].mean(axis=1)
    return mean_d <= mean_d.mean() + std_ratio * mean_d.std()


def estimate_normals(points: np.ndarray, k: int = 16, viewpoint: np.ndarray | None = None) -> np.ndarray:
    """Unit normals (N, 3) by local PCA, oriented towards ``viewpoint`` (3,) if given, else away from the
    centroid.

    points: (N, 3) metres.
    """
    k = min(k, len(points))
    _, idx = cKDTree(points).query(points, k=k)
    neighbours = points[idx] - points[idx].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", neighbours, neighbours)
    _, vecs = np.linalg.eigh(cov)
    return orient_normals(points, vecs[:, :, 0], viewpoint)


def orient_normals(points: np.ndarray, normals: np.ndarray,
                   viewpoint: np.ndarray | None = None) -> np.ndarray:
    """Normals (N, 3) flipped to face ``viewpoint`` (3,) if given (every surface a camera sees faces it),
    else away from the centroid of points (N, 3)."""
    if viewpoint is not None:
        flip = np.einsum("ni,ni->n", normals, np.asarray(viewpoint, float) - points) < 0
    else:
        flip = np.einsum("ni,ni->n", normals, points - points.mean(axis=0)) < 0
    normals = normals.copy()
    normals[flip] *= -1
    return normals


def thin_in_scene(points: np.ndarray, target: int, plane: np.ndarray | None,
                  viewpoint: np.ndarray | None) -> np.ndarray:
    """Indices of about ``target`` of the points (N, 3), one per voxel of a grid laid out in the scene's
    frame (so the choice does not depend on the robot's frame)."""
    frame = scene_frame(points, plane, None if viewpoint is None else np.asarray(viewpoint, float))
    grid_points = points if frame is None else frame.to_canonical(points)
    return voxel_downsample(grid_points, voxel_for_count(grid_points, target))


def _take(points: np.ndarray, normals: np.ndarray | None,
          index: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    return points[index], None if normals is None else normals[index]


def scene_frame(points: np.ndarray, plane: np.ndarray | None, viewpoint: np.ndarray | None) -> Frame | None:
    """The frame the pipeline lays its grids out in, fixed by the scene and not by the robot's choice of
    frame: z along the table's unit normal, the table at z = 0, x the camera's horizontal viewing direction
    (the points' main horizontal axis without a camera, or with one overhead), the origin under the points'
    centroid. points (N, 3), plane (4,) with a unit normal, viewpoint (3,) or None, in the cloud's frame.
    The voxel grids, the GP's box and symmetry search and the planner's candidate grid follow its axes, so
    they turn with the scene. None without a table (up is unknown): the cloud's own frame is used."""
    if plane is None:
        return None
    up = plane[:3]
    centroid = points.mean(axis=0)
    flat = points - centroid
    flat -= np.outer(flat @ up, up)
    heading = np.zeros(3)
    if viewpoint is not None:
        heading = centroid - viewpoint
        heading -= (heading @ up) * up
    if np.linalg.norm(heading) < 1e-3:  # no camera, or one straight overhead
        heading = np.linalg.eigh(flat.T @ flat)[1][:, -1]
        heading *= 1.0 if ((flat @ heading) ** 3).sum() >= 0 else -1.0  # the longer tail decides the sign
    x = heading / np.linalg.norm(heading)
    R = np.stack([x, np.cross(up, x), up])
    origin = centroid - (centroid @ up + plane[3]) * up
    return Frame(R, -R @ origin)


def clean_cloud(cloud: Cloud, target_points: int = 600, viewpoint: np.ndarray | None = None,
                support_plane: np.ndarray | None = None, drop_flying_pixels: bool = False) -> Cloud:
    """Validated, outlier-free, downsampled cloud with outward normals.

    target_points: working size after voxel downsampling (the GPIS cost grows with it).
    support_plane: (4,) [nx, ny, nz, d], n pointing up; points on or below the table (within 3 mm, or its
    noise's band where the cloud shows the table: table_band) are dropped, since they belong to the table, not
    the object. drop_flying_pixels: the raw cloud's lone points (isolated_points) go first, for sensors that
    give spikes or mixed edge pixels; off by default, since a clean view loses 0.1-0.7 % of its points to it
    too.
    """
    points, normals = clean_points(cloud, target_points, viewpoint, support_plane, drop_flying_pixels)
    if normals is None:
        return Cloud(points, estimate_normals(points, viewpoint=viewpoint))
    length = np.linalg.norm(normals, axis=1)
    normals = normals / np.maximum(length, 1e-12)[:, None]
    if (length < 1e-9).any():  # zero normals in the input: estimate those
        normals[length < 1e-9] = estimate_normals(points, viewpoint=viewpoint)[length < 1e-9]
    # Given normals are trusted as outward unless a camera position says otherwise.
    return Cloud(points, normals if viewpoint is None else orient_normals(points, normals, viewpoint))


def clean_points(cloud: Cloud, target_points: int = 600, viewpoint: np.ndarray | None = None,
                 support_plane: np.ndarray | None = None,
                 drop_flying_pixels: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
    """clean_cloud's points (n, 3) and the given normals of those points (n, 3), or None when the cloud came
    without: what is left of the cloud before any normal is estimated or oriented."""
    points = validate_cloud(cloud).points
    normals = cloud.normals
    plane = unit_plane(support_plane)
    above = check_scene(points, plane)
    if above is not None:
        points = points[above]
        normals = None if normals is None else normals[above]
    if drop_flying_pixels:
        alone = isolated_points(points)
        if len(points) - alone.sum() >= MIN_POINTS:  # a cloud that sparse is left to the statistical test
            points, normals = _take(points, normals, np.flatnonzero(~alone))
    # Outliers are judged on a cloud thinned to a few times the working size: the same statistic, far less
    # neighbour search on dense sensor clouds.
    if len(points) > 4 * target_points:
        points, normals = _take(points, normals, thin_in_scene(points, 4 * target_points, plane, viewpoint))
    points, normals = _take(points, normals, np.flatnonzero(remove_outliers(points)))
    if len(points) > target_points:
        points, normals = _take(points, normals, thin_in_scene(points, target_points, plane, viewpoint))
    return points, normals
