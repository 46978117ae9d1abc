"""``boxfish tune``: search the fuzzy sets and gains, validate on held-out layouts,
save the result as a preset.

The work is in :mod:`trials.tune` (the search), :mod:`trials.space` (what is searched)
and :mod:`trials.executor` (where the trials run); this module reads the arguments,
shows progress, handles Ctrl-C (the first stops after the generation in flight, the
second at once; the study keeps what finished, ``--resume`` continues it) and prints.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import signal
import sys
import threading
import time
from pathlib import Path
from typing import IO, Any

from console.cmd_plan import load_run_config
from console.cmd_trial import trial_pool

__all__ = ["run"]


class _Bar:
    """One status line on stderr: trials done, the best score so far, an ETA."""

    def __init__(self, stream: IO[str], total: int) -> None:
        self.stream = stream
        self.total = max(1, total)
        self.done = 0
        self.base = 0
        self.best = "-"
        self.phase = "search"
        self.t0 = time.perf_counter()
        self.tty = stream.isatty()
        self._last = 0.0

    def progress(self, done: int, _n: int) -> None:
        self.done = self.base + done
        now = time.perf_counter()
        if self.tty and now - self._last > 0.2:
            self._last = now
            self.draw()

    def finish_run(self, n: int) -> None:
        self.base += n
        self.done = self.base
        self.draw(newline=not self.tty)

    def draw(self, newline: bool = False) -> None:
        el = time.perf_counter() - self.t0
        eta = el / self.done * (self.total - self.done) if self.done else 0.0
        width = 24
        filled = int(width * min(1.0, self.done / self.total))
        line = (
            f"tune [{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} trials  "
            f"{self.phase}  best {self.best}  {el:4.0f} s, ~{eta:.0f} s left "
        )
        self.stream.write(("\r" if self.tty else "") + line + ("\n" if newline else ""))
        self.stream.flush()


def _fmt_rate(successes: int, trials: int) -> str:
    return f"{successes}/{trials} ({100 * successes / trials:.0f} %)" if trials else "-"


def run(args: argparse.Namespace) -> int:
    from core.presets import preset_path, save_preset
    from trials.space import load_space
    from trials.tune import Report, Search, TuneSettings, default_study_dir, describe_params
    from trials.tune_plot import plot_search, plot_sets

    config = load_run_config(args)
    settings = TuneSettings(
        budget=args.budget,
        per_candidate=args.trials_per_candidate,
        seed=args.seed,
        holdout=args.holdout,
        holdout_seed=args.holdout_seed,
        method=args.method,
        time_limit_s=args.time_limit,
    ).validate()
    space = load_space(args.space, config)
    if args.list_space:
        print(f"space {space.name}: {len(space.params)} parameters")
        for line in describe_params(space):
            print("  " + line)
        return 0
    if args.resume and not args.study and not args.storage:
        print("boxfish: --resume needs --study DIR (or --storage URL)", file=sys.stderr)
        return 2
    name = args.name or f"tuned-{_dt.datetime.now():%Y%m%d-%H%M%S}"
    presets_dir = config.console.presets_dir
    target = preset_path(name, presets_dir)  # a bad name is refused here, before any work
    if target.exists() and not args.force:
        print(
            f"boxfish: preset {name!r} exists ({target}): pass --force or choose another --name",
            file=sys.stderr,
        )
        return 2
    study_dir = Path(args.study) if args.study else default_study_dir()
    t0 = time.perf_counter()
    with trial_pool(args) as pool:  # a scheduler that does not answer fails here
        search = Search(
            config, space, settings, study_dir, resume=args.resume, storage=args.storage
        )
        total = search.planned_trials() + 2 * settings.holdout
        bar = _Bar(sys.stderr, total)
        stop, cancel = threading.Event(), threading.Event()

        again = (
            f"--study {study_dir} --resume"
            if not args.storage
            else f"--storage {search.where} --resume"
        )

        def on_sigint(_sig: int, _frame: Any) -> None:
            # only flags: the handler may interrupt the main thread inside a write to
            # stderr (a second write there is a RuntimeError); the main thread says it
            if stop.is_set() or bar.phase == "held-out":
                cancel.set()  # at once: what is queued is dropped
                return
            stop.set()

        announced = threading.Event()

        def announce() -> None:
            if stop.is_set() and not announced.is_set():
                announced.set()
                sys.stderr.write(
                    "\nboxfish tune: stopping after the generation in flight "
                    "(Ctrl-C again to stop now)\n"
                )

        def progress(done: int, n: int) -> None:
            announce()
            bar.progress(done, n)

        def on_step(got: list[Any]) -> None:
            announce()
            best = search.best
            base = search.baseline
            if best is not None and base is not None:
                bar.best = (
                    f"{best.score:.3f}, {_fmt_rate(best.successes, best.trials)} "
                    f"(baseline {base.score:.3f}, {_fmt_rate(base.successes, base.trials)})"
                )
            bar.finish_run(settings.per_candidate * len(got))

        old = signal.signal(signal.SIGINT, on_sigint)
        from trials.executor import Cancelled

        try:
            sys.stderr.write(
                f"boxfish tune: {len(space.params)} parameters ({space.name}), "
                f"generations of {search.popsize}, {settings.per_candidate} layouts each, "
                f"on {pool.describe()}; study {search.where}\n"
            )
            search.run(pool, progress=progress, on_step=on_step, stop=stop, cancel=cancel)
            if stop.is_set() and not search.done:
                print(
                    f"boxfish tune: stopped after {search.evaluated} of {settings.budget} "
                    f"candidates; continue with {again}",
                    file=sys.stderr,
                )
                return 130
            best = search.best
            if best is None:
                print("boxfish tune: no candidate was evaluated", file=sys.stderr)
                return 1
            bar.phase = "held-out"
            holdout = search.validate(pool, best, progress=bar.progress, cancel=cancel)
            bar.finish_run(2 * settings.holdout)
        except Cancelled:
            print(
                f"\nboxfish tune: stopped; {search.evaluated} candidates are in the study: "
                f"continue with {again}",
                file=sys.stderr,
            )
            return 130
        finally:
            signal.signal(signal.SIGINT, old)
    from trials.tune import tuned_preset

    tuned, control, prov = tuned_preset(search, best, holdout)
    note = ("BEATS" if holdout.better else "does not beat") + " the baseline on held-out layouts"
    preset = save_preset(
        tuned.fuzzy,
        name,
        presets_dir,
        note=f"boxfish tune: {note}",
        control=control,
        provenance=prov,
        force=args.force,
    )
    importances = search.importances()
    pictures = {
        "search_png": str(
            plot_search(
                search.candidates(),
                study_dir / "search.png",
                importances=importances,
                generation=search.popsize,
                title=f"boxfish tune --space {space.name}",
            )
        ),
        "sets_png": str(plot_sets(config.fuzzy, tuned.fuzzy, study_dir / "sets.png")),
    }
    report = Report(search, holdout, preset, time.perf_counter() - t0, extra=pictures)
    out = report.to_json()
    out["importances"] = importances
    out["study"] = search.where
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    base = search.baseline
    assert base is not None
    print(f"tuned {len(space.params)} parameters ({space.name}) in {out['wall_s']:.0f} s")
    print(
        f"  training (seeds {settings.seed}-{settings.seed + settings.per_candidate - 1}): "
        f"baseline {_fmt_rate(base.successes, base.trials)}, best candidate "
        f"{_fmt_rate(best.successes, best.trials)} of {search.evaluated} evaluated"
    )
    for label, side in (("best", holdout.best), ("baseline", holdout.baseline)):
        lo, hi = side.ci
        med = f"{side.median_time_s:.1f} s" if side.median_time_s is not None else "-"
        print(
            f"  held-out {label:8}: {100 * side.rate:.1f} % ({100 * lo:.1f}-{100 * hi:.1f}), "
            f"median time {med}"
        )
    print("  " + holdout.verdict())
    print(f"  preset {preset} (--preset {name}); pictures {study_dir}/search.png, sets.png")
    return 0
