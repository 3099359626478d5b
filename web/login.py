"""Login panel: nothing but a key field until the API accepts the key, then the panels of that key's role.

Story: a browser connects and sees only the key field; "Log in" asks the API whose key it is (``GET /v1/me``:
name and role); on success the field goes and the role's panels are built in this client's own GUI and scene
(annotator: browse + paint; reviewer: browse + review; admin: all; robot: browse). "Log out" clears this
client's scene and GUI and shows the key field again.
"""

from __future__ import annotations

import viser

from client import ApiError
from web.browse import BrowsePanel
from web.paint import PaintPanel
from web.review import ReviewPanel
from web.session import Session, ViewerClient

TITLE = "### tigrasp viewer\nTask-informed grasping: reference objects, task functions and grasp reviews."


class LoginPanel:
    """Owns one browser tab from connection to disconnection."""

    def __init__(self, client: viser.ClientHandle, api_url: str) -> None:
        self.client = client
        self.api_url = api_url
        self.session: Session | None = None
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

    def build(self) -> None:
        """The panels the session's role may use, in its own GUI."""
        s = self.session
        assert s is not None
        gui = self.client.gui
        gui.add_markdown(f"{TITLE}\n\nLogged in as *{s.name}* (**{s.role}**).")
        gui.add_button("Log out", icon=viser.Icon.LOGOUT).on_click(lambda _: self.log_out())
        try:
            if s.can("browse"):
                browse = BrowsePanel(s, expanded=s.can("paint") or not s.can("review"))
                if s.can("paint"):
                    PaintPanel(s, browse)
            if s.can("review"):
                ReviewPanel(s)
        except ApiError as exc:
            s.notify("The API refused a request", exc.message, error=True)

    def log_out(self) -> None:
        if self.session is not None:
            self.session.close()
            self.session = None
        self.show_login("Logged out.")

    def disconnected(self) -> None:
        if self.session is not None:
            self.session.close()
