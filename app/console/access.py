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
import hashlib
import hmac
import threading
import time
import urllib.parse
import weakref
from collections import Counter
from collections.abc import Callable

from app.console import whitelist as wl
from app.console.guesses import GuessThrottle

TOKEN_REFUSAL = "this browser is not unlocked: enter the access token"
MIN_TOKEN_LENGTH = 8  # [characters]
_ALLOWED, _REFUSED, _CLOSE = object(), object(), object()  # verdicts of the guard


def check_token(token) -> None:
    """Refuse a token that is not a str of at least MIN_TOKEN_LENGTH characters (None: no
    token). Called before anything binds a port, so a bad token ends with this message."""
    if token is None:
        return
    if not isinstance(token, str) or len(token) < MIN_TOKEN_LENGTH or token != token.strip():
        raise ValueError(
            f"an access token must be a string of at least {MIN_TOKEN_LENGTH} characters "
            "without leading or trailing whitespace"
        )


def _digest(text: str) -> bytes:
    return hashlib.sha256(text.encode("utf-8", "surrogatepass")).digest()


class TokenGate:
    """Which browsers are authorised. Without a token, all; with one, those that entered it."""

    def __init__(self, server, token: str | None, throttle: GuessThrottle | None = None) -> None:
        check_token(token)
        self.token = token
        self.throttle = throttle or GuessThrottle()
        self._digest = None if token is None else _digest(token)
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

    def matches(self, attempt) -> bool:
        """Whether ``attempt`` is the whole token: a str, compared as SHA-256 digests with
        ``hmac.compare_digest``, so the time taken depends on neither the attempt's length nor
        how much of it is right. No prefix, truncation, extension, case change or added
        whitespace matches; the empty string never does."""
        if self._digest is None or not isinstance(attempt, str):
            return False
        return hmac.compare_digest(_digest(attempt), self._digest)

    def unlock(self, client_id: int, attempt, key: object = None) -> bool:
        """Unlock ``client_id`` if ``attempt`` is the token. Attempts are throttled per ``key``
        (the remote address): after a few wrong ones, a lockout that doubles
        (app/console/guesses.py) during which nothing is compared."""
        ok = self.throttle.attempt(key, lambda: self.matches(attempt))
        if ok:
            with self._lock:
                self._unlocked.add(client_id)
        return bool(ok)

    def _on_connect(self, client) -> None:
        key = _remote_host(self._server, client.client_id)
        url_token = _url_token(self._server, client.client_id)
        if url_token and self.unlock(client.client_id, url_token, key):
            return  # opened with the printed URL, which carries the token
        with client.gui.add_folder("Access", order=-100) as folder:
            client.gui.add_markdown("Enter the access token to see and steer the console.")
            text = client.gui.add_text("access token", "")
            button = client.gui.add_button("Unlock")

        @button.on_click
        def _(_event) -> None:
            if self.unlock(client.client_id, text.value, key):
                folder.remove()
                client.add_notification(
                    "Unlocked", "this browser may watch and steer", auto_close_seconds=3.0
                )
                return
            text.value = ""
            wait = self.throttle.wait(key)
            why = f"too many wrong tokens: try again in {wait:.0f} s" if wait > 0 else ""
            client.add_notification(
                "Wrong token",
                why or "the console stays locked",
                color="red",
                auto_close_seconds=3.0,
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


def _remote_host(server, client_id: int) -> object:
    """The remote host of ``client_id``'s connection (the token-guess throttle's key)."""
    try:
        address = server._websock_server._live_connections[client_id].remote_address
    except (AttributeError, KeyError):
        return None
    return address[0] if isinstance(address, tuple) and address else address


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
    """What :func:`guard_server` let through and refused, and the rules it applies.

    Rates [messages/s, 1 s windows, per connection, from its first message]: ``max_rate`` for
    an authorised client, ``unauthorised_rate`` before it has entered the token; a connection
    sending more than ``disconnect_factor`` times its rate in one window is closed (1008). The
    rate is taken as each message arrives, before it is decoded (:func:`_install_paced_consumer`):
    what a flood sends over its rate costs a byte search, not a decode.
    An authorised client's E-STOP press has its own budget (``estop_rate``) and is judged
    before any other rule, so a flood never queues it behind itself.

    Refusals are counted by kind (:mod:`app.console.whitelist`'s ``REFUSED_*``) in total
    (``refused``) and per connected client (``by_client``); :meth:`summary` is the line the
    console shows.
    """

    def __init__(
        self,
        max_rate: float = 200.0,
        unauthorised_rate: float = 100.0,
        estop_rate: float = 20.0,
        disconnect_factor: float = 5.0,
    ) -> None:
        for name, v in (
            ("max_rate", max_rate),
            ("unauthorised_rate", unauthorised_rate),
            ("estop_rate", estop_rate),
            ("disconnect_factor", disconnect_factor),
        ):
            if not isinstance(v, int | float) or not v > 0:
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        self.max_rate = float(max_rate)
        self.unauthorised_rate = float(unauthorised_rate)
        self.estop_rate = float(estop_rate)
        self.disconnect_factor = float(disconnect_factor)
        # set by the console: who may steer now, the GUI elements any authorised client may
        # use (E-STOP, "Take control"), E-STOP's own, the drag handle's name, the value checks
        # of its widgets (raise ConsoleInputError) and who hears of a refused value
        self.may_steer: Callable[[int], bool] | None = None
        self.open_uuids: frozenset[str] = frozenset()
        self.estop_uuids: frozenset[str] = frozenset()
        self.drag_names: frozenset[str] = frozenset()
        self.value_checks: dict[str, Callable[[object], object]] = {}
        self.on_value_refused: Callable[[int, str], None] | None = None
        self.on_estop: Callable[[int], None] | None = None  # an authorised E-STOP press
        self.revert_delay = 0.6  # a refused value stays in its sender's box this long [s]
        self.refused: Counter[str] = Counter()
        self.by_client: dict[int, Counter[str]] = {}
        self.passed = 0
        self.disconnected = 0
        self.last_refusal = ""
        self._windows: dict[int, tuple[float, int]] = {}
        self._estop_windows: dict[int, tuple[float, int]] = {}
        self._closing: set[int] = set()
        self.paced: set[int] = set()  # connections whose rate is taken before decoding
        self._seq: dict[tuple[int, str], int] = {}

    # -- counters ----------------------------------------------------------------------
    def refuse(self, client_id: int, kind: str, why: str = "") -> None:
        self.refused[kind] += 1
        self.by_client.setdefault(client_id, Counter())[kind] += 1
        if why:
            self.last_refusal = f"{kind} from viser-{client_id}: {why}"

    @property
    def rate_limited(self) -> int:
        return self.refused[wl.REFUSED_RATE]

    @property
    def share_refusals(self) -> int:
        return self.refused[wl.REFUSED_SHARE]

    def summary(self) -> str:
        """One line: what was refused, by kind, and who sends the most now."""
        total = sum(self.refused.values())
        if not total:
            return "guard: nothing refused"
        kinds = ", ".join(f"{k} {n}" for k, n in self.refused.most_common())
        line = f"guard refused {total}: {kinds}"
        worst = max(self.by_client.items(), key=lambda kv: sum(kv[1].values()), default=None)
        if worst is not None:
            line += f" (most from viser-{worst[0]}: {sum(worst[1].values())})"
        return line

    # -- rates ---------------------------------------------------------------------------
    @staticmethod
    def _count(windows: dict, client_id: int, now: float) -> int:
        start, count = windows.get(client_id, (now, 0))
        if now - start >= 1.0:
            start, count = now, 0
        count += 1
        windows[client_id] = (start, count)
        if len(windows) > 1024:  # backstop: forget clients that went quiet
            for k in [k for k, v in windows.items() if now - v[0] >= 2.0]:
                del windows[k]
        return count

    def allow_rate(self, client_id: int, now: float, rate: float | None = None) -> bool:
        """At most ``rate`` (default ``max_rate``) messages per second per client."""
        return self._count(self._windows, client_id, now) <= (rate or self.max_rate)

    def flooding(self, client_id: int, rate: float) -> bool:
        """Whether ``client_id`` sent over ``disconnect_factor`` x ``rate`` in this window."""
        return self._windows.get(client_id, (0.0, 0))[1] > self.disconnect_factor * rate

    def allow_estop(self, client_id: int, now: float) -> bool:
        return self._count(self._estop_windows, client_id, now) <= self.estop_rate

    def forget(self, client_id: int) -> None:
        """Drop what is kept per connection when it closes (else one entry per client)."""
        self._windows.pop(client_id, None)
        self._estop_windows.pop(client_id, None)
        self.paced.discard(client_id)
        self.by_client.pop(client_id, None)
        self._closing.discard(client_id)
        for key in [k for k in self._seq if k[0] == client_id]:
            del self._seq[key]

    @property
    def tracked_clients(self) -> int:
        """How many connections have per-connection state now."""
        return len(self._windows.keys() | self._estop_windows.keys() | self.by_client.keys())

    # -- a refused value's box -----------------------------------------------------------
    def note_value(self, client_id: int, uuid: str) -> int:
        key = (client_id, uuid)
        self._seq[key] = self._seq.get(key, 0) + 1
        return self._seq[key]

    def latest_value(self, client_id: int, uuid: str) -> int:
        return self._seq.get((client_id, uuid), 0)


def _restore(server, client_id: int, uuid: str) -> None:
    """Show ``client_id``'s browser the shared value of widget ``uuid`` again."""
    from viser import _messages

    handle = server.gui._gui_input_handle_from_uuid.get(uuid)
    client = server.get_clients().get(client_id)
    if handle is None or client is None or handle._impl.is_button:
        return
    client._websock_connection.queue_message(
        _messages.GuiUpdateMessage(uuid, {"value": handle._impl.value})
    )


# websocket connection -> pace(raw) (the guard's verdict before decoding), guarded servers only
_PACED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _install_paced_consumer() -> None:
    """Replace viser's per-connection receive loop (``viser.infra._infra._message_consumer``,
    looked up by name for each new connection) by one that, for a connection of a guarded
    server, asks the guard about each raw message before decoding it: over the rate it is
    dropped undecoded (a message carrying the E-STOP's id is always decoded and judged, it has
    its own budget), and a flooding connection is closed. Connections of other servers run
    viser's own loop unchanged."""
    from viser.infra import _infra

    if getattr(_infra._message_consumer, "_paced", False):
        return
    inner = _infra._message_consumer

    async def consumer(websocket, handle_message, message_class) -> None:
        pace = _PACED.get(websocket)
        if pace is None:
            return await inner(websocket, handle_message, message_class)
        while True:
            raw = await websocket.recv()
            if not isinstance(raw, bytes):
                raise TypeError("viser messages are binary")  # closes this connection only
            verdict = pace(raw)
            if verdict is _CLOSE:
                await websocket.close(1008, "message flood")
                await websocket.recv()  # raises ConnectionClosed: viser tears the client down
            if verdict is _ALLOWED:
                handle_message(message_class.deserialize(raw))

    consumer._paced = True
    _infra._message_consumer = consumer


def guard_server(server, gate: TokenGate, max_rate: float = 200.0) -> ServerGuard:
    """Enforce ``gate``, the whitelist (app/console/whitelist.py) and the rates inside
    ``server`` (a viser.ViserServer), and refuse share URLs.

    viser hands each incoming message to two handlers, the server's (shared GUI and scene)
    and the connection's (camera, the client's own GUI), each as a task. Here the server's is
    emptied and the connection's replaced, on connection, by a gate that judges the message
    once and only then calls both of viser's handlers: nothing refused reaches viser's state,
    its broadcast or a callback. An authorised E-STOP press is applied by the gate itself
    (``on_estop``); the rates are taken before decoding (:func:`_install_paced_consumer`).
    """
    from viser import _messages

    guard = ServerGuard(max_rate)
    ws = server._websock_server
    owner = server.scene._owner_id
    transform_types = (
        _messages.TransformControlsDragStartMessage,
        _messages.TransformControlsUpdateMessage,
        _messages.TransformControlsDragEndMessage,
    )

    def refuse_share(client_id=None) -> None:
        if client_id is None:  # server-side code
            guard.refused[wl.REFUSED_SHARE] += 1
        client = server.get_clients().get(client_id) if client_id is not None else None
        if client is not None:
            client.add_notification(
                "Refused", "share URLs (public tunnels) are disabled", color="red"
            )
        return None

    # the share-URL request: viser's handler is removed, and the method itself replaced
    for cls in (_messages.ShareUrlRequest, _messages.ShareUrlDisconnect):
        if cls in ws._incoming_handlers:
            ws.unregister_handler(cls)
    server.request_share_url = lambda *a, **k: refuse_share()

    # viser's own handler, kept from the first guard installed on this server (tests build
    # several consoles on one server: the newest guard replaces the one before)
    inner_server = ws.__dict__.setdefault("_unguarded_incoming", ws._handle_incoming_message)
    loop = server.get_event_loop()

    def restore_later(client_id: int, uuid: str) -> None:
        seq = guard.latest_value(client_id, uuid)

        def later() -> None:  # unless the client sent this widget something since
            if guard.latest_value(client_id, uuid) == seq:
                _restore(server, client_id, uuid)

        loop.call_later(guard.revert_delay, later)

    def close_flooder(client_id: int) -> None:
        conn = ws._live_connections.get(client_id)
        if conn is None or client_id in guard._closing:
            return
        guard._closing.add(client_id)
        guard.disconnected += 1
        loop.create_task(conn.close(1008, "message flood"))

    estop_bytes: dict[frozenset, tuple[bytes, ...]] = {}

    def estop_ids() -> tuple[bytes, ...]:
        ids = guard.estop_uuids
        if ids not in estop_bytes:
            estop_bytes.clear()
            estop_bytes[ids] = tuple(u.encode() for u in ids)
        return estop_bytes[ids]

    def judge(client_id: int, message) -> tuple[str, str] | None:
        """(kind, why) when ``message`` is refused; None lets it through."""
        t = type(message)
        authorised = gate.authorised(client_id)
        paced = client_id in guard.paced  # its rates were taken before decoding
        if t is _messages.GuiUpdateMessage and authorised and message.uuid in guard.estop_uuids:
            handle = server.gui._gui_input_handle_from_uuid.get(message.uuid)
            refusal = wl.gui_update_refusal(message, handle)
            if refusal is None and (paced or guard.allow_estop(client_id, time.monotonic())):
                return None  # E-STOP first: before the rate and everything else
            return refusal or (wl.REFUSED_RATE, "E-STOP pressed too often")
        rate = guard.max_rate if authorised else guard.unauthorised_rate
        if not paced and not guard.allow_rate(client_id, time.monotonic(), rate):
            if guard.flooding(client_id, rate):
                close_flooder(client_id)
            return wl.REFUSED_RATE, ""
        if t is _messages.ViewerCameraMessage:
            why = wl.camera_refusal(message)
            return None if why is None else (wl.REFUSED_CAMERA, why)
        if t is _messages.ShareUrlRequest:
            refuse_share(client_id)
            return wl.REFUSED_SHARE, "share URLs are disabled"
        client = server._connected_clients.get(client_id)
        if client is None:  # not a full client yet (no camera message)
            return wl.REFUSED_UNAUTHORISED, "not a full client"
        if t is _messages.GuiUpdateMessage:
            own = client.gui._gui_input_handle_from_uuid.get(message.uuid)
            if own is not None:  # its own widgets: the Access box
                return wl.gui_update_refusal(message, own)
            if not authorised:
                return wl.REFUSED_UNAUTHORISED, ""
            handle = server.gui._gui_input_handle_from_uuid.get(message.uuid)
            refusal = wl.gui_update_refusal(message, handle)
            if refusal is not None and refusal[0] != wl.REFUSED_VALUE:
                return refusal  # other fields, or no such widget
            steer = guard.may_steer
            if steer is not None and message.uuid not in guard.open_uuids and not steer(client_id):
                _restore(server, client_id, message.uuid)  # a watcher's box shows the value
                return wl.REFUSED_WATCHER, ""
            guard.note_value(client_id, message.uuid)
            if refusal is not None:  # the value: reported to its sender, its box reverted
                if guard.on_value_refused is not None:
                    guard.on_value_refused(client_id, refusal[1])
                restore_later(client_id, message.uuid)
                return refusal
            check = guard.value_checks.get(message.uuid)
            if check is not None:
                try:
                    check(message.updates["value"])
                except (TypeError, ValueError) as exc:  # ConsoleInputError is a ValueError
                    if guard.on_value_refused is not None:
                        guard.on_value_refused(client_id, str(exc))
                    restore_later(client_id, message.uuid)
                    return wl.REFUSED_VALUE, str(exc)
            return None
        if t in transform_types:
            if not authorised:
                return wl.REFUSED_UNAUTHORISED, ""
            why = wl.transform_refusal(message, guard.drag_names, owner)
            if why is not None:
                return wl.REFUSED_DRAG, why
            steer = guard.may_steer
            if steer is not None and not steer(client_id):
                return wl.REFUSED_WATCHER, ""
            return None
        return wl.REFUSED_TYPE, t.__name__

    async def nothing(client_id, message) -> None:
        return None  # every message is judged and dispatched by its connection's gate

    ws._handle_incoming_message = nothing
    _install_paced_consumer()

    def on_connect(conn) -> None:
        inner_conn = conn._handle_incoming_message
        websocket = ws._live_connections.get(conn.client_id)
        if websocket is not None:  # its rate is taken before decoding (_paced_consumer)
            cid = conn.client_id
            guard.paced.add(cid)

            def pace(raw: bytes):
                now, authorised = time.monotonic(), gate.authorised(cid)
                if authorised and any(u in raw for u in estop_ids()):
                    if guard.allow_estop(cid, now):  # E-STOP's own budget, never the flood's
                        return _ALLOWED
                rate = guard.max_rate if authorised else guard.unauthorised_rate
                if guard.allow_rate(cid, now, rate):
                    return _ALLOWED
                guard.refuse(cid, wl.REFUSED_RATE)
                if guard.flooding(cid, rate) and cid not in guard._closing:
                    guard._closing.add(cid)
                    guard.disconnected += 1
                    return _CLOSE
                return _REFUSED

            _PACED[websocket] = pace

        async def gated(client_id, message) -> None:
            try:
                refusal = judge(client_id, message)
            except Exception as exc:  # a message the judges did not foresee: refused
                refusal = (wl.REFUSED_TYPE, f"{type(message).__name__}: {exc!r}")
            if refusal is not None:
                guard.refuse(client_id, *refusal)
                return
            guard.passed += 1
            if type(message) is _messages.GuiUpdateMessage and message.uuid in guard.estop_uuids:
                if guard.on_estop is not None:  # pressed here: nothing for viser to do
                    guard.on_estop(client_id)
                return
            await inner_server(client_id, message)
            await inner_conn(client_id, message)

        conn._handle_incoming_message = gated

    previous = ws.__dict__.get("_guard_on_connect")
    if previous in ws._client_connect_cb:
        ws._client_connect_cb.remove(previous)
    ws._guard_on_connect = on_connect
    ws._client_connect_cb.insert(0, on_connect)  # before any other connect callback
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
