"""What each extension of the paper is worth: an ablation on held-out seeds, paired.

For every key that goes beyond Section III and has a paper value
(:func:`core.config.extensions`), the defaults are run with that one key at its paper
value on the same seeded random layouts as the defaults themselves, and so is the
paper's whole method (:meth:`core.config.Config.paper`). Each variant is compared
with the defaults seed by seed:

- **success**: the discordant pairs (only the defaults succeeded / only the variant
  did) and the exact McNemar p-value (:func:`trials.stats.mcnemar_exact`);
- **time**: on the seeds both succeeded, how often each was faster, with the exact
  sign test (the same binomial test), and the median of the paired differences.

:func:`run_ablation` computes it (``boxfish ablate``); :func:`deviations_markdown`
writes ``docs/deviations.md`` from the schema and a recorded ablation.
"""

from __future__ import annotations

import statistics
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from core.config import Config, Extension, extensions, with_key, with_paper_method
from trials.batch import Progress, TrialTask, run_trials
from trials.executor import TrialPool
from trials.results import TrialResult
from trials.stats import mcnemar_exact, wilson_interval

__all__ = [
    "DEFAULTS",
    "PAPER",
    "Variant",
    "ablation_variants",
    "compare",
    "deviations_markdown",
    "records",
    "run_ablation",
]

DEFAULTS = "defaults"
PAPER = "paper"


@dataclass(frozen=True)
class Variant:
    """One configuration of an ablation: its name, the key it sets (None for the
    defaults and the paper's method) and the configuration."""

    name: str
    key: str | None
    value: Any
    config: Config


def ablation_variants(base: Config, keys: Sequence[str] | None = None) -> list[Variant]:
    """The defaults, the paper's method, and ``base`` with each extension key (of
    ``keys``, default all with a paper value) at its paper value."""
    out = [
        Variant(DEFAULTS, None, None, base),
        Variant(PAPER, None, None, with_paper_method(base)),
    ]
    exts = {e.key: e for e in extensions(base) if e.has_paper_value}
    for key in keys if keys is not None else list(exts):
        if key not in exts:
            from core.config import ConfigError

            raise ConfigError(key, "not an extension with a paper value")
        e = exts[key]
        out.append(Variant(key, key, e.paper, with_key(base, key, e.paper)))
    return out


def compare(defaults: Sequence[TrialResult], variant: Sequence[TrialResult]) -> dict[str, Any]:
    """A variant against the defaults, seed by seed (the same seeds in the same order)."""
    if [r.seed for r in defaults] != [r.seed for r in variant]:
        raise ValueError("a paired comparison needs the same seeds on both sides")
    n = len(variant)
    wins = sum(r.success for r in variant)
    only_d = sum(1 for a, b in zip(defaults, variant) if a.success and not b.success)
    only_v = sum(1 for a, b in zip(defaults, variant) if b.success and not a.success)
    both = [(a.time_s, b.time_s) for a, b in zip(defaults, variant) if a.success and b.success]
    d_faster = sum(1 for a, b in both if a < b)
    v_faster = sum(1 for a, b in both if b < a)
    times = [r.time_s for r in variant if r.success]
    lo, hi = wilson_interval(wins, n)
    return {
        "trials": n,
        "successes": wins,
        "success_rate": wins / n if n else 0.0,
        "success_ci": [lo, hi],
        "median_time_s": statistics.median(times) if times else None,
        "only_defaults": only_d,
        "only_variant": only_v,
        "p_success": mcnemar_exact(only_d, only_v),
        "both_succeeded": len(both),
        "defaults_faster": d_faster,
        "variant_faster": v_faster,
        "p_time": mcnemar_exact(d_faster, v_faster),
        "median_time_change_s": statistics.median([b - a for a, b in both]) if both else None,
    }


def run_ablation(
    base: Config,
    *,
    seed: int,
    trials: int,
    keys: Sequence[str] | None = None,
    workers: int | None = None,
    progress: Progress | None = None,
    time_limit_s: float | None = None,
    pool: TrialPool | None = None,
) -> dict[str, Any]:
    """Run the ablation (every variant on seeds ``seed .. seed + trials - 1``), on
    ``pool`` (:func:`trials.batch.run_trials`) or ``workers`` local processes.

    Returns:
        A JSON-ready dict: ``seeds``, ``time_limit_s``, ``variants`` (per name: the key,
        its paper value and :func:`compare` against the defaults) and ``per_trial``
        (per name: ``[success, time_s]`` for each seed, in seed order).

    Raises:
        ValueError: ``trials`` < 1.
    """
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    variants = ablation_variants(base, keys)
    seeds = list(range(seed, seed + trials))
    tasks = [TrialTask(v.config, s, time_limit_s) for v in variants for s in seeds]
    results = run_trials(tasks, workers=workers, progress=progress, pool=pool)
    by: dict[str, list[TrialResult]] = {}
    for k, v in enumerate(variants):
        by[v.name] = results[k * trials : (k + 1) * trials]
    defaults = by[DEFAULTS]
    return {
        "seeds": [seed, seed + trials - 1],
        "trials": trials,
        "time_limit_s": time_limit_s if time_limit_s is not None else base.episode.time_limit_s,
        "variants": {
            v.name: {"key": v.key, "paper_value": v.value, **compare(defaults, by[v.name])}
            for v in variants
        },
        "per_trial": {
            v.name: [[r.success, round(r.time_s, 3)] for r in by[v.name]] for v in variants
        },
    }


# ------------------------------------------------------------------- the document


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def _pct(x: float) -> str:
    return f"{100.0 * x:.1f}"


def _p(p: float) -> str:
    return "<0.001" if p < 0.001 else f"{p:.3f}"


def _contribution(row: Mapping[str, Any], defaults: Mapping[str, Any]) -> str:
    """What the key is worth, from its ablation row: the change of the success rate at
    the paper value, the discordant pairs with the McNemar p, and which was faster."""
    delta = row["success_rate"] - defaults["success_rate"]
    return (
        f"at the paper value {100.0 * delta:+.1f} pts (only the defaults "
        f"{row['only_defaults']} / only the paper value {row['only_variant']}, "
        f"p {_p(row['p_success'])}); faster {row['defaults_faster']} / "
        f"{row['variant_faster']} (p {_p(row['p_time'])})"
    )


HEADER = """# Where boxfish goes beyond the paper

Generated from the schema (`core/config.py`: every key declared with `extension(...)`)
and the recorded experiments named in the comments above; do not edit by hand: `make
deviations` writes it again, and `tests/trials/test_ablation.py` fails when it is stale.

`Config.paper()` (`boxfish trial|batch|console --method paper`) sets every key below
that has a paper value to that value; the paper gives no value for the others (a gain,
a margin, a speed it leaves open), or they only tune another extension (*tunes*).
Choices that are not keys — fixed in the code, or data such as the fuzzy sets, whose
numbers the paper's figures do not give and whose pushing speeds are the project's
own — are described in [method.md](method.md).

"""

_COLUMNS = (
    "success % (95 % CI) | only {ref} / only variant | p | median time s | "
    "faster: {ref} / variant (p)"
)


def _row(label: str, row: Mapping[str, Any], reference: bool = False) -> str:
    """One table row: success with its Wilson interval, the discordant pairs with the
    McNemar p, the median time, and the sign test on the seeds both succeeded."""
    lo, hi = row["success_ci"]
    med = row["median_time_s"]
    if reference:
        pair, p, tc = "–", "–", "–"
    else:
        pair = f"{row['only_defaults']} / {row['only_variant']}"
        p = _p(row["p_success"])
        tc = f"{row['defaults_faster']} / {row['variant_faster']} ({_p(row['p_time'])})"
    median = f"{med:.1f}" if med is not None else "–"
    rate = f"{_pct(row['success_rate'])} ({_pct(lo)}–{_pct(hi)})"
    return f"| {label} | {rate} | {pair} | {p} | {median} | {tc} |\n"


def _table(ref: str, rows: Sequence[str]) -> str:
    head = f"| variant | {_COLUMNS.format(ref=ref)} |\n|---|---|---|---|---|---|\n"
    return head + "".join(rows) + "\n"


def _seeds(block: Mapping[str, Any]) -> str:
    first, last = block["seeds"]
    return f"seeds {first}–{last}"


def _pruning_section(
    pruning: Mapping[str, Any],
    variants: Mapping[str, Any],
    defaults: Mapping[str, Any],
    known: set[str],
    record: str,
) -> list[str]:
    """``## Removing them together``: the pruning record (which groups of the
    extensions that did not pay on their own the defaults need back, judged on fresh
    seeds) and the keys removed from the schema."""
    groups: Mapping[str, Sequence[str]] = pruning["groups"]
    together = pruning["removed_together"]
    ref = together["reference"]
    (name, row), *_ = together["variants"].items()
    out = [
        "## Removing them together\n\n"
        "The rows above are one key at a time. The keys of the groups below did not pay "
        f"on their own, but with all of them at their paper values (*{name}*) the "
        f"success rate moved by "
        f"{100.0 * (row['success_rate'] - together['reference_figures']['success_rate']):+.1f}"
        f" pts against the {ref} on fresh {_seeds(together)}"
        + (f" (the record: [{_md(record)}]({_md(record)}))" if record else "")
        + ": single-key removals miss how the extensions work together. So they were "
        f"added back in groups to the {name} defaults and paired with them, then judged "
        "on seeds never used to choose, by a rule fixed before that run.\n\n",
        _table(ref, [_row(f"**{ref}**", together["reference_figures"], True), _row(name, row)]),
        "The groups: "
        + "; ".join(f"*{g}* ({', '.join(f'`{k}`' for k in keys)})" for g, keys in groups.items())
        + ".\n\n",
    ]
    for i, rnd in enumerate(pruning["rounds"], 1):
        out.append(f"Round {i}, {_seeds(rnd)}, each paired with {rnd['reference']}:\n\n")
        out.append(_table(rnd["reference"], _rows(rnd)))
    judged = pruning["judgement"]
    out.append(f"The rule: {pruning['rule']}. The judgement, {_seeds(judged)}:\n\n")
    out.append(_table(judged["reference"], _rows(judged)))
    out.append(
        "Kept: "
        + ", ".join(f"*{g}*" for g in pruning["kept"])
        + ". Removed: "
        + ", ".join(f"*{g}*" for g in pruning["removed"])
        + ".\n\n"
    )
    gone = [(n, r) for n, r in variants.items() if r.get("key") and r["key"] not in known]
    if gone:
        group_of = {k: g for g, keys in groups.items() for k in keys}
        out.append(
            "Removed from the schema (the code does what the paper does there), with "
            "what each was worth on its own:\n\n"
        )
        out.extend(
            f"- `{n}`"
            + (f" (*{group_of[n]}*)" if n in group_of else "")
            + f": {_contribution(r, defaults)}\n"
            for n, r in gone
        )
        out.append("\n")
    return out


def _rows(block: Mapping[str, Any]) -> list[str]:
    """A block's table rows: its reference's own figures first, then each variant
    paired with it."""
    ref = block["reference"]
    rows = [_row(f"**{ref}**", block["reference_figures"], True)]
    return rows + [_row(n, r) for n, r in block["variants"].items()]


def _md(record: str) -> str:
    """The experiment record (``.md``) that describes a JSON record of the same name."""
    return record[: -len(".json")] + ".md" if record.endswith(".json") else record


def deviations_markdown(
    ablation: Mapping[str, Any] | None = None,
    *,
    record: str = "",
    exts: Sequence[Extension] | None = None,
    pruning: Mapping[str, Any] | None = None,
    pruning_record: str = "",
) -> str:
    """``docs/deviations.md``: per key its paper value, default, why, and (from a
    recorded ``boxfish ablate --json``) its measured contribution.

    Args:
        ablation: the ablation's JSON (:func:`run_ablation`), or None.
        record: the experiment record the ablation comes from (a relative link).
        exts: the extensions to list (default: the schema's).
        pruning: the record of removing the extensions that did not pay, in groups
            (``docs/experiments/2026-12-17-pruning.json``), or None.
        pruning_record: where that record is (a relative link).
    """
    exts = list(exts if exts is not None else extensions())
    lines = [f"<!-- ablation: {record} -->\n" if record else ""]
    if pruning_record:
        lines.append(f"<!-- pruning: {pruning_record} -->\n")
    lines.append(HEADER)
    variants: Mapping[str, Any] = ablation["variants"] if ablation else {}
    defaults = variants.get(DEFAULTS)
    known = {e.key for e in exts}
    kept: dict[str, str] = {}
    if ablation and defaults is not None:
        first, last = ablation["seeds"]
        lines.append(
            f"## The ablation\n\nSeeds {first}–{last} ({ablation['trials']} random layouts, "
            f"not used to choose anything before it), time limit "
            f"{ablation['time_limit_s']:g} s, "
            f"the defaults of commit {str(ablation.get('commit', '?'))[:7]}"
            + (f"; the record: [{_md(record)}]({_md(record)})" if record else "")
            + ". Each row is the defaults with that one key at its paper value, paired "
            "with the defaults on the same seeds: success rate with its 95 % Wilson "
            "interval, the discordant pairs (only the defaults / only the variant "
            "succeeded) with the exact McNemar p-value, the median time to the goal over "
            "its successes, and on the seeds both succeeded which was faster (the "
            "defaults / the variant) with the sign test's p-value.\n\n"
        )
        rows = []
        for name, row in variants.items():
            label = {"defaults": "**defaults**", "paper": "**the paper's method**"}.get(
                name, f"`{name}` = {_value(row['paper_value'])}"
            )
            rows.append(_row(label, row, reference=name == DEFAULTS))
        lines.append(_table("defaults", rows))
        if pruning is not None:
            lines.extend(_pruning_section(pruning, variants, defaults, known, pruning_record))
            kept = {k: g for g in pruning["kept"] for k in pruning["groups"][g]}
    lines.append(
        "## The keys\n\n| key | paper | default | why | measured |\n|---|---|---|---|---|\n"
    )
    for e in exts:
        paper = _value(e.paper) if e.has_paper_value else "not in the paper"
        why = e.why + (f" (tunes `{e.requires}`)" if e.requires else "")
        row = variants.get(e.key)
        if row is not None and defaults is not None:
            measured = _contribution(row, defaults)
            if e.key in kept:
                measured += f"; kept with its group *{kept[e.key]}* (removing them together)"
        elif e.judged is not None:
            measured = f"judged with and without it on unchosen seeds: [{e.judged}]({e.judged})"
        elif e.has_paper_value:
            measured = "not measured"
        else:
            measured = "no paper value to ablate"
        lines.append(f"| `{e.key}` | {paper} | {_value(e.default)} | {why} | {measured} |\n")
    return "".join(lines)


def records(markdown: str) -> dict[str, str]:
    """The experiment records a generated ``docs/deviations.md`` was made from (its
    leading ``<!-- name: path -->`` comments), relative to ``docs/``."""
    out: dict[str, str] = {}
    for line in markdown.splitlines():
        if not (line.startswith("<!-- ") and line.endswith(" -->") and ": " in line):
            break
        name, _, path = line[len("<!-- ") : -len(" -->")].partition(": ")
        out[name] = path
    return out


def ablation_record(markdown: str) -> str | None:
    """The ablation record a generated ``docs/deviations.md`` was made from (its first
    comment), relative to ``docs/``; None when it names none."""
    return records(markdown).get("ablation")
