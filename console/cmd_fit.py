"""``boxfish fit LOG...``: the fish's gear tables and lags from recorded runs, and their check.

The work is :mod:`trials.fit`: :func:`trials.fit.fit_logs` (per fish: steady speed per
speed gear, turn rate per direction gear, the sharp-turn factor, the two lags, each with
its standard error), then :func:`trials.fit.validate` (the logged gears replayed
open-loop through the simulator with the fitted and with the starting model). This
module prints the tables (or ``--json``), writes ``--out`` (the fitted ``[fish]`` values
merged into a config file atomically, the rest of the file kept) and ``--png`` (the
recorded and simulated paths, :func:`trials.plot.plot_validation`). Exit 0 done, 2 bad
input: one line naming the file and what is missing.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from console.cmd_plan import load_run_config
from core.config import Config, load_config
from trials.fit import FishFit, FitError, FitResult, Validation, fit_logs, load_logs, validate

__all__ = ["run"]


def run(args: argparse.Namespace) -> int:
    """Fit ``args.logs``; print, write and draw what was asked."""
    from trials.fit import write_fit

    fish = None
    if args.fish is not None:
        try:
            fish = int(args.fish)
        except ValueError:
            print(f"boxfish: fit: --fish {args.fish}: not a fish (0 or 1)", file=sys.stderr)
            return 2
    base = load_run_config(args)
    if args.out and Path(args.out).exists():
        load_config(args.out, base)  # a broken file: refused (one line) before any work
    try:
        logs = load_logs(args.logs)
        result = fit_logs(logs, fish=fish, base=base)
        fitted = result.config(base)
        check = validate(logs, fitted, base, fish=[f.index for f in result.fish])
    except FitError as e:
        print(f"boxfish: fit: {e}", file=sys.stderr)
        return 2
    if args.out:
        write_fit(result, args.out, base)  # a ConfigError is the CLI's one line, exit 2
    if args.png:
        from trials.plot import plot_validation

        try:
            plot_validation(check, (base.tank.length_m, base.tank.width_m), args.png)
        except (OSError, ValueError) as e:
            print(f"boxfish: fit: --png {args.png}: {e}", file=sys.stderr)
            return 2
    if args.json:
        print(json.dumps({**result.to_json(), "validation": check.to_json()}, indent=1))
        return 0
    print(_text(result, base, check))
    if args.out:
        print(f"wrote the fitted [fish] values into {args.out}")
    if args.png:
        print(f"wrote {args.png}")
    return 0


def _pm(v: float | None, se: float | None, fmt: str) -> str:
    if v is None:
        return "-"
    if se is None or not math.isfinite(se):
        return format(v, fmt)
    return f"{format(v, fmt)} ± {format(se, fmt)}"


def _fish_text(f: FishFit, start: Any) -> list[str]:
    u = f.uncertainty
    lines = [
        f"fish {f.index}: {f.samples} camera samples from {len(f.logs)} log(s); "
        f"residuals {f.rms_position_mm:.1f} mm, {f.rms_heading_deg:.2f} deg",
        f"  {'gear':>4}  {'speed [mm/s]':>18}  {'start':>7}  {'held [s]':>8}"
        f"   {'turn [rad/s]':>18}  {'start':>8}  {'held [s]':>8}",
    ]
    for g in range(16):
        speed = _pm(f.speed_table_mm_s[g], u["speed_table_mm_s"][g], ".1f")
        row = (
            f"  {g:>4}  {speed:>18}  {start.speed_table_mm_s[g]:>7.1f}  "
            f"{f.dwell_s['speed'][g]:>8.1f}"
        )
        if g < 15:
            turn = _pm(f.turn_table_rad_s[g], u["turn_table_rad_s"][g], ".4f")
            held = f.dwell_s["turn"][g] + f.dwell_s["sharp"][g]
            row += f"   {turn:>18}  {start.turn_table_rad_s[g]:>8.4f}  {held:>8.1f}"
        lines.append(row)
    lines += [
        f"  sharp-turn factor {_pm(f.sharp_turn_factor, u['sharp_turn_factor'], '.3f')} "
        f"(start {start.sharp_turn_factor:g})",
        f"  speed_tau_s {_pm(f.speed_tau_s, u['speed_tau_s'], '.3f')} (start "
        f"{start.speed_tau_s:g}), turn_tau_s {_pm(f.turn_tau_s, u['turn_tau_s'], '.3f')} "
        f"(start {start.turn_tau_s:g}); dead times {f.speed_delay_s:.3f} s (speed), "
        f"{f.turn_delay_s:.3f} s (turn)",
        "  (- : not held long enough in free water to fit; the config keeps the start's value)",
    ]
    return lines


def _validation_text(check: Validation, index: int) -> list[str]:
    fv = next((f for f in check.fish if f.index == index), None)
    if fv is None or not fv.windows:
        return ["  open-loop check: no window of free swimming long enough"]
    lines = [
        f"  open-loop replay ({len(fv.windows)} windows): error after   position median / p90 [m]"
        f"      heading median / p90 [deg]",
    ]
    for h in check.horizons_s:
        key = f"{h:g}"
        cells = []
        for model in ("fitted", "start"):
            e = fv.errors[model][key]
            if e["position_m"] is None:
                cells.append(f"{model}: -")
                continue
            p, d = e["position_m"], e["heading_deg"]
            cells.append(
                f"{model} {p['median']:.3f} / {p['p90']:.3f}  {d['median']:.1f} / {d['p90']:.1f}"
            )
        lines.append(
            f"    {h:>4g} s ({fv.errors['fitted'][key]['windows']:>3}):  " + "   |   ".join(cells)
        )
    return lines


def _text(result: FitResult, base: Config, check: Validation) -> str:
    out: list[str] = []
    for f in result.fish:
        out += _fish_text(f, base.fish_for(f.index))
        out += _validation_text(check, f.index)
        out.append("")
    for i, why in sorted(result.skipped.items()):
        out.append(f"fish {i} not fitted: {why}")
    return "\n".join(out).rstrip()
