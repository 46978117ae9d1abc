"""Who may steer: loopback rule, passphrase, lockout, the one command gate (no browser)."""

from __future__ import annotations

import dataclasses

import pytest

from console.access import Access, is_loopback
from console.app import Console
from core.config import Config, ConfigError


@pytest.mark.parametrize(
    ("host", "loopback"),
    [
        ("127.0.0.1", True),
        ("localhost", True),
        ("::1", True),
        ("127.0.0.2", False),
        ("0.0.0.0", False),
        ("192.168.1.20", False),
        ("::", False),
    ],
)
def test_only_the_plain_loopback_names_are_trusted(host: str, loopback: bool) -> None:
    assert is_loopback(host) is loopback


def test_loopback_makes_everyone_an_operator() -> None:
    a = Access(open_to_all=True)
    assert a.is_operator(1) and a.is_operator(99)
    assert not a.is_operator(None)  # an event without a client is never trusted


def test_passphrase_grants_only_that_client() -> None:
    a = Access(open_to_all=False, passphrase="tank-2")
    assert not a.is_operator(1)
    assert a.try_passphrase(1, "tank-1") == "wrong"
    assert not a.is_operator(1)
    assert a.try_passphrase(1, "tank-2") == "granted"
    assert a.is_operator(1) and not a.is_operator(2)
    a.forget(1)
    assert not a.is_operator(1)


def test_empty_passphrase_never_grants() -> None:
    a = Access(open_to_all=False, passphrase="")
    assert a.try_passphrase(1, "") == "wrong"


def test_too_many_wrong_attempts_lock_the_client_out() -> None:
    a = Access(open_to_all=False, passphrase="x", max_failures=3, lockout_s=60.0)
    for _ in range(3):
        assert a.try_passphrase(5, "guess") == "wrong"
    assert a.try_passphrase(5, "x") == "locked"  # even the right one, for a while
    assert a.try_passphrase(6, "x") == "granted"  # others are not affected


def test_listening_beyond_loopback_without_a_passphrase_is_refused() -> None:
    c = Config.default()
    c = c.replace(console=dataclasses.replace(c.console, host="0.0.0.0", passphrase=""))
    with pytest.raises(ConfigError) as e:
        Console(c)
    assert e.value.key == "console.passphrase"


def test_a_write_to_a_removed_handle_is_told_apart_from_a_failure() -> None:
    """The render thread may hold a browser's widgets a moment after they are removed:
    viser's refusal is recognised (and skipped by the panel and the Fuzzy tab), anything
    else is not."""
    from conftest import free_port

    from console.access import ConsoleServer, handle_removed

    server = ConsoleServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        button = server.gui.add_button("gone")
        button.remove()
        with pytest.raises(RuntimeError) as caught:
            button.disabled = True
        assert handle_removed(caught.value)
        assert not handle_removed(RuntimeError("something else"))
        assert not handle_removed(ValueError("on a removed GuiButtonHandle"))
    finally:
        server.stop()
