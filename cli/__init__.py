"""The ``tigrasp`` command line: one sub-command per module, each exposing ``add_arguments`` and ``run``."""

from __future__ import annotations

import argparse
import importlib
import sys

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
        ("transfer", "bench.transfer",
         "task-function transfer MAE of default / fm / icp / cpd, self and class; Table I"),
    ],
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tigrasp", description="Task-informed grasping of partial objects")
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
    parser.set_defaults(handler=module.run)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.handler(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
