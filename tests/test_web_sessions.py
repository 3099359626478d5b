"""A viewer tab's session against a real API that changes under it: a double click on Log in, a key revoked
while logged in, the API stopped and started again, two annotators saving the same task, a reviewer who
leaves a running job for another, an admin switching between the object and the job, the number boxes
beside the sliders.

A real ``tigrasp serve`` (SQLite; its jobs on a Redis queue of their own, run by a ``tigrasp worker`` only
while the fixture makes the job to review, so that later ones stay queued as long as a test needs; stopped
and started again by the last test), the viewer in this process (web.app.make_server: its clients' scenes can
be read) and headless Chromium.
"""

from __future__ import annotations

import json
import re
import secrets
import threading
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest
import redis
import viser
from playwright.sync_api import BrowserContext, Page, expect, sync_playwright
from viewer_live import (
    CHROMIUM_ARGS,
    DATASET,
    REDIS_URL,
    UI_TIMEOUT_MS,
    Api,
    choose,
    field,
    free_port,
    log_in,
    open_page,
)

from client import Job, TigraspClient
from web.app import make_server
from web.review import LISTED

BOTTLE = "ycb_006_mustard_bottle"
Tab = Callable[[], Page]  # opens the viewer in a new browser tab


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict]:
    """The API with a key per role (two annotators), the bottle with its 'pour' task, a succeeded job of
    three grasps, and the viewer."""
    tmp = tmp_path_factory.mktemp("web_sessions")
    admin_key = secrets.token_urlsafe(32)
    queue = "tigrasp-viewer-" + secrets.token_hex(4)
    api = Api(tmp, admin_key, celery_queue=queue)
    viewer: viser.ViserServer | None = None
    try:
        api.start()
        api.start_worker()  # for the reference's precomputation and one job; the later jobs stay queued
        admin = TigraspClient(api.url, admin_key)
        keys = {name: admin.create_key(f"sessions-{name}", name.rstrip("2")).key
                for name in ("annotator", "annotator2", "reviewer", "robot")}  # fmt: skip
        annotator = TigraspClient(api.url, keys["annotator"])
        bottle = annotator.upload_object(DATASET / "objects" / f"{BOTTLE}.obj", BOTTLE, "bottle")
        pour = json.loads((DATASET / f"{BOTTLE}.json").read_text())["tasks"]["pour"]
        annotator.put_task(bottle.id, "pour", pour["points"], pour["values"], pour["lengthscale"])
        view = np.load(DATASET / "clouds" / f"{BOTTLE}__view0.npz")
        robot = TigraspClient(api.url, keys["robot"], timeout=120.0)

        def submit(max_grasps: int, every: int = 1) -> Job:
            """A grasp request for the bottle's view (every: of its points, for a quick one)."""
            params = {"support_plane": [0, 0, 1, 0], "viewpoint": view["T_world_camera"][:3, 3].tolist(),
                      "max_grasps": max_grasps}  # fmt: skip
            cloud = view["points"][::every]
            return robot.request_grasps(cloud, "pour", bottle.id, frame_id="world", params=params)

        shown = robot.wait(submit(3).id, timeout=240.0)
        assert shown.status == "succeeded" and shown.result.grasps, shown
        api.stop_worker()
        viewer = make_server(api.url, port=free_port())
        url = f"http://127.0.0.1:{viewer.get_port()}"
        keys["admin"] = admin_key
        yield {"api": api, "admin": admin, "keys": keys, "robot": robot, "submit": submit, "job": shown,
               "bottle": bottle, "viewer": viewer, "url": url}  # fmt: skip
    finally:
        if viewer is not None:
            viewer.stop()
        api.stop_worker()
        api.stop()
        redis.Redis.from_url(REDIS_URL).delete(queue)


@pytest.fixture(scope="module")
def browser(tmp_path_factory: pytest.TempPathFactory) -> Iterator[BrowserContext]:
    expect.set_options(timeout=UI_TIMEOUT_MS)  # what a busy machine's software-rendered browser needs
    with sync_playwright() as p:
        context = p.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("chromium-profile")), executable_path="/usr/bin/chromium",
            args=CHROMIUM_ARGS, headless=True, viewport={"width": 1024, "height": 720},
        )  # fmt: skip
        yield context
        context.close()
    expect.set_options(timeout=5_000)  # playwright's own default, for the modules after this one


@pytest.fixture
def tab(stack: dict, browser: BrowserContext) -> Iterator[Tab]:
    """tab() opens the viewer in a new tab; each is closed after the test, also when it fails (a tab left
    open goes on rendering, and slows every test after it)."""
    opened: list[Page] = []

    def open_tab() -> Page:
        opened.append(open_page(browser, stack["url"]))
        return opened[-1]

    yield open_tab
    for page in opened:
        page.close()


def _client(stack: dict) -> viser.ClientHandle:
    """The viewer's side of the tab opened last."""
    clients = stack["viewer"].get_clients()
    return clients[max(clients)]


def _shown(client: viser.ClientHandle) -> list[str]:
    """The workspaces (scene roots) this client shows."""
    nodes = client.scene._handle_from_node_name
    return [root for root in ("/object", "/job") if root in nodes and nodes[root].visible]


def _threads(name: str) -> int:
    """How many live threads of this process have that name."""
    return sum(t.name == name for t in threading.enumerate())


def test_a_double_click_on_log_in_opens_one_session(stack: dict, tab: Tab) -> None:
    """Both clicks on the Log in button at once: logged in once, with each panel of the role once, and one job
    list reader. (A second click 250 ms later, landing on the Log out button that took its place, is ignored
    within DOUBLE_CLICK_SECONDS of it appearing; not tested here, as on a loaded machine the click's callback
    may run later than that.)"""
    for role in ("admin", "reviewer"):
        page = tab()
        client = _client(stack)
        field(page, "API key").fill(stack["keys"][role])
        page.get_by_role("button", name="Log in").click(click_count=2)
        page.get_by_text("Grasp 1 of", exact=False).first.wait_for()
        time.sleep(3.0)  # whatever a second login would build
        for text in ("Log out", "Review jobs", "Objects"):
            expect(page.get_by_text(text, exact=True)).to_have_count(1)
        expect(page.get_by_text("Logged in as")).to_have_count(1)
        if role == "admin":
            expect(page.get_by_text("Paint a task function", exact=True)).to_have_count(1)
        assert _threads(f"jobs-{client.client_id}") == 1
        page.close()  # before the next: a tab left open goes on rendering


def test_an_admin_shows_the_object_or_the_job(stack: dict, tab: Tab) -> None:
    """An admin logs in on the newest job; the Objects panel names the bottle, which is not on screen, and
    picking it again is no change: "Show" puts it there, and the job back. No verdict while the object is
    shown, as the grasp judged would not be on screen."""
    job = stack["job"]
    page = tab()
    client = _client(stack)
    log_in(page, stack["keys"]["admin"], f"Grasp 1 of {len(job.result.grasps)}")
    assert _shown(client) == ["/job"]
    page.get_by_role("button", name="Reference object").click()
    expect(page.get_by_text(f"{BOTTLE} (bottle")).to_be_visible()
    _until(lambda: _shown(client) == ["/object"])
    page.get_by_role("button", name="Approve").click()
    page.get_by_text("The job is not on screen").first.wait_for()
    assert not stack["admin"].list_reviews(job.id)
    page.get_by_role("button", name="Job", exact=True).click()
    _until(lambda: _shown(client) == ["/job"])
    page.get_by_role("button", name="Approve").click()
    page.get_by_text("approved by").first.wait_for()
    assert [(r.rank, r.verdict) for r in stack["admin"].list_reviews(job.id)] == [(0, "approved")]


def _until(condition, seconds: float = 20.0) -> None:
    """Until condition() holds (the viewer updates its scene on its own threads)."""
    deadline = time.monotonic() + seconds
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError("the condition never held")
        time.sleep(0.2)


def test_a_reviewer_who_leaves_a_running_job_stays_on_the_job_picked(stack: dict, tab: Tab) -> None:
    """A reviewer logs in on the newest job, queued (its events followed), and picks a finished one: when
    the queued job ends, it is not put on screen in place of the one picked (where a verdict would go to
    it)."""
    robot, shown = stack["robot"], stack["job"]
    left = stack["submit"](2)  # no worker runs meanwhile: it stays queued until cancelled
    page = tab()
    log_in(page, stack["keys"]["reviewer"], "Review jobs")
    expect(page.get_by_role("combobox", name="Job")).to_have_value(re.compile(rf"^#{left.id} queued"))
    choose(page, "Job", f"#{shown.id} succeeded - pour, {len(shown.result.grasps)} grasps")
    page.get_by_text(f"Grasp 1 of {len(shown.result.grasps)}").wait_for()
    robot.cancel_job(left.id)  # its stream ends
    assert robot.wait(left.id).status == "cancelled"
    time.sleep(2 * 2.0 + 1.0)  # two polls of the job list, and the stream's end
    expect(page.get_by_role("combobox", name="Job")).to_have_value(re.compile(rf"^#{shown.id} succeeded"))
    expect(page.get_by_text(f"Grasp 1 of {len(shown.result.grasps)}")).to_be_visible()
    expect(page.get_by_text(re.compile(r"^cancelled"))).to_have_count(0)


def test_two_annotators_saving_one_task_do_not_bury_each_other(stack: dict, tab: Tab) -> None:
    """Annotator A has the bottle open (its 'pour' v1) while annotator B saves v2 (another viewer, a script):
    A's "Start from saved version" takes up v2, not the v1 A's tab loaded. B saves v3 meanwhile: A's save
    of a draft started from v2 is refused with word of v3, nothing stored; A's second press, knowing,
    stores v4."""
    admin, bottle = stack["admin"], stack["bottle"]
    other = TigraspClient(stack["api"].url, stack["keys"]["annotator2"])

    def b_saves(version: int) -> int:
        """B drops the last point of the latest version; the number of points B's version has."""
        latest = other.get_task(bottle.id, "pour")
        saved = other.put_task(bottle.id, "pour", latest.points[:-1], latest.values[:-1], latest.lengthscale)
        assert saved.version == version
        return len(saved.points)

    page = tab()
    log_in(page, stack["keys"]["annotator"], f"{BOTTLE} (bottle")
    field(page, "Task name").fill("pour")
    n = b_saves(2)
    page.get_by_role("button", name="Start from saved version").click()
    page.get_by_text(f"{n} points, length-scale").first.wait_for()  # v2's, not v1's
    page.get_by_role("button", name="Delete selected point").click()
    page.get_by_text(f"{n - 1} points, length-scale").first.wait_for()
    b_saves(3)
    page.get_by_role("button", name="Save as new version").click()
    page.get_by_text("Not saved: someone saved pour v3 since you loaded v2").first.wait_for()
    assert admin.get_task(bottle.id, "pour").version == 3  # B's, untouched
    page.get_by_role("button", name="Save as new version").click()
    page.get_by_text("Saved pour v4").first.wait_for()
    stored = admin.get_task(bottle.id, "pour")
    assert stored.version == 4 and len(stored.points) == n - 1  # A's draft


def test_numbers_typed_beside_the_sliders_are_kept_in_range(stack: dict, tab: Tab) -> None:
    """The number box beside a slider takes any number typed (until it loses the focus): a point's value
    stays in [0, 1], where a value of 1.7 went into the draft, its markers and its live function, and the
    length-scale within the slider's 2 to 60 mm."""
    page = tab()
    log_in(page, stack["keys"]["annotator"], f"{BOTTLE} (bottle")
    field(page, "Task name").fill("pour")
    page.get_by_role("button", name="Start from saved version").click()
    page.get_by_text(re.compile(r"^\d+ points, length-scale")).first.wait_for()
    point = page.get_by_role("combobox", name="Selected point")
    for typed, shown in (("1.7", "1.00"), ("-0.5", "0.00")):
        field(page, "Value").fill(typed)
        field(page, "Value").press("Enter")  # the box keeps the focus: no clamping by the browser
        expect(point).to_have_value(re.compile(rf": value {shown}$"))
    lengthscale = page.locator(".mantine-NumberInput-root input").nth(1)  # Value's box, then this one
    lengthscale.fill("500")
    lengthscale.press("Enter")
    page.get_by_text(re.compile(r"points, length-scale 60\.0 mm")).first.wait_for()


def test_a_revoked_key_ends_its_session(stack: dict, tab: Tab) -> None:
    """An administrator deletes the key of a reviewer who is logged in: the tab says so and shows the key
    field again, rather than a panel whose every request now fails."""
    admin = stack["admin"]
    key = admin.create_key("sessions-revoked", "reviewer")
    page = tab()
    log_in(page, key.key, "Review jobs")
    admin.delete_key(key.id)
    page.get_by_text("your key no longer works").first.wait_for()
    expect(page.get_by_role("button", name="Log in")).to_be_visible()
    expect(page.get_by_text("Review jobs", exact=True)).to_have_count(0)


def test_the_job_on_screen_stays_listed_when_newer_ones_push_it_off(stack: dict, tab: Tab) -> None:
    """A reviewer looks at a job while robots submit as many as the list holds: the list goes on naming the
    job on screen (it named the newest while the older one stayed on screen), and the verdict goes to it."""
    shown = stack["job"]
    page = tab()
    log_in(page, stack["keys"]["reviewer"], "Review jobs")
    choose(page, "Job", f"#{shown.id} succeeded - pour, {len(shown.result.grasps)} grasps")
    page.get_by_text(f"Grasp 1 of {len(shown.result.grasps)}").wait_for()
    newer = [stack["submit"](1, every=20) for _ in range(LISTED)]  # queued: no worker runs them
    page.get_by_role("combobox", name="Job").click()
    page.get_by_role("option", name=re.compile(rf"^#{newer[-1].id} ")).wait_for()  # the list has them
    page.keyboard.press("Escape")
    expect(page.get_by_role("combobox", name="Job")).to_have_value(re.compile(rf"^#{shown.id} succeeded"))
    field(page, "Comment").fill("too close to the cap")
    page.get_by_role("button", name="Reject").click()
    page.get_by_text("rejected by").first.wait_for()
    assert (0, "rejected", "too close to the cap") in [
        (r.rank, r.verdict, r.comment) for r in stack["admin"].list_reviews(shown.id)]
    for job in newer:
        stack["robot"].cancel_job(job.id)


def test_an_api_that_goes_away_is_reported_and_the_panels_carry_on(stack: dict, tab: Tab) -> None:
    """The API stops while a reviewer's tab is open: the panel says so (it used to go on showing the job list
    as if it were live); started again, the report goes and the list shows a job submitted since."""
    api = stack["api"]
    page = tab()
    log_in(page, stack["keys"]["reviewer"], "Review jobs")
    api.stop()
    try:
        page.get_by_text("The API is not answering").first.wait_for()
    finally:
        api.start()
    expect(page.get_by_text("The API is not answering")).to_have_count(0)
    new = stack["submit"](1)
    page.get_by_role("combobox", name="Job").click()
    page.get_by_role("option", name=re.compile(rf"^#{new.id} ")).wait_for()
    stack["robot"].cancel_job(new.id)
