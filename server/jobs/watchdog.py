"""The lost-job watchdog: no job stays ``running`` after its worker died, none stays ``queued`` unseen."""

from __future__ import annotations

import logging
import threading

from db.session import Database
from server.jobs import store
from server.jobs.runners import QueueUnavailable, Runner

log = logging.getLogger("tigrasp.jobs")


class Watchdog:
    """Every ``period`` seconds (or at once after ``kick()``): requeue or fail jobs of dead workers, and hand
    the runner the queued jobs it does not know (after a restart or a broken pool)."""

    def __init__(self, db: Database, runner: Runner, period: float, stale_after: float,
                 timeout: float) -> None:
        self.db, self.runner, self.period = db, runner, period
        self.stale_after, self.timeout = stale_after, timeout
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="tigrasp-watchdog", daemon=True)

    def sweep(self, resubmit_all: bool = False) -> list[int]:
        """One pass; returns the ids handed to the runner."""
        requeued = store.recover(self.db, self.stale_after, self.timeout, self.runner.spared())
        queued = store.queued_ids(self.db)
        ids = queued if resubmit_all else sorted(set(requeued) | set(self.runner.orphans(queued)))
        for job_id in ids:
            try:
                self.runner.submit(job_id)
            except QueueUnavailable as exc:
                log.error("cannot resubmit job %s: %s", job_id, exc)
                break
        return ids

    def kick(self) -> None:
        self._wake.set()

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=5)

    def _loop(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(self.period)
            self._wake.clear()
            if self._stop.is_set():
                return
            try:
                self.sweep()
            except Exception:  # a database hiccup must not end the watchdog
                log.exception("watchdog sweep failed")
