"""A hostile browser, over a raw websocket: passphrase guessing and crafted GUI messages.

The console listens beyond loopback (127.0.0.2, so a passphrase is needed); the
attacker connects from 127.0.0.3 with :mod:`console.wsclient`, making the handshake a
browser makes, and the lab's operator from 127.0.0.4. The lockout's clock is a hand
clock, so no test depends on how fast the machine is.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from conftest import HandClock, free_port, snapshot

from console.access import Access
from console.app import Console
from console.wsclient import RawClient, connect
from core.config import Config

PASSPHRASE = "tank-7"
HOST = "127.0.0.2"


@pytest.fixture
def lab() -> Iterator[tuple[Console, HandClock]]:
    clock = HandClock()
    cfg = Config.default()
    cfg = cfg.replace(
        console=dataclasses.replace(
            cfg.console, host=HOST, port=free_port(HOST), passphrase=PASSPHRASE
        )
    )
    access = Access(open_to_all=False, passphrase=PASSPHRASE, clock=clock)
    console = Console(cfg, access=access)
    snapshot(console.session, lambda s: s.decision is not None, "the first decision")
    try:
        yield console, clock
    finally:
        console.close()


def attempt(client: RawClient, guess: str) -> str:
    """Type ``guess`` into the passphrase field, click Unlock, and return what the
    console answered (the new notification's body)."""
    before = len(client.notifications())
    client.update(client.uuid_of("Passphrase"), value=guess)
    client.update(client.uuid_of("Unlock controls"), value=True)
    client.until(lambda _m: len(client.notifications()) > before, "the console's answer")
    return client.notifications()[before]


def lockout_lines(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [r.getMessage() for r in caplog.records if "locked out for" in r.getMessage()]


def test_a_browser_that_reconnects_stays_locked_out_by_its_address(
    lab: tuple[Console, HandClock], caplog: pytest.LogCaptureFixture
) -> None:
    console, clock = lab
    port = console.config.console.port
    caplog.set_level(logging.WARNING, logger="console.access")
    answers: list[str] = []
    for k in range(40):  # 40 reconnects, 3 guesses each: a new client id every time
        with connect(HOST, port, source="127.0.0.3") as attacker:
            for j in range(3):
                answers.append(attempt(attacker, f"guess-{k}-{j}"))
    wrong = sum(a == "Wrong passphrase." for a in answers)
    locked = sum(a.startswith("Too many wrong attempts") for a in answers)
    assert (wrong, locked) == (5, 115), answers[:8]
    assert lockout_lines(caplog) == [
        "operator passphrase: 5 wrong tries from 127.0.0.3; locked out for 30 s (lockout 1)"
    ]
    # even the right passphrase is refused from that address until the lockout ends ...
    with connect(HOST, port, source="127.0.0.3") as attacker:
        assert attempt(attacker, PASSPHRASE).startswith("Too many wrong attempts")
    # ... while the lab's operator, on another machine, unlocks at once
    with connect(HOST, port, source="127.0.0.4") as operator:
        assert attempt(operator, PASSPHRASE) == "You are an operator in this browser."
    assert not console.access.is_operator(None)


def test_each_lockout_of_an_address_lasts_twice_as_long(
    lab: tuple[Console, HandClock], caplog: pytest.LogCaptureFixture
) -> None:
    console, clock = lab
    port = console.config.console.port
    caplog.set_level(logging.WARNING, logger="console.access")
    waits: list[float] = []
    for _ in range(4):
        with connect(HOST, port, source="127.0.0.3") as attacker:
            for _ in range(5):
                assert attempt(attacker, "nope") == "Wrong passphrase."
            answer = attempt(attacker, "nope")
            assert answer.startswith("Too many wrong attempts from this address; wait")
            waits.append(console.access.locked_for(0, "127.0.0.3"))
        clock.advance(waits[-1] + 0.1)  # the lockout ends: 5 more tries
    assert waits == [30.0, 60.0, 120.0, 240.0]
    assert len(lockout_lines(caplog)) == 4
    with connect(HOST, port, source="127.0.0.3") as late_operator:
        assert attempt(late_operator, PASSPHRASE) == "You are an operator in this browser."


def state(console: Console) -> str:
    """What a visitor must not be able to change: the run, the world, the goal, the
    configuration and tuning in force, who is an operator, the presets on disk."""
    snap = console.session.flush()
    parts: list[Any] = [
        snap.state,
        snap.speed,
        snap.world_kind,
        snap.scenario,
        snap.seed,
        snap.goal,
        snap.truth if snap.state.name != "RUNNING" else None,
        repr(console.session.config),
        [cid for cid in range(200) if console.access.is_operator(cid)],
        sorted(p.name for p in Path(console.config.console.presets_dir).glob("*.toml")),
    ]
    return hashlib.sha256(repr(parts).encode()).hexdigest()


CRAFTED: tuple[Any, ...] = (
    "zzz",
    -1e308,
    1e308,
    float("nan"),
    [1, 2],
    {"a": 1},
    None,
    True,
    12,
    "",
    "x" * 5000,
)


def test_crafted_messages_from_a_visitor_change_nothing_and_leave_no_traceback(
    lab: tuple[Console, HandClock],
    caplog: pytest.LogCaptureFixture,
    capfd: pytest.CaptureFixture[str],
) -> None:
    console, _clock = lab
    port = console.config.console.port
    console.server.guard.log_every_s = 3600.0  # one line per browser for the whole test
    before = state(console)
    sent = 0
    with connect(HOST, port, source="127.0.0.3") as visitor:
        visitor.uuid_of("Unlock controls")  # its page is built
        visitor.drain()
        seen = sorted(visitor.gui())
        # uuids it cannot see: ones an operator page would have (guessed) and nonsense
        guessed = ["viser-control-panel", "0" * 36, "run-control", "STOP ALL FISH"]
        for uuid in [*seen, *guessed]:
            for value in CRAFTED:
                visitor.update(uuid, value=value)
                sent += 1
            visitor.update(uuid, bogus_property=1, value=0.5)
            visitor.update(uuid, **{"": 1})
            sent += 2
        # not messages at all, and messages of the wrong shape
        for raw in (b"\x00\x01garbage", b"", "a text frame", b"\x81\xa4type\xa3Nop"):
            visitor.send_bytes(raw)
            sent += 1
        visitor.send({"type": "GuiUpdateMessage", "uuid": 7, "updates": [1]})
        visitor.send({"type": "SceneNodeClickMessage", "name": "/box", "bogus": 1})
        sent += 2
        assert sent > 500
        assert visitor.open, "the console dropped the visitor's connection"
        # the console still answers this very connection: the crafted clicks on Unlock
        # were wrong passphrases, and it says so until the address is locked out
        visitor.until(
            lambda _m: any(n.startswith("Too many wrong") for n in visitor.notifications()),
            "the lockout notice",
        )
    assert state(console) == before
    assert console.server.guard.dropped.get("127.0.0.3", 0) > 0
    out, err = capfd.readouterr()
    assert "Traceback" not in out + err
    assert not [r for r in caplog.records if r.exc_info], "a traceback was logged"
    lines = [r.getMessage() for r in caplog.records if "does not fit" in r.getMessage()]
    assert len(lines) == 1, lines  # rate-limited: one line per browser
    # and the server is alive for the next browser
    with connect(HOST, port, source="127.0.0.4") as operator:
        assert attempt(operator, PASSPHRASE) == "You are an operator in this browser."


def test_browsers_that_connect_at_the_same_moment_all_get_their_controls(
    lab: tuple[Console, HandClock], capfd: pytest.CaptureFixture[str]
) -> None:
    """Two pages opened at once once built their folders in the Run tab concurrently,
    which viser refuses: one of them got no Operator access and no View folder."""
    console, _clock = lab
    port = console.config.console.port
    n = 8
    barrier = threading.Barrier(n)
    got: dict[int, set[str]] = {}

    def page(k: int) -> None:
        barrier.wait()
        with connect(HOST, port, source=f"127.0.0.{10 + k}") as c:
            c.uuid_of("Unlock controls")
            c.uuid_of("Top view")
            got[k] = {str(m["props"].get("label")) for m in c.gui().values()}

    threads = [threading.Thread(target=page, args=(k,)) for k in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(got) == list(range(n))
    for labels in got.values():
        assert {"Operator access", "View (this browser only)"} <= labels
    _out, err = capfd.readouterr()
    assert "Traceback" not in err
