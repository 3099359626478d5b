"""Picking the reference of a category that best matches an observed cloud.

The measure is the D2 shape distribution (Osada et al., 2002): the histogram of distances between random pairs
of surface points. It is invariant to the unknown pose of the cloud and sensitive to size and proportions,
which is what tells one reference of a class from another (a small cup from a large one, an apple from a
banana).
Two distributions are compared by the earth mover's distance on the line, in metres: the L1 distance of the
cumulative histograms times the bin width. A partial view shortens the longest distances somewhat; it does so
for every candidate alike, so the ranking stays meaningful.
"""

from __future__ import annotations

import numpy as np

from pipeline.meshmap import sample_surface

N_SAMPLES = 800
N_BINS = 64


def pair_distances(points: np.ndarray, n: int = N_SAMPLES, seed: int = 0) -> np.ndarray:
    """Distances (m) between all pairs of at most ``n`` points drawn from ``points`` (N, 3)."""
    if len(points) > n:
        points = points[np.random.default_rng(seed).choice(len(points), n, replace=False)]
    i, j = np.triu_indices(len(points), k=1)
    return np.linalg.norm(points[i] - points[j], axis=1)


def d2_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Earth mover's distance (m) between the D2 distributions of two sets of pair distances."""
    top = float(max(a.max(), b.max()))
    edges = np.linspace(0.0, top, N_BINS + 1)
    cdf_a = np.cumsum(np.histogram(a, edges)[0]) / len(a)
    cdf_b = np.cumsum(np.histogram(b, edges)[0]) / len(b)
    return float(np.abs(cdf_a - cdf_b).sum() * (top / N_BINS))


def rank_references(cloud: np.ndarray, meshes: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """D2 distances (K,) in metres from an observed cloud (N, 3) to each reference mesh (vertices, faces)."""
    observed = pair_distances(cloud)
    references = (pair_distances(sample_surface(v, f, N_SAMPLES)[0]) for v, f in meshes)
    return np.array([d2_distance(observed, reference) for reference in references])
