"""``boxfish console``: the operator console on viser.

:class:`Console` wires a :class:`~console.session.Session` (the control loop on its
own thread), a :class:`~console.scene.TankScene` and a :class:`~console.panel.Panel`
to one viser server, and runs the render loop: at up to ``console.render_hz`` it
draws the latest snapshot inside ``server.atomic()``. :func:`run` is the command.

The server binds ``console.host`` (127.0.0.1 by default). Listening anywhere else
(``--host 0.0.0.0``, a LAN address, 127.0.0.2) needs an operator passphrase; without
one the console refuses to start. Share tunnels are refused whoever asks
(:class:`console.access.ConsoleServer`).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import signal
import sys
import threading
import time

from console.access import Access, ConsoleServer, is_loopback
from console.hwview import HardwareView
from console.manual_view import ManualControls
from console.panel import Panel
from console.recorder import RunsFolder
from console.replay import ReplayError, ReplayLog, load_replay
from console.replay_view import ReplayControls
from console.scene import TankScene
from console.session import (
    Session,
    WorldFactory,
    _device_error,
    default_world_factory,
    hardware_available,
)
from console.snapshot import Snapshot, WorldKind
from console.status import WORLD_LABELS
from console.workbench import Workbench
from core.config import Config, ConfigError, load_config, method_config
from core.scenarios import resolve
from core.world import World
from trials.executor import TrialPool

__all__ = ["Console", "run"]

logger = logging.getLogger(__name__)


class Console:
    """A running console: server, session, scene, panel and render loop.

    Args:
        config: the configuration; ``config.console`` gives host, port, passphrase
            and render rate.
        world: ``"sim"``, ``"hil"`` or ``"hw"`` (falls back to the simulator, and
            says so, while the hardware world is unavailable; :func:`run` refuses to
            start instead).
        scenario: ``paper``, ``random`` or a TOML file.
        seed: seed of the random scenario and of the simulator.
        world_factory: builds the world (tests may inject one).
        verbose: print viser's banner.
        preset: the fuzzy preset ``config.fuzzy`` came from (``--preset``), shown in the
            Fuzzy tab as the tuning in force.
        config_path: the ``--config`` file; the Camera tab saves the calibration and
            the colour thresholds into it (None: they are not saved).
        replay: a recorded trial to show instead of the live run (``--replay``); the
            live run's controls are left out then.
        access: who may steer (tests pass one with their own clock); default: every
            browser on a loopback bind, else those that enter ``console.passphrase``.
        record: record every run into ``console.runs_dir`` (:mod:`console.recorder`).
        log_file: record every run to this file as well (``--log``; ``.mcap`` is MCAP).

    Raises:
        ConfigError: listening beyond loopback without a passphrase.
    """

    def __init__(
        self,
        config: Config,
        *,
        world: WorldKind = "sim",
        scenario: str = "paper",
        seed: int = 0,
        world_factory: WorldFactory = default_world_factory,
        verbose: bool = False,
        preset: str | None = None,
        config_path: str | None = None,
        replay: ReplayLog | None = None,
        pool: TrialPool | None = None,
        access: Access | None = None,
        record: bool = True,
        log_file: str | None = None,
    ) -> None:
        cc = config.console
        loopback = is_loopback(cc.host)
        if not loopback and not cc.passphrase:
            raise ConfigError(
                "console.passphrase",
                f"required when the console listens beyond loopback (host {cc.host}); "
                "give --passphrase or set it in the config",
            )
        self.config = config
        # the session first: it is started only once the GUI is built, so if building it
        # fails there is no thread yet (closing a session never started is harmless)
        self.runs = RunsFolder(cc.runs_dir, cc.runs_keep, cc.runs_max_mb) if record else None
        self.session = Session(
            config,
            world=world,
            scenario=scenario,
            seed=seed,
            world_factory=world_factory,
            runs=self.runs,
            log_file=log_file,
        )
        self.server = ConsoleServer(host=cc.host, port=cc.port, label="boxfish", verbose=verbose)
        self.pool = pool
        self.access = (
            access if access is not None else Access(open_to_all=loopback, passphrase=cc.passphrase)
        )
        try:
            self._build(config, preset, config_path, replay)
        except BaseException:
            # a Ctrl-C (or an error) while the GUI is being built: the server already
            # serves and the session may already drive the fish; stop both
            self.session.close()
            self.server.stop()
            raise

    def _build(
        self,
        config: Config,
        preset: str | None,
        config_path: str | None,
        replay: ReplayLog | None,
    ) -> None:
        self.scene = TankScene(self.server, config)
        self.panel = Panel(
            self.server,
            self.session,
            self.scene,
            config,
            access=self.access,
            live_controls=replay is None,
        )
        self.replay = ReplayControls(self.server, self.panel, config, log=replay, runs=self.runs)
        self.manual = ManualControls(self.server, self.panel, self.session)
        self.hwview = HardwareView(
            self.server, self.session, self.panel, self.scene, config, config_path=config_path
        )
        evaluator = autotuner = None
        if self.pool is not None:  # --scheduler: Evaluate and Auto-tune run on the cluster
            from functools import partial

            from console.autotune import AutoTuner
            from console.tuning import Evaluator
            from trials.batch import run_batch

            shared = self.pool
            evaluator = Evaluator(config, batch=partial(run_batch, pool=shared))
            autotuner = AutoTuner(lambda: shared, own_pool=False)
        self.workbench = Workbench(
            self.server,
            self.session,
            self.panel,
            config,
            preset=preset,
            evaluator=evaluator,
            autotuner=autotuner,
        )
        self._stop = threading.Event()
        self.frame_ms: list[float] = []
        """Server time of the most recent rendered frames [ms] (last 300)."""
        self.session.start()
        self._render_thread = threading.Thread(
            target=self._render_loop, name="boxfish-render", daemon=True
        )
        self._render_thread.start()

    @property
    def host(self) -> str:
        return self.server.get_host()

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        host = self.host
        shown = "localhost" if host in ("0.0.0.0", "::") else host
        if ":" in shown:
            shown = f"[{shown}]"
        return f"http://{shown}:{self.port}/"

    def _render_loop(self) -> None:
        period = 1.0 / self.config.console.render_hz
        next_due = time.monotonic()
        while not self._stop.is_set():
            try:
                snap = self.replay.shown(self.session.latest)
                t0 = time.perf_counter()
                drawn = self.scene.draw(snap)
                self.panel.update(snap)
                self.replay.update()
                self.manual.update(self.session.latest)
                self.workbench.update(snap)
                self.hwview.update(snap)
                if drawn:
                    self.frame_ms.append((time.perf_counter() - t0) * 1000.0)
                    del self.frame_ms[:-300]
            except Exception:  # the render thread's boundary: it must never stop drawing
                logger.exception("render loop: drawing a frame failed")
            next_due += period
            now = time.monotonic()
            if next_due < now:
                next_due = now
            self._stop.wait(next_due - now)

    def close(self) -> None:
        """Stop the fish, the session, the render loop and the server."""
        self._stop.set()
        self.session.close()  # the fish first: nothing below may delay their stop
        self.replay.close()
        self.manual.close()
        self.workbench.close()
        self._render_thread.join(2.0)
        self.server.stop()
        if self.pool is not None:
            self.pool.close()


def _config_from_args(args: argparse.Namespace) -> Config:
    config = load_config(args.config, method_config(args.method or "defaults"))
    cc = config.console
    updates: dict[str, object] = {}
    if args.host:
        updates["host"] = args.host
    if args.port is not None:
        updates["port"] = int(args.port)
    if args.passphrase is not None:
        updates["passphrase"] = args.passphrase
    if updates:
        config = config.replace(console=dataclasses.replace(cc, **updates))
    return config


def run(args: argparse.Namespace) -> int:
    """``boxfish console``: start the console, print its address, serve until Ctrl-C."""
    config = _config_from_args(args)
    replay: ReplayLog | None = None
    if args.replay:
        try:
            replay = load_replay(args.replay)
        except ReplayError as e:
            print(f"boxfish console: cannot replay {e}", file=sys.stderr)
            return 2
        # the scene shows the tank, box and fish the trial ran with
        config = replay.config.replace(console=config.console)
        print(f"boxfish console: replaying {replay.summary}")
    scenario = args.scenario or "paper"
    seed = int(args.seed or 0)
    resolve(scenario, config, seed)  # a bad scenario is a one-line error, before binding
    world: WorldKind = "sim"
    if replay is None and args.world == "hil":
        world = "hil"
    elif replay is None and args.world == "hw":
        world = "hw"
    if world != "sim" and not hardware_available():
        # asked for the camera and radio code, the simulator would be a silent swap
        print(
            f"boxfish console: --world {world}: the hardware world is unavailable "
            "(hw.tank does not import)",
            file=sys.stderr,
        )
        return 2
    if args.preset:
        from core.presets import apply_preset

        config = apply_preset(config, args.preset)  # a bad preset is a ConfigError naming the key
        print(f"boxfish console: fuzzy preset {args.preset!r}")
    cc = config.console
    access = "open to this machine" if is_loopback(cc.host) else "operators need the passphrase"
    # Ctrl-C and SIGTERM (systemd, a closing terminal) stop the fish from the moment the
    # server serves (inside Console()) to the end. The first one only sets a flag that
    # this thread polls: a KeyboardInterrupt raised by the handler can land in code that
    # swallows it (an import's lock callback) and leave the console serving.
    pool = None
    if getattr(args, "scheduler", None) or getattr(args, "scheduler_file", None):
        from console.cmd_trial import trial_pool

        pool = trial_pool(args)  # a scheduler that does not answer: one line, exit 2
        print(f"boxfish console: Evaluate and Auto-tune run on {pool.describe()}")
    interrupts = _Interrupts()
    previous = {sig: signal.signal(sig, interrupts) for sig in (signal.SIGINT, signal.SIGTERM)}
    console: Console | None = None
    opened: list[World] = []
    try:
        if world == "hw":
            # opened before serving: a tank that cannot be opened (no camera, no radio
            # port, no calibration) is one line and exit 2, never the simulator instead
            try:
                opened.append(default_world_factory("hw", config, seed))
            except (RuntimeError, ValueError, OSError) as e:  # HardwareError, ConfigError
                print(
                    f"boxfish console: --world hw: the tank cannot be opened: {_device_error(e)}",
                    file=sys.stderr,
                )
                return 2
        console = Console(
            config,
            world=world,
            scenario=scenario,
            seed=seed,
            world_factory=_handing_over(opened),
            preset=args.preset or None,
            config_path=args.config,
            replay=replay,
            pool=pool,
            record=replay is None,
            log_file=getattr(args, "log", None) or None,
        )
        if console.port != cc.port:
            print(f"boxfish console: port {cc.port} was busy, using {console.port}")
        if world != "sim" and not interrupts.count:
            snap = _first_decision(console, interrupts, timeout=30.0)
            if snap.decision is None and not snap.error and not interrupts.count:
                print(f"boxfish console: the {WORLD_LABELS[world]} world has not answered in 30 s")
            elif snap.decision is None and snap.error:
                print(f"boxfish console: --world {world}: {snap.error}", file=sys.stderr)
                return 2
        if not interrupts.count:
            print(f"boxfish console: {console.url}  ({access}; Ctrl-C to quit)", flush=True)
        while not interrupts.count:
            time.sleep(0.1)
    except KeyboardInterrupt:
        pass  # a second Ctrl-C: whatever was slow is abandoned, the fish still stop
    finally:
        if console is not None or interrupts.count:
            print("\nboxfish console: stopping the fish and shutting down", flush=True)
        if console is not None:
            console.close()
        elif pool is not None:
            pool.close()
        for unused in opened:  # the tank opened for a console that never took it
            unused.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0


def _handing_over(opened: list[World]) -> WorldFactory:
    """The default world factory, except that the first tank asked for is the one
    :func:`run` opened already (taken out of ``opened``)."""

    def factory(kind: WorldKind, config: Config, seed: int) -> World:
        if kind == "hw" and opened:
            return opened.pop()
        return default_world_factory(kind, config, seed)

    return factory


class _Interrupts:
    """The signal handler: counts Ctrl-C / SIGTERM; the second one raises
    KeyboardInterrupt, to break out of a step that does not poll the count."""

    def __init__(self) -> None:
        self.count = 0

    def __call__(self, signum: int, frame: object) -> None:
        self.count += 1
        if self.count > 1:
            raise KeyboardInterrupt


def _first_decision(console: Console, interrupts: _Interrupts, timeout: float) -> Snapshot:
    """The first snapshot with a decision or an error (the hardware world opened or
    failed), polling for Ctrl-C meanwhile; the latest snapshot after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        snap = console.session.latest
        if snap.decision is not None or snap.error or interrupts.count:
            return snap
        if time.monotonic() > deadline:
            return snap
        time.sleep(0.05)
