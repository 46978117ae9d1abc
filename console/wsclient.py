"""A headless console client: a raw websocket that speaks viser's wire protocol.

It makes the handshake a browser makes (the ``viser-v<version>`` subprotocol and the
first camera message), from a chosen source address (``127.0.0.3`` and so on: every
127/8 address is this machine), decodes what the server sends (zstd-compressed msgpack
windows of messages) and sends whatever it is told to: well-formed GUI updates,
wrong-typed ones, garbage bytes. ``boxfish soak`` keeps such clients connected for
its whole run; the hostile-browser tests attack the console with them.

Public names: :class:`RawClient`, :func:`connect`.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import msgspec
import viser
import websockets.sync.client
import zstandard
from websockets.exceptions import ConnectionClosed

__all__ = ["RawClient", "connect"]

GUARD_S = 60.0


class RawClient:
    """One websocket connection to a console, with every message it has received."""

    def __init__(self, ws: Any, *, keep: bool = True) -> None:
        self.ws = ws
        self.keep = keep
        """Keep every received message in :attr:`messages` (False: only count them)."""
        self.messages: list[dict[str, Any]] = []
        self.received = 0
        """Messages received so far."""
        self._zstd = zstandard.ZstdDecompressor()

    # ---------------------------------------------------------------- receiving

    def _decode(self, raw: bytes) -> list[dict[str, Any]]:
        size = int.from_bytes(raw[0:8], "little")
        compressed = int.from_bytes(raw[8:16], "little")
        inner = self._zstd.decompress(raw[16 : 16 + compressed], max_output_size=size)
        window = msgspec.msgpack.decode(inner)
        return list(window.get("messages", ()))

    def receive(self, timeout: float) -> list[dict[str, Any]]:
        """The messages of the next window (empty when none came within ``timeout``)."""
        try:
            raw = self.ws.recv(timeout=timeout)
        except TimeoutError:
            return []
        if not isinstance(raw, bytes):
            return []
        got = self._decode(raw)
        self.received += len(got)
        if self.keep:
            self.messages.extend(got)
        return got

    def until(self, pred: Callable[[dict[str, Any]], bool], what: str) -> dict[str, Any]:
        """The first message (received so far or from now on) that ``pred`` accepts."""
        for m in self.messages:
            if pred(m):
                return m
        deadline = time.monotonic() + GUARD_S
        while time.monotonic() < deadline:
            for m in self.receive(0.5):
                if pred(m):
                    return m
        raise AssertionError(f"waited {GUARD_S:g} s (hang guard) for {what}")

    def drain(self) -> None:
        """Take in what the server has sent so far (windows already on their way)."""
        while self.receive(0.05):
            pass

    def gui(self) -> dict[str, dict[str, Any]]:
        """Every GUI element this client was shown: uuid -> its creation message."""
        out: dict[str, dict[str, Any]] = {}
        for m in self.messages:
            kind = str(m.get("type", ""))
            if kind.startswith("Gui") and "uuid" in m and "props" in m:
                out[str(m["uuid"])] = m
        return out

    def uuid_of(self, label: str) -> str:
        """The uuid of the GUI element labelled ``label`` (waits for it)."""
        m = self.until(
            lambda m: isinstance(m.get("props"), dict) and m["props"].get("label") == label,
            f"a GUI element labelled {label!r}",
        )
        return str(m["uuid"])

    def notifications(self) -> list[str]:
        """The bodies of the notifications shown to this client, oldest first."""
        return [
            str(m.get("props", {}).get("body", ""))
            for m in self.messages
            if m.get("type") == "NotificationShowMessage" and isinstance(m.get("props"), dict)
        ]

    # ------------------------------------------------------------------ sending

    def send(self, message: dict[str, Any]) -> None:
        self.ws.send(msgspec.msgpack.encode(message))

    def send_bytes(self, data: bytes | str) -> None:
        self.ws.send(data)

    def send_camera(self, width: int = 1400, height: int = 860) -> None:
        """The ``ViewerCameraMessage`` a browser sends once its canvas is up (viser
        waits for it before a client's camera, and so its controls, can be set up)."""
        self.send(
            {
                "type": "ViewerCameraMessage",
                "wxyz": [1.0, 0.0, 0.0, 0.0],
                "position": [1.6, 1.1, 5.0],
                "fov": 0.9,
                "near": 0.01,
                "far": 100.0,
                "image_height": height,
                "image_width": width,
                "look_at": [1.6, 1.1, 0.0],
                "up_direction": [0.0, 0.0, 1.0],
            }
        )

    def update(self, uuid: str, **updates: Any) -> None:
        """A ``GuiUpdateMessage`` (what a browser sends when a control changes)."""
        self.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": updates})

    @property
    def open(self) -> bool:
        try:
            self.ws.ping().wait(GUARD_S)
        except ConnectionClosed:
            return False
        return True


@contextmanager
def connect(
    host: str, port: int, *, source: str = "127.0.0.3", keep: bool = True
) -> Iterator[RawClient]:
    """A :class:`RawClient` connected to ``host:port`` from address ``source`` (``keep``:
    whether it keeps what it receives)."""
    sock = socket.create_connection((host, port), timeout=GUARD_S, source_address=(source, 0))
    ws = websockets.sync.client.connect(
        f"ws://{host}:{port}",
        sock=sock,
        subprotocols=[websockets.Subprotocol(f"viser-v{viser.__version__}")],
        max_size=None,
        open_timeout=GUARD_S,
    )
    client = RawClient(ws, keep=keep)
    client.send_camera()
    try:
        yield client
    finally:
        ws.close()


def main(argv: list[str] | None = None) -> int:
    """``python -m console.wsclient --port P [--clients K]``: keep K headless clients
    connected to a console on this machine, reading everything it sends, until stdin
    closes (``boxfish soak`` runs them in this separate process, so that the console's
    memory is measured without theirs). Prints ``connected K`` once all are connected;
    a client whose connection fails prints one ``error:`` line on stderr and exit
    status 1 follows."""
    import argparse
    import sys
    import threading

    p = argparse.ArgumentParser(prog="python -m console.wsclient")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, required=True)
    p.add_argument("--clients", type=int, default=2)
    args = p.parse_args(argv)
    stop = threading.Event()
    ready = threading.Barrier(args.clients + 1)
    failed: list[str] = []

    def run(k: int) -> None:
        try:
            with connect(args.host, args.port, source=args.host, keep=False) as c:
                ready.wait()
                while not stop.is_set():
                    c.receive(0.5)
        except Exception as e:  # reported on stderr: the soak counts it as an error
            if not stop.is_set():
                failed.append(f"client {k}: {type(e).__name__} {e}")
                print(f"error: client {k}: {type(e).__name__} {e}", file=sys.stderr, flush=True)
            ready.abort()

    threads = [threading.Thread(target=run, args=(k,), daemon=True) for k in range(args.clients)]
    for t in threads:
        t.start()
    try:
        ready.wait()
        print(f"connected {args.clients}", flush=True)
    except threading.BrokenBarrierError:
        pass
    sys.stdin.read()  # until the soak closes our stdin
    stop.set()
    for t in threads:
        t.join(timeout=5.0)
    return 1 if failed else 0


if __name__ == "__main__":  # pragma: no cover - run by boxfish soak
    raise SystemExit(main())
