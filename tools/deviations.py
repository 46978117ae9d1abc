"""Write ``docs/deviations.md`` from the schema and a recorded ablation.

    .venv/bin/python tools/deviations.py [--record experiments/<date>-ablation.json]

The record (a ``boxfish ablate --out`` JSON, relative to ``docs/``) defaults to the one
the current file names in its first line; ``make deviations`` runs this.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from trials.ablation import ablation_record, deviations_markdown  # noqa: E402

DOC = ROOT / "docs" / "deviations.md"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="write docs/deviations.md")
    parser.add_argument("--record", help="the ablation JSON, relative to docs/")
    args = parser.parse_args(argv)
    record = args.record or (ablation_record(DOC.read_text()) if DOC.exists() else None)
    ablation = None
    if record:
        try:
            ablation = json.loads((DOC.parent / record).read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            print(f"deviations: cannot read docs/{record}: {e}", file=sys.stderr)
            return 2
    DOC.write_text(deviations_markdown(ablation, record=record or ""), encoding="utf-8")
    print(f"wrote {DOC.relative_to(ROOT)}" + (f" from docs/{record}" if record else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
