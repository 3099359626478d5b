"""Shape estimation from one partial view: GPIS training set, sparse grid, marching cubes (METHOD.md, 2).

The field h is trained as an approximate signed distance (metres, scaled): 0 on the surface, positive outside,
negative inside. Training points (``build_training_set``): the observed surface; a symmetric completion of it
(a 180-degree turn about a vertical axis, where the view says that is consistent, appendages left out); a
shell pushed 2 mm outwards along the normals; exterior points in space the camera saw to be empty, labelled
with their distance to the surface; a box around it all (standing on the table, when there is one).
The field is then clipped where the scene rules it outside: below the table (f = max(h, -height), so the
surface closes there) and in seen-free space (a visual hull). Its zero level set is extracted on a sparse
grid (``pipeline.isosurface``), parts far from the data are dropped, and the GP variance is evaluated at
the vertices only.

All arrays are float64 metres in the cloud's frame unless stated.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from pipeline.cloud import Cloud, CloudError, unit_plane
from pipeline.cloud_clean import scene_frame
from pipeline.freespace import FreeSpace, SeenSpace, Symmetry, find_symmetry, table_axes
from pipeline.gpis import GPIS, available_workers, one_blas_thread
from pipeline.isosurface import keep_components_near, sparse_marching_cubes
from pipeline.meshmap import vertex_normals
from pipeline.voxels import voxel_downsample, voxel_for_count


@dataclass(frozen=True)
class GPISParams:
    """Tuning of the reconstruction. Distances in metres; noise is a variance in the GP's normalised units."""

    n_surface: int = 400  # observed points used for training
    n_mirrored: int = 300  # at most this many symmetric-completion points
    n_free: int = 150  # at most this many seen-free exterior points
    n_shell: int = 700  # at most this many outward shell points (from the observed + mirrored surface)
    shell_offset: float = 0.002  # outward shell distance
    box_margin: float = 0.15  # box margin as a fraction of the surface's largest extent
    # exterior points per edge of that box (its faces' lattice): with 3 (corners, edge midpoints, face
    # centres) the field could dip below zero between them behind an object without a symmetric completion,
    # a ghost surface out to the box (the power drill's view 1: Chamfer 7.3 mm, 3.4 with 5)
    box_layers: int = 5
    resolution: int = 48  # fine grid cells along the box's largest side ...
    min_cell: float = 0.0025  # ... but fine cells no smaller than this (metres)
    block: int = 4  # coarse cell = block x block x block fine cells (a power of two)
    near_blocks: float = 1.0  # refine a cell whose corner |f| is below this many cell edges
    noise_observed: float = 1e-5
    noise_mirrored: float = 1e-3
    noise_free: float = 1e-3
    # V(x) at the vertices by eq. (2) conditioned on the evidence: never on the mirrored points (they are a
    # guess about the unseen back; conditioning on them would report that guess as certain), and by default
    # not on the shell either: it sits 2 mm off the surface points and only fixes the field's gradient, so
    # leaving it out moves the normalised variance by at most ~0.08 (ycb_025_mug view0) at a third of the cost
    variance_with_shell: bool = False
    symmetry: bool = True  # complete the unseen back by symmetry (needs viewpoint and support plane)
    # skip the completion when a larger fraction of the turned points lands in seen-free space
    max_symmetry_violations: float = 0.15
    # a turned point violates seen-free space when this many point spacings (at least 2 mm) in front of it
    symmetry_margin: float = 1.0


@dataclass
class Reconstruction:
    """vertices (M, 3) metres; faces (F, 3) int64, outward; normals (M, 3) unit; variance (M,) >= 0 in the
    GP's units (coordinates scaled so the surface's box has unit half-extent): compare it within one
    reconstruction, e.g. normalised to [0, 1] as eq. (8) does."""

    vertices: np.ndarray
    faces: np.ndarray
    variance: np.ndarray
    normals: np.ndarray
    diagnostics: dict = field(default_factory=dict)


@dataclass(frozen=True)
class TrainingSet:
    """GP training data in metres: points X (n, 3), labels y (n,) signed distances, noise (n,), and ``kind``
    (n,) in {0 observed, 1 mirrored, 2 shell, 3 free, 4 box}."""

    X: np.ndarray
    y: np.ndarray
    noise: np.ndarray
    kind: np.ndarray
    surface: np.ndarray  # (s, 3) observed + mirrored surface points
    symmetry: Symmetry | None
    free: FreeSpace | SeenSpace | None  # the views' seen-free space, if a viewpoint was given
    margin: float  # metres in front of the observed surface that count as clearly free


OBSERVED, MIRRORED, SHELL, FREE, BOX = range(5)


def reconstruct(cloud: Cloud, support_plane: np.ndarray | None = None, viewpoint: np.ndarray | None = None,
                params: GPISParams | None = None, free: SeenSpace | None = None) -> Reconstruction:
    """Closed mesh of the object in a cleaned cloud (``pipeline.cloud_clean.clean_cloud``), with GP variance.

    support_plane: (4,) [nx, ny, nz, d], n up, n.x + d = 0 on the table; gives 'up' and closes the bottom.
    viewpoint: (3,) camera position; gives seen-free space and enables the symmetric completion.
    free: for a cloud merged from several views (pipeline.views), their seen-free space in the cloud's
    frame; viewpoint is then the latest camera, which only sets the frame the grids are laid out in.
    Deterministic for a given input; with a support plane, the same scene in any frame of the robot's gives
    the same surface (it is built in ``scene_frame``).
    """
    points = np.asarray(cloud.points, np.float64)
    if cloud.normals is None or len(points) < 10:
        raise CloudError("reconstruct needs a cleaned cloud with normals (use clean_cloud)", "invalid_cloud")
    normals = np.asarray(cloud.normals, np.float64)
    plane = _unit_plane(support_plane)
    view = None if viewpoint is None else np.asarray(viewpoint, np.float64).ravel()
    if view is not None and (view.size != 3 or not np.isfinite(view).all()):
        raise CloudError("viewpoint must be 3 finite numbers: the camera position in the cloud's frame",
                         "invalid_viewpoint")
    frame = scene_frame(points, plane, view)
    if frame is not None:
        points, normals = frame.to_canonical(points), normals @ frame.R.T
        plane, view = np.array([0.0, 0.0, 1.0, 0.0]), None if view is None else frame.to_canonical(view)
        free = None if free is None else free.to_frame(frame)
    workers = available_workers()  # BLAS's own thread count, read before it is held to one
    with one_blas_thread():
        result = _reconstruct(points, normals, plane, view, params or GPISParams(), workers, free)
    if frame is not None:
        result.vertices, result.normals = frame.from_canonical(result.vertices), result.normals @ frame.R
        centre = result.diagnostics["symmetry_centre"]
        if centre is not None:
            result.diagnostics["symmetry_centre"] = frame.from_canonical(np.asarray(centre)).tolist()
    return result


def _reconstruct(points: np.ndarray, normals: np.ndarray, plane: np.ndarray | None, view: np.ndarray | None,
                 params: GPISParams, workers: int, free: SeenSpace | None = None) -> Reconstruction:
    timings: dict[str, float] = {}
    start = time.perf_counter()
    training = build_training_set(points, normals, plane, view, params, free)
    timings["labels"] = time.perf_counter() - start

    # Normalise: centre on the surface's box, unit half-extent, so the noise levels do not depend on size.
    lo, hi = training.surface.min(axis=0), training.surface.max(axis=0)
    centre, scale = 0.5 * (lo + hi), 0.5 * float((hi - lo).max())
    t0 = time.perf_counter()
    with ThreadPoolExecutor(1) as pool:  # the variance's GP factorises on a second core meanwhile
        evidence = training.kind != MIRRORED
        if not params.variance_with_shell:
            evidence &= training.kind != SHELL
        evidence_fit = pool.submit(GPIS.fit, (training.X[evidence] - centre) / scale,
                                   training.y[evidence] / scale, training.noise[evidence], workers)
        gp = GPIS.fit((training.X - centre) / scale, training.y / scale, training.noise, workers)
        variance_gp = evidence_fit.result()
    timings["fit"] = time.perf_counter() - t0

    margin = params.box_margin * 2.0 * scale
    box_lo, box_hi = lo - margin, hi + margin
    extent = float((box_hi - box_lo).max())  # min_cell gives way on tiny objects: at least 24 cells across
    cell = max(extent / params.resolution, min(params.min_cell, extent / 24))
    if plane is not None:  # the surface closes on the table, so the grid must reach down to it
        foot = training.surface - np.outer(training.surface @ plane[:3] + plane[3], plane[:3])
        box_lo = np.minimum(box_lo, foot.min(axis=0) - 2 * cell)
        box_hi = np.maximum(box_hi, foot.max(axis=0) + 2 * cell)

    def field_at(Q: np.ndarray) -> np.ndarray:
        """The trained field in metres (approximate signed distance) at Q (q, 3), clipped where the scene says
        it is outside: below the table, and in space the camera saw to be empty (a visual hull)."""
        f = gp.mean((Q - centre) / scale) * scale
        if plane is not None:
            f = np.maximum(f, -(Q @ plane[:3] + plane[3]))
        if training.free is not None:
            f = np.maximum(f, np.minimum(training.free.clearance(Q) - training.margin, 2.0 * cell))
        return f

    t0 = time.perf_counter()
    try:
        vertices, faces, grid_info = sparse_marching_cubes(field_at, box_lo, box_hi, cell, params.block,
                                                           params.near_blocks)
    except ValueError as exc:
        raise CloudError("the reconstruction found no surface: the cloud may be too sparse or too flat",
                         "reconstruction_failed") from exc
    n_raw = len(vertices)
    vertices, faces = keep_components_near(vertices, faces, points, max(2.0 * cell, training.margin))
    grid_info["n_vertices_dropped"] = n_raw - len(vertices)
    timings["surface"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    variance = variance_gp.variance((vertices - centre) / scale)
    timings["variance"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - start
    kinds = np.bincount(training.kind, minlength=5)
    diagnostics = {
        "n_points": len(points),
        "n_training": len(training.X),
        "n_observed": int(kinds[OBSERVED]), "n_mirrored": int(kinds[MIRRORED]), "n_shell": int(kinds[SHELL]),
        "n_free": int(kinds[FREE]), "n_box": int(kinds[BOX]),
        "symmetry_centre": None if training.symmetry is None else training.symmetry.centre.tolist(),
        "symmetry_violations": None if training.symmetry is None else training.symmetry.violations,
        "kernel_R": gp.R * scale,
        **grid_info,
        "seconds": timings,
    }
    return Reconstruction(vertices, faces, variance, vertex_normals(vertices, faces), diagnostics)


def _unit_plane(support_plane: np.ndarray | None) -> np.ndarray | None:
    if support_plane is None:
        return None
    plane = np.asarray(support_plane, np.float64).ravel()
    if plane.size != 4 or not np.isfinite(plane).all() or np.hypot.reduce(plane[:3]) < 1e-9:
        raise CloudError("support_plane must be 4 finite numbers [nx, ny, nz, d] with a non-zero normal",
                         "invalid_support_plane")
    return unit_plane(plane)


# ----------------------------------------------------------------------------------------------------------
# training set
# ----------------------------------------------------------------------------------------------------------

def build_training_set(points: np.ndarray, normals: np.ndarray, plane: np.ndarray | None,
                       viewpoint: np.ndarray | None, params: GPISParams,
                       free: SeenSpace | None = None) -> TrainingSet:
    """Labelled training points from the observed points (N, 3) with outward normals (N, 3); the seen-free
    space is the viewpoint's, or ``free`` (several views) when given."""
    spacing = float(np.median(cKDTree(points).query(points, k=2)[0][:, 1]))
    if free is None and viewpoint is not None:
        free = FreeSpace.from_view(points, viewpoint)
    margin = max(3.0 * spacing, 0.003)  # what counts as clearly in front of the surface

    surface, surface_normals = _subsample(points, normals, params.n_surface)
    parts = [(surface, np.zeros(len(surface)), params.noise_observed, OBSERVED)]
    symmetry = None
    if params.symmetry and free is not None and plane is not None:
        symmetry_margin = max(params.symmetry_margin * spacing, 0.002)
        symmetry = find_symmetry(points, plane[:3], free, symmetry_margin, normals)
        if symmetry.violations <= params.max_symmetry_violations:
            mirrored, mirrored_normals = _mirror(points, normals, symmetry, free, symmetry_margin, spacing,
                                                 params)
            parts.append((mirrored, np.zeros(len(mirrored)), params.noise_mirrored, MIRRORED))
            surface = np.vstack([surface, mirrored])
            surface_normals = np.vstack([surface_normals, mirrored_normals])
        else:
            symmetry = None
    shell_base, shell_normals = _subsample(surface, surface_normals, params.n_shell)
    shell = shell_base + params.shell_offset * shell_normals
    parts.append((shell, np.full(len(shell), params.shell_offset), params.noise_observed, SHELL))

    lo, hi = surface.min(axis=0), surface.max(axis=0)
    margin_box = params.box_margin * float((hi - lo).max())
    tree = cKDTree(surface)
    if free is not None:
        exterior = _free_points(points, free, lo - margin_box, hi + margin_box, margin, plane, params)
        parts.append((exterior, tree.query(exterior)[0], params.noise_free, FREE))
    box = _box_points(surface, margin_box, plane, params.box_layers)
    parts.append((box, tree.query(box)[0], params.noise_free, BOX))

    X = np.vstack([p[0] for p in parts])
    y = np.concatenate([p[1] for p in parts])
    noise = np.concatenate([np.full(len(p[0]), p[2]) for p in parts])
    kind = np.concatenate([np.full(len(p[0]), p[3]) for p in parts])
    return TrainingSet(X, y, noise, kind, surface, symmetry, free, margin)


def _subsample(points: np.ndarray, normals: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    if len(points) <= n:
        return points, normals
    keep = voxel_downsample(points, voxel_for_count(points, n))
    return points[keep], normals[keep]


def _mirror(points: np.ndarray, normals: np.ndarray, symmetry: Symmetry, free: FreeSpace | SeenSpace,
            margin: float, spacing: float, params: GPISParams) -> tuple[np.ndarray, np.ndarray]:
    """Turned copies of the observed points, without those that land in seen-free space (appendages such as a
    handle, which has no twin) or on an observed point facing the same way (where the turn maps the seen side
    onto itself). A twin facing the other way is kept: that is the far side of a thin wall, as in a cup."""
    turned, turned_normals = symmetry.apply(points), symmetry.apply_vectors(normals)
    keep = free.clearance(turned) <= margin
    distance, index = cKDTree(points).query(turned, k=4, distance_upper_bound=1.5 * spacing)
    near = np.isfinite(distance)
    facing = np.einsum("nkj,nj->nk", normals[np.where(near, index, 0)], turned_normals) > 0.5
    keep &= ~(near & facing).any(axis=1)
    return _subsample(turned[keep], turned_normals[keep], params.n_mirrored)


def _free_points(points: np.ndarray, free: FreeSpace | SeenSpace, lo: np.ndarray, hi: np.ndarray,
                 margin: float, plane: np.ndarray | None, params: GPISParams) -> np.ndarray:
    """Up to ``n_free`` exterior points the cameras saw to be empty: a lattice over the box and points along
    the rays from the observed surface to each camera, kept only when clearly free and above the table."""
    axes = [np.linspace(a, b, 9) for a, b in zip(lo, hi, strict=True)]
    lattice = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    starts = np.tile(points, (len(free.cameras), 1))
    rays = np.vstack([camera - points for camera in free.cameras])
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    extent = float((hi - lo).max())
    along = np.vstack([starts + s * extent * rays for s in (0.08, 0.2)])
    candidates = np.vstack([lattice, along])
    keep = free.clearance(candidates) > margin
    if plane is not None:
        keep &= candidates @ plane[:3] + plane[3] > margin
    candidates = candidates[keep]
    if len(candidates) > params.n_free:
        candidates = candidates[voxel_downsample(candidates, voxel_for_count(candidates, params.n_free))]
    return candidates


def _box_points(surface: np.ndarray, margin: float, plane: np.ndarray | None, layers: int) -> np.ndarray:
    """Exterior points (k, 3) on a box ``margin`` metres around the surface points (S, 3): the nodes of a
    ``layers``-per-axis lattice that lie on the box's faces. With a table the box stands on it (third axis
    along the table's normal) and its bottom face sits just above the table, without the nodes under the
    object: so the unseen space behind the object near the table is labelled outside too (below the table
    the clip rules)."""
    axes = np.eye(3) if plane is None else table_axes(plane[:3])
    coords = surface @ axes.T
    inner_lo, inner_hi = coords.min(axis=0), coords.max(axis=0)
    lo, hi = inner_lo - margin, inner_hi + margin
    if plane is not None:
        lo[2] = -plane[3] + 0.5 * margin
    ticks = [np.linspace(a, b, layers) for a, b in zip(lo, hi, strict=True)]
    lattice = np.stack(np.meshgrid(*ticks, indexing="ij"), axis=-1).reshape(-1, 3)
    index = np.stack(np.meshgrid(*[np.arange(layers)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    on_face = ((index == 0) | (index == layers - 1)).any(axis=1)
    if plane is not None:
        inside = (lattice[:, :2] > inner_lo[:2]) & (lattice[:, :2] < inner_hi[:2])
        on_face &= ~((index[:, 2] == 0) & inside.all(axis=1))
    return lattice[on_face] @ axes
