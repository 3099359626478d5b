"""The benchmarks' command lines refuse a wrong dataset folder, gripper, method or object name up front."""

from __future__ import annotations

import pytest

from cli import main


@pytest.mark.parametrize("argv, says", [
    (["eval", "grasps", "--gripper", "robotiq"], "invalid choice: 'robotiq'"),
    (["eval", "grasps", "--transfer", "magic"], "invalid choice: 'magic'"),
    (["bench", "pipeline", "--dataset", "/nonexistent"], "not a dataset folder"),
    (["sim", "--gripper", "robotiq"], "invalid choice: 'robotiq'"),
])
def test_bad_arguments_are_refused_with_the_choices(argv, says, tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        main([*argv, "--out", str(tmp_path / "out.json")])
    assert stop.value.code == 2
    assert says in capsys.readouterr().err
    assert not (tmp_path / "out.json").exists()


@pytest.mark.parametrize("argv", [["eval", "transfer"], ["bench", "reconstruct"], ["sim"]])
def test_unknown_objects_are_named_with_the_choices(argv, tmp_path):
    with pytest.raises(SystemExit) as stop:
        main([*argv, "--objects", "ycb_999_nothing", "--out", str(tmp_path / "out.json")])
    assert "ycb_999_nothing" in str(stop.value.code) and "ycb_021_bleach_cleanser" in str(stop.value.code)
    assert not (tmp_path / "out.json").exists()
