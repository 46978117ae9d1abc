"""``boxfish soak``: the console at full speed for a long time, to show memory stays flat.

It starts a real console (:class:`console.app.Console`: viser server, session thread,
render loop) on the simulator, connects ``clients`` headless clients to it from a
separate process (:mod:`console.wsclient`: each makes a browser's handshake and reads
everything the server sends, as a browser does; in their own process so that what they
allocate is not counted as the console's), and then runs random layouts back to back at full
speed, resetting after each run, until ``minutes`` have passed. Every
``sample_every_s`` it reads the process's resident memory and thread count.

The figures (:class:`SoakResult`): how many resets and how much simulated time, the
resident memory at the start and the end, its slope over time after the first minute
(least squares, MB per minute; over the second half when the whole soak is shorter
than two minutes), the most threads seen, the 99th percentile of the session thread's
step time, and the errors (runs that ended in ERROR, log records of level ERROR or
worse, and client connections that dropped).

Resident memory is read from ``/proc/self/status`` (Linux); elsewhere the soak refuses
to start.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from console.commands import Reset, SetSpeed, Start
from console.snapshot import RunState, Speed
from core.config import Config, ConfigError

__all__ = ["SoakResult", "rss_mb", "soak"]

logger = logging.getLogger(__name__)

_ENDED = (RunState.SUCCESS, RunState.TIMEOUT, RunState.ERROR, RunState.STOPPED)


@dataclasses.dataclass(frozen=True)
class SoakResult:
    minutes: float
    clients: int
    resets: int
    sim_time_s: float
    rss_start_mb: float
    rss_end_mb: float
    rss_slope_mb_per_min: float
    threads_max: int
    tick_p99_ms: float
    errors: int
    samples: tuple[tuple[float, float], ...]
    """(wall time since the start [s], resident memory [MB]) every sample."""
    error_details: tuple[str, ...] = ()

    def as_json(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["samples"] = [list(s) for s in self.samples]
        d["error_details"] = list(self.error_details)
        return d


def _status(field: str) -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return float(line.split()[1])
    raise OSError(f"/proc/self/status has no {field}")


def rss_mb() -> float:
    """This process's resident memory now [MB] (Linux ``/proc/self/status``)."""
    return _status("VmRSS") / 1024.0


def _threads() -> int:
    return int(_status("Threads"))


def _free_port(host: str) -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def slope_mb_per_min(samples: list[tuple[float, float]], after_s: float) -> float:
    """Least-squares slope of resident memory over wall time, for samples after
    ``after_s`` [MB/min] (NaN with fewer than three)."""
    pts = [(t, m) for t, m in samples if t >= after_s]
    if len(pts) < 3:
        return math.nan
    t = np.array([p[0] for p in pts]) / 60.0
    m = np.array([p[1] for p in pts])
    return float(np.polyfit(t, m, 1)[0])


class _ErrorCount(logging.Handler):
    def __init__(self) -> None:
        super().__init__(level=logging.ERROR)
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(f"{record.name}: {record.getMessage()}")


def soak(
    config: Config,
    *,
    minutes: float,
    clients: int = 2,
    scenario: str = "random",
    seed: int = 0,
    sample_every_s: float = 2.0,
    progress: Any = None,
) -> SoakResult:
    """Run the console at full speed for ``minutes`` with ``clients`` headless clients.

    Args:
        config: the configuration (its ``console`` host and port are replaced by a free
            loopback port).
        minutes: how long [min of wall time]; > 0.
        clients: headless clients connected all along; 0-16.
        scenario: ``random`` (each run a new seed, from ``seed`` on) or any scenario the
            console takes (``paper``, a TOML file), the same each run.
        seed: the first run's seed.
        sample_every_s: how often memory and threads are read [s].
        progress: called with (elapsed s, resets, rss MB) after each sample, or None.

    Raises:
        ConfigError: ``minutes`` or ``clients`` out of range, or no ``/proc/self/status``.
    """
    from console.app import Console

    if not (math.isfinite(minutes) and 0 < minutes <= 24 * 60):
        raise ConfigError("minutes", f"must be in (0, 1440], got {minutes}")
    if not 0 <= clients <= 16:
        raise ConfigError("clients", f"must be in 0-16, got {clients}")
    try:
        rss_mb()
    except OSError as e:
        raise ConfigError("soak", f"cannot read resident memory: {e}") from None
    host = "127.0.0.1"
    # every run is recorded, as in any console, into a folder of its own that goes at
    # the end: the memory measured includes the recorder, the checkout gets no files
    runs = tempfile.mkdtemp(prefix="boxfish-soak-runs-")
    cfg = config.replace(
        console=dataclasses.replace(config.console, host=host, port=_free_port(host), runs_dir=runs)
    )
    errors = _ErrorCount()
    logging.getLogger().addHandler(errors)
    console = Console(cfg, scenario=scenario, seed=seed)
    stop = threading.Event()
    dropped: list[str] = []
    clients_proc: subprocess.Popen[str] | None = None
    if clients:
        # the clients run in their own process: the console's memory is measured alone
        clients_proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "console.wsclient",
                "--host",
                host,
                "--port",
                str(cfg.console.port),
                "--clients",
                str(clients),
            ],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        assert clients_proc.stdout is not None
        line = clients_proc.stdout.readline().strip()
        if line != f"connected {clients}":
            clients_proc.kill()
            _out, err = clients_proc.communicate()
            console.close()
            logging.getLogger().removeHandler(errors)
            shutil.rmtree(runs, ignore_errors=True)
            raise ConfigError("clients", f"the headless clients did not connect: {err.strip()}")
    session = console.session
    samples: list[tuple[float, float]] = []
    threads_seen = [0]
    resets = 0
    sim_time = 0.0
    run_errors: list[str] = []
    t0 = time.monotonic()

    def sample() -> None:
        samples.append((time.monotonic() - t0, rss_mb()))
        threads_seen[0] = max(threads_seen[0], _threads())
        if progress is not None:
            progress(samples[-1][0], resets, samples[-1][1])

    def sampler() -> None:
        while not stop.wait(sample_every_s):
            sample()

    sampling = threading.Thread(target=sampler, name="soak-sampler", daemon=True)
    try:
        session.submit(SetSpeed(Speed.MAX))
        t0 = time.monotonic()
        end = t0 + 60.0 * minutes
        sample()
        sampling.start()
        run_seed = seed
        while True:
            now = time.monotonic()
            if now >= end:
                break
            session.submit(Start())
            try:
                snap = session.wait_for(lambda s: s.state in _ENDED, timeout=end - now)
            except TimeoutError:  # the soak's time is up in the middle of a run
                sim_time += session.latest.time_s
                break
            sim_time += snap.time_s
            if snap.state is RunState.ERROR:
                run_errors.append(f"seed {run_seed}: {snap.error}")
            run_seed += 1
            session.submit(Reset(seed=run_seed) if scenario == "random" else Reset())
            session.wait_for(lambda s: s.state is RunState.READY, timeout=60.0)
            resets += 1
        stop.set()
        sampling.join()
        sample()
        ticks = session.tick_times_ms()
    finally:
        stop.set()
        if clients_proc is not None:
            _out, err = clients_proc.communicate(input="", timeout=30)
            dropped.extend(line for line in err.splitlines() if line.startswith("error:"))
        console.close()
        logging.getLogger().removeHandler(errors)
        shutil.rmtree(runs, ignore_errors=True)
    threads_max = threads_seen[0]
    total_s = samples[-1][0]
    after = 60.0 if total_s >= 120.0 else total_s / 2.0
    details = (*run_errors, *errors.lines, *dropped)
    return SoakResult(
        minutes=round(total_s / 60.0, 3),
        clients=clients,
        resets=resets,
        sim_time_s=round(sim_time, 1),
        rss_start_mb=round(samples[0][1], 1),
        rss_end_mb=round(samples[-1][1], 1),
        rss_slope_mb_per_min=round(slope_mb_per_min(samples, after), 3),
        threads_max=threads_max,
        tick_p99_ms=round(float(np.percentile(ticks, 99)), 2) if ticks else math.nan,
        errors=len(details),
        samples=tuple((round(t, 1), round(m, 2)) for t, m in samples),
        error_details=details,
    )


def run(args: Any) -> int:
    """``boxfish soak``: print the figures (``--json``: one JSON object)."""
    import contextlib
    import json

    from core.presets import load_run_config

    config = load_run_config(args.config, args.preset, args.method or "defaults")

    def progress(elapsed_s: float, resets: int, mb: float) -> None:
        if not args.json and int(elapsed_s) % 60 < 2:
            print(f"  {elapsed_s / 60:5.1f} min  resets {resets:4d}  rss {mb:6.1f} MB", flush=True)

    # viser prints its banner on stdout: with --json, stdout is the JSON object alone
    quiet = contextlib.redirect_stdout(sys.stderr) if args.json else contextlib.nullcontext()
    try:
        with quiet:
            result = soak(
                config,
                minutes=float(args.minutes),
                clients=int(args.clients),
                scenario=args.scenario,
                seed=int(args.seed),
                progress=progress,
            )
    except ConfigError as e:
        print(f"boxfish soak: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result.as_json()))
        return 0 if result.errors == 0 else 1
    r = result
    print(
        f"soak: {r.minutes:.1f} min, {r.clients} clients, {r.resets} resets, "
        f"{r.sim_time_s:.0f} s simulated\n"
        f"  rss {r.rss_start_mb:.1f} -> {r.rss_end_mb:.1f} MB, "
        f"slope {r.rss_slope_mb_per_min:+.3f} MB/min after the first minute\n"
        f"  threads max {r.threads_max}, step p99 {r.tick_p99_ms:.2f} ms, errors {r.errors}"
    )
    for line in r.error_details[:20]:
        print(f"  error: {line}")
    return 0 if r.errors == 0 else 1
