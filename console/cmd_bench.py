"""``boxfish bench``: medians of the control core's stages, with scikit-fuzzy as the peer.

Each stage is called ``--repeat`` times; every call is timed on its own and the
median is reported in microseconds (the machine is noisy: medians, not means).
``targets_met`` says whether the figures meet :data:`TARGETS`, and ``targets_missed``
names each one missed, with the figure measured and its target.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from collections.abc import Callable

import numpy as np

import boxfish_native
from console.cmd_plan import load_run_config, scenario_observation
from core.config import Config
from core.controller import Controller
from core.decision import Role
from core.fuzzy import push_controller, sync_controller
from core.fuzzy_reference import skfuzzy_reference
from core.paths import semi_feasible_paths
from core.regions import attack_side
from core.scenarios import paper, random_scenario


def _median_us(fn: Callable[[], object], repeat: int, warmup: int = 50) -> tuple[float, float]:
    for _ in range(warmup):
        fn()
    samples = []
    clock = time.perf_counter_ns
    for _ in range(repeat):
        t0 = clock()
        fn()
        samples.append(clock() - t0)
    samples.sort()
    return statistics.median(samples) / 1000.0, samples[int(0.99 * (len(samples) - 1))] / 1000.0


def bench(config: Config, repeat: int = 2000) -> dict:
    """Time every stage; returns medians [us] (and p99 for the control step)."""
    scen = paper()
    obs = scenario_observation(scen)
    ctrl = Controller(config)
    step_med, step_p99 = _median_us(lambda: ctrl.step(obs), repeat)

    # a cold step: the controller forgets its roles and paths before each call, so both
    # assignments are planned in full (all four fish-point pairs), as on a trial's
    # first tick
    cold = Controller(config)

    def cold_step() -> None:
        cold.reset()
        cold.step(obs)

    cold_med, _ = _median_us(cold_step, repeat)

    # the control step over varied random layouts (one observation each, cycled)
    rng = np.random.default_rng(7)
    layouts = [scenario_observation(random_scenario(rng, config)) for _ in range(50)]
    ctrl2 = Controller(config)
    it = iter(range(10**9))
    varied_med, varied_p99 = _median_us(lambda: ctrl2.step(layouts[next(it) % 50]), repeat)

    sync = sync_controller(config)
    push = push_controller(config)
    # distinct inputs on every call: skfuzzy's ControlSystemSimulation caches results by
    # input values, so repeating one input would time a dictionary lookup
    lo, hi = config.fuzzy.sync.inputs["WL"].universe
    pairs = [tuple(v) for v in rng.uniform(lo, hi, size=(repeat + 100, 2)).tolist()]
    thetas = rng.uniform(-math.pi, math.pi, size=repeat + 100).tolist()
    k = iter(range(10**9))
    sync_med, _ = _median_us(
        lambda: sync.evaluate(WL=pairs[next(k) % len(pairs)][0], WR=pairs[next(k) % len(pairs)][1]),
        repeat,
    )
    k = iter(range(10**9))
    push_med, _ = _median_us(lambda: push.evaluate(theta=thetas[next(k) % len(thetas)]), repeat)
    side = attack_side(scen.box, Role.LEFT, config)
    fish = scen.fish[0]
    rc = config.comfortable_radius
    paths_med, _ = _median_us(lambda: semi_feasible_paths(fish, side, rc), repeat)
    ref = skfuzzy_reference(config.fuzzy.sync, config.fuzzy.centroid_resolution)
    sk_repeat = max(50, repeat // 20)
    k = iter(range(10**9))
    sk_med, sk_p99 = _median_us(
        lambda: ref(WL=pairs[next(k) % len(pairs)][0], WR=pairs[next(k) % len(pairs)][1]),
        sk_repeat,
        warmup=5,
    )
    out = {
        "control_step_us": round(step_med, 2),
        "control_step_p99_us": round(step_p99, 2),
        "control_step_cold_us": round(cold_med, 2),
        "control_step_random_layouts_us": round(varied_med, 2),
        "control_step_random_layouts_p99_us": round(varied_p99, 2),
        "sync_fuzzy_us": round(sync_med, 3),
        "push_fuzzy_us": round(push_med, 3),
        "paths_us": round(paths_med, 2),
        "skfuzzy_sync_us": round(sk_med, 1),
        "skfuzzy_sync_p99_us": round(sk_p99, 1),
        "speedup_sync_vs_skfuzzy": round(sk_med / sync_med, 1) if sync_med > 0 else math.inf,
        "targets": {"control_step_us_max": 200.0, "speedup_min": 100.0},
        "build": boxfish_native.state(),
        "repeat": repeat,
    }
    missed = targets_missed(out)
    out["targets_met"] = not missed
    out["targets_missed"] = missed
    return out


TARGETS: tuple[tuple[str, str, str], ...] = (
    ("control_step_us", "control_step_us_max", "max"),
    ("speedup_sync_vs_skfuzzy", "speedup_min", "min"),
)
"""Each target of :func:`bench`: the figure, its key in ``targets``, and whether the
figure must stay at most (``max``) or at least (``min``) that value."""


def targets_missed(result: dict) -> list[dict]:
    """The targets ``result`` (from :func:`bench`) misses, in :data:`TARGETS` order:
    ``{"figure": ..., "measured": ..., "max": ...}`` (or ``"min"``); empty when every
    one is met. A figure that is not a number (NaN) misses its target."""
    missed = []
    for figure, key, bound in TARGETS:
        measured = result[figure]
        limit = result["targets"][key]
        ok = measured <= limit if bound == "max" else measured >= limit
        if not ok:  # NaN compares False: missed
            missed.append({"figure": figure, "measured": measured, bound: limit})
    return missed


def missed_text(missed: list[dict]) -> str:
    """One line on the missed targets: ``control_step_us 250.1 > 200.0 (max); ...``."""
    parts = []
    for m in missed:
        bound = "max" if "max" in m else "min"
        sign = ">" if bound == "max" else "<"
        parts.append(f"{m['figure']} {m['measured']} {sign} {m[bound]} ({bound})")
    return "; ".join(parts) if parts else "none"


def print_result(result: dict) -> None:
    """``boxfish bench`` without ``--json``: one line per figure, the missed targets
    said by name, with what was measured and the target."""
    for k, v in result.items():
        if k == "targets_missed":
            v = missed_text(v)
        print(f"{k:>36}: {v}")


def run(args: argparse.Namespace) -> int:
    config = load_run_config(args)
    result = bench(config, repeat=max(100, int(args.repeat)))
    if args.vision:
        import dataclasses

        from hw.vision.bench import run_vision_benchmark

        result["vision"] = {
            m: dataclasses.asdict(run_vision_benchmark(config, m, frames=int(args.frames)))
            for m in ("aruco", "colour")
        }
    if args.console:
        from console.render_bench import bench_render

        result["console_render"] = bench_render(config, frames=300)
    if args.executors:
        from trials.executor_bench import bench_executors

        result["executors"] = bench_executors(
            config, trials=max(1, int(args.executor_trials)), rounds=max(1, int(args.rounds))
        )
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print_result(result)
    return 0
