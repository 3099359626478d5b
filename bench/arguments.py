"""Command-line arguments shared by the benchmarks, validated where they are read: a wrong value stops the
command with a message that says what to give instead, before any work is done."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

from bench.errors import DatasetError


def dataset_folder(value: str) -> Path:
    """argparse type of --dataset: a folder holding the dataset's index.json."""
    path = Path(value)
    if not (path / "index.json").is_file():
        raise argparse.ArgumentTypeError(f"{value} is not a dataset folder (it has no index.json)")
    return path


def output_file(value: str) -> Path:
    """argparse type of --out: a file path whose folder exists or can be made, and can be written to, so that
    minutes of measuring are not lost to a typo in the path at the end."""
    path = Path(value)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{value} is a folder: give a file name such as "
                                         f"{path / 'report.json'}")
    folder = path.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise argparse.ArgumentTypeError(f"cannot make the folder of {value}: {exc.strerror}") from exc
    existed = path.exists()
    try:
        with path.open("a"):
            pass
    except OSError as exc:
        raise argparse.ArgumentTypeError(f"cannot write {value}: {exc.strerror}") from exc
    if not existed:
        path.unlink()
    return path


def gripper_names() -> list[str]:
    """The choices of --gripper."""
    from pipeline.grippers import GRIPPERS

    return list(GRIPPERS)


def check_parser(description: str) -> argparse.ArgumentParser:
    """The parser of a scripts/ check: its module docstring as the help, --dataset (the project's by default)
    and --gripper."""
    from bench.dataset import DEFAULT_DATASET

    parser = argparse.ArgumentParser(description=description,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", type=dataset_folder, default=DEFAULT_DATASET, help="dataset folder")
    parser.add_argument("--gripper", default="pg70", choices=gripper_names(), help="pg70 is the paper's")
    return parser


def run_check(main: Callable[[], object]) -> None:
    """Run a scripts/ check's main: a DatasetError (a bad dataset folder, an unknown --objects name) is one
    line on stderr and exit status 2, as from tigrasp."""
    try:
        main()
    except DatasetError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None


def pick_objects(objects: list, names: list[str] | None, what: str = "objects") -> list:
    """The objects (DatasetObject-like, with .name) whose names are given, all of them when none is;
    DatasetError (exit status 2, as for any bad option) naming the unknown names and the choices."""
    if not names:
        return objects
    known = {o.name for o in objects}
    unknown = [n for n in names if n not in known]
    if unknown:
        raise DatasetError(f"not {what} of the dataset: {', '.join(unknown)}; choose from "
                           f"{', '.join(sorted(known))}")
    return [o for o in objects if o.name in set(names)]


class _Names(argparse.Action):
    """A list option that takes its names separated by spaces or commas (as --methods takes its list)."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values,
                 option_string: str | None = None) -> None:
        setattr(namespace, self.dest, [name for value in values for name in value.split(",") if name])


def add_objects(parser: argparse.ArgumentParser, what: str) -> None:
    """--objects NAME [NAME ...] (or NAME,NAME): only these objects (default: all of them)."""
    parser.add_argument("--objects", nargs="*", default=None, action=_Names,
                        help=f"only these {what}, separated by spaces or commas (default: all)")


def add_pair_views(parser: argparse.ArgumentParser) -> None:
    """--pair-views: each view together with the object's next one (bench.dataset.paired_views)."""
    parser.add_argument("--pair-views", action="store_true",
                        help="each view together with the object's next view, moved into its frame, as one "
                             "request of two views (the paper's dual views)")


def add_withhold_viewpoint(parser: argparse.ArgumentParser) -> None:
    """--withhold-viewpoint: requests without the camera position (bench.dataset.View.camera_withheld)."""
    parser.add_argument("--withhold-viewpoint", action="store_true",
                        help="send each view without its camera position, as a robot that does not know it "
                             "(the pipeline estimates one: pipeline.viewpoint)")


def withheld_with_more_views(args: argparse.Namespace) -> str | None:
    """What is wrong with --withhold-viewpoint next to --max-views above 1, or None."""
    if args.withhold_viewpoint and args.max_views > 1:
        return ("--withhold-viewpoint: a robot that does not send its camera sends no next views' either: "
                "give it without --max-views")
    return None


def withheld(views: list, withhold: bool) -> list:
    """The views (bench.dataset.View) with their cameras withheld from the requests, when withhold."""
    import dataclasses

    return [dataclasses.replace(v, camera_withheld=True) for v in views] if withhold else views


def withheld_cases(cases: list, withhold: bool) -> list:
    """The cases (bench.cases.Case: a view each) with their views' cameras withheld, when withhold."""
    import dataclasses

    views = withheld([case.view for case in cases], withhold)
    return [dataclasses.replace(case, view=view) for case, view in zip(cases, views, strict=True)]


def view_count(value: str) -> int:
    """argparse type of --views and --max-views: an integer in [1, 20]."""
    try:
        n = int(value)
    except ValueError:
        n = 0
    if not 1 <= n <= 20:
        raise argparse.ArgumentTypeError(f"must be an integer in [1, 20], got {value!r}")
    return n
