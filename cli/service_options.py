"""What `tigrasp serve`, `tigrasp worker` and `tigrasp viewer` share: flags that override TIGRASP_* settings,
the settings themselves (a wrong value is one line on stderr, not a traceback), logging, and SIGTERM."""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from db.session import Database
    from server.settings import Settings

LOG_LEVELS = ("critical", "error", "warning", "info", "debug")


def apply_overrides(args: argparse.Namespace, flags: dict[str, str]) -> None:
    """Put each given flag (``flags``: attribute name -> environment variable) into the environment, where
    pydantic-settings reads it: the command line wins, in this process and in its children."""
    for flag, variable in flags.items():
        if getattr(args, flag) is not None:
            os.environ[variable] = str(getattr(args, flag))


def configure_logging(level: str) -> None:
    logging.basicConfig(level=level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")


def add_log_level(parser: argparse.ArgumentParser, default: str) -> None:
    parser.add_argument("--log-level", default=default, type=str.lower, choices=LOG_LEVELS)


def load_settings() -> Settings:
    """The TIGRASP_* settings; exits with status 2 naming each wrong variable and why."""
    from pydantic import ValidationError

    from server.settings import Settings

    try:
        return Settings()
    except ValidationError as exc:
        for error in exc.errors(include_url=False):
            name = "TIGRASP_" + "_".join(str(part) for part in error["loc"]).upper()
            given = f" (got {error['input']!r})" if "input" in error and name != "TIGRASP_ADMIN_KEY" else ""
            print(f"tigrasp: {name}: {error['msg'].removeprefix('Value error, ')}{given}", file=sys.stderr)
        raise SystemExit(2) from None


def open_database(url: str) -> Database:
    """The database at ``url``, migrated to the latest schema; exits with status 2 when it cannot be
    reached."""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import OperationalError

    from db.session import Database

    db = Database(url)
    try:
        db.migrate()
    except OperationalError as exc:
        shown = make_url(url).render_as_string(hide_password=True)
        reason = str(exc.orig or exc).strip().splitlines()[0]
        print(f"tigrasp: cannot use the database at {shown}: {reason}", file=sys.stderr)
        raise SystemExit(2) from None
    return db


def interrupt_on_sigterm() -> None:
    """SIGTERM (docker stop, systemd) stops the process as Ctrl-C does: a process that is its container's
    PID 1 gets no default action for it, and would be killed only after the grace period."""
    def interrupt(_signal: int, _frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, interrupt)
