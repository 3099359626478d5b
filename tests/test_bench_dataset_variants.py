"""The benchmarks on a dataset folder other than data/dataset, in the same format: other cut names and cuts
without ``fraction_of_points``, a .ply mesh, a class with one task, a test object sharing no task with its
reference, a view the pipeline refuses; and a malformed folder refused with exit code 2 and what to fix.
Each folder is a few real objects (the round fruit, about 8k vertices) copied from data/dataset."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh

from bench.dataset import DEFAULT_DATASET, DatasetObject
from bench.transfer import table1, to_markdown
from cli import main
from cli.plan import read_task
from pipeline.meshmap import sample_surface
from pipeline.taskfn import default_lengthscale, task_function


def copy_object(root: Path, source: str, name: str, tasks: list[str], views: list[int], role: str,
                reference: str | None = None, mesh_ext: str = "obj") -> dict:
    """Copy data/dataset's ``source`` into root as ``name``: its mesh (re-saved as mesh_ext), the ground truth
    and task definitions of ``tasks``, the views numbered ``views``. Returns the record (written)."""
    record = json.loads((DEFAULT_DATASET / f"{source}.json").read_text())
    for sub in ("objects", "clouds", "groundtruth"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    mesh = trimesh.load(DEFAULT_DATASET / record["mesh"], force="mesh", process=False)
    record.update(object=name, role=role, mesh=f"objects/{name}.{mesh_ext}",
                  tasks={t: record["tasks"][t] for t in tasks}, views=[])
    mesh.export(root / record["mesh"])
    for k in views:
        file = f"clouds/{name}__view{k}.npz"
        shutil.copy(DEFAULT_DATASET / "clouds" / f"{source}__view{k}.npz", root / file)
        record["views"].append({"file": file})
    record.pop("reference", None)
    if reference:
        record["reference"] = reference
    with np.load(DEFAULT_DATASET / "groundtruth" / f"{source}.npz") as z:
        np.savez(root / "groundtruth" / f"{name}.npz",
                 **{f"{kind}_{t}": z[f"{kind}_{t}"] for t in tasks for kind in ("region", "function")})
    write_record(root, record)
    return record


def write_record(root: Path, record: dict) -> None:
    (root / f"{record['object']}.json").write_text(json.dumps(record))
    index = root / "index.json"
    entries = [e for e in (json.loads(index.read_text()) if index.exists() else [])
               if e["object"] != record["object"]]
    index.write_text(json.dumps(entries + [{"object": record["object"], "role": record["role"]}]))


def add_cuts(root: Path, record: dict, cuts: list[tuple[str, float | None]]) -> None:
    """Cuts of the record's mesh (object frame): the 2000-point surface sample below each fraction of the
    height; (file name suffix, fraction_of_points or None to leave the key out)."""
    mesh = trimesh.load(root / record["mesh"], force="mesh", process=False)
    points = sample_surface(np.asarray(mesh.vertices), np.asarray(mesh.faces), 2000, seed=0)[0]
    record["cuts"] = []
    for i, (suffix, fraction) in enumerate(cuts):
        z = points[:, 2]
        keep = points[z <= z.min() + (0.5 + 0.2 * i) * np.ptp(z)]
        file = f"clouds/{record['object']}__{suffix}.npz"
        np.savez(root / file, points=keep.astype(np.float32), T_world_object=np.eye(4))
        entry = {"file": file} if fraction is None else {"file": file, "fraction_of_points": fraction}
        record["cuts"].append(entry)
    write_record(root, record)


@pytest.fixture
def fruit(tmp_path) -> Path:
    """The apple as reference of its class with one task (handover); the orange as a test object."""
    root = tmp_path / "fruit"
    copy_object(root, "ycb_013_apple", "apple", ["handover"], [], "reference")
    copy_object(root, "ycb_017_orange", "orange", ["handover", "stack"], [0], "test", "apple")
    return root


def run(argv: list[str], root: Path, tmp_path: Path) -> tuple[int, dict | None]:
    out = tmp_path / "out" / "report.json"
    code = main([*argv, "--dataset", str(root), "--out", str(out)])
    return code, json.loads(out.read_text()) if out.exists() else None


# ----------------------------------------------------------------------------------------------------------
# eval transfer: Table I on any object's cuts
# ----------------------------------------------------------------------------------------------------------

def _cut_cases(obj: str, cuts: list[str], tasks: list[str]) -> tuple[list[dict], list[dict]]:
    cases = [{"object": obj, "view": c, "task": t, "method": "icp", "mode": "class", "mae": 0.1, "cut": True}
             for c in cuts for t in tasks]
    views = [{"object": obj, "view": c, "chamfer_mm": 2.0} for c in cuts]
    return cases, views


def test_table_one_takes_any_cut_name_and_a_cut_without_its_fraction(tmp_path):
    record = {"object": "jar", "class": "jar", "role": "test", "mesh": "objects/jar.obj",
              "cuts": [{"file": "clouds/jar__cut_low.npz"}, {"file": "clouds/jar__cutx.npz",
                                                             "fraction_of_points": 0.42}]}
    cases, views = _cut_cases("jar", ["cut_low", "cutx"], ["open", "pour"])
    rows = table1(cases, views, {"jar": DatasetObject(tmp_path, record)})
    assert [(r["cut"], r["fraction_of_points"], r["icp"]) for r in rows] == [("cut_low", None, 0.1),
                                                                             ("cutx", 0.42, 0.1)]
    markdown = to_markdown({"summary": {}, "table1": rows, "failed": []})
    assert "| cut_low | - | 2.00 | [0.100] |" in markdown and "| cutx | 42.0 |" in markdown


def test_table_one_of_an_object_without_open_and_pour_averages_its_own_tasks(tmp_path):
    record = {"object": "mug", "class": "mug", "role": "test", "mesh": "objects/mug.obj",
              "cuts": [{"file": "clouds/mug__cutz1.npz", "fraction_of_points": 0.3}]}
    cases, views = _cut_cases("mug", ["cutz1"], ["drink", "stack"])
    cases[0]["mae"] = 0.3  # drink
    rows = table1(cases, views, {"mug": DatasetObject(tmp_path, record)})
    assert rows[0]["tasks"] == ["drink", "stack"] and rows[0]["icp"] == pytest.approx(0.2)
    assert "mean MAE of drink and stack" in to_markdown({"summary": {}, "table1": rows, "failed": []})


def test_eval_transfer_on_other_cuts_a_ply_mesh_and_a_test_object_without_shared_tasks(fruit, tmp_path):
    orange = copy_object(fruit, "ycb_017_orange", "orange", ["handover", "stack"], [], "test", "apple",
                         mesh_ext="ply")
    add_cuts(fruit, orange, [("cut_low", None), ("cutx", 0.6)])
    copy_object(fruit, "ycb_014_lemon", "lemon", ["stack"], [0], "test", "apple")  # the apple has no stack
    code, report = run(["eval", "transfer", "--methods", "icp", "--modes", "class"], fruit, tmp_path)
    assert code == 0
    assert {(c["object"], c["task"]) for c in report["cases"]} == {("orange", "handover")}
    assert [(r["cut"], r["fraction_of_points"], r["tasks"]) for r in report["table1"]] == [
        ("cut_low", None, ["handover"]), ("cutx", 0.6, ["handover"])]
    assert all(r["icp"] < 0.3 for r in report["table1"])
    markdown = (tmp_path / "out" / "report.md").read_text()
    assert "mean MAE of handover" in markdown and "| cut_low | - |" in markdown


# ----------------------------------------------------------------------------------------------------------
# a view the pipeline refuses is a failed request, not the end of the run
# ----------------------------------------------------------------------------------------------------------

@pytest.fixture
def sparse(fruit) -> Path:
    """The orange with a second view of 40 points (the pipeline needs 50)."""
    record = json.loads((fruit / "orange.json").read_text())
    with np.load(fruit / record["views"][0]["file"]) as z:
        arrays = dict(z)
    arrays["points"] = arrays["points"][:: len(arrays["points"]) // 40][:40]
    np.savez(fruit / "clouds" / "orange__view1.npz", **arrays)
    record["views"].append({"file": "clouds/orange__view1.npz"})
    write_record(fruit, record)
    return fruit


@pytest.mark.parametrize("argv, measured, view", [
    (["bench", "reconstruct"], "cases", "view1"),
    (["eval", "transfer", "--methods", "icp", "--modes", "class"], "views", 1),
    (["bench", "pipeline"], "requests", "view1"),
])
def test_a_refused_view_is_listed_and_the_others_are_measured(sparse, tmp_path, argv, measured, view):
    code, report = run(argv, sparse, tmp_path)
    assert code == 0
    assert [(f["view"], f["error"]) for f in report["failed"]] == [(view, "too_few_points")]
    assert len(report[measured]) == 1
    assert "too_few_points" in (tmp_path / "out" / "report.md").read_text()


def test_views_sent_without_their_cameras_are_planned_on_an_estimate(fruit, tmp_path):
    code, given = run(["bench", "pipeline"], fruit, tmp_path)
    assert code == 0 and not any("estimate_viewpoint" in r["timings"] for r in given["requests"])
    code, withheld = run(["bench", "pipeline", "--withhold-viewpoint"], fruit, tmp_path)
    assert code == 0 and withheld["withhold_viewpoint"] and len(withheld["requests"]) == 1
    assert withheld["stages"]["estimate_viewpoint"]["median"] > 0.0
    assert "without their cameras" in (tmp_path / "out" / "report.md").read_text()


def test_eval_grasps_counts_a_refused_view_as_no_grasp(sparse, tmp_path):
    code, report = run(["eval", "grasps", "--k-u-sweep", "0.8"], sparse, tmp_path)
    assert code == 0
    refused = [r for r in report["rows"] if r["view"] == "view1"]
    assert [(r["n_grasps"], r["reason_code"]) for r in refused] == [(0, "too_few_points")]
    assert report["overall"]["n"] == 2


def test_a_reference_that_lies_on_the_table_is_prepared_as_it_rests(tmp_path):
    """A banana as the reference of another banana: its record's ``frame.up`` is its body's long axis, while
    it lies on the table in every view. The benchmarks prepare a reference with the up it rests by
    (DatasetObject.rest_up, from its views), as ``eval transfer`` does; with the record's up the reference was
    stood on its end and 2 of the 6 requests' best grasps missed their part."""
    root = tmp_path / "bananas"
    banana = copy_object(root, "ycb_011_banana", "banana", ["handover", "stack"], [0], "reference")
    copy_object(root, "ycb_011_banana", "other_banana", ["handover", "stack"], [0, 1, 2], "test", "banana")
    lying = DatasetObject(root, banana)
    assert abs(lying.up[2]) < 0.1 and lying.rest_up[2] > 0.99  # the body axis is horizontal
    code, report = run(["eval", "grasps", "--k-u-sweep", "0.8"], root, tmp_path)
    assert code == 0 and report["overall"]["n"] == 6
    assert all(r["top1"] for r in report["rows"]), [(r["view"], r["task"]) for r in report["rows"]]


# ----------------------------------------------------------------------------------------------------------
# a malformed folder: exit code 2 and what to fix, before any work
# ----------------------------------------------------------------------------------------------------------

def _edit_record(root: Path, name: str, **changes) -> None:
    record = json.loads((root / f"{name}.json").read_text())
    record.update(changes)
    for key in [k for k, v in changes.items() if v is None]:
        del record[key]
    write_record(root, record)


def _rewrite_npz(path: Path, drop: str | None = None, **arrays) -> None:
    with np.load(path) as z:
        kept = {k: z[k] for k in z.files if k != drop}
    np.savez(path, **{**kept, **arrays})


def _scale_task(root: Path, name: str, task: str, factor: float) -> None:
    tasks = json.loads((root / f"{name}.json").read_text())["tasks"]
    tasks[task]["points"] = (factor * np.asarray(tasks[task]["points"])).tolist()
    _edit_record(root, name, tasks=tasks)


VIEW = Path("clouds") / "orange__view0.npz"
EVALUATIONS = [["eval", "transfer"], ["eval", "grasps"]]
EVERY = [*EVALUATIONS, ["bench", "pipeline"], ["bench", "reconstruct"]]
# (what is wrong, how to break the folder, what the message says, the commands that read it: the ground
# truth is only read by the evaluations)
BREAKAGES = [
    ("unreadable record", lambda r: (r / "orange.json").write_text("{not json"),
     "orange.json is not readable", EVERY),
    ("record without class", lambda r: _edit_record(r, "orange", **{"class": None}), "lacks class", EVERY),
    ("unknown reference", lambda r: _edit_record(r, "orange", reference="pear"), "reference 'pear'", EVERY),
    ("missing view file", lambda r: (r / VIEW).unlink(), "orange__view0.npz, not in", EVERY),
    ("view without camera", lambda r: _rewrite_npz(r / VIEW, drop="T_world_camera"),
     "needs T_world_camera of shape 4 x 4", EVERY),
    ("points not N x 3", lambda r: _rewrite_npz(r / VIEW, points=np.zeros((9, 2))),
     "needs points of shape N x 3, got 9 x 2", EVERY),
    ("task without lengthscale",
     lambda r: _edit_record(r, "apple", tasks={"handover": {"points": [[0, 0, 0]], "values": [1]}}),
     "task 'handover' needs points, values and lengthscale", EVERY),
    ("task in millimetres", lambda r: _scale_task(r, "apple", "handover", 1000.0), "from the surface", EVERY),
    ("ground truth of another mesh",
     lambda r: _rewrite_npz(r / "groundtruth" / "orange.npz", region_stack=np.zeros(10, bool)),
     "region_stack has shape (10,)", EVALUATIONS),
    ("ground truth without a task",
     lambda r: _rewrite_npz(r / "groundtruth" / "orange.npz", drop="function_stack"),
     "lacks function_stack", EVALUATIONS),
]


@pytest.mark.parametrize("mutate, says, argv", [pytest.param(m, s, c, id=f"{b}-{' '.join(c)}")
                                                for b, m, s, cs in BREAKAGES for c in cs])
def test_a_malformed_dataset_is_refused_with_what_to_fix(fruit, tmp_path, capsys, mutate, says, argv):
    mutate(fruit)
    code, report = run(argv, fruit, tmp_path)
    assert code == 2 and report is None
    assert says in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["eval", "transfer"], ["eval", "grasps"], ["bench", "pipeline"]])
def test_a_dataset_without_test_views_is_refused(tmp_path, capsys, argv):
    root = tmp_path / "refs"
    copy_object(root, "ycb_013_apple", "apple", ["handover"], [0], "reference")
    code, report = run(argv, root, tmp_path)
    assert code == 2 and report is None
    assert "test" in capsys.readouterr().err


def test_bench_reconstruct_without_any_view_is_refused(tmp_path, capsys):
    root = tmp_path / "bare"
    copy_object(root, "ycb_013_apple", "apple", ["handover"], [], "reference")
    assert run(["bench", "reconstruct"], root, tmp_path) == (2, None)
    assert "no view to reconstruct" in capsys.readouterr().err


# ----------------------------------------------------------------------------------------------------------
# records as they may come
# ----------------------------------------------------------------------------------------------------------

def test_a_record_with_a_null_frame_stands_up_along_z(tmp_path):
    record = {"object": "x", "class": "c", "role": "test", "mesh": "m.obj", "frame": None}
    obj = DatasetObject(tmp_path, record)
    assert obj.up.tolist() == [0.0, 0.0, 1.0]


def test_a_task_with_a_null_lengthscale_takes_the_default_from_the_objects_size():
    apple = DatasetObject(DEFAULT_DATASET, json.loads((DEFAULT_DATASET / "ycb_013_apple.json").read_text()))
    given = apple.tasks["stack"]
    record = {**apple.record, "tasks": {"stack": {"points": given.points.tolist(),
                                                  "values": given.values.tolist(), "lengthscale": None}}}
    task = DatasetObject(DEFAULT_DATASET, record).tasks["stack"]
    assert task.lengthscale is None
    values = task_function(apple.mesh.vertices, task.points, task.values, task.lengthscale)
    assert np.allclose(values, task_function(apple.mesh.vertices, given.points, given.values,
                                             default_lengthscale(apple.mesh.vertices)))


def test_plan_takes_a_records_only_task_and_explains_one_without_tasks(tmp_path, capsys):
    record = tmp_path / "apple.json"
    record.write_text(json.dumps({"object": "apple", "tasks": {"handover": {"points": [[0, 0, 0]],
                                                                             "values": [1]}}}))
    assert read_task(record, None) == ("handover", {"points": [[0, 0, 0]], "values": [1]})
    demo = Path(__file__).resolve().parent.parent / "data" / "demo" / "mustard_bottle_pour.json"
    name, task = read_task(demo, None)  # the README's example: a task that names its object
    assert name == "pour" and len(task["points"]) == len(task["values"]) > 0
    for content, says in (({"object": "sponge", "class": "sponge"}, "without task definitions"),
                          ({"object": "apple", "tasks": {"stack": {"values": [1]}}}, "needs \"points\"")):
        record.write_text(json.dumps(content))
        code = main(["plan", "--reference", str(tmp_path / "none.obj"), "--task", str(record), "--cloud",
                     str(DEFAULT_DATASET / "clouds" / "ycb_013_apple__view0.npz"),
                     "--out", str(tmp_path / "result.json")])
        assert code == 2 and says in capsys.readouterr().err
