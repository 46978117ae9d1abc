"""Write ``docs/deviations.md`` from the schema and a recorded ablation.

    .venv/bin/python tools/deviations.py [--record experiments/<date>-ablation.json]
                                         [--pruning experiments/<date>-pruning.json]

The records (a ``boxfish ablate --out`` JSON and the record of removing extensions in
groups, relative to ``docs/``) default to the ones the current file names in its first
lines; ``make deviations`` runs this.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from trials.ablation import deviations_markdown, records  # noqa: E402

DOC = ROOT / "docs" / "deviations.md"


REQUIRED = {
    "ablation": ("seeds", "trials", "time_limit_s", "variants"),
    "pruning": ("groups", "removed_together", "rounds", "rule", "judgement", "kept", "removed",
                "per_trial"),
}  # fmt: skip
"""The keys each kind of record must have at its top level."""


class RecordError(Exception):
    """A record that cannot be used; the message names the file and what is wrong."""


def _shown(record: str) -> str:
    """A record as a message names it (relative to the checkout)."""
    return record if Path(record).is_absolute() else f"docs/{record}"


def _read(record: str, kind: str) -> dict:
    where = _shown(record)
    a = "an" if kind[0] in "aeiou" else "a"
    try:
        data = json.loads((DOC.parent / record).read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise RecordError(f"cannot read {where}: {e}") from None
    if not isinstance(data, dict):
        raise RecordError(f"{where}: not a JSON object ({a} {kind} record is one)")
    missing = [k for k in REQUIRED[kind] if k not in data]
    if missing:
        raise RecordError(f"{where}: not {a} {kind} record (no {', '.join(missing)})")
    if kind == "ablation" and "defaults" not in (data["variants"] or {}):
        raise RecordError(f"{where}: not an ablation record (no variants.defaults)")
    return data


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="write docs/deviations.md")
    parser.add_argument("--record", help="the ablation JSON, relative to docs/")
    parser.add_argument("--pruning", help="the pruning record JSON, relative to docs/")
    args = parser.parse_args(argv)
    named = records(DOC.read_text(encoding="utf-8")) if DOC.exists() else {}
    record = args.record or named.get("ablation", "")
    pruning_record = args.pruning or named.get("pruning", "")
    try:
        if pruning_record and not record:
            raise RecordError(f"{_shown(pruning_record)}: a pruning record needs the ablation's")
        ablation = _read(record, "ablation") if record else None
        pruning = _read(pruning_record, "pruning") if pruning_record else None
        try:
            text = deviations_markdown(
                ablation, record=record, pruning=pruning, pruning_record=pruning_record
            )
        except (KeyError, TypeError, ValueError, IndexError) as e:
            names = " and ".join(_shown(r) for r in (record, pruning_record) if r)
            raise RecordError(f"{names}: bad record ({type(e).__name__}: {e})") from None
    except RecordError as e:
        print(f"deviations: {e}", file=sys.stderr)
        return 2
    # written whole or not at all
    tmp = DOC.with_name(f".{DOC.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, DOC)
    print(
        f"wrote {DOC.relative_to(ROOT)}"
        + "".join(f" from docs/{r}" for r in (record, pruning_record) if r)
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
