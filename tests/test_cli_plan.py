"""``tigrasp plan``'s command line: numbers as a program prints them, and messages that name the file or
option to fix."""

from __future__ import annotations

import json

import numpy as np
import trimesh

from bench.dataset import DEFAULT_DATASET
from cli import build_parser, main

CLOUD = DEFAULT_DATASET / "clouds" / "ycb_006_mustard_bottle__view0.npz"


def test_negative_numbers_in_exponent_notation_are_numbers():
    """A camera position as Python prints it (-5.551115123125783e-17) is a number, not an option."""
    args = build_parser().parse_args(
        ["plan", "--reference", "r.obj", "--task", "t.json", "--cloud", "c.npz", "--out", "o.json",
         "--viewpoint", "-0.3", "-1e-3", "-5.551115123125783e-17",
         "--support-plane", "0", "-0e-3", "1", "-2."])
    assert args.viewpoint == [[-0.3, -0.001, -5.551115123125783e-17]]
    assert args.support_plane == [0.0, 0.0, 1.0, -2.0]


def _plan(tmp_path, capsys, task: str, *extra: str) -> tuple[int, str]:
    (tmp_path / "task.json").write_text(task)
    code = main(["plan", "--reference", str(tmp_path / "ref.obj"), "--task", str(tmp_path / "task.json"),
                 "--cloud", str(CLOUD), "--support-plane", "0", "0", "1", "0", "--no-cache",
                 "--out", str(tmp_path / "out.json"), *extra])
    return code, capsys.readouterr().out


def test_a_task_file_that_is_not_json_is_named(tmp_path, capsys):
    code, out = _plan(tmp_path, capsys, "{points: [[0, 0, 0]]}")
    assert code == 2 and "task.json is not valid JSON" in out and '"points", "values"' in out


def test_task_points_given_in_millimetres_with_a_millimetre_reference_get_the_hint(tmp_path, capsys):
    """--units mm scales the reference file; the task's points stay metres in its frame."""
    trimesh.creation.icosphere(subdivisions=3, radius=40.0).export(tmp_path / "ref.obj")
    task = json.dumps({"points": [[0.0, 0.0, 40.0]], "values": [1.0]})
    code, out = _plan(tmp_path, capsys, task, "--units", "mm")
    assert code == 2 and "error (point_off_surface)" in out
    assert "--units mm scales the reference file only" in out
    metres = json.dumps({"points": [[0.0, 0.0, 0.04]], "values": [1.0]})
    code, out = _plan(tmp_path, capsys, metres, "--units", "mm")
    assert code == 0, out
    assert np.isfinite(json.loads((tmp_path / "out.json").read_text())["stats"]["graspable_fraction"])
