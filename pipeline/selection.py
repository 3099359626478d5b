"""Which reference of a category best matches an observed cloud: shape distributions compared like with like.

The measure is the D2 shape distribution (Osada et al., 2002): the distribution of distances between pairs of
surface points, which does not depend on the pose and follows the size and the proportions (a small cup from
a large one, an apple from a banana). Two distributions are compared by the earth mover's distance on the
line, in metres: the mean absolute difference of their quantiles.

A view shows only the side facing the camera, and its distances are shorter than its whole object's: against
whole reference surfaces, a view of an orange matched a strawberry and a view of the bleach bottle the smaller
mustard bottle. So each reference is seen the way a request is: ray-cast by a virtual depth camera from
``AZIMUTHS`` x ``ELEVATIONS_DEG`` directions above the table, each view thinned as a request's cloud is
(pipeline.cloud_clean.clean_points), and the cloud's distance to a reference is the smallest over its views
(and its whole surface, which a cloud merged from several views approaches). Computed once per reference
(``view_signatures``, stored in its ReferenceModel).

Arrays: metres; a reference's vertices (V, 3) in its upright canonical frame (z up, z = 0 on the table).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.distance import pdist

N_QUANTILES = 128
MAX_POINTS = 600  # a cleaned cloud's size, the request's as the views' (pipeline.run.observe's too)
ELEVATIONS_DEG = (15.0, 35.0, 55.0, 75.0)
AZIMUTHS = 8
# metres between neighbouring rays at the reference's centre: a depth camera's pixel there (f = 525 px at
# 0.525 m); the cleaning keeps one point per voxel, but which edge points survive follows the density
PIXEL = 0.001
RAYS_ACROSS = (64, 400)  # along each side of a view's square, which spans the reference: coarser if large
CAMERA_DISTANCE = 0.55  # metres from the reference's centre, at least 3 reference radii (the dataset's range)


def distance_quantiles(points: np.ndarray, n: int = MAX_POINTS, seed: int = 0) -> np.ndarray:
    """The N_QUANTILES quantiles (Q,) of the distances (m) between all pairs of at most n of the points
    (N, 3)."""
    points = np.asarray(points, float)
    if len(points) > n:
        points = points[np.random.default_rng(seed).choice(len(points), n, replace=False)]
    distances = np.sort(pdist(points))
    return distances[((np.arange(N_QUANTILES) + 0.5) / N_QUANTILES * len(distances)).astype(int)]


def view_directions() -> np.ndarray:
    """Unit vectors (D, 3) from the reference's centre to its virtual cameras, above the table."""
    elevation = np.radians(np.repeat(ELEVATIONS_DEG, AZIMUTHS))
    azimuth = np.tile(2.0 * np.pi * np.arange(AZIMUTHS) / AZIMUTHS, len(ELEVATIONS_DEG))
    return np.stack([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                     np.sin(elevation)], axis=1)


def view_signatures(vertices: np.ndarray, faces: np.ndarray, samples: np.ndarray) -> np.ndarray:
    """Distance quantiles (1 + D, Q) of the reference (vertices (V, 3), faces (F, 3), upright canonical
    frame): first its whole surface (samples (P, 3), area-uniform), then each virtual depth view."""
    import open3d as o3d

    from pipeline.cloud import Cloud, CloudError
    from pipeline.cloud_clean import clean_points

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(vertices, np.float32)),
                        o3d.core.Tensor(np.asarray(faces, np.uint32)))
    centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    radius = 0.5 * float(np.linalg.norm(np.ptp(vertices, axis=0)))
    distance = max(CAMERA_DISTANCE, 3.0 * radius)
    n_rays = int(np.clip(np.ceil(2.0 * radius / PIXEL), *RAYS_ACROSS))
    offsets = np.linspace(-1.0, 1.0, n_rays) * radius / distance  # the image plane at unit depth
    across, down = (a.reshape(-1, 1) for a in np.meshgrid(offsets, offsets))
    plane = np.array([0.0, 0.0, 1.0, 0.0])
    signatures = [distance_quantiles(samples)]
    for direction in view_directions():
        eye = centre + distance * direction
        forward = -direction
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        rays = forward + across * right + down * np.cross(forward, right)
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        cast = np.hstack([np.broadcast_to(eye, rays.shape), rays]).astype(np.float32)
        depth = scene.cast_rays(o3d.core.Tensor(cast))["t_hit"].numpy()
        hit = np.isfinite(depth)
        try:
            points, _ = clean_points(Cloud(eye + rays[hit] * depth[hit, None]), MAX_POINTS, eye, plane)
        except CloudError:  # a view no request could send either (parts apart, too little above the table)
            continue
        signatures.append(distance_quantiles(points))
    return np.stack(signatures)


def mesh_signatures(vertices: np.ndarray, faces: np.ndarray, up=(0.0, 0.0, 1.0),
                    n_samples: int = 3000) -> np.ndarray:
    """view_signatures (1 + D, Q) of a mesh in its own frame (vertices (V, 3), faces (F, 3)) standing on its
    lowest point along up (3,), as prepare_reference computes them for its ReferenceModel."""
    from pipeline.baselines import Frame
    from pipeline.meshmap import sample_surface

    canonical = Frame.upright(vertices, np.asarray(up, float)).to_canonical(vertices)
    return view_signatures(canonical, faces, sample_surface(canonical, faces, n_samples)[0])


def signature_distances(cloud_points: np.ndarray, signatures: list[np.ndarray]) -> np.ndarray:
    """Earth mover's distances (K,) in metres from the cleaned cloud (N, 3) to each of K references, each the
    smallest over that reference's signatures (S, Q) (view_signatures)."""
    observed = distance_quantiles(cloud_points)
    return np.array([float(np.abs(s - observed).mean(axis=1).min()) for s in signatures])
