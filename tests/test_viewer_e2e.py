"""End to end: a real ``tigrasp serve``, a real ``tigrasp viewer`` and a real headless Chromium (playwright).

An annotator logs in, clicks twice on the mug and saves: the API then holds a new task version with those
two points on the mesh surface. A reviewer opens the finished job and approves grasp 0: the API then holds
that review; another recolours the surface by variance (the pixels change), steps to grasp 1 and rejects it.
The annotator overlays the mug's two tasks. A browser that has not logged in sees no object meanwhile.
Screenshots of every step go to test-artifacts/viewer/.
"""

from __future__ import annotations

import json
import os
import re
import secrets
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
from playwright.sync_api import BrowserContext, Page, expect, sync_playwright
from viewer_live import CHROMIUM_ARGS, UI_TIMEOUT_MS, choose, field, free_port, log_in, open_page, wait_http

from client import Job, TigraspClient

ROOT = Path(__file__).resolve().parents[1]
DATASET = ROOT / "data" / "dataset"
ARTIFACTS = ROOT / "test-artifacts" / "viewer"
TIGRASP = str(Path(sys.executable).with_name("tigrasp"))


def _start(args: list[str], env: dict[str, str], log: Path) -> subprocess.Popen:
    return subprocess.Popen(args, env=env, stdout=log.open("w"), stderr=subprocess.STDOUT, cwd=ROOT)


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict]:
    """API + viewer as subprocesses, a mug and a bottle with a task each, a key per role, one grasp job."""
    tmp = tmp_path_factory.mktemp("viewer_e2e")
    admin_key = secrets.token_urlsafe(32)
    env = {
        **os.environ, "TIGRASP_ADMIN_KEY": admin_key, "TIGRASP_DATABASE_URL": f"sqlite:///{tmp}/tigrasp.db",
        "TIGRASP_WORKERS": "1",
    }  # fmt: skip
    api_url = f"http://127.0.0.1:{free_port()}"
    viewer_port = free_port()
    procs = []
    try:
        api_log = tmp / "serve.log"
        procs.append(
            _start([TIGRASP, "serve", "--port", api_url.rsplit(":", 1)[1], "--no-demo"], env, api_log)
        )
        wait_http(f"{api_url}/health", procs[-1], api_log)
        admin = TigraspClient(api_url, admin_key)
        keys = {
            role: admin.create_key(f"e2e-{role}", role).key for role in ("annotator", "reviewer", "robot")
        }
        annotator = TigraspClient(api_url, keys["annotator"])
        objects = {}
        for name, category, task in (
            ("ycb_025_mug", "mug", "handover"),
            ("ycb_006_mustard_bottle", "bottle", "pour"),
        ):
            objects[name] = annotator.upload_object(DATASET / "objects" / f"{name}.obj", name, category)
            definition = json.loads((DATASET / f"{name}.json").read_text())["tasks"][task]
            annotator.put_task(objects[name].id, task, definition["points"], definition["values"],
                               definition["lengthscale"])  # fmt: skip
        # The job to review: the bottle's "pour" from one partial view (a robot's request).
        view = np.load(DATASET / "clouds" / "ycb_006_mustard_bottle__view0.npz")
        robot = TigraspClient(api_url, keys["robot"], timeout=120.0)
        params = {"support_plane": [0, 0, 1, 0], "viewpoint": view["T_world_camera"][:3, 3].tolist()}
        bottle = objects["ycb_006_mustard_bottle"]

        def submit() -> Job:
            return robot.request_grasps(view["points"], "pour", bottle.id, frame_id="world", params=params)

        job = submit()  # it runs while the annotator's tests do; the reviewer's test waits for it
        viewer_log = tmp / "viewer.log"
        viewer_args = [TIGRASP, "viewer", "--api", api_url, "--port", str(viewer_port)]
        procs.append(_start(viewer_args, env, viewer_log))
        wait_http(f"http://127.0.0.1:{viewer_port}", procs[-1], viewer_log)
        yield {"viewer": f"http://127.0.0.1:{viewer_port}", "keys": keys, "admin": admin, "robot": robot,
               "submit": submit, "mug": objects["ycb_025_mug"], "job_id": job.id}  # fmt: skip
    finally:
        for proc in reversed(procs):
            proc.terminate()
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()


@pytest.fixture(scope="module")
def browser(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[BrowserContext, list[str]]]:
    """Headless Chromium with a fresh profile; collects every console error and page error of its pages."""
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    errors: list[str] = []
    with sync_playwright() as p:
        context = p.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("chromium-profile")), executable_path="/usr/bin/chromium",
            args=CHROMIUM_ARGS, headless=True, viewport={"width": 1280, "height": 800},
        )  # fmt: skip
        context.on("page", lambda page: _watch(page, errors))
        yield context, errors
        context.close()


def _watch(page: Page, errors: list[str]) -> None:
    page.on("console", lambda m: m.type == "error" and errors.append(f"{page.url}: {m.text}"))
    page.on("pageerror", lambda e: errors.append(f"{page.url}: {e}"))


def _shot(page: Page, name: str) -> np.ndarray:
    """Screenshot into test-artifacts/viewer/NAME.png; returns its pixels (H, W, 3) uint8."""
    path = ARTIFACTS / f"{name}.png"
    page.screenshot(path=str(path))
    return np.asarray(o3d.io.read_image(str(path)))[..., :3]


def _scene_pixels(image: np.ndarray) -> np.ndarray:
    """The middle of the 3-D view (left of the control panel, away from the corner gizmo)."""
    h, w = image.shape[:2]
    return image[int(0.2 * h) : int(0.8 * h), int(0.15 * w) : int(0.6 * w)]


def _wait_drawn(page: Page, name: str) -> None:
    """Until the 3-D view shows more than its background: the mesh has reached the browser."""
    deadline = time.monotonic() + UI_TIMEOUT_MS / 1000
    while np.ptp(_scene_pixels(_shot(page, name)).reshape(-1, 3), axis=0).max() <= 60:
        if time.monotonic() > deadline:
            raise AssertionError("the 3-D view never showed the object")
        time.sleep(0.5)


def _click_until(page: Page, x: float, y: float, shows: str, tries: int = 5) -> None:
    """Click at (x, y), once the object is drawn, until the panel shows the text. A click is given 15 s to
    show: retried sooner, a slow first click and its retry both landed (two points where one was meant)."""
    _wait_drawn(page, "00_before_click")
    for _ in range(tries):
        page.mouse.click(x, y)
        try:
            page.get_by_text(shows).first.wait_for(timeout=15_000)
            return
        except Exception:  # playwright's TimeoutError: not there yet, click again
            continue
    raise AssertionError(f"clicking at ({x:.0f}, {y:.0f}) never showed {shows!r}")


def _clicked_at(page: Page) -> np.ndarray:
    """The last clicked surface point as the panel shows it, (3,) centimetres."""
    text = page.get_by_text("Clicked (").first.inner_text()
    match = re.search(r"Clicked \(([-\d.]+), ([-\d.]+), ([-\d.]+)\) cm", text)
    assert match, text
    return np.array([float(g) for g in match.groups()])


def _click_until_moved(page: Page, x: float, y: float, before: np.ndarray, tries: int = 20) -> None:
    for _ in range(tries):
        page.mouse.click(x, y)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            if not np.allclose(_clicked_at(page), before):
                return
            time.sleep(0.2)
    raise AssertionError(f"clicking at ({x:.0f}, {y:.0f}) never moved the point from {before} cm")


def _selected_point(page: Page) -> str:
    return page.get_by_role("combobox", name="Selected point").input_value()


@pytest.fixture(scope="module")
def annotator(stack: dict, browser: tuple) -> Iterator[Page]:
    """A tab logged in with the annotator's key (it stays open: the stranger's tab is opened beside it)."""
    page = open_page(browser[0], stack["viewer"])
    _shot(page, "01_login")
    log_in(page, stack["keys"]["annotator"], "Paint a task function")
    yield page
    page.close()


def test_annotator_paints_and_saves_a_task_version(stack: dict, browser: tuple, annotator: Page) -> None:
    page, errors = annotator, browser[1]
    assert page.get_by_text("Review jobs").count() == 0  # an annotator cannot review or approve
    choose(page, "Category", "mug")
    page.get_by_text("ycb_025_mug (mug").wait_for()
    _shot(page, "02_annotator_logged_in")

    box = page.locator("canvas").first.bounding_box()
    cx, cy = box["x"] + 0.5 * box["width"], box["y"] + 0.5 * box["height"]  # the camera looks at the mug
    _click_until(page, cx, cy, "1 points, length-scale")
    page.get_by_text("Clicked (").wait_for()
    assert _selected_point(page).startswith("1:")
    _shot(page, "03_first_point")
    page.mouse.click(cx + 25, cy + 40)
    page.get_by_text("2 points, length-scale").wait_for()
    _shot(page, "04_second_point")
    page.mouse.click(cx - 30, cy + 20)
    page.get_by_text("3 points, length-scale").wait_for()
    page.get_by_role("button", name="Undo").click()  # the third point goes again
    page.get_by_text("2 points, length-scale").wait_for()
    # The next click moves the selected (second) point; deleting it is undone too.
    before = _clicked_at(page)
    choose(page, "A click on the mesh", "Move selected")
    _click_until_moved(page, cx + 10, cy - 35, before)
    moved = _clicked_at(page)
    page.get_by_text("2 points, length-scale").wait_for()
    page.get_by_role("button", name="Delete selected point").click()
    page.get_by_text("1 points, length-scale").wait_for()
    page.get_by_role("button", name="Undo").click()
    page.get_by_text("2 points, length-scale").wait_for()
    page.get_by_role("button", name="Save as new version").click()
    page.get_by_text("Saved grasp v1").first.wait_for()
    _shot(page, "05_saved")

    task = stack["admin"].get_task(stack["mug"].id, "grasp")
    assert task.version == 1 and task.points.shape == (2, 3) and np.allclose(task.values, 1.0)
    V, F = stack["admin"].get_mesh(stack["mug"].id)
    surface = o3d.t.geometry.RaycastingScene()
    surface.add_triangles(o3d.core.Tensor(V, o3d.core.float32), o3d.core.Tensor(F, o3d.core.uint32))
    distance = surface.compute_distance(o3d.core.Tensor(task.points, o3d.core.float32)).numpy()
    assert np.all(distance < 1e-5), distance  # the clicked points lie on the mesh surface
    assert np.linalg.norm(task.points[0] - task.points[1]) > 1e-3  # two distinct clicks
    assert np.allclose(100 * task.points[1], moved, atol=0.06)  # where the move put it (shown in 0.1 cm)
    assert not errors, errors


def test_a_browser_that_has_not_logged_in_sees_no_object(
    stack: dict, browser: tuple, annotator: Page
) -> None:
    context, errors = browser
    # The annotator's tab shows an object; a tab opened beside it, not logged in, shows nothing.
    annotator.get_by_text("vertices, ").first.wait_for()
    stranger = open_page(context, stack["viewer"])
    time.sleep(3.0)  # let the stranger's viewer render whatever it was sent
    stranger_pixels = _scene_pixels(_shot(stranger, "06_not_logged_in"))
    shown_pixels = _scene_pixels(_shot(annotator, "07_logged_in_beside_it"))
    assert stranger.get_by_text("Objects", exact=True).count() == 0
    assert stranger.get_by_text("ycb_").count() == 0
    assert np.ptp(stranger_pixels.reshape(-1, 3), axis=0).max() <= 8  # one flat background colour
    assert np.ptp(shown_pixels.reshape(-1, 3), axis=0).max() > 60  # the object is drawn for the other tab
    log_in(stranger, "not-a-key-" + secrets.token_urlsafe(8), "Login failed")  # a wrong key opens nothing
    assert stranger.get_by_text("Objects", exact=True).count() == 0
    assert not errors, errors
    stranger.close()


def test_reviewer_approves_grasp_zero(stack: dict, browser: tuple) -> None:
    context, errors = browser
    job = stack["robot"].wait(stack["job_id"], timeout=240.0)
    assert job.status == "succeeded" and job.result is not None and job.result.grasps, job
    page = open_page(context, stack["viewer"])
    log_in(page, stack["keys"]["reviewer"], "Review jobs")
    assert page.get_by_text("Paint a task function").count() == 0  # a reviewer cannot paint
    page.get_by_text(f"Grasp 1 of {len(job.result.grasps)}").wait_for()
    assert page.get_by_role("combobox", name="Job").input_value().startswith(f"#{job.id} succeeded")
    # the surface is greyed outside the region the job itself used (region.npy), named with its params
    page.get_by_text(re.compile(r"The job's region \(u > 0\.50, k_u = 0\.80\)")).wait_for()
    time.sleep(2.0)  # the reconstruction and glyphs reach the browser after the panel text
    _shot(page, "08_reviewer_job")
    field(page, "Comment").fill("stable, clear of the handle")
    page.get_by_role("button", name="Approve").click()
    page.get_by_text("approved by").first.wait_for()
    _shot(page, "09_approved")

    reviews = stack["admin"].list_reviews(job.id)
    assert [(r.rank, r.verdict) for r in reviews] == [(0, "approved")]
    assert reviews[0].comment == "stable, clear of the handle"

    # A robot submits another request: it appears in the open list without a reload.
    new = stack["submit"]()
    page.get_by_role("combobox", name="Job").click()
    page.get_by_role("option", name=re.compile(rf"^#{new.id} ")).wait_for()
    _shot(page, "10_new_job_listed")
    page.get_by_role("option", name=re.compile(rf"^#{new.id} ")).click()  # follow it to its end
    expect(page.get_by_role("combobox", name="Job")).to_have_value(
        re.compile(rf"^#{new.id} succeeded"), timeout=UI_TIMEOUT_MS
    )
    page.get_by_text(f"Grasp 1 of {len(stack['robot'].get_job(new.id).result.grasps)}").wait_for()
    assert not errors, errors
    page.close()


def test_reviewer_recolours_steps_and_rejects(stack: dict, browser: tuple) -> None:
    context, errors = browser
    page = open_page(context, stack["viewer"])
    log_in(page, stack["keys"]["reviewer"], "Review jobs")
    page.get_by_text(re.compile(r"Grasp 1 of \d+")).first.wait_for()
    job_id = int(re.match(r"#(\d+) ", page.get_by_role("combobox", name="Job").input_value()).group(1))
    n_grasps = len(stack["robot"].get_job(job_id).result.grasps)
    time.sleep(2.0)  # the reconstruction reaches the browser after the panel text
    by_utility = _scene_pixels(_shot(page, "11_coloured_by_u")).astype(int)
    choose(page, "Colour surface by", "variance")
    time.sleep(3.0)
    by_variance = _scene_pixels(_shot(page, "12_coloured_by_variance")).astype(int)
    changed = np.abs(by_variance - by_utility).max(axis=2) > 40
    assert changed.mean() > 0.02, changed.mean()  # the surface took other colours
    if n_grasps > 1:
        page.get_by_role("button", name="Next").click()
        page.get_by_text(f"Grasp 2 of {n_grasps}").wait_for()
    rank = 1 if n_grasps > 1 else 0
    field(page, "Comment").fill("fingers too close to the cap")
    page.get_by_role("button", name="Reject").click()
    page.get_by_text("rejected by").first.wait_for()
    _shot(page, "13_rejected")
    verdicts = [(r.rank, r.verdict, r.comment) for r in stack["admin"].list_reviews(job_id)]
    assert (rank, "rejected", "fingers too close to the cap") in verdicts
    assert not errors, errors
    page.close()


def test_a_job_without_a_scene_leaves_no_grasp_to_review(stack: dict, browser: tuple) -> None:
    """A cancelled job picked after a succeeded one: the grasps and reviews of the job before are cleared,
    its label does not read as still running, and a verdict is refused instead of landing on a grasp the
    reviewer no longer sees."""
    context, errors = browser
    robot = stack["robot"]
    cancelled = stack["submit"]()
    robot.cancel_job(cancelled.id)
    assert robot.wait(cancelled.id).status == "cancelled"
    shown = robot.wait(stack["job_id"], timeout=240.0)
    n_reviews = len(stack["admin"].list_reviews(shown.id))
    page = open_page(context, stack["viewer"])
    log_in(page, stack["keys"]["reviewer"], "Review jobs")
    choose(page, "Job", f"#{shown.id} succeeded - pour, {len(shown.result.grasps)} grasps")
    page.get_by_text(f"Grasp 1 of {len(shown.result.grasps)}").wait_for()
    choose(page, "Job", f"#{cancelled.id} cancelled")
    page.get_by_text(re.compile(r"^cancelled: ")).first.wait_for()
    expect(page.get_by_text(re.compile(r"Grasp \d+ of \d+"))).to_have_count(0)
    page.get_by_role("button", name="Approve").click()
    page.get_by_text("Nothing to review").first.wait_for()
    assert len(stack["admin"].list_reviews(shown.id)) == n_reviews
    assert not stack["admin"].list_reviews(cancelled.id)
    assert not errors, errors
    page.close()


def test_annotator_overlays_the_tasks(browser: tuple, annotator: Page) -> None:
    """After the save the mug has two tasks (handover and grasp): the overlay colours the mesh by both at once
    and its legend names them."""
    page, errors = annotator, browser[1]
    choose(page, "Colour by", "handover")
    time.sleep(3.0)
    one_task = _scene_pixels(_shot(page, "14_one_task")).astype(int)
    choose(page, "Colour by", "all tasks (overlay)")
    page.get_by_text("Tasks overlaid (grey = 0, colour = 1)").wait_for()
    time.sleep(3.0)
    overlaid = _scene_pixels(_shot(page, "15_tasks_overlaid")).astype(int)
    assert (np.abs(overlaid - one_task).max(axis=2) > 40).mean() > 0.02  # the mesh took other colours
    assert not errors, errors


def test_an_unsaved_draft_waits_on_its_object(browser: tuple, annotator: Page) -> None:
    """Looking at another object does not throw away the draft painted on this one: back on it, the draft
    and its undo stack are as they were; the other object starts with its own empty draft."""
    page, errors = annotator, browser[1]
    choose(page, "Category", "mug")
    page.get_by_text("ycb_025_mug (mug").wait_for()
    page.get_by_role("button", name="Clear draft").click()
    page.get_by_text("Click on the mesh to add points.").wait_for()
    box = page.locator("canvas").first.bounding_box()
    cx, cy = box["x"] + 0.5 * box["width"], box["y"] + 0.5 * box["height"]
    _click_until(page, cx, cy, "1 points, length-scale")
    choose(page, "Category", "bottle")
    page.get_by_text("ycb_006_mustard_bottle (bottle").wait_for()
    page.get_by_text("Click on the mesh to add points.").wait_for()
    choose(page, "Category", "mug")
    page.get_by_text("1 points, length-scale").wait_for()
    page.get_by_role("button", name="Undo").click()  # the click is undone: the draft is empty again
    page.get_by_text("Click on the mesh to add points.").wait_for()
    assert not errors, errors
