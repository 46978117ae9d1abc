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
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from trials.ablation import deviations_markdown, records  # noqa: E402

DOC = ROOT / "docs" / "deviations.md"


def _read(record: str) -> dict | None:
    try:
        return json.loads((DOC.parent / record).read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        print(f"deviations: cannot read docs/{record}: {e}", file=sys.stderr)
        return None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="write docs/deviations.md")
    parser.add_argument("--record", help="the ablation JSON, relative to docs/")
    parser.add_argument("--pruning", help="the pruning record JSON, relative to docs/")
    args = parser.parse_args(argv)
    named = records(DOC.read_text(encoding="utf-8")) if DOC.exists() else {}
    record = args.record or named.get("ablation", "")
    pruning_record = args.pruning or named.get("pruning", "")
    ablation = _read(record) if record else None
    pruning = _read(pruning_record) if pruning_record else None
    if (record and ablation is None) or (pruning_record and pruning is None):
        return 2
    text = deviations_markdown(
        ablation, record=record, pruning=pruning, pruning_record=pruning_record
    )
    DOC.write_text(text, encoding="utf-8")
    print(
        f"wrote {DOC.relative_to(ROOT)}"
        + "".join(f" from docs/{r}" for r in (record, pruning_record) if r)
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
