"""`tigrasp serve`, `worker` and `viewer` as a deployment runs them: a wrong setting is one line naming the
variable (not a traceback), and SIGTERM (docker stop) stops them cleanly."""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
import uuid

import pytest
from tigrasp_live import REDIS_URL, TIGRASP

from server.embedded import free_port
from server.settings import Settings


def _serve(tmp_path, env: dict[str, str], *flags: str) -> subprocess.CompletedProcess:
    """`tigrasp serve FLAGS` (--no-demo unless a dataset is given), expected to exit at once."""
    base = {**os.environ, "TIGRASP_DATABASE_URL": f"sqlite:///{tmp_path / 'serve.db'}"}
    demo = () if "--dataset" in flags else ("--no-demo",)
    return subprocess.run([TIGRASP, "serve", *demo, "--port", str(free_port()), *flags],
                          env={**base, **env}, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize(("env", "flags", "says"), [
    ({"TIGRASP_QUEUE": "redis"}, (), "TIGRASP_QUEUE: Input should be 'local' or 'celery' (got 'redis')"),
    ({"TIGRASP_WORKERS": "0"}, (), "TIGRASP_WORKERS: Input should be greater than or equal to 1"),
    ({"TIGRASP_DATABASE_URL": "mysql://u@h/db"}, (), "TIGRASP_DATABASE_URL: expected sqlite:///path or "
                                                      "postgresql+psycopg://user@host/db (got 'mysql://u@h/db')"),
    ({"TIGRASP_DATABASE_URL": "postgresql+psycopg://postgres:secret@127.0.0.1:1/x"}, (),
     "cannot use the database at postgresql+psycopg://postgres:***@127.0.0.1:1/x: connection failed"),
    ({"TIGRASP_REDIS_URL": "notaurl"}, (), "TIGRASP_REDIS_URL: expected redis://host:port/db"),
    ({"TIGRASP_ADMIN_KEY": "short"}, (), "TIGRASP_ADMIN_KEY: the admin key must be at least 16 characters"),
    ({}, ("--dataset", "/nonexistent"), "--dataset /nonexistent holds no reference object records"),
    ({}, ("--log-level", "trace"), "argument --log-level: invalid choice: 'trace'"),
])
def test_a_wrong_setting_is_one_line_naming_it(tmp_path, env, flags, says) -> None:
    done = _serve(tmp_path, env, *flags)
    assert done.returncode == 2 and says in done.stderr, done.stderr[-2000:]
    assert "Traceback" not in done.stderr and ":secret@" not in done.stderr  # nor the password


def test_an_empty_admin_key_is_none() -> None:
    """TIGRASP_ADMIN_KEY= (set but empty) made sha256('') the admin key, which no request can send."""
    assert Settings(admin_key="").admin_key is None and Settings(admin_key="  ").admin_key is None
    assert Settings(admin_key="k" * 16).admin_key.get_secret_value() == "k" * 16


def _stops_cleanly_on_sigterm(command: list[str], env: dict[str, str], ready_lines: int, marker: str) -> None:
    """Start the command, wait for ``ready_lines`` lines of its output holding ``marker``, SIGTERM it."""
    proc = subprocess.Popen(command, env={**os.environ, **env}, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + 120
        while sum(marker in line for line in list(lines)) < ready_lines:
            assert proc.poll() is None and time.monotonic() < deadline, "".join(lines)[-2000:]
            time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0, "".join(lines)[-2000:]  # stopped, not killed by it (-15)
    finally:
        if proc.poll() is None:
            proc.kill()


def test_the_viewer_stops_on_sigterm() -> None:
    _stops_cleanly_on_sigterm([TIGRASP, "viewer", "--api", "http://127.0.0.1:1", "--port", str(free_port())],
                              {}, 1, "tigrasp viewer on")


def test_workers_stop_on_sigterm_and_take_their_children_with_them(tmp_path) -> None:
    env = {"TIGRASP_DATABASE_URL": f"sqlite:///{tmp_path / 'worker.db'}", "TIGRASP_REDIS_URL": REDIS_URL,
           "TIGRASP_CELERY_QUEUE": "tigrasp-sigterm-test-" + uuid.uuid4().hex[:8]}
    _stops_cleanly_on_sigterm([TIGRASP, "worker", "--concurrency", "2", "--log-level", "info"], env, 2,
                              " ready.")


def test_a_worker_without_its_broker_says_so_at_once(tmp_path) -> None:
    """Celery retried an unreachable Redis up to 100 times before giving up."""
    env = {**os.environ, "TIGRASP_DATABASE_URL": f"sqlite:///{tmp_path / 'w.db'}"}
    done = subprocess.run([TIGRASP, "worker", "--redis-url", "redis://127.0.0.1:1/0"], env=env,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "cannot reach Redis at redis://127.0.0.1:1/0" in done.stderr
    assert "Traceback" not in done.stderr
