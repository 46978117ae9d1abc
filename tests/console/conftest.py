"""Fixtures for the console tests: consoles on free ports, one headless Chromium per module."""

from __future__ import annotations

import dataclasses
import os
import socket
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest
import viser.transforms as tf

from console.app import Console
from core.config import Config

CHROMIUM = "/usr/bin/chromium"
LAUNCH_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
VIEWPORT = {"width": 800, "height": 600}
SCENE_READY_JS = """() => {
  const m = window.__viserMutable;
  return !!(m && m.nodeRefFromName && m.nodeRefFromName['/fish/1']
            && m.nodeRefFromName['/tank/water'] && m.nodeRefFromName['/box']);
}"""


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def make_console(*, host: str = "127.0.0.1", passphrase: str = "", **kwargs: Any) -> Console:
    cfg = Config.default()
    cfg = cfg.replace(
        console=dataclasses.replace(
            cfg.console, host=host, port=free_port(host), passphrase=passphrase
        )
    )
    console = Console(cfg, **kwargs)
    console.session.wait_for(lambda s: s.decision is not None, timeout=20.0)
    return console


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    if not os.path.exists(CHROMIUM):
        pytest.skip(f"Debian chromium not found at {CHROMIUM} (make test installs it)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=LAUNCH_ARGS)
        yield b
        b.close()


def wait_until(pred: Callable[[], Any], timeout: float = 10.0, every: float = 0.05) -> Any:
    """Poll ``pred`` until it returns something truthy [s of timeout]."""
    deadline = time.monotonic() + timeout
    while True:
        value = pred()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"condition not met within {timeout} s")
        time.sleep(every)


def new_client(console: Console, open_page: Callable[[], Any]) -> tuple[Any, Any]:
    """Open a page and return it with the server's handle of its client."""
    before = set(console.server.get_clients())
    page = open_page()
    cid = wait_until(lambda: set(console.server.get_clients()) - before, timeout=15.0)
    client = console.server.get_clients()[next(iter(cid))]
    # the console fits the camera on connect; wait for the browser to echo it
    wait_until(lambda: abs(client.camera.look_at[0] - 1.6) < 1e-3 and client.camera.fov < 0.5)
    return page, client


def world_to_page(
    page: Any, client: Any, x: float, y: float, z: float = 0.0
) -> tuple[float, float]:
    """Page pixel of the tank point ``(x, y, z)`` [m], from the client's camera."""
    box = page.locator("canvas[data-engine]").bounding_box()
    assert box is not None
    cam = client.camera
    rot = tf.SO3(np.asarray(cam.wxyz))
    pc = rot.inverse().apply(np.array([x, y, z]) - np.asarray(cam.position))
    f = 0.5 * box["height"] / np.tan(0.5 * cam.fov)
    u = 0.5 * box["width"] + f * pc[0] / pc[2]
    v = 0.5 * box["height"] + f * pc[1] / pc[2]
    return (box["x"] + float(u), box["y"] + float(v))
