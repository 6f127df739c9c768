"""Who may see and who may steer the console: the token gate, the control lease, and the guard
that enforces them inside the viser server.

- :class:`TokenGate`: without a token every browser is authorised (loopback use); with one,
  only the browsers that entered it in their own "Access" box (a per-client GUI folder).
- :class:`ControlLease`: one authorised client holds control, the others watch. The first one
  to steer takes a free lease; taking it from its holder is an explicit act ("Take control"),
  shown to everyone. A client that disconnects releases it.
- :func:`guard_server` patches *our* server instance (viser 1.1.1 internals, see below):
  an unauthorised client receives none of the shared (broadcast) state, scene, plots or values,
  only its own Access box, and nothing it sends reaches a server-level handler; a watcher (an
  authorised client without the lease) can use only E-STOP and "Take control", its other
  input is dropped before viser applies it to the shared widgets; every client is
  rate-limited; viser's share-URL request (a public tunnel through an outside server) is
  refused for everyone, whether it comes from a browser or from server-side code.

viser internals used (viser/infra/_infra.py, viser/_viser.py of 1.1.1): each connection
streams ``WebsockServer._broadcast_buffer.window_generator(client_id, ...)`` (the shared state,
replayed from its persistent backlog when the generator is created) and its own per-client
buffer; incoming messages go to ``WebsockServer._handle_incoming_message`` (server-scoped
handlers: shared GUI and scene) and to the connection's own handlers (camera, per-client GUI);
``ShareUrlRequest`` is a server-scoped handler calling ``ViserServer.request_share_url``.
"""

from __future__ import annotations

import asyncio
import secrets
import threading
import time
import urllib.parse
from collections.abc import Callable

TOKEN_REFUSAL = "this browser is not unlocked: enter the access token"


class TokenGate:
    """Which browsers are authorised. Without a token, all; with one, those that entered it."""

    def __init__(self, server, token: str | None) -> None:
        if token is not None and (not isinstance(token, str) or len(token) < 8):
            raise ValueError("an access token must be a string of at least 8 characters")
        self.token = token
        self._server = server
        self._unlocked: set[int] = set()
        self._lock = threading.Lock()
        if token is not None:
            server.on_client_connect(self._on_connect)
            server.on_client_disconnect(self._on_disconnect)

    def authorised(self, client_id: int | None) -> bool:
        if self.token is None:
            return True
        with self._lock:
            return client_id in self._unlocked

    def unlock(self, client_id: int, attempt: str) -> bool:
        """Unlock ``client_id`` if ``attempt`` is the token (constant-time compare)."""
        ok = isinstance(attempt, str) and secrets.compare_digest(
            attempt.encode(), str(self.token).encode()
        )
        if ok:
            with self._lock:
                self._unlocked.add(client_id)
        return ok

    def _on_connect(self, client) -> None:
        if self.unlock(client.client_id, _url_token(self._server, client.client_id)):
            return  # opened with the printed URL, which carries the token
        with client.gui.add_folder("Access", order=-100) as folder:
            client.gui.add_markdown("Enter the access token to see and steer the console.")
            text = client.gui.add_text("access token", "")
            button = client.gui.add_button("Unlock")

        @button.on_click
        def _(_event) -> None:
            if self.unlock(client.client_id, text.value):
                folder.remove()
                client.add_notification(
                    "Unlocked", "this browser may watch and steer", auto_close_seconds=3.0
                )
            else:
                text.value = ""
                client.add_notification(
                    "Wrong token", "the console stays locked", color="red", auto_close_seconds=3.0
                )

    def _on_disconnect(self, client) -> None:
        with self._lock:
            self._unlocked.discard(client.client_id)


def token_url(host: str, port: int, token: str | None) -> str:
    """The URL the operator opens: with a token, the page's websocket address carries it.

    The viser client connects to the address in its ``?websocket=`` query parameter; the
    token rides in that address's own query, which the server reads on connection.
    """
    page = f"http://{host}:{port}/"
    if token is None:
        return page
    ws = f"ws://{host}:{port}/?" + urllib.parse.urlencode({"token": token})
    return page + "?" + urllib.parse.urlencode({"websocket": ws})


def _url_token(server, client_id: int) -> str:
    """The token in the query of ``client_id``'s websocket request, or "" (viser internals)."""
    try:
        conn = server._websock_server._live_connections[client_id]
        query = urllib.parse.urlparse(conn.request.path).query
    except (AttributeError, KeyError):
        return ""
    values = urllib.parse.parse_qs(query).get("token", [])
    return values[0] if len(values) == 1 else ""


class ControlLease:
    """One holder (a client id) at a time. ``on_change(old, new)`` is called on every change."""

    def __init__(self, on_change: Callable[[int | None, int | None], None] | None = None) -> None:
        self._holder: int | None = None
        self._lock = threading.Lock()
        self._on_change = on_change

    @property
    def holder(self) -> int | None:
        return self._holder

    def _set(self, new: int | None) -> None:
        old, self._holder = self._holder, new
        if old != new and self._on_change is not None:
            self._on_change(old, new)

    def claim(self, client_id: int) -> bool:
        """True when ``client_id`` holds the lease, taking it if it is free."""
        with self._lock:
            if self._holder is None:
                self._set(client_id)
            return self._holder == client_id

    def take(self, client_id: int) -> int | None:
        """The explicit takeover; returns the previous holder."""
        with self._lock:
            old = self._holder
            self._set(client_id)
            return old

    def release(self, client_id: int) -> bool:
        """Release the lease if ``client_id`` holds it (disconnect); True if it did."""
        with self._lock:
            if self._holder != client_id:
                return False
            self._set(None)
            return True


class ServerGuard:
    """Counts what :func:`guard_server` refused: ``dropped`` (unauthorised or over the rate),
    ``rate_limited`` (over ``max_rate`` [1/s]), ``malformed`` (viser's handler refused it),
    ``share_refusals`` (share-URL requests)."""

    def __init__(self, max_rate: float) -> None:
        self.max_rate = max_rate
        # set by the console: who may steer now, and the GUI elements any authorised client
        # may use (E-STOP, "Take control"); messages of the others are dropped
        self.may_steer: Callable[[int], bool] | None = None
        self.open_uuids: frozenset[str] = frozenset()
        self.watcher_dropped = 0
        self.dropped = 0
        self.rate_limited = 0
        self.share_refusals = 0
        self.malformed = 0
        self._windows: dict[int, tuple[float, int]] = {}

    def allow_rate(self, client_id: int, now: float) -> bool:
        """At most ``max_rate`` messages per second per client (1 s fixed windows)."""
        start, count = self._windows.get(client_id, (now, 0))
        if now - start >= 1.0:
            start, count = now, 0
        count += 1
        self._windows[client_id] = (start, count)
        if len(self._windows) > 1024:  # backstop: forget clients that went quiet
            self._windows = {k: v for k, v in self._windows.items() if now - v[0] < 2.0}
        return count <= self.max_rate

    def forget(self, client_id: int) -> None:
        """Drop the rate window of a connection that closed (else one entry per client)."""
        self._windows.pop(client_id, None)

    @property
    def tracked_clients(self) -> int:
        """How many connections have a rate window now."""
        return len(self._windows)


def _restore(server, client, message) -> None:
    """Show a watcher's browser the shared value again after dropping its change."""
    from viser import _messages

    if not isinstance(message, _messages.GuiUpdateMessage):
        return
    handle = server.gui._gui_input_handle_from_uuid.get(message.uuid)
    if handle is None or handle._impl.is_button or "value" not in message.updates:
        return
    client._websock_connection.queue_message(
        _messages.GuiUpdateMessage(message.uuid, {"value": handle._impl.value})
    )


def _not_a_bool_for_a_checkbox(server, message) -> bool:
    """A checkbox update whose value is not a bool: viser would cast it (None or [] to False,
    a string or [1, 2] to True) before any callback could see what was sent, so it is refused
    here, before viser stores it."""
    from viser import _messages

    if not isinstance(message, _messages.GuiUpdateMessage) or "value" not in message.updates:
        return False
    handle = server.gui._gui_input_handle_from_uuid.get(message.uuid)
    if handle is None or handle._impl.is_button or type(handle._impl.value) is not bool:
        return False
    return type(message.updates["value"]) is not bool


def guard_server(server, gate: TokenGate, max_rate: float = 200.0) -> ServerGuard:
    """Enforce ``gate`` and refuse share URLs inside ``server`` (a viser.ViserServer)."""
    from viser import _messages

    guard = ServerGuard(max_rate)
    ws = server._websock_server

    def refuse_share(client_id=None, _message=None) -> None:
        guard.share_refusals += 1
        client = server.get_clients().get(client_id) if client_id is not None else None
        if client is not None:
            client.add_notification(
                "Refused", "share URLs (public tunnels) are disabled", color="red"
            )
        return None

    # the share-URL request: viser's handler is replaced, and so is the method itself
    if _messages.ShareUrlRequest in ws._incoming_handlers:
        ws.unregister_handler(_messages.ShareUrlRequest)
    ws.register_handler(
        _messages.ShareUrlRequest,
        lambda client_id, msg: server._thread_executor.submit(refuse_share, client_id),
    )
    server.request_share_url = lambda *a, **k: refuse_share()

    inner_handle = ws._handle_incoming_message

    async def gated_incoming(client_id, message) -> None:
        if not guard.allow_rate(client_id, time.monotonic()):
            guard.rate_limited += 1
            return
        clients = server.get_clients()
        if not gate.authorised(client_id) or client_id not in clients:
            guard.dropped += 1  # unauthorised, or not a full client (no camera yet)
            return
        if guard.may_steer is not None and getattr(message, "uuid", None) not in guard.open_uuids:
            if not guard.may_steer(client_id):  # a watcher: its input never touches shared state
                guard.watcher_dropped += 1
                _restore(server, clients[client_id], message)
                return
        if _not_a_bool_for_a_checkbox(server, message):
            guard.malformed += 1
            _restore(server, clients[client_id], message)  # its box shows the shared value
            return
        try:
            await inner_handle(client_id, message)
        except Exception:  # viser's own handlers assert/cast crafted values: drop them
            guard.malformed += 1

    ws._handle_incoming_message = gated_incoming
    # every connection, also one that never became a full client (no camera message)
    ws.on_client_disconnect(lambda connection: guard.forget(connection.client_id))

    buffer = ws._broadcast_buffer
    inner_windows = buffer.window_generator

    def gated_windows(client_id, backlog_done_message=None):
        async def windows():
            while not gate.authorised(client_id):  # nothing shared until unlocked
                await asyncio.sleep(0.05)
            gen = inner_windows(client_id, backlog_done_message=backlog_done_message)
            try:
                async for window in gen:
                    yield window
            finally:
                await gen.aclose()

        return windows()

    buffer.window_generator = gated_windows
    return guard
