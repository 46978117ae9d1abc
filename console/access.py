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
:func:`refuse`, :class:`ConsoleServer`.
"""

from __future__ import annotations

import hmac
import logging
import threading
import time
from typing import Literal

import viser

__all__ = [
    "LOOPBACK_HOSTS",
    "VIEW_ONLY",
    "Access",
    "ConsoleServer",
    "OperatorGate",
    "is_loopback",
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

    Args:
        open_to_all: every client is an operator (loopback bind).
        passphrase: the operator passphrase (required when not ``open_to_all``).
        max_failures: wrong attempts before a client is locked out for ``lockout_s``.
        lockout_s: lockout after too many wrong attempts [s].
    """

    def __init__(
        self,
        *,
        open_to_all: bool,
        passphrase: str = "",
        max_failures: int = 5,
        lockout_s: float = 30.0,
    ) -> None:
        self.open_to_all = open_to_all
        self._passphrase = passphrase.encode()
        self._operators: set[int] = set()
        self._failures: dict[int, tuple[int, float]] = {}
        self._max_failures = max_failures
        self._lockout_s = lockout_s
        self._lock = threading.Lock()

    def is_operator(self, client_id: int | None) -> bool:
        if client_id is None:
            return False
        if self.open_to_all:
            return True
        with self._lock:
            return client_id in self._operators

    def try_passphrase(self, client_id: int, attempt: str) -> Literal["granted", "wrong", "locked"]:
        """Grant operator rights to ``client_id`` if ``attempt`` is the passphrase."""
        now = time.monotonic()
        with self._lock:
            count, since = self._failures.get(client_id, (0, now))
            if count >= self._max_failures and now - since < self._lockout_s:
                return "locked"
            if count >= self._max_failures:
                count = 0
            if self._passphrase and hmac.compare_digest(attempt.encode(), self._passphrase):
                self._operators.add(client_id)
                self._failures.pop(client_id, None)
                return "granted"
            self._failures[client_id] = (count + 1, now)
            return "wrong"

    def forget(self, client_id: int) -> None:
        with self._lock:
            self._operators.discard(client_id)
            self._failures.pop(client_id, None)


def refuse(client: viser.ClientHandle | None, message: str) -> None:
    """A red "Refused" notice in one browser (nothing when it is unknown).

    A browser that has gone already costs nothing: viser buffers the message for it.
    """
    if client is None:
        return
    client.add_notification("Refused", message, color="red", auto_close_seconds=5.0)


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
    """A viser server that never opens a public share tunnel.

    viser lets any connected browser ask for a share URL (a tunnel through a public
    relay); the console must not be reachable that way, so the request is refused.
    """

    refused_share_requests: int = 0

    def request_share_url(self, verbose: bool = True) -> str | None:  # noqa: ARG002
        self.refused_share_requests += 1
        logger.warning("refused a request to open a public share tunnel")
        return None
