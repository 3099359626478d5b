"""The ``tigrasp`` command line: one sub-command per module, each exposing ``add_arguments`` and ``run``."""

from __future__ import annotations

import argparse
import importlib
import re
import sys

from bench.errors import DatasetError

# (command, module, help). A module defines add_arguments(parser) and run(args) -> int.
COMMANDS: list[tuple[str, str, str]] = [
    ("reconstruct", "cli.reconstruct", "closed mesh (GPIS) from one partial point cloud"),
    ("serve", "cli.serve", "the REST API with its job runner (loads the demo references when empty)"),
    ("worker", "cli.worker", "Celery worker(s) taking grasp jobs from Redis"),
    ("viewer", "cli.viewer", "browser viewer: log in, paint task functions, review grasp jobs"),
    ("plan", "cli.plan", "task-informed grasps on one partial cloud (reference mesh + task definition)"),
    ("sim", "sim.cli", "PyBullet lift / rotate / shake trials of task-informed grasps, per class"),
]

# Grouped commands: `tigrasp bench NAME`, `tigrasp eval NAME`.
GROUPS: dict[str, list[tuple[str, str, str]]] = {
    "bench": [
        ("reconstruct", "bench.reconstruct", "GPIS speed and Chamfer distance on every dataset view"),
        ("pipeline", "bench.pipeline", "end-to-end plan_grasps speed per stage on every test view"),
        ("service", "bench.service", "REST service req/s and latency for 1, 4, 16 clients; overhead"),
    ],
    "eval": [
        ("grasps", "bench.grasps", "part success of top-1 / top-5 grasps, no-grasp rate, K_u sweep"),
        ("novel", "bench.novel",
         "part success on procedural bottles, mugs, cups and fruit not in the dataset (generalisation)"),
        ("transfer", "bench.transfer",
         "task-function transfer MAE of default / fm / icp / cpd, self and class; Table I"),
    ],
}


class Parser(argparse.ArgumentParser):
    """argparse that takes ``-1e-3`` for a number, as it takes ``-0.001``: its own pattern knows neither an
    exponent nor ``-1.``, and read them as options (``--viewpoint -0.3 -1e-3 0.35``: "expected 3
    arguments"). Sub-command parsers are made of the same class."""

    def __init__(self, *args, **kwargs) -> None:  # noqa: ANN002, ANN003 (argparse's own signature)
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="tigrasp", description="Task-informed grasping of partial objects")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, module, help_text in COMMANDS:
        cmd = sub.add_parser(name, help=help_text, description=help_text)
        _attach(cmd, module)
    for group, entries in GROUPS.items():
        group_parser = sub.add_parser(group, help=f"{group} commands")
        group_sub = group_parser.add_subparsers(dest=f"{group}_command", required=True)
        for name, module, help_text in entries:
            _attach(group_sub.add_parser(name, help=help_text, description=help_text), module)
    return parser


def _attach(parser: argparse.ArgumentParser, module_name: str) -> None:
    module = importlib.import_module(module_name)
    module.add_arguments(parser)
    parser.set_defaults(handler=module.run, parser=parser)


def _numbers(text: str, kind: type) -> list:
    return [kind(v) for v in str(text).split(",") if v.strip()]


def check_arguments(args: argparse.Namespace) -> str | None:
    """What is wrong with the shared options of the commands (``--limit``, ``--k-u``, ``--epsilon``,
    ``--k-u-sweep``, ``--clients``, ``--requests``, ``--workers``, ``--concurrency``, ``--seed``, ``--port``),
    or None: refused before any work."""
    limit, k_u, epsilon = (getattr(args, name, None) for name in ("limit", "k_u", "epsilon"))
    if limit is not None and limit < 1:
        return f"--limit must be at least 1, got {limit}"
    for name, value, closed in (("--k-u", k_u, True), ("--epsilon", epsilon, False)):
        if value is not None and not (0.0 <= value <= 1.0 if closed else 0.0 <= value < 1.0):
            return f"{name} must be in [0, 1{']' if closed else ')'}, got {value}"
    checks = (("k_u_sweep", "--k-u-sweep", float, lambda v: 0.0 <= v <= 1.0, "numbers in [0, 1]"),
              ("clients", "--clients", int, lambda v: v >= 1, "positive integers"))
    for attr, flag, kind, ok, what in checks:
        text = getattr(args, attr, None)
        if text is None:
            continue
        try:
            values = _numbers(text, kind)
        except ValueError:
            values = []
        if not values or not all(ok(v) for v in values):
            return f"{flag} must be comma-separated {what}, got {text!r}"
    for attr, low in (("requests", 0), ("workers", 1), ("concurrency", 1), ("seed", 0), ("trials", 1)):
        value = getattr(args, attr, None)
        if isinstance(value, int) and value < low:
            return f"--{attr} must be at least {low}, got {value}"
    port = getattr(args, "port", None)
    if isinstance(port, int) and not 1 <= port <= 65535:
        return f"--port must be 1 to 65535, got {port}"
    return None


def main(argv: list[str] | None = None) -> int:
    """Run one command; its exit code (2: bad options, or a dataset folder not in the documented format)."""
    args = build_parser().parse_args(argv)
    problem = check_arguments(args)
    if problem:
        args.parser.error(problem)
    try:
        return int(args.handler(args) or 0)
    except DatasetError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C: stopped as asked, not a failure to show a traceback for
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
