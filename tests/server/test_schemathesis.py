"""A bounded schemathesis run against /openapi.json of a live server: no input makes it answer 500.

It runs on PostgreSQL, the stricter store (NUL characters and over-long strings fail there), with NUL
characters in the generated text."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

from tigrasp_live import World, live_server, pg_schema

SCHEMATHESIS = shutil.which("schemathesis") or str(Path(sys.executable).with_name("schemathesis"))


def test_no_input_causes_a_server_error(tmp_path) -> None:
    with pg_schema() as url, live_server(database_url=url, workers=1) as live:
        World(live.url, live.admin_key)  # objects, tasks and keys for the generated requests to meet
        run = subprocess.run(
            [SCHEMATHESIS, "run", f"{live.url}/openapi.json", "--checks", "not_a_server_error",
             "--header", f"X-API-Key: {live.admin_key}", "--max-examples", "12", "--seed", "7",
             "--phases", "examples,coverage,fuzzing", "--workers", "2", "--request-timeout", "60",
             "--generation-allow-x00", "true",
             "--exclude-operation-id", "delete_key_v1_keys__key_id__delete", "--no-color"],
            capture_output=True, text=True, timeout=400, cwd=tmp_path)
    assert run.returncode == 0, run.stdout[-6000:] + run.stderr[-2000:]
