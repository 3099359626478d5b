"""Grasp requests made from the dataset: every test object's views with its class reference (class transfer),
and the per-reference precomputation and task functions, prepared once."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from bench.dataset import DatasetError, DatasetObject, View, by_name, check_objects
from pipeline.params import PlanParams
from pipeline.run import Reference
from pipeline.taskfn import task_function

# the paper's Table II (simulation): grasps in the right part, per class
PAPER_PART_SUCCESS = {"bottle": 96.1, "mug": 92.8, "fruit": 90.0}


@dataclass
class PreparedReference:
    """A reference object with its precomputation done; task_values: task -> (S,) on the stored vertices."""

    obj: DatasetObject
    reference: Reference
    task_values: dict[str, np.ndarray]
    seconds: float  # the cold cost of prepare_reference


@dataclass
class Case:
    """One test view of one test object, with the reference to transfer from and the tasks they share."""

    obj: DatasetObject
    view: View
    reference: PreparedReference
    tasks: list[str]


def prepare(obj: DatasetObject) -> PreparedReference:
    """Precompute a reference object and its task functions (the dataset's annotator definitions)."""
    vertices, faces = np.asarray(obj.mesh.vertices, float), np.asarray(obj.mesh.faces, np.int64)
    reference = Reference(vertices, faces, tuple(obj.rest_up), name=obj.name)
    start = time.perf_counter()
    reference.prepared()
    seconds = time.perf_counter() - start
    values = {name: task_function(vertices, t.points, t.values, t.lengthscale, faces)
              for name, t in obj.tasks.items()}
    return PreparedReference(obj, reference, values, seconds)


def test_objects(objects: list[DatasetObject], only: list[str] | None = None) -> list[DatasetObject]:
    """The test objects (role test, with a reference) of a dataset; only those named, when ``only`` is."""
    return [o for o in objects if o.role == "test" and o.reference and (not only or o.name in only)]


def check_test_objects(objects: list[DatasetObject], tests: list[DatasetObject], groundtruth: bool = True,
                       reference_groundtruth: bool = False) -> None:
    """bench.dataset.check_objects on the test objects and on the references they name (each once), with
    or without their ground truth."""
    names = by_name(objects)
    check_objects(tests, groundtruth)
    check_objects([names[n] for n in dict.fromkeys(o.reference for o in tests)], reference_groundtruth)


def test_cases(objects: list[DatasetObject], limit: int | None = None,
               groundtruth: bool = True) -> list[Case]:
    """Every view of every test object (class transfer from its record's reference), up to ``limit`` views;
    references are prepared once each. The test objects and their references are checked first
    (bench.dataset.check_objects; the test objects' ground truth too with ``groundtruth``); DatasetError
    when the dataset has no test view to run."""
    names = by_name(objects)
    tests = test_objects(objects)
    check_test_objects(objects, tests, groundtruth)
    prepared: dict[str, PreparedReference] = {}
    cases = []
    for obj in tests:
        for view in obj.views():
            if limit is not None and len(cases) >= limit:
                return cases
            if obj.reference not in prepared:
                prepared[obj.reference] = prepare(names[obj.reference])
            ref = prepared[obj.reference]
            tasks = [t for t in obj.tasks if t in ref.task_values]
            if tasks:
                cases.append(Case(obj, view, ref, tasks))
    if not cases:
        raise DatasetError("the dataset has no test view to run: it needs an object with role \"test\", "
                           "views, and a reference whose record defines one of its tasks")
    return cases


def view_params(view: View, **overrides) -> PlanParams:
    """Request parameters of a rendered view: the table and the camera (each view's, for merged views), as
    a robot would send them."""
    plane = None if view.support_plane is None else view.support_plane.tolist()
    if view.cameras is not None and not view.camera_withheld:
        return PlanParams(support_plane=plane, views=view.cameras, **overrides)
    camera = None if view.viewpoint is None else view.viewpoint.tolist()
    return PlanParams(support_plane=plane, viewpoint=camera, **overrides)


def percentiles(values: list[float]) -> dict:
    """median, p90, mean, min, max of a list of seconds (or anything)."""
    a = np.asarray(values, float)
    if len(a) == 0:
        return {"n": 0}
    return {"n": int(len(a)), "median": float(np.median(a)), "p90": float(np.percentile(a, 90)),
            "mean": float(a.mean()), "min": float(a.min()), "max": float(a.max())}


def with_neighbour(points: np.ndarray, neighbour: np.ndarray, gap: float) -> np.ndarray:
    """A view's points (N, 3, world frame, table z = 0) with another object's view (M, 3) set down on the
    table ``gap`` metres from it along +y: (N + M, 3), a crop that left a neighbour in."""
    from scipy.spatial import cKDTree

    moved = neighbour - neighbour.mean(axis=0) + [*points.mean(axis=0)[:2], neighbour.mean(axis=0)[2]]
    moved[:, 1] += points[:, 1].max() - moved[:, 1].min()
    for _ in range(3):  # touching extents leave a gap where the shapes curve away: close it
        moved[:, 1] -= cKDTree(points).query(moved)[0].min() - gap
    return np.vstack([points, moved])
