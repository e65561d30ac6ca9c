"""`serve` with a plugin method: the page's method list offers it, and one that fails is
replaced by cbf with its line shown (a real viser server, the loop process, and a websocket
client speaking the page's protocol)."""

from __future__ import annotations

import threading

import pytest
from method_plugin import install, uninstall
from test_serve import free_port
from test_tabs import until

from sandbox.paths import DEFAULT_SCENE, SCENES_DIR
from sandbox.ui.app import SandboxApp
from sandbox.ui.probe import ViewerProbe


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    yield install(tmp_path, monkeypatch)
    uninstall(monkeypatch)


def test_the_page_offers_a_plugin_method_and_a_failing_one_falls_back_to_cbf(plugin):
    app = SandboxApp(DEFAULT_SCENE, SCENES_DIR, host="127.0.0.1", port=free_port())
    threading.Thread(target=app.serve_forever, daemon=True).start()
    try:
        until(lambda: app.views_drawn > 3, "the first snapshots")
        assert app.server is not None
        page = ViewerProbe(f"ws://127.0.0.1:{app.server.get_port()}")
        until(lambda: "method" in page.gui and page.texts(), "the panel")

        def method() -> dict:
            return page.gui_props[page.gui["method"]]

        assert set(method()["options"]) == {
            "ia-acbf",
            "cbf",
            "apf",
            "none",
            "passthrough",
            "failing",
        }
        assert method()["value"] == "ia-acbf"
        page.set_gui("method", "failing")  # it raises at once: t >= its default 0.1 s
        line = (
            "method 'failing' (plugin demo-methods 1.2): RuntimeError: the solver diverged; "
            "the method is now cbf"
        )
        until(lambda: any(line in text for text in page.texts()), "the failure's line")
        until(lambda: method()["value"] == "cbf", "the method list showing cbf")
        status = app.last_snapshot.status
        assert status["qp_failures"] >= 1  # the proxy braked on the failing tick
        page.close()
    finally:
        app.close()
