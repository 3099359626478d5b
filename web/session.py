"""One browser's login: its API client, its role, and the two roots of its private scene.

Everything a login shows lives under ``client.scene`` / ``client.gui`` of that browser tab; the shared
``server.scene`` (which every browser receives, logged in or not) is never touched.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Any

import httpx
import viser

from client import ApiError, TigraspClient

# What each role may do in the viewer (API.md's roles): browse objects, paint task functions, review jobs.
CAPABILITIES: dict[str, frozenset[str]] = {
    "admin": frozenset({"browse", "paint", "review"}),
    "annotator": frozenset({"browse", "paint"}),
    "reviewer": frozenset({"browse", "review"}),
    "robot": frozenset({"browse"}),
}
WORKSPACES = ("/object", "/job")


class Quiet:
    """Marks programmatic GUI changes: viser calls on_update callbacks for them too (synchronously, in the
    assigning thread), and a handler that sees ``if self.quiet:`` skips them. Per thread, so a person's own
    input arriving on another thread meanwhile is not lost."""

    def __init__(self) -> None:
        self._local = threading.local()

    def __enter__(self) -> Quiet:
        self._local.depth = getattr(self._local, "depth", 0) + 1
        return self

    def __exit__(self, *exc: object) -> None:
        self._local.depth -= 1

    def __bool__(self) -> bool:
        return getattr(self._local, "depth", 0) > 0


class ViewerClient(TigraspClient):
    """A viewer tab's REST client: an API that does not answer (down, restarting, unreachable) is an ApiError
    (503 ``api_unreachable``) like any refusal, so every panel tells the person so instead of a callback
    dying with a traceback in the viewer's log."""

    def _request(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        try:
            return super()._request(method, path, **kwargs)
        except httpx.TransportError as exc:
            raise ApiError(503, "api_unreachable", f"the API at {self._http.base_url} did not answer "
                           f"({type(exc).__name__}); try again once it is back") from exc


@dataclass
class Session:
    """A logged-in browser tab. api: the REST client under this login's key; role and name: that key's."""

    client: viser.ClientHandle
    api: TigraspClient
    role: str
    name: str = ""
    lock: threading.RLock = field(default_factory=threading.RLock)
    closed: threading.Event = field(default_factory=threading.Event)
    roots: dict[str, viser.FrameHandle] = field(default_factory=dict)
    workspace: str = ""  # the scene root shown, one of WORKSPACES

    def __post_init__(self) -> None:
        for root in WORKSPACES:
            self.roots[root] = self.client.scene.add_frame(root, show_axes=False, visible=False)

    def can(self, capability: str) -> bool:
        return capability in CAPABILITIES.get(self.role, frozenset())

    def focus(self, workspace: str) -> None:
        """Show one workspace's scene root (the reference object or a job) and hide the other."""
        self.workspace = workspace
        for root, handle in self.roots.items():
            handle.visible = root == workspace

    def notify(self, title: str, body: str, error: bool = False) -> None:
        self.client.add_notification(title, body, color="red" if error else "green", auto_close_seconds=6.0)

    def close(self) -> None:
        self.closed.set()
        self.api.close()
