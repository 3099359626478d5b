"""Review panel: the live list of grasp jobs, one job's scene, and verdicts on its grasps.

Story: a background thread polls the job list, so jobs appear as robots submit them; a running job's progress
follows its Server-Sent Events stream. Selecting a finished job fetches its artifacts and draws, under
``/job`` in this client's scene, the observed cloud, the reconstruction coloured by g, the variance or u, the
graspable region the job used (``region.npy``, its epsilon and k_u from the Result's params; a what-if epsilon
on u is a choice), the cameras, the table the hand was kept above, and the ranked grasps as glyphs of the
job's gripper, to size. The reviewer steps through
the grasps and approves or rejects each with a comment (stored through the reviews API).
"""

from __future__ import annotations

import threading

import httpx
import numpy as np

from client import ApiError, Job
from web.colormap import NEUTRAL, colorbar_html, viridis
from web.jobnotes import (
    DEFAULT_EPSILON,
    JOB_REGION,
    NO_REGION,
    WHAT_IF,
    job_cameras,
    job_support_plane,
    pose_warning,
    reference_note,
    region_rule,
    shown_region,
    table_note,
    timings_markdown,
)
from web.scene import (
    SceneDataError,
    aim_camera,
    fresh_group,
    read_npy,
    read_ply_mesh,
    show_camera,
    show_grasps,
    show_mesh,
    show_points,
    show_support_plane,
)
from web.session import Quiet, Session

FIELDS = {"u (utility)": "utility.npy", "g (task value)": "task_values.npy", "variance": "variance.npy"}
POLL_SECONDS = 2.0
LISTED = 50  # the newest jobs listed
NO_JOBS = "(no jobs yet)"
NO_GRASPS = "(no grasps)"


def job_label(job: Job) -> str:
    """How a job reads in the list: id, status, and for a result its task and grasp count."""
    label = f"#{job.id} {job.status}"
    if job.result is not None:
        label += f" - {job.result.task}, {len(job.result.grasps)} grasps"
    elif job.done:  # failed or cancelled: the stage it stopped at would read as still running
        label += f" - {job.error['code']}" if job.status == "failed" and job.error else ""
    elif job.stage:
        label += f" - {job.stage} {100 * job.progress:.0f}%"
    return label


def labelled_job_id(label: str) -> int | None:
    """The id a list label starts with (``#12 running - ...``); None for the placeholder."""
    head = label.split(" ", 1)[0]
    return int(head[1:]) if head.startswith("#") and head[1:].isdigit() else None


class ReviewPanel:
    """The Jobs folder of a reviewer (or admin)."""

    def __init__(self, session: Session) -> None:
        self.session = session
        self.quiet = Quiet()
        self.jobs: dict[int, Job] = {}  # the listed jobs by id
        self.job: Job | None = None
        self.fields: dict[str, np.ndarray] = {}
        self.vertices = np.zeros((0, 3))
        self.faces = np.zeros((0, 3), dtype=np.int64)
        self.index = 0
        self.observed = np.zeros((0, 3))
        self.following: tuple[int, object] | None = None  # the job whose stream is read, its reader's token

        gui = session.client.gui
        with gui.add_folder("Review jobs"):
            self.job_list = gui.add_dropdown("Job", [NO_JOBS])
            self.progress = gui.add_progress_bar(0.0, animated=False)
            self.state = gui.add_markdown("")
            with gui.add_folder("Display"):
                self.color_by = gui.add_dropdown("Colour surface by", list(FIELDS))
                self.region = gui.add_dropdown("Grey out", [JOB_REGION, WHAT_IF, NO_REGION])
                self.epsilon = gui.add_slider(
                    "What-if epsilon", 0.0, 0.99, 0.01, DEFAULT_EPSILON, disabled=True
                )
                self.cloud = gui.add_checkbox("Observed cloud", True)
                self.legend = gui.add_html("")
            with gui.add_folder("Grasps"):
                self.grasp_list = gui.add_dropdown("Grasp (rank, score)", [NO_GRASPS])
                self.step = gui.add_button_group("Step", ["Previous", "Next"])
                self.grasp_info = gui.add_markdown("")
                self.comment = gui.add_text("Comment", "")
                self.verdict = gui.add_button_group("Verdict", ["Approve", "Reject"])
                self.reviews = gui.add_markdown("")
            with gui.add_folder("Stage timings", expand_by_default=False):
                self.timings = gui.add_markdown("")
        self.job_list.on_update(lambda _: self.quiet or self.select(labelled_job_id(self.job_list.value)))
        for widget in (self.color_by, self.region, self.epsilon, self.cloud):
            widget.on_update(lambda _: self.quiet or self.draw())
        self.step.on_click(lambda _: self.move(-1 if self.step.value == "Previous" else 1))
        self.grasp_list.on_update(lambda _: self.quiet or self._pick())
        self.verdict.on_click(
            lambda _: self.review("approved" if self.verdict.value == "Approve" else "rejected")
        )
        self.refresh_jobs()
        threading.Thread(target=self._poll, name=f"jobs-{session.client.client_id}", daemon=True).start()

    # -- the live list ------------------------------------------------------------------------------------

    def _poll(self) -> None:
        while not self.session.closed.wait(POLL_SECONDS):
            try:
                self.refresh_jobs()
            except (ApiError, httpx.HTTPError):  # the API restarting (the login panel says so): next tick
                continue
            except RuntimeError:  # a logout closed its client mid-request: the loop ends
                if not self.session.closed.is_set():
                    raise

    def refresh_jobs(self) -> None:
        """Refill the job list (newest first), keeping the selection; show the newest job if none is shown,
        and re-show the shown one when its status changed (it finished)."""
        jobs = sorted(self.session.api.list_jobs(limit=LISTED), key=lambda j: -j.id)
        with self.session.lock:
            shown = self.job
            # The job on screen stays listed when newer ones push it off: the list would name another.
            if shown is not None and all(j.id != shown.id for j in jobs):
                jobs.append(shown)
            self.jobs = {j.id: j for j in jobs}
            options = [job_label(j) for j in jobs] or [NO_JOBS]
            current = self.jobs.get(shown.id) if shown is not None else None
            # A choice made in the browser can arrive after a refresh and name a label that is gone: the
            # list then shows the shown job's current label again.
            if tuple(options) != self.job_list.options or self.job_list.value not in options:
                with self.quiet:
                    self.job_list.options = options
                    self.job_list.value = job_label(current) if current is not None else options[0]
            if shown is None and jobs:
                self.select(jobs[0].id)
            elif current is not None and current.status != shown.status:
                if self.session.workspace == "/job":  # not while an admin is painting meanwhile
                    self.select(current.id)

    def _follow(self, token: tuple[int, object]) -> None:
        """Read a running job's event stream into the progress bar; reload the job when it is done. Stops
        as soon as another job is shown (select gives following another token)."""
        job_id = token[0]
        try:
            for event in self.session.api.events(job_id):
                with self.session.lock:
                    if self.session.closed.is_set() or self.following is not token:
                        return
                    if event.event == "stage":
                        self.progress.value = 100.0 * float(event.data.get("progress", 0.0))
                        self.state.content = f"Running: **{event.data.get('stage')}**"
        except (ApiError, httpx.HTTPError) as exc:
            with self.session.lock:
                if self.following is token and not self.session.closed.is_set():
                    self.following = None  # showing the job again reads its stream again
                    self.state.content = f"Lost the event stream ({exc}); the list keeps polling."
            return
        with self.session.lock:
            if self.following is not token:
                return
            self.following = None
            if self.session.workspace == "/job":  # not while an admin paints meanwhile
                self.select(job_id)

    # -- one job ------------------------------------------------------------------------------------------

    def select(self, job_id: int | None) -> None:
        """Show that listed job: progress while it runs, its whole scene once it has a result."""
        if job_id not in self.jobs:
            return
        api = self.session.api
        try:
            job = api.get_job(job_id)
        except ApiError as exc:
            with self.session.lock:
                self.job, self.following = None, None
                self._show_nothing(f"**Cannot load job {job_id}:** {exc.message}")
            return
        with self.session.lock:
            self.job, self.index, self.fields = job, 0, {}
            self.session.focus("/job")
            self.timings.content = timings_markdown(job.timings)
            self.progress.value = 100.0 * job.progress if not job.done else 100.0
            # Only the job shown is followed: a stream still read for one shown before would write its
            # progress over this job's state and, once it ended, put that job on screen in this one's place.
            if job.done:
                self.following = None
            elif self.following is None or self.following[0] != job.id:
                self.following = (job.id, object())
                threading.Thread(target=self._follow, args=(self.following,), daemon=True).start()
            if not job.done:
                self._show_nothing(f"{job.status}: **{job.stage or 'waiting'}**")
                return
            if job.status != "succeeded" or job.result is None:
                message = (job.error or {}).get("message") or "ended without a result"
                self._show_nothing(f"**{job.status}**: {message}")
                return
            try:
                files = api.get_artifacts(job.id)
                needed = ("reconstruction.ply", "observed.npy", *FIELDS.values())
                missing = [k for k in needed if k not in files]
                if missing:
                    raise SceneDataError("missing_artifact", f"the job has no {', '.join(missing)}")
                self.vertices, self.faces = read_ply_mesh(files["reconstruction.ply"])
                n = len(self.vertices)
                self.fields = {k: read_npy(files[k], k, (n,)) for k in FIELDS.values()}
                if "region.npy" in files:
                    self.fields["region.npy"] = read_npy(files["region.npy"], "region.npy", (n,), bool)
                observed = read_npy(files["observed.npy"], "observed.npy", (None, None))
            except (ApiError, SceneDataError) as exc:
                self._show_nothing(f"**Cannot show job {job.id}:** {exc}")
                return
            self.observed = observed[:, :3]
            result = job.result
            stats, params = result.stats, result.params
            reason = f" ({stats['reason']})" if "reason" in stats else ""
            self.state.content = (
                f"**succeeded**: task *{result.task}*, {len(result.grasps)} grasps{reason}, "
                f"{stats.get('n_points', len(self.observed))} points observed, frame `{result.frame_id}`, "
                f"gripper {result.gripper.get('name', '?')}, {reference_note(result.raw)}"
                f"{table_note(stats)}; "
                f"region *{params.get('region', 'uncertainty')}*: "
                f"{region_rule(params)}{pose_warning(stats)}"
            )
            with self.quiet:  # a what-if starts from the job's own epsilon
                self.epsilon.value = float(params.get("epsilon", DEFAULT_EPSILON))
            self.draw()
            aim_camera(self.session.client.camera, self.vertices.min(axis=0), self.vertices.max(axis=0))
            self.show_reviews()

    def show(self) -> None:
        """Put the job chosen in the list back on screen, framed (after the reference object was looked at:
        choosing the same job again is no change a list reports); one that ended meanwhile as it is now."""
        with self.session.lock:
            shown = self.job
            listed = self.jobs.get(shown.id) if shown is not None else None
            if shown is None or (listed is not None and listed.status != shown.status):
                job_id = shown.id if shown is not None else labelled_job_id(self.job_list.value)
                if job_id is None:
                    self.session.notify("No job to show", "No job is listed yet.", error=True)
                    return
                self.select(job_id)
                return
            self.session.focus("/job")
            if self.fields:
                aim_camera(self.session.client.camera, self.vertices.min(axis=0), self.vertices.max(axis=0))

    def _show_nothing(self, state: str) -> None:
        """A job without a scene to show (running, failed, cancelled, unreadable): its state, and no grasps,
        reviews or surface left from the job shown before, so that no verdict goes to a grasp not shown."""
        self.fields = {}
        self.state.content = state
        fresh_group(self.session.client.scene, "/job/data")
        with self.quiet:
            self.grasp_list.options = [NO_GRASPS]
            self.grasp_list.value = NO_GRASPS
        self.grasp_info.content = ""
        self.reviews.content = ""
        self.legend.content = ""

    def draw(self) -> None:
        """(Re)draw the job's scene with the current colouring, region, cloud and selected grasp."""
        if self.job is None or self.job.result is None or not self.fields:
            return
        scene = self.session.client.scene
        with self.session.lock:
            fresh_group(scene, "/job/data")
            name = self.color_by.value
            values = self.fields[FIELDS[name]]
            lo, hi = (0.0, 1.0) if name != "variance" else (float(values.min()), float(values.max()))
            colors = viridis(values, lo, hi)
            legend = colorbar_html(name, lo, hi, fmt="{:.2f}" if name != "variance" else "{:.2g}")
            self.epsilon.disabled = self.region.value != WHAT_IF
            inside, caption = shown_region(
                self.fields, self.job.result.params, self.region.value, float(self.epsilon.value)
            )
            if inside is not None:
                colors[~inside] = np.round(0.35 * colors[~inside] + 0.65 * NEUTRAL).astype(np.uint8)
                legend += (
                    f"<div style='font-size:0.85em'>{caption}: {100 * float(np.mean(inside)):.0f} % "
                    "of vertices in colour, the rest greyed</div>"
                )
            show_mesh(scene, "/job/data/reconstruction", self.vertices, self.faces, colors)
            self._draw_cameras()
            self._draw_support_plane()
            if self.cloud.value:
                size = 0.0025 * float(np.linalg.norm(np.ptp(self.vertices, axis=0)))
                show_points(scene, "/job/data/observed", self.observed, (230, 80, 30), size)
            self.legend.content = legend
            self._draw_grasp()

    def _draw_cameras(self) -> None:
        """The request's cameras and where the answer suggests to look from (job_cameras)."""
        assert self.job is not None and self.job.result is not None
        centre = 0.5 * (self.vertices.min(axis=0) + self.vertices.max(axis=0))
        for key, position, label, color in job_cameras(self.job.result.params, self.job.result.stats):
            show_camera(self.session.client.scene, f"/job/data/{key}", position, centre, label, color)

    def _draw_support_plane(self) -> None:
        """The table the grasps were kept above (job_support_plane), reaching well past the object."""
        assert self.job is not None and self.job.result is not None
        plane = job_support_plane(self.job.result.params, self.job.result.stats)
        if plane is None:
            return
        lo, hi = self.vertices.min(axis=0), self.vertices.max(axis=0)
        show_support_plane(self.session.client.scene, "/job/data/table", plane, 0.5 * (lo + hi),
                           0.6 * float(np.linalg.norm(hi - lo)))

    def _draw_grasp(self) -> None:
        assert self.job is not None and self.job.result is not None
        grasps = self.job.result.grasps
        show_grasps(
            self.session.client.scene, "/job/data/grasps", self.job.result, self.index if grasps else None
        )
        labels = [f"#{g.rank}  score {g.score:.3f}" for g in grasps] or [NO_GRASPS]
        with self.quiet:
            self.grasp_list.options = labels
            self.grasp_list.value = labels[self.index if grasps else 0]
        if not grasps:
            self.grasp_info.content = "No grasps to review."
            return
        g = grasps[self.index]
        self.grasp_info.content = (
            f"Grasp **{self.index + 1} of {len(grasps)}** (rank {g.rank}): score {g.score:.3f}, "
            f"width {g.width * 1000:.1f} mm, task value {g.task_value:.2f}, uncertainty {g.uncertainty:.2f}"
        )

    def _pick(self) -> None:
        if self.grasp_list.value in self.grasp_list.options and self.grasp_list.value != NO_GRASPS:
            self.index = self.grasp_list.options.index(self.grasp_list.value)
            self._draw_grasp()

    def move(self, delta: int) -> None:
        if self.job is None or self.job.result is None or not self.job.result.grasps:
            return
        self.index = (self.index + delta) % len(self.job.result.grasps)
        self._draw_grasp()

    def review(self, verdict: str) -> None:
        """Store a verdict on the selected grasp through the API."""
        if self.job is None or self.job.result is None or not self.job.result.grasps or not self.fields:
            self.session.notify("Nothing to review", "Select a finished job with grasps first.", error=True)
            return
        if self.session.workspace != "/job":  # an admin's or reviewer's object is on screen instead
            self.session.notify("The job is not on screen", "Show the job first, then give your verdict.",
                                error=True)
            return
        rank = self.job.result.grasps[self.index].rank
        try:
            self.session.api.create_review(self.job.id, rank, verdict, self.comment.value)
        except ApiError as exc:
            self.session.notify("Review not stored", exc.message, error=True)
            return
        self.session.notify("Review stored", f"Job {self.job.id}, grasp {rank}: {verdict}.")
        self.comment.value = ""
        self.show_reviews()

    def show_reviews(self) -> None:
        assert self.job is not None
        try:
            reviews = self.session.api.list_reviews(self.job.id)
        except ApiError as exc:
            self.reviews.content = f"Could not load the reviews: {exc.message}"
            return
        lines = [
            f"- grasp {r.rank}: **{r.verdict}** by {r.reviewer}" + (f": {r.comment}" if r.comment else "")
            for r in reviews
        ]
        self.reviews.content = ("**Reviews**\n" + "\n".join(lines)) if lines else "No reviews yet."
