"""Paint panel: author a task function by clicking labelled points on the reference mesh.

Story: each click on the mesh becomes a point where the click ray meets the surface (so no point can lie off
the mesh), carrying the value in the slider (1 = grasp here, 0 = not here); the SE-kernel task function
(pipeline.taskfn, paper III-B) is recomputed on every change and drawn live; points can be re-valued, moved
(the next click moves the selected point) or deleted, every change can be undone, and "Save" stores the
draft as a new version of the task through the API.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import viser

from client import ApiError
from pipeline.taskfn import TaskError, default_lengthscale, task_function
from web.browse import BrowsePanel
from web.picking import Hit
from web.scene import fresh_group
from web.session import Quiet, Session

ADD, MOVE = "Add point", "Move selected"
UNDO_DEPTH = 100
MAX_NUMBERED = 12  # points labelled with their number


@dataclass(frozen=True)
class Draft:
    """A task definition being edited: points (P, 3) metres in the object frame, values (P,) in [0, 1]."""

    points: np.ndarray
    values: np.ndarray
    lengthscale: float

    def with_point(self, point: np.ndarray, value: float) -> Draft:
        return replace(self, points=np.vstack([self.points, point]), values=np.append(self.values, value))


class PaintPanel:
    """The Paint folder of an annotator (or admin): the draft, its markers, its undo stack, saving."""

    def __init__(self, session: Session, browse: BrowsePanel) -> None:
        self.session = session
        self.browse = browse
        self.quiet = Quiet()
        self.draft = Draft(np.zeros((0, 3)), np.zeros(0), 0.01)
        self.history: list[Draft] = []
        self.draft_object: int | None = None  # the object the draft is painted on
        self.drafts: dict[int, tuple[Draft, list[Draft]]] = {}  # unsaved drafts of the objects left, by id

        gui = session.client.gui
        with gui.add_folder("Paint a task function"):
            self.task = gui.add_text("Task name", "grasp", hint="an existing task to edit, or a new name")
            self.start = gui.add_button("Start from saved version", icon=viser.Icon.DOWNLOAD)
            self.mode = gui.add_dropdown("A click on the mesh", [ADD, MOVE])
            self.point = gui.add_dropdown("Selected point", ["(none)"])
            self.value = gui.add_slider("Value", 0.0, 1.0, 0.05, 1.0, hint="1 = grasp here, 0 = do not")
            self.delete = gui.add_button("Delete selected point", icon=viser.Icon.TRASH)
            self.lengthscale = gui.add_slider("Length-scale (mm)", 2.0, 60.0, 0.5, 10.0)
            self.description = gui.add_text("Description", "")
            self.undo = gui.add_button("Undo", icon=viser.Icon.ARROW_BACK_UP)
            self.clear = gui.add_button("Clear draft", icon=viser.Icon.ERASER)
            self.save = gui.add_button("Save as new version", icon=viser.Icon.DEVICE_FLOPPY, color="green")
            self.status = gui.add_markdown("Click on the mesh to add points.")

        browse.click_listeners.append(self.clicked)
        browse.object_listeners.append(self.object_changed)
        self.start.on_click(lambda _: self.load_saved())
        self.point.on_update(lambda _: self.quiet or self._select_point())
        self.value.on_update(lambda _: self.quiet or self._revalue())
        self.lengthscale.on_update(lambda _: self.quiet or self._relength())
        self.delete.on_click(lambda _: self._delete())
        self.undo.on_click(lambda _: self.pop())
        self.clear.on_click(
            lambda _: self.change(replace(self.draft, points=np.zeros((0, 3)), values=np.zeros(0)))
        )
        self.save.on_click(lambda _: self.save_draft())
        if browse.obj is not None:
            self.object_changed()

    # -- the draft ----------------------------------------------------------------------------------------

    def object_changed(self) -> None:
        """Another object: the unsaved draft of the one left is kept with its undo stack, and this object's
        kept draft taken up again, else an empty one with its default length-scale."""
        if self.draft_object is not None and len(self.draft.points):
            self.drafts[self.draft_object] = (self.draft, self.history)
        self.draft_object = None if self.browse.obj is None else self.browse.obj.id
        kept = self.drafts.pop(self.draft_object, None)
        if kept is None:
            ell = default_lengthscale(self.browse.vertices)
            self.draft, self.history = Draft(np.zeros((0, 3)), np.zeros(0), ell), []
        else:
            self.draft, self.history = kept
        with self.quiet:
            self.lengthscale.value = round(self.draft.lengthscale * 1000, 1)
        self._draw_points()
        self._show_function()  # the browse panel draws the mesh itself once the new object is loaded

    def load_saved(self) -> None:
        """Start from the latest stored version of the named task (its points, values, length-scale,
        description): loaded again, as another annotator may have saved one since this object was opened."""
        if not self.browse.load_tasks(redraw=False):  # change() below redraws
            return
        saved = self.browse.tasks.get(self.task.value.strip())
        if saved is None:
            self.browse.redraw()  # in the tasks' colours as loaded
            self.session.notify("Nothing saved yet", f"'{self.task.value}' has no version on this object.")
            return
        with self.quiet:
            self.description.value = saved.description
            self.lengthscale.value = round(saved.lengthscale * 1000, 1)
        self.change(Draft(saved.points.copy(), saved.values.copy(), saved.lengthscale))

    def change(self, draft: Draft) -> None:
        """Replace the draft (keeping the old one for undo) and redraw."""
        self.history = [*self.history[-UNDO_DEPTH + 1 :], self.draft]
        self.draft = draft
        self.refresh()

    def pop(self) -> None:
        if not self.history:
            self.status.content = "Nothing to undo."
            return
        self.draft = self.history.pop()
        with self.quiet:
            self.lengthscale.value = round(self.draft.lengthscale * 1000, 1)
        self.refresh()

    def clicked(self, hit: Hit) -> None:
        """A click on the mesh: add a point there, or move the selected point there."""
        selected = self._selected()
        if self.mode.value == MOVE and selected is not None:
            points = self.draft.points.copy()
            points[selected] = hit.point
            self.change(replace(self.draft, points=points))
        else:
            self.change(self.draft.with_point(hit.point, self._in_range(self.value)))
            self._select(len(self.draft.points) - 1)

    # -- widgets ------------------------------------------------------------------------------------------

    def _selected(self) -> int | None:
        label = self.point.value
        return int(label.split(":")[0]) - 1 if label[0].isdigit() else None

    def _select(self, index: int) -> None:
        with self.quiet:
            self.point.value = self.point.options[index]
        self._draw_points()

    def _select_point(self) -> None:
        index = self._selected()
        if index is not None:
            self._select(index)

    def _revalue(self) -> None:
        index = self._selected()
        if index is None:
            return
        values = self.draft.values.copy()
        values[index] = self._in_range(self.value)
        self.change(replace(self.draft, values=values))

    def _relength(self) -> None:
        self.change(replace(self.draft, lengthscale=self._in_range(self.lengthscale) / 1000.0))

    def _in_range(self, slider: viser.GuiSliderHandle) -> float:
        """A slider's value within its bounds, and shown so: the number box beside a slider takes any number
        typed (a value of 1.7, a length-scale of 500 mm) until it loses the focus."""
        value = float(np.clip(float(slider.value), slider.min, slider.max))
        if value != slider.value:
            with self.quiet:
                slider.value = value
        return value

    def _delete(self) -> None:
        index = self._selected()
        if index is not None:
            keep = np.arange(len(self.draft.values)) != index
            self.change(replace(self.draft, points=self.draft.points[keep], values=self.draft.values[keep]))

    # -- drawing and saving -------------------------------------------------------------------------------

    def refresh(self) -> None:
        """Redraw the markers and the live task function, and refill the point list."""
        self._draw_points()
        if self._show_function():
            self.browse.redraw()

    def _show_function(self) -> bool:
        """The draft's task function as the browse panel's colouring, and the status line; False (the last
        colouring kept) when the draft cannot be computed."""
        d = self.draft
        if not len(d.points):
            self.browse.override = None
            self.status.content = "Click on the mesh to add points."
            return True
        try:
            g = task_function(self.browse.vertices, d.points, d.values, d.lengthscale, self.browse.faces)
        except TaskError as exc:
            self.status.content = f"**Cannot compute:** {exc}"
            return False
        self.browse.override = (f"{self.task.value} (draft): task value g", g)
        self.status.content = (
            f"{len(d.points)} points, length-scale {d.lengthscale * 1000:.1f} mm, "
            f"graspable (g > 0.5) on {100 * float(np.mean(g > 0.5)):.0f} % of vertices."
        )
        return True

    def _draw_points(self) -> None:
        """Markers (red = 0 to green = 1, unlike the colormap); the selected one larger and labelled with its
        value. Numbers on the others only while they are few: past that they would bury the mesh."""
        d = self.draft
        labels = [f"{i + 1}: value {v:.2f}" for i, v in enumerate(d.values)] or ["(none)"]
        selected = self._selected()
        if selected is None or selected >= len(d.values):
            selected = len(d.values) - 1 if len(d.values) else None
        with self.quiet:
            self.point.options = labels
            self.point.value = labels[selected or 0]
            if selected is not None:
                self.value.value = float(d.values[selected])
        scene = self.session.client.scene
        fresh_group(scene, "/object/points")
        radius = 0.01 * float(np.linalg.norm(np.ptp(self.browse.vertices, axis=0)))
        numbered = len(d.values) <= MAX_NUMBERED
        for i, (p, v) in enumerate(zip(d.points, d.values, strict=True)):
            color = (int(255 * (1 - v)), int(60 + 160 * v), 60)
            r, text = (1.6 * radius, f"{i + 1}: {v:.2f}") if i == selected else (radius, str(i + 1))
            scene.add_icosphere(f"/object/points/{i}", r, color, subdivisions=2, position=p)
            if numbered or i == selected:
                scene.add_label(
                    f"/object/points/{i}/label", text, position=(0.0, 0.0, 1.2 * r), font_screen_scale=0.8,
                    anchor="bottom-center",
                )  # fmt: skip

    def save_draft(self) -> None:
        """PUT the draft as a new version of the task; the browse panel then shows the stored function."""
        name = self.task.value.strip()
        obj = self.browse.obj
        if obj is None or not name or len(self.draft.points) == 0:
            self.session.notify(
                "Nothing to save", "Pick an object, name the task and click points.", error=True
            )
            return
        try:
            if self._saved_meanwhile(obj.id, name):
                return
            saved = self.session.api.put_task(
                obj.id,
                name,
                self.draft.points,
                self.draft.values,
                self.draft.lengthscale,
                description=self.description.value,
            )
        except ApiError as exc:
            self.session.notify(f"Could not save '{name}'", exc.message, error=True)
            return
        self.session.notify("Saved", f"{name} v{saved.version} on {obj.name} ({len(saved.points)} points).")
        self.browse.load_tasks(prefer=name)
        self.status.content = f"Saved **{name} v{saved.version}**. Further edits make the next version."

    def _saved_meanwhile(self, object_id: int, name: str) -> bool:
        """Whether the task changed on the server since this tab last loaded it (another annotator saved a
        version, or deleted it): then nothing is saved, the person is told, and the tasks are loaded again,
        so that pressing Save once more, knowing, stores the draft over it. Without this, every save is a new
        version on top of whatever is there: one annotator's work would silently bury the other's.

        The API has no conditional PUT, so a save landing between this check and the PUT still wins."""
        known = self.browse.tasks.get(name)
        try:
            current: int | None = self.session.api.get_task(object_id, name).version
        except ApiError as exc:
            if exc.code != "task_not_found":
                raise
            current = None
        seen = None if known is None else known.version
        if current == seen:
            return False
        if current is None:
            what = f"{name} v{seen} was deleted since you loaded it. Your draft is kept: press Save again"
        else:
            since = "this object" if seen is None else f"v{seen}"
            what = (f"someone saved {name} v{current} since you loaded {since}. Your draft is kept: colour "
                    f"by {name} to look at theirs, 'Start from saved version' to take it up (Undo brings "
                    "your draft back), or press Save again")
        self.browse.load_tasks(redraw=self.browse.override is None)  # else the draft stays on screen
        self.status.content = f"**Not saved:** {what} to store your draft as the next version."
        self.session.notify(f"'{name}' changed meanwhile", "Nothing was saved: see the Paint panel.",
                            error=True)
        return True
