"""The benchmarks' command lines refuse a wrong dataset folder, gripper, method, object name, option value
or output path up front."""

from __future__ import annotations

import argparse

import pytest

from bench.arguments import add_objects
from cli import main


@pytest.mark.parametrize("argv, says", [
    (["eval", "grasps", "--gripper", "robotiq"], "invalid choice: 'robotiq'"),
    (["eval", "grasps", "--transfer", "magic"], "invalid choice: 'magic'"),
    (["bench", "pipeline", "--dataset", "/nonexistent"], "not a dataset folder"),
    (["sim", "--gripper", "robotiq"], "invalid choice: 'robotiq'"),
    (["sim", "--trials", "0"], "--trials must be at least 1"),
    (["eval", "grasps", "--k-u", "2"], "--k-u must be in [0, 1]"),
    (["eval", "grasps", "--epsilon", "1"], "--epsilon must be in [0, 1)"),
    (["eval", "grasps", "--k-u-sweep", "a,b"], "--k-u-sweep must be comma-separated numbers"),
    (["eval", "grasps", "--limit", "0"], "--limit must be at least 1"),
    (["bench", "service", "--clients", "0"], "--clients must be comma-separated positive integers"),
    (["bench", "service", "--requests", "-5"], "--requests must be at least 0"),
    (["eval", "novel", "--objects-per-class", "1,2"], "4 comma-separated counts"),
    (["eval", "novel", "--objects-per-class", "1,-1,0,0"], "non-negative"),
    (["eval", "novel", "--objects-per-class", "0,0,0,0"], "not all 0"),
    (["eval", "novel", "--objects-per-class", "a,b,c,d"], "such as 12,10,7,7"),
    (["eval", "novel", "--views", "0"], "--views: must be an integer in [1, 20]"),
    (["eval", "grasps", "--max-views", "0"], "--max-views: must be an integer in [1, 20]"),
    (["eval", "novel", "--elevation", "60,20"], "0 <= LO <= HI <= 89"),
    (["eval", "novel", "--elevation", "90"], "such as 20,60"),
    (["eval", "novel", "--gripper", "robotiq"], "invalid choice: 'robotiq'"),
    (["eval", "novel", "--dataset", "/nonexistent"], "not a dataset folder"),
])
def test_bad_arguments_are_refused_with_the_choices(argv, says, tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        main([*argv, "--out", str(tmp_path / "out.json")])
    assert stop.value.code == 2
    assert says in capsys.readouterr().err
    assert not (tmp_path / "out.json").exists()


@pytest.mark.parametrize("command", [["eval", "grasps"], ["eval", "novel"]])
def test_withheld_cameras_and_more_views_are_refused_together(command, tmp_path, capsys):
    out = tmp_path / "out.json"
    assert main([*command, "--withhold-viewpoint", "--max-views", "2", "--out", str(out)]) == 2
    assert "give it without --max-views" in capsys.readouterr().out
    assert not out.exists()


@pytest.mark.parametrize("argv", [["eval", "transfer"], ["bench", "reconstruct"], ["sim"]])
def test_unknown_objects_are_named_with_the_choices(argv, tmp_path, capsys):
    """Exit status 2, as for any bad option (it was 1, a failure of the run)."""
    assert main([*argv, "--objects", "ycb_999_nothing", "--out", str(tmp_path / "out.json")]) == 2
    said = capsys.readouterr().err
    assert "ycb_999_nothing" in said and "ycb_021_bleach_cleanser" in said
    assert not (tmp_path / "out.json").exists()


def test_objects_are_named_with_spaces_or_commas(tmp_path, capsys):
    parser = argparse.ArgumentParser()
    add_objects(parser, "test objects")
    assert parser.parse_args(["--objects", "ycb_014_lemon,ycb_017_orange", "ycb_025_mug"]).objects == [
        "ycb_014_lemon", "ycb_017_orange", "ycb_025_mug"]
    assert parser.parse_args([]).objects is None
    # the list reaches the command whole: both names are checked
    assert main(["eval", "transfer", "--objects", "ycb_014_lemon,ycb_999_nothing",
                 "--out", str(tmp_path / "o.json")]) == 2
    assert capsys.readouterr().err.startswith("error: not test objects of the dataset: ycb_999_nothing;")


@pytest.mark.parametrize("argv", [["eval", "grasps"], ["bench", "pipeline"], ["sim"], ["bench", "service"]])
def test_an_output_that_cannot_be_written_is_refused_before_any_work(argv, tmp_path, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    for out, says in ((blocker / "report.json", "cannot make the folder"), (tmp_path, "is a folder")):
        with pytest.raises(SystemExit) as stop:
            main([*argv, "--out", str(out)])
        assert stop.value.code == 2
        assert says in capsys.readouterr().err
    assert blocker.read_text() == "not a folder"


def test_a_writable_output_is_left_as_it_was(tmp_path):
    from bench.arguments import output_file

    fresh = tmp_path / "new" / "report.json"
    assert output_file(str(fresh)) == fresh and not fresh.exists() and fresh.parent.is_dir()
    kept = tmp_path / "old.json"
    kept.write_text("{}")
    assert output_file(str(kept)) == kept and kept.read_text() == "{}"


@pytest.mark.parametrize("argv, says", [
    (["--object", "ycb_999_nothing"], "ycb_021_bleach_cleanser"),
    (["--task", "juggle"], "choose from handover, open, pour"),
    (["--object", "ycb_026_sponge"], "the class has no reference"),
])
def test_the_service_benchmark_names_a_wrong_object_or_task(argv, says, capsys):
    assert main(["bench", "service", *argv]) == 2
    assert says in capsys.readouterr().err
