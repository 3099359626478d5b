"""The viewer's entry point: a Viser server whose every browser tab starts at the login panel.

Nothing is ever added to the shared ``server.scene`` or ``server.gui`` beyond the up direction and the
title: each tab's login builds its own panels and scene (web.login), so a tab that has not logged in sees
no object and no other tab's work.
"""

from __future__ import annotations

import viser

from web.login import LoginPanel


def make_server(api_url: str, host: str = "127.0.0.1", port: int = 8080) -> viser.ViserServer:
    """Start the viewer for the REST API at api_url; returns the running server (stop() to end it)."""
    server = viser.ViserServer(host=host, port=port, label="tigrasp", verbose=False)
    server.gui.configure_theme(control_width="large", show_share_button=False)
    server.scene.set_up_direction("+z")
    panels: dict[int, LoginPanel] = {}

    @server.on_client_connect
    def _(client: viser.ClientHandle) -> None:
        panels[client.client_id] = LoginPanel(client, api_url)

    @server.on_client_disconnect
    def _(client: viser.ClientHandle) -> None:
        panel = panels.pop(client.client_id, None)
        if panel is not None:
            panel.disconnected()

    return server
