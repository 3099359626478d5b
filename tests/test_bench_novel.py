"""``tigrasp eval novel``: the procedural objects are closed, plausibly sized and carry the right parts; a
tiny run writes a consistent report (its bad options: tests/test_bench_arguments.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bench import procedural
from cli import main

# (generator, keyword arguments, (min, max) extent in metres of the largest side)
GENERATORS = [
    (procedural.bottle, {}, (0.15, 0.30)),
    (procedural.mug, {"separate_handle": False}, (0.09, 0.135)),
    (procedural.mug, {"separate_handle": True}, (0.09, 0.135)),
    (procedural.cup, {}, (0.06, 0.11)),
    (procedural.fruit, {}, (0.04, 0.11)),
]
# parts that must not share a vertex
DISJOINT = {"bottle": [("open", "pour"), ("open", "handover"), ("pour", "handover")],
            "mug": [("drink", "handover"), ("drink", "stack"), ("drink", "store"), ("handover", "stack")],
            "cup": [("stack", "handover")], "fruit": []}


@pytest.mark.parametrize("make, kwargs, extent", GENERATORS,
                         ids=["bottle", "mug-joined", "mug-separate", "cup", "fruit"])
@pytest.mark.parametrize("seed", [0, 1])
def test_each_generator_gives_a_closed_object_with_its_parts(make, kwargs, extent, seed):
    instance = make(np.random.default_rng(seed), **kwargs)
    mesh, V = instance.mesh, np.asarray(instance.mesh.vertices)
    assert mesh.is_watertight
    assert abs(V[:, 2].min()) < 1e-9  # standing on the table
    assert extent[0] <= np.ptp(V, axis=0).max() <= extent[1]
    assert mesh.edges_unique_length.max() <= procedural.MAX_EDGE + 1e-6
    assert set(instance.regions) == set(procedural.TASKS[instance.category])
    for task, part in instance.regions.items():
        assert part.shape == (len(V),) and part.dtype == bool and part.any(), task
    for a, b in DISJOINT[instance.category]:
        assert not (instance.region(a) & instance.region(b)).any(), (a, b)
    again = make(np.random.default_rng(seed), **kwargs)
    assert np.array_equal(np.asarray(again.mesh.vertices), V)  # deterministic from the Generator


@pytest.mark.parametrize("separate", [False, True])
def test_the_mugs_drink_part_is_its_handle(separate):
    instance = procedural.mug(np.random.default_rng(3), separate_handle=separate)
    V = np.asarray(instance.mesh.vertices)
    radius = np.hypot(V[:, 0], V[:, 1])
    drink, handover = instance.region("drink"), instance.region("handover")
    assert (radius[drink] > instance.params["width"] / 2).all() and (V[drink, 0] > 0).all()  # on +x
    assert (V[handover, 0] < 0).all()  # opposite the handle


def test_build_names_and_counts_each_class():
    instances = procedural.build({"bottle": 2, "mug": 2, "cup": 0, "fruit": 1}, seed=5)
    assert [i.name for i in instances] == ["bottle00", "bottle01", "mug00", "mug01", "fruit00"]
    assert [i.params.get("separate_handle") for i in instances[2:4]] == [False, True]
    alone = procedural.build({"bottle": 1}, seed=5)[0]  # instance i is the same whatever the other counts
    assert np.array_equal(alone.mesh.vertices, instances[0].mesh.vertices)


def test_a_tiny_run_writes_a_consistent_report(tmp_path):
    out = tmp_path / "novel.json"
    assert main(["eval", "novel", "--out", str(out), "--objects-per-class", "1,1,0,0", "--views", "1"]) == 0
    report = json.loads(out.read_text())
    assert set(report) == {"summary", "per_class", "per_class_task", "rows"}
    rows, summary = report["rows"], report["summary"]
    assert len(rows) == summary["n"] == 3 + 4  # bottle: 3 tasks, mug: 4, one view each
    assert sum(s["n"] for s in report["per_class"].values()) == summary["n"]
    assert sum(s["n"] for s in report["per_class_task"].values()) == summary["n"]
    assert summary["n_feasible"] == sum(r["feasible"] for r in rows)
    assert summary["top1"] == pytest.approx(100 * np.mean([r["top1"] for r in rows]))
    no_grasp = [r for r in rows if r["n_grasps"] == 0]
    assert summary["no_grasp"] == pytest.approx(100 * len(no_grasp) / len(rows))
    assert sum(summary["no_grasp_reasons"].values()) == len(no_grasp)
    assert all(r["reason_code"] for r in no_grasp)
    assert any(r["top1"] for r in rows)
    assert "| overall |" in out.with_suffix(".md").read_text()


def test_a_second_view_is_taken_only_when_the_answer_suggests_one(tmp_path):
    out = tmp_path / "novel.json"
    assert main(["eval", "novel", "--out", str(out), "--objects-per-class", "0,1,0,0", "--views", "1",
                 "--max-views", "2"]) == 0
    report = json.loads(out.read_text())
    rows, summary = report["rows"], report["summary"]
    assert len(rows) == 4 and summary["max_views"] == 2
    again = [r for r in rows if r["views"] == 2]
    assert again  # mug00's `store` answer suggests another view
    assert not any(r["first_top1"] for r in again)  # here: answered with no grasp
    assert all(r["views"] == 1 and r["first_top1"] == r["top1"] for r in rows if r not in again)
    assert all(r["suggested_viewpoint"] is None for r in rows if r not in again)  # nothing asked, no look
    assert summary["second_views"] == pytest.approx(100 * len(again) / len(rows))
    assert summary["top1_first_view"] == pytest.approx(100 * np.mean([r["first_top1"] for r in rows]))
    assert summary["top1_first_view"] <= summary["top1"]


def test_views_come_from_the_elevation_asked_for(tmp_path):
    from bench.staged import place_and_render

    instance = procedural.build({"cup": 1}, seed=2)[0]
    T_world_object, views = place_and_render(instance, np.random.default_rng(0), 2, tmp_path, (8.0, 12.0))
    V = np.asarray(instance.mesh.vertices) @ T_world_object[:3, :3].T + T_world_object[:3, 3]
    centre = 0.5 * (V.min(0) + V.max(0))
    for T_world_camera, points in views:
        offset = T_world_camera[:3, 3] - centre
        assert 8.0 - 1e-6 <= np.degrees(np.arcsin(offset[2] / np.linalg.norm(offset))) <= 12.0 + 1e-6
        assert len(points) > 100
