"""``boxfish excite``: drive one fish through the excitation plan and record it.

The work is :func:`trials.excite.run_excitation` (an ordinary episode whose controller
is the excitation's); this module reads the arguments, opens the world the way the
console does (:func:`console.session.default_world_factory`: the simulator, the
hardware-in-the-loop world or the tank), prints a line per step and a summary, and
returns the exit status: 0 when the plan was done, 1 when the time limit or a stop
ended it first, 2 for bad input (one line: the fish, the world, the config, the log
file), 130 after Ctrl-C (the fish are stopped first).

The log goes to ``--log FILE``, or by default into the console's recordings folder
(``console.runs_dir``, named like the console's recordings: ``YYYYmmdd-HHMMSS-excite-
fishN.jsonl``), so the console's Replay lists it and ``boxfish fit`` reads it.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import IO

from console.cmd_plan import load_run_config
from console.cmd_trial import log_path_problem

__all__ = ["WORLDS", "run"]

WORLDS = ("sim", "hil", "hw")


def _fail(message: str) -> int:
    print(f"boxfish excite: {message}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    """Run the excitation; print progress and the summary (``--json``: the JSON)."""
    from console.recorder import RunsFolder
    from console.session import _device_error, default_world_factory, hardware_available
    from trials.excite import (
        ExciteController,
        ExciteSafety,
        excitation_plan,
        excitation_scenario,
        run_excitation,
    )

    try:
        fish = int(args.fish)
    except ValueError:
        return _fail(f"--fish {args.fish}: not a fish index (0 or 1)")
    if fish not in (0, 1):
        return _fail(f"--fish {fish}: no such fish (0 or 1)")
    world_kind = str(args.world)
    if world_kind not in WORLDS:
        return _fail(f"--world {world_kind}: not a world (sim, hil or hw)")
    hold_scale = float(args.hold_scale)
    if not (math.isfinite(hold_scale) and 0.0 < hold_scale <= 10.0):
        return _fail(f"--hold-scale {args.hold_scale}: must be in (0, 10]")
    margin = args.margin
    config = load_run_config(args)  # a bad or missing file: ConfigError, one line from the CLI
    if margin is not None:
        tank = config.tank
        if not (math.isfinite(margin) and 0.0 <= margin < 0.5 * min(tank.length_m, tank.width_m)):
            return _fail(
                f"--margin {margin}: must leave water in the {tank.length_m:g} x "
                f"{tank.width_m:g} m tank (0 to {0.5 * min(tank.length_m, tank.width_m):g} m)"
            )
    if world_kind != "sim" and not hardware_available():
        return _fail(
            f"--world {world_kind}: the hardware world is unavailable (hw.tank does not import)"
        )
    if args.log:
        problem = log_path_problem(args.log)
        if problem:
            return _fail(f"--log {args.log}: {problem}")
        log_path = str(args.log)
    else:
        cc = config.console
        runs = RunsFolder(cc.runs_dir, cc.runs_keep, cc.runs_max_mb)
        try:
            new = runs.new_path(f"excite-fish{fish}")
            runs.prune(keep_also=new)
            log_path = str(new)
        except OSError as e:
            return _fail(f"cannot write into {cc.runs_dir}: {e.strerror or e}")
    seed = int(args.seed)
    plan = excitation_plan(config.fish_for(fish), seed=seed, hold_scale=hold_scale)
    safety = ExciteSafety(margin_m=margin)
    try:
        world = default_world_factory(world_kind, config, seed)  # type: ignore[arg-type]
    except (RuntimeError, ValueError, OSError) as e:  # HardwareError, Config/CalibrationError
        return _fail(f"--world {world_kind}: cannot be opened: {_device_error(e)}")
    out: IO[str] = sys.stderr if args.json else sys.stdout
    print(
        f"excitation of fish {fish} on the {world_kind} world: {len(plan.steps)} steps, "
        f"{plan.total_s:.0f} s of holds (seed {seed}); log {log_path}",
        file=out,
        flush=True,
    )
    for line in plan.unreachable:
        print(f"  not in the plan: {line}", file=out)
    shown = [-1]

    def on_tick(c: ExciteController, t: float, wall: float) -> bool:
        p = c.progress
        if p.steps_done != shown[0] and not p.done:
            shown[0] = p.steps_done
            print(f"  {t:6.1f} s  {p.line()}", file=out, flush=True)
        return True

    try:
        result = run_excitation(
            world,
            config,
            fish,
            plan=plan,
            seed=seed,
            scenario=excitation_scenario(config, fish),
            safety=safety,
            log_path=log_path,
            time_limit_s=args.time_limit,
            on_tick=on_tick,
        )
    except KeyboardInterrupt:
        # run_excitation stopped the fish before this; the log reads up to here
        print(
            f"\nboxfish excite: stopped by Ctrl-C; every fish stopped; log {log_path}",
            file=sys.stderr,
        )
        return 130
    finally:
        world.close()
    if args.json:
        print(json.dumps(result.to_json(), indent=2))
    else:
        p = result.progress
        print(
            f"{result.outcome}: {p.steps_done}/{p.total} steps in {result.duration_s:.1f} s of "
            f"world time, {p.recovers} recover segments"
        )
        print(f"  speed gears visited: {_ranges(result.speed_gears)}")
        normal = [d for d, m in result.direction_gears if m == 0]
        sharp = [d for d, m in result.direction_gears if m == 1]
        print(f"  direction gears visited: {_ranges(normal)}; sharp: {_ranges(sharp)}")
        print(
            f"  closest approach of the head to a wall: {result.closest_wall_m:.3f} m "
            f"(margin {safety.margin(config.fish_for(fish)):.2f} m)"
        )
        for s in p.skipped:
            print(f"  skipped: {s}")
        print(f"  log: {log_path}")
    return 0 if result.outcome == "done" else 1


def _ranges(values: list[int] | tuple[int, ...]) -> str:
    """``0-9, 11, 13-14``; ``none`` for none."""
    vs = sorted(set(values))
    if not vs:
        return "none"
    parts, start, prev = [], vs[0], vs[0]
    for v in [*vs[1:], None]:
        if v is not None and v == prev + 1:
            prev = v
            continue
        parts.append(f"{start}" if start == prev else f"{start}-{prev}")
        if v is not None:
            start = prev = v
    return ", ".join(parts)
