"""``boxfish trial``, ``batch`` and ``ablate``: headless simulated trials from the command line.

The work is in :mod:`trials`; this module reads the arguments, prints, and returns the
exit status (0 = trial succeeded / batch ran, 1 = the trial did not reach the goal,
2 = a usage error such as an option that is not available yet).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from console.cmd_plan import load_run_config
from core.config import Config
from core.scenarios import resolve

if TYPE_CHECKING:
    from trials.executor import TrialPool
    from trials.results import TrialResult

__all__ = ["run_ablate", "run_batch", "run_trial", "trial_pool"]


def run_trial(args: argparse.Namespace) -> int:
    """Run one trial; print its metrics (``--json``: the JSON object)."""
    from trials.episode import run_trial as trial
    from trials.plot import plot_trial

    config = load_run_config(args)
    scenario = resolve(args.scenario, config, args.seed)
    extra: dict = {}
    diagnose = bool(args.diagnose)
    faults = tuple(getattr(args, "fault", None) or ())
    if args.log:
        problem = log_path_problem(args.log)
        if problem:
            print(f"boxfish: --log {args.log}: {problem}", file=sys.stderr)
            return 2
    if args.hil:
        if diagnose:
            print("boxfish: --diagnose runs on the simulator only, not with --hil", file=sys.stderr)
            return 2
        # the whole chain: rendered camera -> vision -> controller -> radio -> pty ->
        # fish emulator -> simulator
        from trials.hil import run_hil_trial

        hil = run_hil_trial(
            config,
            scenario,
            args.seed,
            time_limit_s=args.time_limit,
            log_path=args.log,
            record_trace=bool(args.plot),
            faults=faults,
        )
        result = hil.trial
        extra = hil.to_json()
    else:
        result = trial(
            config,
            scenario,
            seed=args.seed,
            time_limit_s=args.time_limit,
            log_path=args.log,
            record_trace=bool(args.plot),
            diagnose=diagnose,
            faults=faults,
        )
    if args.plot:
        plot_trial(result, args.plot)
    if args.json:
        print(json.dumps(extra or result.to_json(), indent=2))
    else:
        r = result
        print(f"scenario {r.scenario}, seed {r.seed}")
        print(
            f"  {'SUCCESS' if r.success else 'no success'} after {r.time_s:.1f} s simulated "
            f"({r.realtime_factor:.0f}x real time)"
        )
        print(
            f"  box {r.final_distance_m:.3f} m from the goal, heading error "
            f"{r.final_heading_error_deg:+.1f} deg, path {r.box_path_m:.2f} m, "
            f"efficiency {r.efficiency:.2f}"
        )
        gap = "-" if r.sync_gap_s is None else f"{r.sync_gap_s:.1f} s"
        counts = ", ".join(f"{k} {v}" for k, v in r.situation_counts.items())
        print(f"  sync gap {gap}; fish-ticks: {counts}")
        print(f"  role changes {r.role_changes}, wall contacts {r.wall_contacts}")
        if args.plot:
            print(f"  plot: {args.plot}")
        if args.log:
            print(f"  log: {args.log}")
        for f in r.faults:
            print("  " + _fault_line(f))
        if r.diagnostics is not None:
            from trials.diagnose import format_trial

            print(format_trial(r.diagnostics))
        if extra:
            lat = extra["frame_to_radio_ms"]
            print(
                f"  hardware in the loop: vision error {extra['vision_error_mm']:.1f} mm, "
                f"frame to radio p50 {lat['p50']:.1f} ms / p99 {lat['p99']:.1f} ms, "
                f"malformed frames {extra['malformed_frames']}"
            )
    return 0 if result.success else 1


def _fault_line(f: dict[str, Any]) -> str:
    """One fault of a trial, for humans."""
    fish = "every fish" if f["fish"] is None else f"fish {f['fish']}"
    head = f"fault {f['kind']} at {f['start_s']:g} s for {f['duration_s']:g} s ({fish}):"

    def after(key: str) -> str:
        t = f[key]
        return "-" if t is None else f"+{t - f['start_s']:.2f} s"

    rec = {True: "recovered", False: "did not recover", None: "run ended first"}[f["recovered"]]
    return (
        f"{head} detected {after('detected_s')}, stopped {after('stopped_s')}, {rec}, "
        f"violations {f['violations']}"
    )


class _Progress:
    """A one-line progress bar on a stream: ``\\r`` redraws, a newline at the end."""

    def __init__(self, stream: IO[str], width: int = 30) -> None:
        self._stream = stream
        self._width = width
        self._t0 = time.perf_counter()
        self._wins = 0

    def __call__(self, done: int, total: int, result: TrialResult) -> None:
        if result.success:
            self._wins += 1
        filled = int(self._width * done / total)
        elapsed = time.perf_counter() - self._t0
        eta = elapsed / done * (total - done) if done else 0.0
        bar = "#" * filled + "." * (self._width - filled)
        self._stream.write(
            f"\rbatch [{bar}] {done}/{total}  success {self._wins}/{done}  "
            f"{elapsed:4.0f} s elapsed, ~{eta:.0f} s left "
        )
        if done == total:
            self._stream.write("\n")
        self._stream.flush()


def trial_pool(args: argparse.Namespace, *, nice: int = 0) -> TrialPool:
    """Where a command's trials run: ``--scheduler`` / ``--scheduler-file`` (a Dask
    cluster) or ``--workers`` local processes.

    Raises:
        PoolError: the scheduler does not answer, or has no worker (one line).
    """
    from trials.executor import TrialPool

    return TrialPool(
        getattr(args, "workers", None),
        scheduler=getattr(args, "scheduler", None),
        scheduler_file=getattr(args, "scheduler_file", None),
        nice=nice,
    )


def run_batch(args: argparse.Namespace) -> int:
    """Run ``--trials`` random trials in ``--workers`` processes (or on a Dask cluster);
    print the aggregate."""
    from trials.batch import run_batch as batch

    config = load_run_config(args)
    if args.trials < 1:
        print("boxfish: --trials must be at least 1", file=sys.stderr)
        return 2
    if args.modes_png is not None and not args.diagnose:
        print("boxfish: --modes-png needs --diagnose (it draws the failure modes)", file=sys.stderr)
        return 2
    with trial_pool(args) as pool:
        result = batch(
            config,
            args.trials,
            seed=args.seed,
            progress=_Progress(sys.stderr),
            diagnose=bool(args.diagnose),
            pool=pool,
            inject_faults=bool(getattr(args, "random_faults", False)),
        )
    diag = result.diagnostics(config.cca.goal_radius_m)
    if diag is not None and args.modes_png is not None:
        png = _plot_modes(config, diag["modes"], args.modes_png)
        print(f"boxfish: one trial of each failure mode drawn in {png}", file=sys.stderr)
    if args.json:
        out = result.to_json()
        if diag is not None:
            out["diagnostics"] = diag
        print(json.dumps(out, indent=2))
        return 0
    lo, hi = result.success_ci
    print(f"{result.trials} random trials from seed {result.seed}")
    print(f"  success rate {result.success_rate:.1%} (95% Wilson interval {lo:.1%} - {hi:.1%})")
    if result.median_time_s is not None and result.p90_time_s is not None:
        print(
            f"  time to goal over successful trials: median {result.median_time_s:.1f} s, "
            f"p90 {result.p90_time_s:.1f} s"
        )
    else:
        print("  no trial reached the goal")
    failed = [r for r in result.results if not r.success]
    if failed:
        print("  failed: " + ", ".join(f"seed {r.seed}" for r in failed))
    if result.faults is not None:
        print(_format_faults(result.faults))
    print(f"  wall time {result.wall_time_s:.1f} s")
    if diag is not None:
        from trials.diagnose import format_report

        print(format_report(diag))
    return 0


def _format_faults(fig: dict[str, Any]) -> str:
    """The fault figures of a batch (:func:`trials.faults.fault_figures`), for humans."""

    def spread(d: dict[str, Any]) -> str:
        if not d["n"]:
            return "-"
        return f"median {d['median']:.2f} s, max {d['max']:.2f} s (n {d['n']})"

    kinds = ", ".join(f"{k} {v}" for k, v in fig["by_kind"].items())
    p = fig["paired"]
    return "\n".join(
        [
            f"  faults: {fig['faults']} in {fig['trials']} trials ({kinds}); "
            f"{fig['blinding']} blinding",
            f"  watchdog {fig['watchdog_s']:g} s: violations {fig['violations']} "
            f"(fish commanded to move later than that after a blinding fault), "
            f"undetected {fig['undetected_blinding']}",
            f"  detected after {spread(fig['detected_after_s'])}",
            f"  stopped after {spread(fig['stopped_after_s'])}",
            f"  recovered {fig['recovered']}, did not {fig['not_recovered']}",
            f"  success with faults {fig['success_rate_with_faults']:.1%}, without "
            f"{fig['success_rate_without_faults']:.1%} (same seeds; only without "
            f"{p['only_defaults']}, only with {p['only_variant']}, McNemar p "
            f"{p['p_success']:.3f})",
        ]
    )


def _plot_modes(config: Config, modes: dict[str, Any], path: str) -> str:
    """Run again the first seed of each failure mode (failed, else slow) with its poses
    kept, and draw them side by side (:func:`trials.plot.plot_trials`)."""
    from trials.episode import run_trial
    from trials.modes import MODES
    from trials.plot import plot_trials

    panels = []
    for mode in MODES:
        for kind in ("failed", "slow"):
            seeds = modes[kind][mode]["seeds"]
            if seeds:
                seed = seeds[0]
                r = run_trial(config, resolve("random", config, seed), seed=seed)
                assert r.trace is not None
                outcome = f"success in {r.time_s:.0f} s" if r.success else "failed"
                panels.append((r.trace, f"{mode} ({kind}): seed {seed}, {outcome}"))
                break
    if not panels:
        return "(nothing: no trial failed or was slow)"
    return str(plot_trials(panels, path))


def run_ablate(args: argparse.Namespace) -> int:
    """Run the ablation of every extension (:mod:`trials.ablation`); print the table
    (``--json``: the JSON); ``--out`` also writes the JSON to a file, atomically."""
    from core.tomlfile import write_text_atomic
    from trials.ablation import run_ablation

    config = load_run_config(args)
    if args.trials < 1:
        print("boxfish: --trials must be at least 1", file=sys.stderr)
        return 2
    keys = [k.strip() for k in args.keys.split(",") if k.strip()] if args.keys else None
    with trial_pool(args) as pool:
        out = run_ablation(
            config,
            seed=args.seed,
            trials=args.trials,
            keys=keys,
            progress=_Progress(sys.stderr),
            pool=pool,
        )
    out = {"command": " ".join(["boxfish", *sys.argv[1:]]), **out}
    text = json.dumps(out, indent=1)
    if args.out:
        write_text_atomic(text + "\n", args.out)
    if args.json:
        print(text)
        return 0
    first, last = out["seeds"]
    print(f"ablation on seeds {first}-{last}, each variant against the defaults (paired)")
    print(f"  {'variant':34} {'success':>16} {'only d/v':>9} {'p':>7} {'time chg':>9}")
    for name, row in out["variants"].items():
        lo, hi = row["success_ci"]
        t = row["median_time_change_s"]
        change = f"{t:+.1f} s" if t is not None else "-"
        print(
            f"  {name:34} {row['success_rate']:6.1%} ({lo:.0%}-{hi:.0%})"
            f" {row['only_defaults']:>4}/{row['only_variant']:<4} {row['p_success']:7.3f}"
            f" {change:>9}"
        )
    return 0


def log_path_problem(path: str) -> str:
    """Why a trial log cannot be written at ``path`` ("" when it can): tried before the
    run (the folders made, the file opened and, when new, removed again), so a typo in
    the folder is one line, not a traceback."""
    p = Path(path)
    if p.is_dir():
        return "is a folder, not a file"
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        existed = p.exists()
        with open(p, "a", encoding="utf-8"):
            pass
        if not existed:
            p.unlink()
    except OSError as e:
        return e.strerror or str(e)
    return ""
