"""The target of a transfer, made upright: the reconstruction and the observed points in the canonical frame
of gravity (z up, the table at z = 0), with the camera's seen-free space when its position is known."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

from pipeline import baselines as bl
from pipeline.errors import PipelineError


class TransferError(PipelineError):
    """Bad transfer input; ``code`` is stable snake_case."""

    default_code = "invalid_transfer"


@dataclass
class Request:
    """The target in its upright canonical frame: vertices (M, 3), faces, observed (N, 3) (at most ~600),
    free_clearance(X canonical (q, 3)) -> (q,) metres in front of the observed surface, or None (no
    camera)."""

    frame: bl.Frame
    vertices: np.ndarray
    faces: np.ndarray
    observed: np.ndarray
    free_clearance: Callable[[np.ndarray], np.ndarray] | None = None

    @cached_property
    def vertex_tree(self) -> cKDTree:
        """KD-tree of the vertices, built once and shared by the stages that score poses against them."""
        return cKDTree(self.vertices)

    def height_seen(self, above: float = 0.01, margin: float = 0.004) -> bool:
        """Whether the camera saw free space ``above`` metres over the highest observed point, above most of
        the observed top (the points within 1 cm of the highest): then the observed height is the object's.
        False without a camera. Probed at one height over the top, not over each point: 1 cm over a rim's
        lower side lies in the shadow of its higher side, and the pitcher's top, seen from the viewpoint its
        hidden handle suggested, was judged seen or unseen as the camera moved by a tenth of a millimetre."""
        if self.free_clearance is None:
            return False
        height = self.observed[:, 2].max()
        top = self.observed[self.observed[:, 2] > height - 0.01].copy()
        top[:, 2] = height + above
        return float((self.free_clearance(top) > margin).mean()) > 0.5


def prepare_request(target, observed_points: np.ndarray, support_plane=None, up=None,
                    viewpoint=None, max_observed: int = 600, free=None) -> Request:
    """Put the target (Reconstruction-like: vertices (M, 3), faces) and the observed points (N, 3, cloud
    frame) upright. Gravity comes from support_plane [nx, ny, nz, d] (n up, the table at height -d), else from
    ``up`` (the base is then the lowest observed point), else the cloud frame's +z (REP 103 robot base
    frames). The seen-free space is the viewpoint's, or ``free`` (freespace.SeenSpace of several views,
    cloud frame; viewpoint then the latest camera) when given."""
    from pipeline.voxels import voxel_downsample, voxel_for_count

    vertices = np.asarray(target.vertices, float)
    faces = np.asarray(target.faces, np.int64)
    observed = np.asarray(observed_points, float)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) < 4 or len(faces) < 1:
        raise TransferError("the target needs vertices (M, 3) and faces", "invalid_target")
    if observed.ndim != 2 or observed.shape[1] != 3 or len(observed) < 3 or not np.isfinite(observed).all():
        raise TransferError("observed_points must be a finite N x 3 array (N >= 3)",
                            "invalid_observed_points")
    base = None
    if support_plane is not None:
        plane = np.asarray(support_plane, float)
        norm = np.linalg.norm(plane[:3])
        up, base = plane[:3] / norm, -plane[3] / norm
    up = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, float) / np.linalg.norm(up)
    if base is None:
        base = float((observed @ up).min())
    heading = None if viewpoint is None else observed.mean(axis=0) - np.asarray(viewpoint, float)
    frame = bl.Frame.upright(vertices, up, base, heading)
    space = free
    if space is None and viewpoint is not None:
        from pipeline.freespace import FreeSpace

        space = FreeSpace.from_view(observed, np.asarray(viewpoint, float))
    clearance = None
    if space is not None:
        def clearance(X: np.ndarray) -> np.ndarray:
            return space.clearance(frame.from_canonical(X))

    observed = frame.to_canonical(observed)
    if len(observed) > max_observed:  # on a grid along the frame's axes, which turn with the scene
        observed = observed[voxel_downsample(observed, voxel_for_count(observed, max_observed))]
    return Request(frame, frame.to_canonical(vertices), faces, observed, clearance)
