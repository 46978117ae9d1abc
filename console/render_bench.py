"""Render benchmark: server time per console frame with the full overlay.

:func:`bench_render` runs the paper scenario in a real session (simulator and
controller), and at 30 Hz draws the latest snapshot into a real viser server with
every layer on, timing the server side of each frame: the scene update inside
``server.atomic()`` and, separately, the panel update (status and plots). No browser
is needed: the cost measured is building and queueing the messages, which is what
the server pays per frame whatever the number of browsers (viser serialises each
message once for all of them). The snapshots are recorded from a live run first and
then replayed at the frame rate, so the simulator thread does not compete for the
interpreter while frames are timed.
"""

from __future__ import annotations

import dataclasses
import socket
import time
from typing import Any

import numpy as np

from console.access import Access
from console.commands import SetSpeed, Start
from console.panel import Panel
from console.scene import TankScene
from console.session import Session, WorldFactory, default_world_factory
from console.snapshot import Speed
from core.config import Config

__all__ = ["bench_render"]


def _free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def bench_render(
    config: Config,
    frames: int = 300,
    *,
    rate_hz: float = 30.0,
    world_factory: WorldFactory = default_world_factory,
) -> dict[str, Any]:
    """Time ``frames`` rendered frames at ``rate_hz`` with the full overlay.

    Args:
        config: the configuration.
        frames: frames to time.
        rate_hz: frame rate [Hz].
        world_factory: builds the world (default: the simulator).

    Returns:
        ``frames``, ``scene_median_ms``, ``scene_p90_ms``, ``scene_max_ms`` (scene
        update), ``panel_median_ms``, ``panel_p90_ms`` (status and plots),
        ``median_ms``, ``p90_ms`` (both together, per frame, wall clock),
        ``cpu_median_ms`` (thread CPU time), ``sim_time_s`` (world time covered),
        ``decisions`` (distinct decisions drawn) and ``situations`` (those seen).
    """
    import viser

    server = viser.ViserServer(host="127.0.0.1", port=_free_port(), verbose=False)
    session = Session(config, world_factory=world_factory)
    try:
        scene = TankScene(server, config)
        panel = Panel(server, session, scene, config, access=Access(open_to_all=True))
        # 1. Record the snapshots a live console would draw: the paper scenario at
        #    real time, sampled at the frame rate.
        session.start()
        session.wait_for(lambda s: s.decision is not None, timeout=30.0)
        session.submit(SetSpeed(Speed.X1))
        session.submit(Start())
        session.wait_for(lambda s: s.running, timeout=10.0)
        period = 1.0 / rate_hz
        snaps = []
        next_due = time.monotonic()
        for _ in range(frames):
            snaps.append(session.latest)
            next_due += period
            time.sleep(max(0.0, next_due - time.monotonic()))
        session.close()
        # 2. Draw them at the frame rate with nothing else running, so the figure
        #    is the render cost and not contention with the simulator thread.
        scene_ms: list[float] = []
        panel_ms: list[float] = []
        cpu_ms: list[float] = []
        situations: set[str] = set()
        next_due = time.monotonic()
        for seq, snap in enumerate(snaps, start=1):
            snap = dataclasses.replace(snap, seq=10_000_000 + seq)  # every frame is new
            c0 = time.thread_time()
            t0 = time.perf_counter()
            scene.draw(snap)
            t1 = time.perf_counter()
            panel.update(snap)
            t2 = time.perf_counter()
            cpu_ms.append((time.thread_time() - c0) * 1000.0)
            scene_ms.append((t1 - t0) * 1000.0)
            panel_ms.append((t2 - t1) * 1000.0)
            if snap.decision is not None:
                situations.update(f.situation.value for f in snap.decision.fish)
            next_due += period
            time.sleep(max(0.0, next_due - time.monotonic()))
        total = np.array(scene_ms) + np.array(panel_ms)
        return {
            "frames": frames,
            "rate_hz": rate_hz,
            "median_ms": float(np.median(total)),
            "p90_ms": float(np.percentile(total, 90)),
            "cpu_median_ms": float(np.median(cpu_ms)),
            "scene_median_ms": float(np.median(scene_ms)),
            "scene_p90_ms": float(np.percentile(scene_ms, 90)),
            "scene_max_ms": float(np.max(scene_ms)),
            "panel_median_ms": float(np.median(panel_ms)),
            "panel_p90_ms": float(np.percentile(panel_ms, 90)),
            "sim_time_s": snaps[-1].time_s if snaps else 0.0,
            "decisions": len({id(s.decision) for s in snaps}),
            "situations": sorted(situations),
        }
    finally:
        session.close()
        server.stop()
