"""params.table_margin on real dataset views: every grasp's palm and fingers stay that far above the support
plane, and a margin that leaves no grasp says so in the answer."""

from __future__ import annotations

import numpy as np
import pytest

from bench.cases import prepare, view_params
from bench.dataset import by_name, load_dataset
from pipeline.cloud import Cloud
from pipeline.collision import below_plane
from pipeline.grippers import GRIPPERS
from pipeline.run import plan_grasps

TABLE = np.array([0.0, 0.0, 1.0, 0.0])  # the dataset's views: the table is z = 0


@pytest.fixture(scope="module")
def dataset():
    return by_name(load_dataset())


def plan(dataset, name: str, task: str, **params):
    obj = dataset[name]
    reference = prepare(dataset[obj.reference])
    view = obj.views()[0]
    return plan_grasps(reference.reference, reference.task_values[task], Cloud(view.points),
                       view_params(view, **params))


def lower_than(grasps: list[dict], height: float) -> np.ndarray:
    """(G,) True where a grasp's palm or open fingers (pipeline.grippers boxes) come below ``height`` metres
    above the table."""
    rotations = np.array([g["rotation"] for g in grasps])
    positions = np.array([g["position"] for g in grasps])
    boxes = GRIPPERS["pg70"].boxes(np.array([g["opening"] for g in grasps]))
    return below_plane(rotations, positions, boxes, TABLE, height)


def test_grasps_keep_the_table_margin(dataset):
    default = plan(dataset, "ycb_065-c_cups", "handover")
    wide = plan(dataset, "ycb_065-c_cups", "handover", table_margin=0.015)
    assert default.params["table_margin"] == 0.002 and wide.params["table_margin"] == 0.015
    assert lower_than(default.grasps, 0.015).any()  # this cup is grasped low down by default
    assert wide.grasps and not lower_than(wide.grasps, 0.015 - 1e-6).any()
    assert not lower_than(default.grasps, 0.002 - 1e-6).any()


def test_a_margin_that_leaves_no_grasp_says_so(dataset):
    result = plan(dataset, "ycb_012_strawberry", "stack", table_margin=0.015)
    assert result.grasps == [] and result.stats["reason_code"] == "all_colliding"
    assert "15 mm of the support plane (table_margin)" in result.stats["reason"]
