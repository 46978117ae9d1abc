"""The ``boxfish`` command line.

Each subcommand's work lives in its own module (imported lazily so ``boxfish plan``
does not pay for viser or OpenCV). Errors the user can fix (a bad config, a missing
port) print one line naming what is wrong and exit with status 2.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence
from typing import Any

# subcommand -> "module:function"; the function takes the parsed args, returns exit code
COMMANDS: dict[str, str] = {
    "plan": "console.cmd_plan:run",
    "bench": "console.cmd_bench:run",
    "trial": "console.cmd_trial:run_trial",
    "batch": "console.cmd_trial:run_batch",
    "ablate": "console.cmd_trial:run_ablate",
    "compare": "console.cmd_compare:run",
    "convert": "console.cmd_convert:run",
    "tune": "console.cmd_tune:run",
    "console": "console.app:run",
    "soak": "console.soak:run",
    "emulate-fish": "console.cmd_hw:run_emulator",
    "calibrate": "console.cmd_hw:run_calibrate",
    "excite": "console.cmd_excite:run",
    "fit": "console.cmd_fit:run",
}


LOG_LEVELS: dict[str, int] = {
    "debug": logging.DEBUG,
    "info": logging.INFO,
    "warning": logging.WARNING,
    "error": logging.ERROR,
}
"""``--log-level`` -> the ``logging`` level: what the threads and callbacks report."""


class DefaultsHelpFormatter(argparse.HelpFormatter):
    """``--help`` ends each option's help with its default, ``(default: VALUE)``, when it
    has a value of its own; an option whose default is to go without (None) says in its
    help what that means, and a flag (off unless given) needs only its meaning."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        d = action.default
        none = d is None or d is False or d is argparse.SUPPRESS or d == []
        if action.option_strings and not none and "(default" not in text:
            text += " (default: %(default)s)"
        return text


class _Parser(argparse.ArgumentParser):
    """An argument parser whose ``--help`` shows defaults (so do its subcommands')."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", DefaultsHelpFormatter)
        super().__init__(*args, **kwargs)


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--config",
        metavar="FILE",
        help="TOML config over the method's base (default: none, the method's base alone)",
    )
    p.add_argument(
        "--preset",
        metavar="NAME",
        help="fuzzy-tuning preset: a name in console.presets_dir or a .toml file "
        "(default: none, the config's own fuzzy sets)",
    )
    p.add_argument(
        "--method",
        choices=("defaults", "paper"),
        default="defaults",
        help="the base configuration: the project's defaults, or the paper's own method "
        "(every extension at its paper value, docs/deviations.md)",
    )


def _cluster(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local worker processes; 1 runs the trials in this process, in order "
        "(default: one per CPU)",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="run the trials on a Dask cluster (tcp://HOST:PORT) instead of local processes "
        "(default: none, local processes)",
    )
    p.add_argument(
        "--scheduler-file",
        metavar="FILE",
        default=None,
        help="a Dask scheduler file instead of --scheduler (default: none)",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="boxfish",
        description="Two robotic fish push a box to a goal: control core, simulator, console.",
    )
    parser.add_argument(
        "--log-level",
        choices=tuple(LOG_LEVELS),
        default="warning",
        help="what to log on stderr (failures caught in threads and callbacks are errors)",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("plan", help="print the controller's decision for a scenario; draw it")
    _common(p)
    p.add_argument("--scenario", default="paper", help="paper, random, or a TOML file")
    p.add_argument("--seed", type=int, default=0, help="seed of the random scenario")
    p.add_argument("--png", default="plan.png", help="where to write the top view")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")

    p = sub.add_parser("bench", help="time the control core against scikit-fuzzy")
    _common(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.add_argument("--repeat", type=int, default=2000, help="calls per stage")
    p.add_argument(
        "--console", action="store_true", help="also time the console's frame rendering (~20 s)"
    )
    p.add_argument(
        "--vision", action="store_true", help="also time vision on 1280x720 rendered frames"
    )
    p.add_argument("--frames", type=int, default=200, help="rendered frames per vision mode")
    p.add_argument(
        "--executors",
        action="store_true",
        help="also time a batch on local processes and on a local Dask cluster, side by side",
    )
    p.add_argument("--executor-trials", type=int, default=200, help="trials per executor batch")
    p.add_argument("--rounds", type=int, default=3, help="rounds of the executor comparison")

    p = sub.add_parser("trial", help="run one simulated trial headless")
    _common(p)
    p.add_argument("--scenario", default="paper", help="paper, random, or a TOML file")
    p.add_argument(
        "--seed", type=int, default=0, help="seed of the random scenario and of the simulator"
    )
    p.add_argument("--json", action="store_true", help="print the result as JSON, not text")
    p.add_argument(
        "--plot", metavar="PNG", help="draw the trial's top view in this file (default: none)"
    )
    p.add_argument(
        "--log",
        metavar="FILE",
        help="write every tick to FILE: JSON lines, for `boxfish console --replay`, or "
        "MCAP for Foxglove when it ends in .mcap (default: none)",
    )
    p.add_argument(
        "--time-limit",
        type=_time_limit,
        default=None,
        help="simulated seconds (default: episode.time_limit_s, 180)",
    )
    p.add_argument("--hil", action="store_true", help="hardware in the loop: camera + radio")
    p.add_argument(
        "--diagnose", action="store_true", help="also count where the time went (trials.diagnose)"
    )
    p.add_argument(
        "--fault",
        action="append",
        type=_fault,
        default=[],
        metavar="KIND:START_S:DURATION_S[:FISH]",
        help="inject a fault (repeatable); kinds: camera-blackout, camera-freeze, "
        "marker-lost, radio-loss, fish-dead, latency (docs/faults.md) (default: none)",
    )

    p = sub.add_parser("batch", help="run many random trials in parallel and aggregate")
    _common(p)
    p.add_argument("--trials", type=int, default=100, help="random layouts, one trial each")
    p.add_argument(
        "--seed", type=int, default=0, help="first seed: the trials run seeds SEED, SEED+1, ..."
    )
    _cluster(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.add_argument(
        "--diagnose",
        action="store_true",
        help="also count where the time went, successes vs failures (trials.diagnose)",
    )
    p.add_argument(
        "--modes-png",
        metavar="PNG",
        default=None,
        help="with --diagnose: draw one trial of each failure mode (its first seed) here "
        "(default: none)",
    )
    p.add_argument(
        "--random-faults",
        action="store_true",
        help="inject seeded faults into every trial and run the same seeds without them: "
        "report the watchdog's violations and both success rates (docs/faults.md)",
    )

    p = sub.add_parser(
        "ablate", help="each extension of the paper at its paper value, paired with the defaults"
    )
    _common(p)
    p.add_argument("--trials", type=int, default=400, help="random layouts per variant")
    p.add_argument("--seed", type=int, default=20000, help="first seed (the recorded ablation's)")
    p.add_argument(
        "--keys", default=None, help="comma-separated extension keys (default: every one)"
    )
    _cluster(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of the table")
    p.add_argument(
        "--out", metavar="JSON", help="also write the JSON here, atomically (default: none)"
    )

    p = sub.add_parser(
        "compare", help="two `batch --json` outputs on the same seeds, paired (McNemar)"
    )
    p.add_argument("base", metavar="BASE.json", help="the batch without the change")
    p.add_argument("new", metavar="NEW.json", help="the batch with it, on the same seeds")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")

    p = sub.add_parser(
        "convert", help="convert a trial log (JSON lines) to MCAP for Foxglove (docs/foxglove.md)"
    )
    p.add_argument(
        "source", metavar="IN.jsonl", help="a `boxfish trial --log` file or a console recording"
    )
    p.add_argument(
        "out", metavar="OUT.mcap", help="the MCAP file to write (an existing one is replaced)"
    )

    p = sub.add_parser(
        "tune",
        help="search the fuzzy sets and gains against the simulator; validate on held-out layouts",
    )
    _common(p)
    p.add_argument(
        "--space",
        default="fuzzy",
        metavar="fuzzy|control|all|FILE.toml",
        help="what to tune: fuzzy (every breakpoint of both controllers' sets), control "
        "(the gains), all (both) or a space file",
    )
    p.add_argument("--budget", type=int, default=48, help="candidates to evaluate")
    p.add_argument(
        "--trials-per-candidate", type=int, default=50, metavar="K", help="layouts per candidate"
    )
    p.add_argument("--seed", type=int, default=100_000, help="first training seed")
    p.add_argument("--holdout", type=int, default=400, metavar="M", help="held-out layouts")
    p.add_argument(
        "--holdout-seed", type=int, default=None, help="first held-out seed (default seed+1000000)"
    )
    p.add_argument(
        "--time-limit",
        type=_time_limit,
        default=None,
        help="simulated seconds per trial (default: episode.time_limit_s, 180)",
    )
    p.add_argument(
        "--study", metavar="DIR", default=None, help="study folder (default: runs/tune-<date>)"
    )
    p.add_argument(
        "--storage",
        metavar="URL",
        default=None,
        help="an Optuna storage URL instead of the study folder's journal (default: none)",
    )
    p.add_argument("--resume", action="store_true", help="continue the study in --study")
    p.add_argument(
        "--name", default=None, help="preset name for the result (default: tuned-<date>)"
    )
    p.add_argument("--force", action="store_true", help="replace a preset of that name")
    p.add_argument("--list-space", action="store_true", help="print the space and exit")
    _cluster(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of text")

    p = sub.add_parser("console", help="start the operator console (browser)")
    _common(p)
    p.add_argument(
        "--host",
        default=None,
        help="bind address; any but 127.0.0.1, localhost and ::1 needs the passphrase "
        "(default: the config's console.host, 127.0.0.1)",
    )
    p.add_argument(
        "--port", type=int, default=None, help="port (default: the config's console.port, 8080)"
    )
    p.add_argument(
        "--world",
        choices=("sim", "hil", "hw"),
        default="sim",
        help="the simulator, hardware in the loop (the simulator through the camera, "
        "vision and radio code, over a pty) or the tank",
    )
    p.add_argument("--scenario", default="paper", help="paper, random, or a TOML file")
    p.add_argument(
        "--seed", type=int, default=0, help="seed of the random scenario and of the simulator"
    )
    p.add_argument(
        "--passphrase",
        default=None,
        help="operator passphrase, needed on any bind but loopback "
        "(default: the config's console.passphrase)",
    )
    p.add_argument(
        "--replay",
        metavar="FILE",
        help="replay a `boxfish trial --log` file, not a live world (default: none)",
    )
    p.add_argument(
        "--log",
        metavar="FILE",
        default=None,
        help="record every run to FILE as well as to console.runs_dir (.mcap: MCAP for "
        "Foxglove, else JSON lines; each run replaces it) (default: none)",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="run Evaluate and Auto-tune on a Dask cluster (tcp://HOST:PORT) "
        "(default: none, local processes)",
    )
    p.add_argument(
        "--scheduler-file",
        metavar="FILE",
        default=None,
        help="a Dask scheduler file instead of --scheduler (default: none)",
    )

    p = sub.add_parser(
        "soak",
        help="run the console at full speed with headless clients, resetting after each "
        "run; report memory, threads, step time and errors",
    )
    _common(p)
    p.add_argument("--minutes", type=float, default=30.0, help="how long to run")
    p.add_argument("--clients", type=int, default=2, help="headless clients connected")
    p.add_argument(
        "--scenario", default="random", help="random (a new seed each run), paper or a TOML file"
    )
    p.add_argument("--seed", type=int, default=0, help="the first run's seed")
    p.add_argument("--json", action="store_true", help="print one JSON object")

    p = sub.add_parser("emulate-fish", help="drive simulated fish from radio frames on a port")
    _common(p)
    p.add_argument("--port", required=True, help="serial port or URL (pty path, loop://)")
    p.add_argument(
        "--scenario", default="paper", help="where the fish start: paper, random or a TOML file"
    )

    p = sub.add_parser("calibrate", help="click the tank corners on the camera image")
    _common(p)
    p.add_argument(
        "--source",
        default=None,
        help="camera index, URL or video file (default: the config's camera.source)",
    )
    p.add_argument("--out", default=None, help="config file to write (default: --config)")
    p.add_argument(
        "--corners",
        default=None,
        help='image corners "u,v;u,v;u,v;u,v", instead of clicking them (default: none)',
    )
    p.add_argument("--host", default="127.0.0.1", help="bind address of the clicking page")
    p.add_argument("--port", type=int, default=8081, help="port of the clicking page")

    p = sub.add_parser(
        "excite",
        help="drive one fish through gear steps kept off the walls, recorded for `boxfish fit`",
    )
    _common(p)
    p.add_argument("--fish", required=True, help="the fish to excite: 0 or 1")
    p.add_argument(
        "--world",
        default="sim",
        help="sim (the simulator), hil (hardware in the loop) or hw (the tank)",
    )
    p.add_argument(
        "--log",
        metavar="FILE",
        help="write the trial log here, JSON lines or .mcap (default: a new recording in "
        "console.runs_dir, runs/YYYYmmdd-HHMMSS-excite-fishN.jsonl)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the plan's order and the world")
    p.add_argument("--json", action="store_true", help="print the summary as JSON, not text")
    p.add_argument(
        "--margin",
        type=float,
        default=None,
        metavar="M",
        help="keep the head this far from every wall [m] (default: two fish lengths)",
    )
    p.add_argument(
        "--hold-scale",
        type=float,
        default=1.0,
        help="every step's hold times this (below 1 the steps do not reach steady state: "
        "for trying it out)",
    )
    p.add_argument(
        "--time-limit",
        type=_time_limit,
        default=None,
        help="world seconds at most (default: five times the plan's holds plus two minutes)",
    )

    p = sub.add_parser(
        "fit",
        help="fit the fish's gear tables and lags to recorded runs; replay them open-loop "
        "(docs/model.md)",
    )
    _common(p)
    p.add_argument(
        "logs",
        nargs="+",
        metavar="LOG",
        help="trial logs with poses and commanded gears (excite, trial --log, recordings)",
    )
    p.add_argument(
        "--fish", default=None, help="fit only this fish, 0 or 1 (default: every fish it can)"
    )
    p.add_argument(
        "--out",
        metavar="FILE",
        default=None,
        help="merge the fitted [fish] values into this config file, atomically, keeping "
        "the rest (default: none, print only)",
    )
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.add_argument(
        "--png",
        metavar="FILE",
        default=None,
        help="draw recorded vs replayed paths (default: none)",
    )
    return parser


def _time_limit(text: str) -> float:
    """``--time-limit``: a finite number of simulated seconds in (0, 3600], the range of
    ``episode.time_limit_s`` (anything else would hang a run or end it at once)."""
    import math

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and 0 < value <= 3600):
        raise argparse.ArgumentTypeError(f"must be in (0, 3600] s, got {text}")
    return value


def _fault(text: str):  # noqa: ANN202 - argparse type: hw.faults.Fault
    """``--fault`` as a :class:`hw.faults.Fault` (a bad one is a one-line usage error)."""
    from hw.faults import parse_fault

    try:
        return parse_fault(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def main(argv: Sequence[str] | None = None) -> int:
    from core.config import ConfigError

    args = build_parser().parse_args(argv)
    # once, here: modules only get their logger (logging.getLogger(__name__))
    logging.basicConfig(
        level=LOG_LEVELS[args.log_level],
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    module_name, func_name = COMMANDS[args.command].split(":")
    func = getattr(importlib.import_module(module_name), func_name)
    from hw.radio import HardwareError
    from trials.executor import PoolError

    try:
        return int(func(args) or 0)
    except ConfigError as e:
        print(f"boxfish: config error: {e}", file=sys.stderr)
        return 2
    except HardwareError as e:
        print(f"boxfish: hardware: {e}", file=sys.stderr)
        return 2
    except PoolError as e:
        print(f"boxfish: cluster: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # `boxfish trial | head`: the reader went away; nothing left to say
        sys.stderr.close()
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
