"""Login panel: nothing but a key field until the API accepts the key, then the panels of that key's role.

Story: a browser connects and sees only the key field; "Log in" asks the API whose key it is (``GET /v1/me``:
name and role); on success the field goes and the role's panels are built in this client's own GUI and scene
(annotator: browse + paint; reviewer: browse + review; admin: all; robot: browse). A role with both an object
and a job to look at gets a "Show" switch between them. While logged in, the key is asked about every few
seconds: an API that stops answering is reported at the top of the panel (and the report goes once it is
back), and a key that was revoked ends the session with a message. "Log out" clears this client's scene and
GUI and shows the key field again.
"""

from __future__ import annotations

import threading
import time

import viser

from client import ApiError
from web.browse import BrowsePanel
from web.paint import PaintPanel
from web.review import ReviewPanel
from web.session import Session, ViewerClient

TITLE = "### tigrasp viewer\nTask-informed grasping: reference objects, task functions and grasp reviews."
WATCH_SECONDS = 2.0  # how often a login asks the API whether its key still works
# The Log out button appears where Log in was: a click that lands on it this soon after logging in is the
# second half of a double click on Log in, not a wish to leave.
DOUBLE_CLICK_SECONDS = 1.0
SHOW_OBJECT, SHOW_JOB = "Reference object", "Job"


class LoginPanel:
    """Owns one browser tab from connection to disconnection."""

    def __init__(self, client: viser.ClientHandle, api_url: str) -> None:
        self.client = client
        self.api_url = api_url
        self.session: Session | None = None
        # Viser runs each click's callback on its own thread: logging in, out and the watcher's reports take
        # turns, so a double click builds one set of panels, not two interleaved in one GUI.
        self.lock = threading.RLock()
        self.opened_at = 0.0  # when the Log out button appeared
        self.browse: BrowsePanel | None = None
        self.review: ReviewPanel | None = None
        self.show_login()

    def show_login(self, message: str = "") -> None:
        gui = self.client.gui
        gui.reset()
        self.client.scene.reset()
        gui.add_markdown(TITLE)
        self.key = gui.add_text("API key", "", hint="the key an administrator gave you")
        button = gui.add_button("Log in", icon=viser.Icon.LOGIN)
        self.error = gui.add_markdown(message)
        button.on_click(lambda _: self.log_in(self.key.value.strip()))

    def log_in(self, key: str) -> None:
        with self.lock:
            if self.session is not None:  # a second click of the one that logged in
                return
            if not key:
                self.error.content = "**Enter your API key.**"
                return
            api = ViewerClient(self.api_url, key, retries=1)
            try:
                me = api.me()
            except ApiError as exc:
                api.close()
                self.error.content = f"**Login failed:** {exc.message}"
                return
            self.client.gui.reset()
            self.session = Session(self.client, api, me.role, me.name)
            self.build()
            threading.Thread(target=self._watch, args=(self.session,), daemon=True,
                             name=f"login-{self.client.client_id}").start()

    def build(self) -> None:
        """The panels the session's role may use, in its own GUI."""
        s = self.session
        assert s is not None
        gui = self.client.gui
        gui.add_markdown(f"{TITLE}\n\nLogged in as *{s.name}* (**{s.role}**).")
        self.connection = gui.add_markdown("")  # the API's state, while it does not answer
        gui.add_button("Log out", icon=viser.Icon.LOGOUT).on_click(
            lambda _: self.log_out(requested=time.monotonic())
        )
        self.opened_at = time.monotonic()
        self.browse, self.review = None, None
        if s.can("browse") and s.can("review"):
            show = gui.add_button_group("Show", [SHOW_OBJECT, SHOW_JOB])
            show.on_click(lambda _: self.show(show.value))
        try:
            if s.can("browse"):
                self.browse = BrowsePanel(s, expanded=s.can("paint") or not s.can("review"))
                if s.can("paint"):
                    PaintPanel(s, self.browse)
            if s.can("review"):
                self.review = ReviewPanel(s)
        except ApiError as exc:
            s.notify("The API refused a request", exc.message, error=True)

    def show(self, what: str) -> None:
        """Put the reference object or the job on screen: picking the object (or job) already chosen in its
        list again does not, as a list only reports a change."""
        if what == SHOW_OBJECT and self.browse is not None:
            self.browse.show()
        elif what == SHOW_JOB and self.review is not None:
            self.review.show()

    def log_out(self, message: str = "Logged out.", requested: float | None = None) -> None:
        """End the session and show the key field; requested: when the person clicked Log out (None: the
        viewer ends it)."""
        with self.lock:
            if self.session is None:
                return
            if requested is not None and requested - self.opened_at < DOUBLE_CLICK_SECONDS:
                return
            self.session.close()
            self.session = None
            self.browse, self.review = None, None
            self.show_login(message)

    def disconnected(self) -> None:
        with self.lock:
            if self.session is not None:
                self.session.close()

    def _watch(self, session: Session) -> None:
        """Ask the API about the key until the session ends: report an API that does not answer (once, and
        that it is back), and end the session of a key that stopped working (revoked, deleted)."""
        down = False
        while not session.closed.wait(WATCH_SECONDS):
            try:
                session.api.me()
            except ApiError as exc:
                if exc.status == 401:
                    self._revoked(session, exc.message)
                    return
                if exc.status >= 500 and not down:
                    down = True
                    self._report(session, f"**The API is not answering** (since {time.strftime('%H:%M:%S')}: "
                                 f"{exc.message}). What is shown may be out of date; the panels carry on "
                                 "once it is back.", exc.message)
                continue
            except RuntimeError:  # the session's client was closed meanwhile (logged out)
                return
            if down:
                down = False
                self._report(session, "", "")

    def _report(self, session: Session, line: str, message: str) -> None:
        """The API's state at the top of the panel, and as a notification, for the session still shown."""
        with self.lock:
            if self.session is not session or session.closed.is_set():
                return
            self.connection.content = line
            if line:
                session.notify("The API is not answering", message, error=True)
            else:
                session.notify("The API is back", "The panels are up to date again.")

    def _revoked(self, session: Session, message: str) -> None:
        with self.lock:
            if self.session is session:
                self.log_out(f"**Logged out:** your key no longer works ({message}). Log in with a valid "
                             "key.")
