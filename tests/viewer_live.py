"""Helpers of the viewer's browser tests: a real ``tigrasp serve`` that can be stopped and started again on
its port, headless Chromium pages, and the viser widgets found by their labels."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
from playwright.sync_api import Locator, Page
from playwright.sync_api import TimeoutError as PlaywrightTimeout

ROOT = Path(__file__).resolve().parents[1]
DATASET = ROOT / "data" / "dataset"
TIGRASP = str(Path(sys.executable).with_name("tigrasp"))
CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
    "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run",
]  # fmt: skip
REDIS_URL = "redis://127.0.0.1:6379/0"
UI_TIMEOUT_MS = 90_000  # a software-rendered browser on a busy 2-core machine is slow, never wrong


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_http(url: str, proc: subprocess.Popen, log: Path, seconds: float = 120.0) -> None:
    """Until url answers 200; the process's log in the error when it exits or never does."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"{url} exited with {proc.returncode}:\n{log.read_text()[-3000:]}")
        try:
            if httpx.get(url, timeout=2.0).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.3)
    raise RuntimeError(f"{url} did not come up:\n{log.read_text()[-3000:]}")


class Api:
    """``tigrasp serve`` on a fixed port of its own, SQLite under tmp: stop() and start() again keep its
    database (a restart, as an operator does one). With celery_queue, jobs go to that Redis queue, run by a
    ``tigrasp worker`` only while start_worker() has one running: a job submitted without one stays queued
    for as long as a test needs it to."""

    def __init__(self, tmp: Path, admin_key: str, celery_queue: str | None = None) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.env = {**os.environ, "TIGRASP_ADMIN_KEY": admin_key, "TIGRASP_WORKERS": "1",
                    "TIGRASP_DATABASE_URL": f"sqlite:///{tmp}/tigrasp.db"}  # fmt: skip
        if celery_queue:
            self.env.update(TIGRASP_QUEUE="celery", TIGRASP_CELERY_QUEUE=celery_queue,
                            TIGRASP_REDIS_URL=REDIS_URL)
        self.log = tmp / "serve.log"
        self.proc: subprocess.Popen | None = None
        self.worker: subprocess.Popen | None = None

    def start(self) -> None:
        args = [TIGRASP, "serve", "--port", str(self.port), "--no-demo"]
        self.proc = _spawn(args, self.env, self.log)
        wait_http(f"{self.url}/health", self.proc, self.log)

    def stop(self) -> None:
        _end(self.proc)
        self.proc = None

    def start_worker(self) -> None:
        self.worker = _spawn([TIGRASP, "worker", "--log-level", "WARNING"], self.env, self.log)

    def stop_worker(self) -> None:
        _end(self.worker)
        self.worker = None


def _spawn(args: list[str], env: dict[str, str], log: Path) -> subprocess.Popen:
    return subprocess.Popen(args, env=env, stdout=log.open("a"), stderr=subprocess.STDOUT, cwd=ROOT)


def _end(proc: subprocess.Popen | None) -> None:
    if proc is None:
        return
    proc.terminate()
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def field(page: Page, label: str) -> Locator:
    """A viser text input by its label (its <label for> does not name the input)."""
    return page.locator(
        f'xpath=//label[text()="{label}"]/ancestor::div[contains(@class,"mantine-Flex-root")][1]//input[not(@type="hidden")]'
    )


def choose(page: Page, label: str, option: str, tries: int = 6) -> None:
    """Pick an option of a viser dropdown (a Mantine select) by its label; the list is opened again when a
    click landed while the server replaced its options."""
    for attempt in range(tries):
        page.get_by_role("combobox", name=label).click()
        try:
            page.get_by_role("option", name=option, exact=True).click(timeout=15_000)
            return
        except PlaywrightTimeout:
            if attempt == tries - 1:
                raise
            page.keyboard.press("Escape")


def open_page(context, url: str) -> Page:
    """A new tab on the viewer, at its login panel."""
    page = context.new_page()
    page.set_default_timeout(UI_TIMEOUT_MS)
    page.goto(url)
    page.get_by_role("button", name="Log in").wait_for()
    # The browser's own note that WebGL runs in software covers part of the view: close it.
    page.locator(".mantine-Notification-closeButton").first.click()
    return page


def log_in(page: Page, key: str, shows: str) -> None:
    field(page, "API key").fill(key)
    page.get_by_role("button", name="Log in").click()
    page.get_by_text(shows).first.wait_for()
