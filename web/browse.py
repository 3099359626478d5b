"""Browse panel: reference objects by category, the selected mesh coloured by its task functions.

Story: list the objects through the API, pick a category and an object, fetch its mesh and task functions,
draw the mesh into this client's scene (under ``/object``) with a colormap and a legend, frame the camera on
it. A click on the mesh is turned into a surface point (web.picking) and handed to whoever listens (painting),
and the value under the cursor is shown.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import viser

from client import ApiError, ObjectInfo, Task
from web.colormap import colorbar_html, overlay_colors, overlay_legend_html, viridis
from web.picking import Hit, intersect_ray_mesh
from web.scene import aim_camera, by_category, show_mesh
from web.session import Quiet, Session

OVERLAY = "all tasks (overlay)"
NO_TASK = "none (plain mesh)"
PLAIN = (200, 200, 200)


class BrowsePanel:
    """The Objects folder and the reference-object scene of one login."""

    def __init__(self, session: Session, expanded: bool = True) -> None:
        self.session = session
        self.objects: dict[str, list[ObjectInfo]] = {}
        self.obj: ObjectInfo | None = None
        self.vertices = np.zeros((0, 3))
        self.faces = np.zeros((0, 3), dtype=np.int64)
        self.tasks: dict[str, Task] = {}
        self.values: dict[str, np.ndarray] = {}
        # A painter's live draft replaces the stored colouring: (title, values (V,)) or None.
        self.override: tuple[str, np.ndarray] | None = None
        self.click_listeners: list[Callable[[Hit], None]] = []
        self.object_listeners: list[Callable[[], None]] = []
        self.mesh: viser.GlbHandle | None = None
        self.shown: np.ndarray | None = None  # values currently drawn, for the value under a click
        self.hit: Hit | None = None  # the last click on the mesh

        gui = session.client.gui
        with gui.add_folder("Objects", expand_by_default=expanded):
            self.category = gui.add_dropdown("Category", ["(loading)"])
            self.object = gui.add_dropdown("Object", ["(none)"])
            self.color_by = gui.add_dropdown("Colour by", [NO_TASK])
            self.legend = gui.add_html("")
            self.info = gui.add_markdown("")
            self.reload = gui.add_button("Reload objects", icon=viser.Icon.REFRESH)
        self.quiet = Quiet()
        self.category.on_update(lambda _: self.quiet or self._fill_objects())
        self.object.on_update(lambda _: self.quiet or self.select(self.object.value))
        self.color_by.on_update(lambda _: self.quiet or self.show_chosen())
        self.reload.on_click(lambda _: self.reload_all())
        self.load_objects()

    # -- data ---------------------------------------------------------------------------------------------

    def load_objects(self) -> None:
        """(Re)list the reference objects through the API and refill the dropdowns."""
        try:
            self.objects = by_category(self.session.api.list_objects())
        except ApiError as exc:
            self.session.notify("Cannot list the objects", exc.message, error=True)
            return
        categories = list(self.objects) or ["(no objects yet)"]
        with self.quiet:
            self.category.options = categories
        self._fill_objects()

    def reload_all(self) -> None:
        """New objects, and new task versions of the shown object (another annotator may have saved one)."""
        self.load_objects()
        if self.obj is not None:
            self.load_tasks()

    def _fill_objects(self) -> None:
        names = [o.name for o in self.objects.get(self.category.value, [])] or ["(none)"]
        with self.quiet:
            self.object.options = names
        self.select(self.object.value)

    def select(self, name: str) -> None:
        """Fetch and show the named object of the current category (its mesh, tasks and task values)."""
        obj = next((o for o in self.objects.get(self.category.value, []) if o.name == name), None)
        if obj is None or (self.obj is not None and self.obj.id == obj.id):
            return
        with self.session.lock:
            try:
                self.vertices, self.faces = self.session.api.get_mesh(obj.id)
            except ApiError as exc:
                self.session.notify(f"Cannot show {obj.name}", exc.message, error=True)
                self._show_choice()
                return
            self.obj = obj
            self.override, self.hit = None, None
            for listener in self.object_listeners:
                listener()
            self.load_tasks(prefer=next(iter(obj.tasks), None))
            self.session.focus("/object")
            self.frame()

    def show(self) -> None:
        """Put the object chosen in the lists back on screen, framed (after a job was looked at: choosing the
        same object again is no change a list reports)."""
        with self.session.lock:
            if self.obj is None:
                self.session.notify("No object to show", "Pick a category and an object first.", error=True)
                return
            self.session.focus("/object")
            self.frame()

    def _show_choice(self) -> None:
        """The dropdowns back on the object shown, after another could not be fetched."""
        if self.obj is None:
            return
        with self.quiet:
            self.category.value = self.obj.category
            self.object.options = [o.name for o in self.objects.get(self.obj.category, [])] or [self.obj.name]
            self.object.value = self.obj.name

    def load_tasks(self, prefer: str | None = None, redraw: bool = True) -> bool:
        """(Re)load this object's task functions; prefer: the task to colour by afterwards; redraw: False
        when the caller redraws anyway (a mesh is sent whole: a large one twice is slow). False when the API
        refused (the person is told, and the mesh is shown without them)."""
        assert self.obj is not None
        api = self.session.api
        loaded = True
        try:
            tasks = {t.task: t for t in api.list_tasks(self.obj.id)}
            values = {name: api.get_task_values(self.obj.id, name) for name in tasks}
        except ApiError as exc:  # the mesh is shown uncoloured: no stale task of another object
            self.session.notify(f"Cannot load the tasks of {self.obj.name}", exc.message, error=True)
            tasks, values, loaded = {}, {}, False
        self.tasks, self.values = tasks, values
        options = [*self.tasks, *([OVERLAY] if len(self.tasks) > 1 else []), NO_TASK]
        current = prefer if prefer in options else self.color_by.value
        with self.quiet:
            self.color_by.options = options
            self.color_by.value = current if current in options else options[0]
        if redraw:
            self.redraw()
        else:
            self._describe()
        return loaded

    # -- drawing ------------------------------------------------------------------------------------------

    def colors(self) -> tuple[np.ndarray, str, np.ndarray | None]:
        """(vertex colours (V, 3) uint8, legend HTML, the values shown (V,) or None) for the choice made."""
        n = len(self.vertices)
        if self.override is not None:
            title, values = self.override
            return viridis(values), colorbar_html(title, 0.0, 1.0), values
        choice = self.color_by.value
        if choice == OVERLAY:
            return overlay_colors(self.values), overlay_legend_html(list(self.values)), None
        if choice in self.values:
            task = self.tasks[choice]
            title = f"{choice} v{task.version}: task value g (1 = grasp here)"
            return viridis(self.values[choice]), colorbar_html(title, 0.0, 1.0), self.values[choice]
        return np.tile(np.array(PLAIN, dtype=np.uint8), (n, 1)), "", None

    def show_chosen(self) -> None:
        """The user picked what to colour by: show it, also over a draft being painted (its next edit shows
        the draft again)."""
        self.override = None
        self.redraw()

    def redraw(self) -> None:
        """Send the mesh with its current colours to this client and re-attach the click handler."""
        if self.obj is None:
            return
        with self.session.lock:
            colors, legend, self.shown = self.colors()
            self.mesh = show_mesh(
                self.session.client.scene, "/object/mesh", self.vertices, self.faces, colors
            )
            self.mesh.on_click(self._clicked)
            self.legend.content = legend
            self._describe()

    def frame(self) -> None:
        """Point this client's camera at the object, and lay a 1 cm grid under it for scale."""
        assert self.obj is not None
        lo, hi = self.obj.bbox_min, self.obj.bbox_max
        aim_camera(self.session.client.camera, lo, hi)
        extent = 2.0 * float(np.max(hi - lo))
        self.session.client.scene.add_grid(
            "/object/grid",
            width=extent,
            height=extent,
            cell_size=0.01,
            section_size=0.05,
            position=(0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), lo[2]),
        )

    def _describe(self) -> None:
        assert self.obj is not None
        o = self.obj
        size = (np.asarray(o.bbox_max) - np.asarray(o.bbox_min)) * 100
        lines = [
            f"**{o.name}** ({o.category}, from a {o.source}): {o.n_vertices} vertices, "
            f"{size[0]:.1f} x {size[1]:.1f} x {size[2]:.1f} cm",
            "Tasks: " + (", ".join(f"{t.task} v{t.version}" for t in self.tasks.values()) or "none yet"),
        ]
        if self.hit is not None:
            value = "" if self.shown is None else f", value {self.shown[self.hit.vertex]:.2f}"
            lines.append(f"Clicked ({', '.join(f'{c * 100:.1f}' for c in self.hit.point)}) cm{value}")
        self.info.content = "  \n".join(lines)

    def _clicked(self, event: viser.SceneNodePointerEvent[viser.GlbHandle]) -> None:
        if self.mesh is None:
            return
        hit = intersect_ray_mesh(
            event.ray_origin,
            event.ray_direction,
            self.vertices,
            self.faces,
            self.mesh.wxyz,
            self.mesh.position,
        )
        if hit is None:  # the browser's raycast grazed an edge that ours did not: nothing to place
            return
        self.hit = hit
        self._describe()
        for listener in self.click_listeners:
            try:
                listener(hit)
            except ApiError as exc:
                self.session.notify("Request failed", exc.message, error=True)
