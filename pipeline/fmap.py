"""Functional maps with pyFM (paper II-B2, eq. 5-6): Laplace-Beltrami basis, WKS descriptors, the map C with
Laplacian and descriptor commutativity and an orientation-preserving term, ZoomOut, point-to-point map.

Shapes are scaled to unit area before the spectral step (beyond the paper: removes its scale limitation). The
reference side (basis, descriptors) is computed once and stored; only the target side is computed per request.
Arrays: vertices (n, 3) metres, faces (m, 3) int64; evecs (n, k) mass-orthonormal; mass (n,) lumped areas.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from pipeline.meshmap import mesh_area


@dataclass
class Spectrum:
    """LB eigenpairs of a unit-area mesh: evals (k,), evecs (n, k), mass (n,); vertices scaled by
    ``scale``."""

    vertices: np.ndarray
    faces: np.ndarray
    evals: np.ndarray
    evecs: np.ndarray
    mass: np.ndarray
    scale: float


@dataclass
class FMParams:
    k: int = 30  # basis size of the fitted map
    k_zoomout: int = 60  # ZoomOut grows the map to this size
    k_spectrum: int = 60
    n_wks: int = 100
    wks_step: int = 10  # every 10th WKS band feeds the map: the orientation operators cost per band
    w_descr: float = 1.0
    w_lap: float = 1e-2
    w_dcomm: float = 1e-1
    w_orient: float = 1e-1  # orientation-preserving term: tells a mug from its mirror image
    orient_reversing: bool = False  # True asks for a mirror map (a target that is a mirrored copy)


def spectrum(vertices: np.ndarray, faces: np.ndarray, k: int = 100) -> Spectrum:
    """First k eigenpairs of the robust (tufted) Laplacian of the mesh scaled to unit area.

    The tufted Laplacian (robust_laplacian, via pyFM) tolerates the slivers of marching cubes and any
    non-manifold edges that survive cleaning.
    """
    from pyFM.mesh import TriMesh
    from scipy.sparse.linalg import eigsh

    scale = 1.0 / np.sqrt(mesh_area(vertices, faces))
    mesh = TriMesh(np.asarray(vertices, float) * scale, np.asarray(faces, np.int64))
    mesh.compute_operators(robust=True)
    # ARPACK's own start vector comes from a seed that advances with every call in the process: the
    # eigenvectors' signs, and so the fitted map, would depend on what the process computed before
    n = len(mesh.vertices)
    start = np.random.default_rng(0).standard_normal(n)
    evals, evecs = eigsh(mesh.stiffness, k=min(k, n - 2), M=mesh.mass, sigma=-0.01, v0=start)
    return Spectrum(mesh.vertices, mesh.faces, evals, evecs, np.asarray(mesh.mass.diagonal()), float(scale))


def wks(spec: Spectrum, n: int = 100) -> np.ndarray:
    """Wave Kernel Signature (n_vertices, n), pyFM's automatic energy range, L2-normalised per band."""
    from pyFM.signatures.WKS_functions import auto_WKS

    d = auto_WKS(spec.evals, spec.evecs, n, scaled=True)
    return d / np.sqrt((spec.mass[:, None] * d**2).sum(0))[None, :]


def _trimesh(spec: Spectrum):
    from pyFM.mesh import TriMesh

    mesh = TriMesh(spec.vertices, spec.faces)
    mesh.eigenvalues, mesh.eigenvectors = spec.evals, spec.evecs
    mesh.mass = sp.diags(spec.mass)
    return mesh


def functional_map(source: Spectrum, target: Spectrum, descr_source: np.ndarray, descr_target: np.ndarray,
                   params: FMParams | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Fit C (eq. 5) from source to target with pyFM, refine with ZoomOut, and return
    (p2p (n_target,) index of the source vertex matched to each target vertex, C (k_zo, k_zo))."""
    from pyFM.functional import FunctionalMapping

    params = params or FMParams()
    k = min(params.k, len(source.evals), len(target.evals))
    model = FunctionalMapping(_trimesh(source), _trimesh(target))
    model.add_descriptors(descr_source, descr_target, normalize=True)
    model.fit(K=(k, k), w_descr=params.w_descr, w_lap=params.w_lap, w_dcomm=params.w_dcomm,
              w_orient=params.w_orient, orient_reversing=params.orient_reversing, optinit="zeros")
    k_zo = min(params.k_zoomout, len(source.evals), len(target.evals))
    C = model.FM_12
    if k_zo > k:
        C = model.zoomout_refine(C, nit=(k_zo - k) // 5, step=5)
    return np.asarray(model.get_p2p(C)), C
