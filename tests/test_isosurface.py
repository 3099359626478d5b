"""The isosurface's orientation test: an open surface (a reconstruction cut by its grid's box) is oriented by
its own shape, not by where the cloud frame's origin happens to lie."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from pipeline.isosurface import signed_volume


def dome() -> tuple[np.ndarray, np.ndarray]:
    """The upper half (z > 0) of a 5 cm sphere: an open surface, faces oriented outwards."""
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    upper = sphere.triangles_center[:, 2] > 0
    return np.asarray(sphere.vertices), np.asarray(sphere.faces)[upper]


@pytest.mark.parametrize("origin_offset", [[0.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.3, -0.2, -0.5],
                                           [1000.0, 1000.0, 1000.0]])
def test_an_open_surface_is_outward_wherever_the_frame_origin_is(origin_offset) -> None:
    """Before, the volume was summed about the frame's origin: with the origin 1 m above the dome (the dome
    at z = -1, as in a frame over the object) or 1 km away the outward dome read as inward and was flipped,
    every reconstruction normal then pointed in, and no antipodal pair was found."""
    vertices, faces = dome()
    moved = vertices + np.asarray(origin_offset)
    assert signed_volume(moved, faces) > 0
    assert signed_volume(moved, faces[:, ::-1]) < 0
    # about its own centroid the dome's signed volume does not depend on the frame
    assert signed_volume(moved, faces) == pytest.approx(signed_volume(vertices, faces), rel=1e-6)
