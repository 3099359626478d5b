"""The evaluations' feasibility check (bench.dataset.part_graspable): can this hand grasp the true part at
all, on the true mesh?"""

from __future__ import annotations

import pytest

from bench.cases import test_cases as dataset_cases
from bench.dataset import load_dataset, part_graspable
from bench.grasps import summarise


def feasible(case, task: str, gripper: str) -> bool:
    return part_graspable(case.obj, case.view.T_world_object, task, gripper, case.view.support_plane)


@pytest.fixture(scope="module")
def cases():
    return {(c.obj.name, c.view.name): c for c in dataset_cases(load_dataset())}


def test_a_part_wider_than_the_stroke_is_infeasible_for_that_hand_only(cases):
    pitcher = cases[("ycb_019_pitcher_base", "view0")]  # body about 11-12 cm across
    assert not feasible(pitcher, "handover", "pg70")  # 70 mm stroke
    assert feasible(pitcher, "handover", "wsg50")  # 110 mm stroke
    assert feasible(pitcher, "drink", "pg70")  # the handle fits


def test_parts_that_fit_are_feasible(cases):
    bleach = cases[("ycb_021_bleach_cleanser", "view1")]
    assert feasible(bleach, "pour", "pg70")
    assert feasible(cases[("ycb_065-a_cups", "view0")], "stack", "pg70")


def test_summary_separates_the_hand_from_the_method():
    rows = [{"top1": True, "top5": 1.0, "n_grasps": 3, "feasible": True},
            {"top1": False, "top5": 0.0, "n_grasps": 0, "feasible": True},
            {"top1": False, "top5": 0.0, "n_grasps": 0, "feasible": False},
            {"top1": False, "top5": 0.0, "n_grasps": 0, "feasible": False}]
    s = summarise(rows)
    assert (s["n"], s["n_feasible"]) == (4, 2)
    assert s["top1"] == pytest.approx(25.0) and s["top1_feasible"] == pytest.approx(50.0)
    assert s["no_grasp"] == pytest.approx(75.0) and s["no_grasp_feasible"] == pytest.approx(50.0)
    assert s["top1_given_grasp"] == pytest.approx(100.0)


def test_looking_again_at_a_hidden_handle_grasps_it(cases):
    """eval grasps --max-views 2: the pitcher's view 2 hides the handle; the answer's suggested viewpoint,
    rendered, shows it and the `drink` grasp lands there. The other tasks and the K_u sweep are untouched."""
    import argparse

    from bench.grasps import evaluate_case, looked_again

    case = cases[("ycb_019_pitcher_base", "view2")]
    rows = evaluate_case(case, "wsg50", "default", 0.5, [0.0, 0.8])
    [drink] = [r for r in rows if r["task"] == "drink" and r["k_u"] == 0.8]
    assert drink["n_grasps"] == 0 and drink["part_hidden"] and drink["suggested_viewpoint"]
    args = argparse.Namespace(gripper="wsg50", transfer="default", epsilon=0.5, k_u=0.8, max_views=2)
    again = looked_again(case, rows, args, 0)
    [drink] = [r for r in again if r["task"] == "drink" and r["k_u"] == 0.8]
    assert drink["views"] == 2 and drink["top1"] and not drink["first_top1"]
    assert [r for r in again if r["k_u"] == 0.0] == [r for r in rows if r["k_u"] == 0.0]


def test_paired_views_are_two_views_of_one_placement(cases):
    """--pair-views: each test view merged with the object's next one, moved into its frame: the other view's
    points land on the true mesh as the first view placed it, each camera keeps its own count, and the
    request's camera is the second's."""
    import numpy as np
    from scipy.spatial import cKDTree

    from bench.cases import view_params
    from bench.grasps import paired

    pitcher = [c for c in cases.values() if c.obj.name == "ycb_019_pitcher_base"]
    merged = paired(pitcher)
    first, second = pitcher[0].view, pitcher[1].view
    view = merged[0].view
    assert view.name == "view0+view1" and len(view.points) == len(first.points) + len(second.points)
    assert [c.n_points for c in view.cameras] == [len(first.points), len(second.points)]
    on_mesh, _ = cKDTree(np.asarray(pitcher[0].obj.mesh.vertices)).query(view.to_object(view.points))
    assert np.median(on_mesh) < 0.003
    assert not np.allclose(view.points[len(first.points):], second.points)  # moved: another placement
    params = view_params(view)
    assert params.viewpoint is None and np.allclose(params.camera, view.cameras[1].viewpoint)
    assert merged[2].view.name == "view2+view0"
