"""`serve --foxglove` under both names of Foxglove's WebSocket subprotocol.

The Foxglove SDK's server (`sandbox.ui.live`, in the loop process) accepts only the
subprotocol `foxglove.sdk.v1`, the new name of `foxglove.websocket.v1`: the same protocol,
renamed. Clients made before the rename (older Lichtblick releases, scripts written to the
protocol's specification) offer the old name alone, and the SDK's server refuses their
handshake. So the SDK's server listens on a loopback port of its own, and `FoxgloveRelay`,
in the page's process (off the loop's core), listens on the served address, accepts either
name, and passes every frame unchanged, both ways, over a connection of its own to the SDK's
server. A client sees the SDK's server as it is (its `serverInfo`, channels, parameters,
client publishing), under the name it asked for.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
from collections.abc import Sequence
from concurrent.futures import Future

from websockets.asyncio.client import connect
from websockets.asyncio.connection import Connection
from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.exceptions import NegotiationError, WebSocketException
from websockets.typing import Subprotocol

from sandbox.errors import SandboxError

SDK_SUBPROTOCOL = Subprotocol("foxglove.sdk.v1")
#: The names a client may ask for, the SDK's first (chosen when a client offers both).
SUBPROTOCOLS = (SDK_SUBPROTOCOL, Subprotocol("foxglove.websocket.v1"))


class FoxgloveRelay:
    """Listens on host:port for Foxglove clients and relays each to the SDK's server.

    Args:
        host: Interface to bind (`serve --host`).
        port: TCP port; 0: any free one (`port` says which).
        upstream: The SDK's server's port, on 127.0.0.1.

    Raises:
        SandboxError: The port cannot be bound.
    """

    def __init__(self, host: str, port: int, upstream: int) -> None:
        self.upstream = f"ws://127.0.0.1:{upstream}"
        self._loop = asyncio.new_event_loop()
        self._server: Server | None = None
        started: Future[int] = Future()
        self._thread = threading.Thread(
            target=self._run, args=(host, port, started), name="foxglove-relay", daemon=True
        )
        self._thread.start()
        try:
            self.port = started.result(timeout=30)
        except OSError as e:
            self._thread.join(timeout=5)
            reason = e.strerror or str(e)
            raise SandboxError(f"serve --foxglove: cannot listen on {host}:{port}: {reason}") from e

    def _run(self, host: str, port: int, started: Future[int]) -> None:
        asyncio.set_event_loop(self._loop)

        async def listen() -> Server:
            return await serve(
                self._relay,
                host,
                port,
                subprotocols=list(SUBPROTOCOLS),
                select_subprotocol=_prefer_sdk,
                compression=None,
                max_size=None,
            )

        try:
            self._server = self._loop.run_until_complete(listen())
        except OSError as e:
            started.set_exception(e)
            self._loop.close()
            return
        started.set_result(self._server.sockets[0].getsockname()[1])
        self._loop.run_until_complete(self._server.wait_closed())
        self._loop.close()

    async def _relay(self, client: ServerConnection) -> None:
        """One client: frames both ways until either side closes."""
        try:
            async with connect(
                self.upstream, subprotocols=[SDK_SUBPROTOCOL], compression=None, max_size=None
            ) as sdk:
                ends = [
                    asyncio.create_task(_copy(client, sdk)),
                    asyncio.create_task(_copy(sdk, client)),
                ]
                _, waiting = await asyncio.wait(ends, return_when=asyncio.FIRST_COMPLETED)
                for task in waiting:
                    task.cancel()
        except (OSError, WebSocketException):  # the SDK's server is gone: the loop stopped
            await client.close(1011, "the loop's Foxglove server is not running")

    def close(self) -> None:
        """Stop listening and drop the clients (idempotent)."""
        server = self._server
        if server is not None and self._thread.is_alive():
            self._loop.call_soon_threadsafe(server.close)
            self._thread.join(timeout=10)


def _prefer_sdk(connection: ServerConnection, offered: Sequence[Subprotocol]) -> Subprotocol:
    """The SDK's name if offered, else the old one.

    Raises:
        NegotiationError: Neither (the handshake is refused, HTTP 400, as the SDK's is).
    """
    chosen = next((name for name in SUBPROTOCOLS if name in offered), None)
    if chosen is None:
        raise NegotiationError(f"offer {' or '.join(SUBPROTOCOLS)}")
    return chosen


async def _copy(source: Connection, target: Connection) -> None:
    with contextlib.suppress(WebSocketException):
        async for frame in source:
            await target.send(frame)
