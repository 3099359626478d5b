"""Uncertainty weighting and the graspable region (paper III-D, eq. 7-9).

g: transferred task function per reconstruction vertex, (M,) in [0, 1]; variance: GPIS variance per vertex
(M,).
"""

from __future__ import annotations

import numpy as np

from pipeline.errors import PipelineError

REGION_MODES = ("uncertainty", "observed", "reconstruction")


class RegionError(PipelineError):
    """Bad region parameters; ``code`` is stable snake_case."""

    default_code = "invalid_region"


def normalised_variance(variance: np.ndarray) -> np.ndarray:
    """v~ = (V - V_min) / (V_max - V_min), (M,) in [0, 1]; all zeros when the variance is constant."""
    variance = np.asarray(variance, float)
    span = float(variance.max() - variance.min()) if len(variance) else 0.0
    if span <= 0.0 or not np.isfinite(span):
        return np.zeros_like(variance)
    return (variance - variance.min()) / span


def utility(g: np.ndarray, variance: np.ndarray, k_u: float) -> np.ndarray:
    """u = (1 - k_u v~) g, eq. (8): task value discounted where the reconstruction is uncertain. (M,)."""
    g = np.asarray(g, float)
    variance = np.asarray(variance, float)
    if g.shape != variance.shape:
        raise RegionError(f"g {g.shape} and variance {variance.shape} must have one value per vertex",
                          "shape_mismatch")
    if not (0.0 <= k_u <= 1.0):
        raise RegionError(f"k_u must lie in [0, 1], got {k_u}", "invalid_k_u", {"k_u": k_u})
    return (1.0 - k_u * normalised_variance(variance)) * g


def graspable_region(mode: str, g: np.ndarray, u: np.ndarray, epsilon: float,
                     observed_mask: np.ndarray) -> np.ndarray:
    """The vertices where grasps may be planned, (M,) bool.

    mode: ``uncertainty`` (u > epsilon, eq. 9), ``observed`` (g > epsilon on observed vertices only, eq. 7) or
    ``reconstruction`` (g > epsilon anywhere on the reconstruction). observed_mask: (M,) bool, vertices near
    an observed point.
    """
    if mode not in REGION_MODES:
        raise RegionError(f"region must be one of {', '.join(REGION_MODES)}, got {mode!r}", "invalid_region",
                          {"region": mode})
    if not (0.0 <= epsilon < 1.0):
        raise RegionError(f"epsilon must lie in [0, 1), got {epsilon}", "invalid_epsilon",
                          {"epsilon": epsilon})
    g = np.asarray(g, float)
    if mode == "uncertainty":
        return np.asarray(u, float) > epsilon
    if mode == "observed":
        return (g > epsilon) & np.asarray(observed_mask, bool)
    return g > epsilon
