"""Several tabs on one page: one drives, all see the same scene.

The first tab to connect drives: its gizmo drags and panel changes reach the loop. Every
other tab sees the same scene and gets a "take control" button; pressing it makes that tab
the driver. When the driving tab closes, the tab connected longest among the others drives.
A change from a tab that does not drive is refused and put back (`Control.allowed`).
"""

from __future__ import annotations

import threading
from typing import Any

import viser

DRIVING = "**This tab drives the scene.**"
WATCHING = "Another tab drives the scene; this one watches."


class Control:
    """Which tab drives, and each tab's control widgets (its own, not shared).

    Args:
        server: The viser server.
    """

    def __init__(self, server: viser.ViserServer) -> None:
        self._lock = threading.Lock()  # viser calls back from its event loop and a pool
        self.driver: int | None = None
        self._order: list[int] = []  # connected tabs, longest connected first
        self._widgets: dict[int, tuple[Any, Any]] = {}  # id -> (status text, button)
        server.on_client_connect(self._connect)
        server.on_client_disconnect(self._disconnect)

    def allowed(self, client_id: int | None) -> bool:
        """Whether a change from this tab may reach the loop (None: from the server)."""
        return client_id is None or client_id == self.driver

    def take(self, client_id: int) -> None:
        """Make a connected tab the driver."""
        with self._lock:
            if client_id in self._order:
                self.driver = client_id
        self._show()

    def _connect(self, client: viser.ClientHandle) -> None:
        text = client.gui.add_markdown(WATCHING, order=-100.0)
        button = client.gui.add_button(
            "take control", order=-99.0, hint="Drive the scene from this tab"
        )
        button.on_click(lambda _: self.take(client.client_id))
        with self._lock:
            self._order.append(client.client_id)
            self._widgets[client.client_id] = (text, button)
            if self.driver is None:
                self.driver = client.client_id
        self._show()

    def _disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            if client.client_id in self._order:
                self._order.remove(client.client_id)
            self._widgets.pop(client.client_id, None)
            if self.driver == client.client_id:
                self.driver = self._order[0] if self._order else None
        self._show()

    def _show(self) -> None:
        with self._lock:
            widgets, driver = dict(self._widgets), self.driver
        for client_id, (text, button) in widgets.items():
            drives = client_id == driver
            text.content = DRIVING if drives else WATCHING
            button.visible = not drives
