"""``tigrasp``'s command line: numbers as a program prints them, messages that name the file or option to fix
(on stderr), options out of range refused before any work, Ctrl-C without a traceback."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from bench.dataset import DEFAULT_DATASET
from cli import build_parser, main
from client.models import Result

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
    printed = capsys.readouterr()
    return code, printed.out + printed.err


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
    written = json.loads((tmp_path / "out.json").read_text())
    assert np.isfinite(written["stats"]["graspable_fraction"])
    result = Result.from_dict(written)  # the API.md Result, as the client reads it
    assert result.reference_object_id is None and len(result.grasps) == len(written["grasps"])
    (tmp_path / "task.json").write_text("{")
    code = main(["plan", "--reference", str(tmp_path / "ref.obj"), "--task", str(tmp_path / "task.json"),
                 "--cloud", str(CLOUD), "--units", "mm", "--out", str(tmp_path / "out.json")])
    printed = capsys.readouterr()
    assert code == 2 and printed.out == "" and "task.json is not valid JSON" in printed.err  # errors: stderr


@pytest.mark.parametrize(("argv", "says"), [
    (["sim", "--seed", "-1", "--out", "unused.json"], "--seed must be at least 0"),
    (["serve", "--port", "99999"], "--port must be 1 to 65535"),
    (["viewer", "--api", "http://127.0.0.1:1", "--port", "0"], "--port must be 1 to 65535"),
    (["worker", "--concurrency", "0"], "--concurrency must be at least 1"),
])
def test_out_of_range_options_are_refused_before_any_work(argv, says, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2 and says in capsys.readouterr().err


def test_ctrl_c_stops_a_command_without_a_traceback(tmp_path, capsys, monkeypatch):
    import cli.plan

    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli.plan, "run", interrupted)  # as if Ctrl-C came while it ran
    code = main(["plan", "--reference", "r.obj", "--task", "t.json", "--cloud", "c.npz", "--out", "o.json"])
    printed = capsys.readouterr()
    assert code == 130 and printed.err.strip() == "interrupted" and "Traceback" not in printed.out
