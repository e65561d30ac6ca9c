"""A minimal Chrome DevTools Protocol driver: `bench serve --browser` and the browser tests.

Launches headless Chromium (Debian's `chromium`) on a fresh profile, opens one page and talks
to it over the DevTools websocket: navigate, evaluate JavaScript, take a screenshot. The page
renders in software (SwiftShader), as on a machine without a GPU.
"""

from __future__ import annotations

import base64
import itertools
import json
import os
import re
import shutil
import subprocess
import tempfile
import threading
import time
import urllib.request

from websockets.sync.client import connect

CHROMIUM_FLAGS = (
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
)


def chromium_path() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


class Browser:
    """One headless Chromium with one page.

    Args:
        width, height: The page's size [px].
        cpus: Keep the browser's processes to these CPUs (`sandbox.pacing`); None: any CPU
            of the machine, whatever the launching thread is kept to (a `SandboxApp` in the
            same process keeps its thread off the loop's core).
    """

    def __init__(
        self, width: int = 1500, height: int = 950, cpus: frozenset[int] | None = None
    ) -> None:
        path = chromium_path()
        if path is None:
            raise RuntimeError("no chromium on PATH (Debian: apt-get install chromium)")
        # Chromium's helper processes may still write to the profile as the browser exits:
        # whatever they leave is left (no error), in the system's temporary folder
        self.profile = tempfile.TemporaryDirectory(
            prefix="sandbox-chromium-", ignore_cleanup_errors=True
        )
        self.process = subprocess.Popen(
            [
                path,
                *CHROMIUM_FLAGS,
                f"--user-data-dir={self.profile.name}",
                f"--window-size={width},{height}",
                "--remote-debugging-port=0",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            preexec_fn=lambda: os.sched_setaffinity(0, cpus or range(os.cpu_count() or 1)),
        )
        port, stderr = None, self.process.stderr
        assert stderr is not None
        deadline = time.monotonic() + 60
        while port is None and time.monotonic() < deadline:
            line = stderr.readline()
            match = re.search(r"DevTools listening on ws://[^:]+:(\d+)/", line)
            port = int(match.group(1)) if match else None
        if port is None:
            raise RuntimeError("chromium did not start its DevTools server")
        # what it logs from now on is read and dropped: a full pipe would stall it
        threading.Thread(target=stderr.read, name="chromium-stderr", daemon=True).start()
        targets = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list"))
        page = next(t for t in targets if t["type"] == "page")
        self.socket = connect(page["webSocketDebuggerUrl"], max_size=None)
        self._ids = itertools.count(1)
        self.call(
            "Emulation.setDeviceMetricsOverride",
            width=width,
            height=height,
            deviceScaleFactor=1,
            mobile=False,
        )

    def call(self, method: str, **params: object) -> dict:
        """One DevTools command; returns its result (events in between are skipped)."""
        message_id = next(self._ids)
        self.socket.send(json.dumps({"id": message_id, "method": method, "params": params}))
        while True:
            reply = json.loads(self.socket.recv(timeout=120))
            if reply.get("id") == message_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})

    def goto(self, url: str) -> None:
        self.call("Page.navigate", url=url)

    def evaluate(self, expression: str) -> object:
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        return result.get("result", {}).get("value")

    def wait_for(self, expression: str, timeout: float = 90.0) -> object:
        """Evaluate until truthy; returns the value."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = self.evaluate(expression)
            if value:
                return value
            time.sleep(0.5)
        raise TimeoutError(f"page never satisfied: {expression}")

    def screenshot(self) -> bytes:
        return base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])

    def close(self) -> None:
        try:
            self.socket.close()
        finally:
            self.process.terminate()
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.process.kill()
            self.profile.cleanup()
