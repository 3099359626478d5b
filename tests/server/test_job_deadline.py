"""A worker's own job timeout (server.jobs.execute.deadline): the job is ended in the worker, not only marked
failed by the API's watchdog, and a worker stuck in one long call gives up its process."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from server.jobs.execute import STUCK_EXIT_CODE, JobTimedOut, deadline


def test_a_job_past_its_deadline_is_ended_at_its_next_instruction() -> None:
    start = time.monotonic()
    with pytest.raises(JobTimedOut, match="longer than 0.2 s") as failure, deadline(0.2, grace=30):
        while True:  # a stage that would never end
            sum(range(1000))
    assert failure.value.code == "job_timeout"
    assert time.monotonic() - start < 2.0
    with deadline(0.2, grace=30):  # the timer and the handler are gone once the job is over
        pass
    time.sleep(0.4)


def test_a_worker_stuck_in_one_long_call_exits_for_another_to_take_its_place() -> None:
    """A 2000 x 2000 SVD is one call of several seconds, which the timeout's signal waits for: the process
    exits once the grace is over (its runner or supervisor starts another), long before the call ends."""
    script = ("import numpy as np\n"
              "from server.jobs.execute import deadline\n"
              "matrix = np.random.default_rng(0).random((2000, 2000))\n"
              "with deadline(0.2, grace=0.5):\n"
              "    np.linalg.svd(matrix)\n"
              "print('the call ended first')\n")
    start = time.monotonic()
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == STUCK_EXIT_CODE, done.stderr
    assert "the call ended first" not in done.stdout
    assert time.monotonic() - start < 5.0


def test_an_alarm_set_before_the_deadline_still_comes() -> None:
    """A test runner's (or any caller's) own SIGALRM survives a job's deadline: the earlier one fires in the
    middle, its handler called; a later one is set again for the time it had left."""
    import signal

    fired: list[float] = []
    previous = signal.signal(signal.SIGALRM, lambda signum, frame: fired.append(time.monotonic()))
    try:
        start = time.monotonic()
        signal.setitimer(signal.ITIMER_REAL, 0.1)
        with pytest.raises(JobTimedOut), deadline(0.3, grace=30):
            while True:
                sum(range(1000))
        assert len(fired) == 1 and fired[0] - start < 0.25
        signal.setitimer(signal.ITIMER_REAL, 0.6)
        with deadline(0.2, grace=30):
            time.sleep(0.05)
        time.sleep(0.8)
        assert len(fired) == 2 and 0.5 < fired[1] - start - 0.3 < 0.9
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def test_a_deadline_passes_through_code_that_catches_every_error() -> None:
    """A reader that turns any Exception into its own format error (as the array and cloud readers do) must
    not turn the timeout into an internal error: the job would fail as a bug, not as job_timeout."""
    with pytest.raises(JobTimedOut), deadline(0.2, grace=30):
        while True:
            try:
                sum(range(1000))
            except Exception as exc:
                raise ValueError("unreadable") from exc
