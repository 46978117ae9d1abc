"""Who may steer the console: operators, visitors, and the server-side gate they pass.

viser has no authentication and no read-only viewer (NOTES.md), so the console keeps
its own separation. On a loopback bind every browser is an operator; listening beyond
loopback, every browser starts as a visitor and becomes an operator by entering the
passphrase (:class:`Access`). Whatever a browser sends — a click on a control only
operators are shown, or a GUI message forged by hand — reaches
:meth:`OperatorGate.allow` on the server before it can become a command, and a refused
browser is told so with :func:`refuse`. :class:`ConsoleServer` refuses every request to
open a public share tunnel.

Public names: :func:`is_loopback`, :class:`Access`, :class:`OperatorGate`,
:func:`refuse`, :func:`masked_input_html`, :class:`ConsoleServer`.
"""

from __future__ import annotations

import asyncio
import hmac
import logging
import math
import threading
import time
import weakref
from collections.abc import Callable, Coroutine
from dataclasses import dataclass
from typing import Any, Literal

import viser

__all__ = [
    "LOOPBACK_HOSTS",
    "VIEW_ONLY",
    "Access",
    "ConsoleServer",
    "OperatorGate",
    "is_loopback",
    "masked_input_html",
    "refuse",
]

logger = logging.getLogger(__name__)

LOOPBACK_HOSTS = frozenset({"127.0.0.1", "localhost", "::1"})

VIEW_ONLY = "This browser is view-only. Enter the operator passphrase to steer."
"""What a visitor is told when it tries to steer."""


def is_loopback(host: str) -> bool:
    """Whether ``host`` is the loopback address the console trusts without a passphrase.

    Deliberately narrow: only 127.0.0.1, localhost and ::1. Any other address
    (0.0.0.0, a LAN address, even 127.0.0.2) counts as listening beyond loopback.
    """
    return host.strip().lower() in LOOPBACK_HOSTS


class Access:
    """Which clients may steer. Thread-safe; checked on every command.

    Wrong passphrases are counted per remote address (a browser that reconnects gets a
    new client id but keeps its address): after ``max_failures`` wrong tries the address
    is locked out for ``lockout_s``, and every further lockout of the same address lasts
    twice as long as the one before, up to ``max_lockout_s``. A lockout survives
    disconnects and is logged as one line. Without an address (a unit test, an
    unknown transport) the client id stands in for it.

    Args:
        open_to_all: every client is an operator (loopback bind).
        passphrase: the operator passphrase (required when not ``open_to_all``).
        max_failures: wrong attempts before an address is locked out.
        lockout_s: the first lockout [s]; each next one doubles.
        max_lockout_s: the longest lockout [s].
        clock: monotonic time [s] (tests pass their own).
    """

    def __init__(
        self,
        *,
        open_to_all: bool,
        passphrase: str = "",
        max_failures: int = 5,
        lockout_s: float = 30.0,
        max_lockout_s: float = 3600.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.open_to_all = open_to_all
        self._passphrase = passphrase.encode()
        self._operators: set[int] = set()
        self._tries: dict[str, _Tries] = {}
        self._max_failures = max_failures
        self._lockout_s = lockout_s
        self._max_lockout_s = max_lockout_s
        self._clock = clock
        self._lock = threading.Lock()

    def is_operator(self, client_id: int | None) -> bool:
        if client_id is None:
            return False
        if self.open_to_all:
            return True
        with self._lock:
            return client_id in self._operators

    @staticmethod
    def _key(client_id: int, address: str | None) -> str:
        return address if address else f"client {client_id}"

    def locked_for(self, client_id: int, address: str | None = None) -> float:
        """How long ``address`` (or ``client_id``) stays locked out [s]; 0 when it is not."""
        with self._lock:
            tries = self._tries.get(self._key(client_id, address))
            return 0.0 if tries is None else max(0.0, tries.locked_until - self._clock())

    def try_passphrase(
        self, client_id: int, attempt: str, *, address: str | None = None
    ) -> Literal["granted", "wrong", "locked"]:
        """Grant operator rights to ``client_id`` if ``attempt`` is the passphrase and
        its ``address`` is not locked out (a locked address is refused even the right
        passphrase until the lockout ends)."""
        key = self._key(client_id, address)
        with self._lock:
            now = self._clock()
            tries = self._tries.get(key)
            if tries is None:
                self._prune(now)
                tries = self._tries[key] = _Tries()
            if now < tries.locked_until:
                return "locked"
            if self._passphrase and hmac.compare_digest(attempt.encode(), self._passphrase):
                self._operators.add(client_id)
                del self._tries[key]
                return "granted"
            tries.failures += 1
            if tries.failures >= self._max_failures:
                lock_s = min(self._max_lockout_s, self._lockout_s * 2.0**tries.lockouts)
                tries.failures = 0
                tries.lockouts += 1
                tries.locked_until = now + lock_s
                logger.warning(
                    "operator passphrase: %d wrong tries from %s; locked out for %.0f s "
                    "(lockout %d)",
                    self._max_failures,
                    key,
                    lock_s,
                    tries.lockouts,
                )
            return "wrong"

    def _prune(self, now: float) -> None:
        """Keep the table bounded: drop addresses whose last lockout ended long ago."""
        if len(self._tries) < _MAX_ADDRESSES:
            return
        stale = [k for k, t in self._tries.items() if now - t.locked_until > self._max_lockout_s]
        for k in stale:
            del self._tries[k]

    def forget(self, client_id: int) -> None:
        """A client left: it is no longer an operator (its address keeps any lockout)."""
        with self._lock:
            self._operators.discard(client_id)


_MAX_ADDRESSES = 4096
"""Addresses the lockout table keeps before it drops those long unlocked."""


@dataclass
class _Tries:
    """Wrong passphrases from one address: since the last lockout, and lockouts so far."""

    failures: int = 0
    lockouts: int = 0
    locked_until: float = -math.inf


def handle_removed(e: BaseException) -> bool:
    """Whether ``e`` is viser refusing a write to a GUI handle already removed: the
    render thread took a browser's widgets just before that browser left or rebuilt
    them. Nothing is wrong then; the next render tick no longer has them."""
    return isinstance(e, RuntimeError) and "on a removed" in str(e)


def refuse(client: viser.ClientHandle | None, message: str) -> None:
    """A red "Refused" notice in one browser (nothing when it is unknown).

    A browser that has gone already costs nothing: viser buffers the message for it.
    """
    if client is None:
        return
    client.add_notification("Refused", message, color="red", auto_close_seconds=5.0)


def masked_input_html(field: viser.GuiTextHandle) -> str:
    """A ``<style>`` for ``gui.add_html`` that shows what is typed into ``field`` as
    discs, as a password input does (the passphrase: not for the next person to read).

    viser 1.1.1's text input has no password mode and its ``<input>`` no id of its own,
    so the rule finds it through the label viser ties to the handle (``<label
    for=UUID>``) in the same row. Chromium, Safari and Firefox 114 or later honour
    ``-webkit-text-security``; what is typed still reaches the server as the field's
    value, like any input's.
    """
    uuid = field._impl.uuid  # noqa: SLF001 (viser's id of the control: no public name)
    return (
        f'<style>div:has(> div > p > label[for="{uuid}"]) input'
        "{-webkit-text-security:disc}</style>"
    )


class OperatorGate:
    """The server-side operator check: every command and action from a browser passes it.

    Args:
        access: who may steer.
        keep: how many refusals :attr:`refused` keeps.

    Attributes:
        refused: (client id, what) of refused requests, newest last (for tests and audits).
    """

    def __init__(self, access: Access, *, keep: int = 100) -> None:
        self.access = access
        self.refused: list[tuple[int | None, str]] = []
        self._keep = keep
        self._lock = threading.Lock()  # callbacks run on viser's thread pool

    def allow(
        self, client_id: int | None, what: str, *, client: viser.ClientHandle | None = None
    ) -> bool:
        """Whether ``client_id`` may ``what``; a refusal is recorded and the browser
        (``client``, when given) is told it is view-only."""
        if self.access.is_operator(client_id):
            return True
        with self._lock:
            self.refused.append((client_id, what))
            del self.refused[: -self._keep]
        refuse(client, VIEW_ONLY)
        return False


class ConsoleServer(viser.ViserServer):
    """A viser server that never opens a public share tunnel and that nothing a browser
    sends can crash.

    viser lets any connected browser ask for a share URL (a tunnel through a public
    relay); the console must not be reachable that way, so the request is refused.

    viser trusts what browsers send: bytes that are not a message end the connection
    with a traceback ("connection handler failed"), and a GUI update whose property or
    value does not fit the control raises inside the server's event loop ("Task
    exception was never retrieved"), after it may have set part of the control's state.
    The console catches both at the boundary (:class:`BrowserGuard`): the message is
    dropped, the control's state is put back as it was, the connection stays up, and
    the server logs one rate-limited line per browser instead of a traceback.
    """

    refused_share_requests: int = 0

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.guard = BrowserGuard(self)

    def request_share_url(self, verbose: bool = True) -> str | None:  # noqa: ARG002
        self.refused_share_requests += 1
        logger.warning("refused a request to open a public share tunnel")
        return None

    def remote_address(self, client_id: int | None) -> str | None:
        """The IP address a connected browser's websocket comes from (None when gone)."""
        if client_id is None:
            return None
        connection = self._websock_server._live_connections.get(client_id)
        remote = getattr(connection, "remote_address", None)
        if not remote:
            return None
        return str(remote[0])

    def ping(self, client_id: int, timeout: float) -> bool:
        """Ping a browser's websocket and wait up to ``timeout`` [s] for its answer
        (browsers answer pings themselves: a live tab does, a frozen or cut-off one
        does not). The manual override's heartbeat (:mod:`console.manual_view`).
        False when the browser is gone or does not answer in time."""
        ws = self._websock_server
        connection = ws._live_connections.get(client_id)
        loop = ws._background_event_loop
        if connection is None or loop is None or loop.is_closed():
            return False

        async def answered() -> bool:
            waiter = await connection.ping()
            await asyncio.wait_for(waiter, timeout)
            return True

        try:
            future = asyncio.run_coroutine_threadsafe(answered(), loop)
        except RuntimeError:  # the loop is closing
            return False
        try:
            return bool(future.result(timeout + 0.5))
        except Exception:  # gone, closed, timed out: not heard from
            future.cancel()
            return False


class BrowserGuard:
    """The console's boundary against what browsers send (see :class:`ConsoleServer`).

    It wraps viser's message dispatch, on the server and on every client connection,
    and its websocket receive loop (viser has no hook for either: NOTES.md), so that a
    message that raises while viser or the console handles it is dropped, with the GUI
    control it addressed restored, and is counted and logged at most once per
    ``log_every_s`` per browser.

    Attributes:
        dropped: messages dropped, per remote address (or client id).
    """

    log_every_s = 10.0

    def __init__(self, server: ConsoleServer) -> None:
        self._server = server
        self.dropped: dict[str, int] = {}
        self._logged: dict[str, tuple[float, int]] = {}
        self._lock = threading.Lock()
        _install_receive_guard()
        _guards[server.get_port()] = self
        ws = server._websock_server
        ws._handle_incoming_message = self._guarded(  # type: ignore[method-assign]
            ws._handle_incoming_message, lambda: server.gui
        )
        server.on_client_connect(self._on_connect)

    def _on_connect(self, client: viser.ClientHandle) -> None:
        conn = client._websock_connection
        conn._handle_incoming_message = self._guarded(  # type: ignore[method-assign]
            conn._handle_incoming_message, lambda: client.gui
        )

    def _guarded(
        self,
        dispatch: Callable[[Any, Any], Coroutine[Any, Any, None]],
        gui: Callable[[], Any],
    ) -> Callable[[Any, Any], Coroutine[Any, Any, None]]:
        async def guarded(client_id: Any, message: Any) -> None:
            saved = _gui_state(gui(), message)
            try:
                await dispatch(client_id, message)
            except Exception as e:  # what a browser sent does not fit: drop it
                _restore(saved)
                self.refuse(client_id, f"{type(message).__name__}: {type(e).__name__} {e}")

        return guarded

    def refuse(self, who: int | str | None, what: str) -> None:
        """Count a dropped message from ``who`` (a client id or an address) and log it,
        one line per browser per ``log_every_s``."""
        if isinstance(who, int):
            key = self._server.remote_address(who) or f"client {who}"
        else:
            key = who or "unknown"
        now = time.monotonic()
        with self._lock:
            self.dropped[key] = self.dropped.get(key, 0) + 1
            last, quiet = self._logged.get(key, (-math.inf, 0))
            if now - last < self.log_every_s:
                self._logged[key] = (last, quiet + 1)
                return
            self._logged[key] = (now, 0)
        more = f" (and {quiet} more since the last line)" if quiet else ""
        logger.warning("ignored a message from browser %s that does not fit: %s%s", key, what, more)


def _gui_state(gui: Any, message: Any) -> tuple[Any, dict[str, Any]] | None:
    """The properties of the GUI control a ``GuiUpdateMessage`` addresses, as they are
    now (None for any other message, or a control that is not there)."""
    updates = getattr(message, "updates", None)
    uuid = getattr(message, "uuid", None)
    if not isinstance(updates, dict) or not isinstance(uuid, str):
        return None
    handle = getattr(gui, "_gui_input_handle_from_uuid", {}).get(uuid)
    if handle is None:
        return None
    impl = handle._impl
    return impl, {k: getattr(impl, k) for k in updates if isinstance(k, str) and hasattr(impl, k)}


def _restore(saved: tuple[Any, dict[str, Any]] | None) -> None:
    if saved is not None:
        impl, values = saved
        for k, v in values.items():
            setattr(impl, k, v)


_receive_guard_installed = False
_guards: weakref.WeakValueDictionary[int, BrowserGuard] = weakref.WeakValueDictionary()
"""The guard of each console server in this process, by the port it listens on."""


def _port_of(websocket: Any) -> int | None:
    local = getattr(websocket, "local_address", None)
    return int(local[1]) if local else None


def _install_receive_guard() -> None:
    """Replace viser's websocket receive loop with one that drops what it cannot decode.

    viser's loop (``viser.infra._infra._message_consumer``) ends the connection, with a
    traceback in the log, on the first frame that is not a message (text, or bytes that
    are not msgpack of a known message). The replacement decodes the same way and hands
    on the same messages; a frame it cannot decode is logged through the server's
    :class:`BrowserGuard` and skipped. Installed once per process.
    """
    global _receive_guard_installed
    if _receive_guard_installed:
        return
    from viser.infra import _infra

    async def receive(websocket: Any, handle_message: Any, message_class: Any) -> None:
        while True:
            raw = await websocket.recv()
            try:
                if not isinstance(raw, bytes):
                    raise TypeError("a text frame")
                message = message_class.deserialize(raw)
            except Exception as e:
                address = getattr(websocket, "remote_address", None)
                who = str(address[0]) if address else None
                port = _port_of(websocket)
                guard = _guards.get(port) if port is not None else None
                if guard is not None:
                    guard.refuse(who, f"undecodable frame: {type(e).__name__} {e}")
                else:
                    logger.warning("ignored an undecodable frame from browser %s", who)
                continue
            handle_message(message)

    _infra._message_consumer = receive  # type: ignore[assignment]
    _receive_guard_installed = True
