"""What `tigrasp serve` and `tigrasp worker` share: flags that override TIGRASP_* settings, and logging."""

from __future__ import annotations

import argparse
import logging
import os


def apply_overrides(args: argparse.Namespace, flags: dict[str, str]) -> None:
    """Put each given flag (``flags``: attribute name -> environment variable) into the environment, where
    pydantic-settings reads it: the command line wins, in this process and in its children."""
    for flag, variable in flags.items():
        if getattr(args, flag) is not None:
            os.environ[variable] = str(getattr(args, flag))


def configure_logging(level: str) -> None:
    logging.basicConfig(level=level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
