"""``boxfish convert IN.jsonl OUT.mcap``: a trial log as MCAP for Foxglove.

The work is :func:`trials.mcap.convert_log`: the log read strictly, its decisions made
again for the scene's geometry, the MCAP written beside ``OUT`` and renamed over it
when complete. This module prints what it wrote and returns the exit status: 0 done,
2 bad input (a log that cannot be read, an ``OUT`` that is not ``.mcap`` or cannot be
written), one line naming the file (and the line of a bad log).
"""

from __future__ import annotations

import argparse
import os
import sys

from trials.log import LogError
from trials.mcap import McapError, convert_log

__all__ = ["run"]


def run(args: argparse.Namespace) -> int:
    """Convert ``args.source`` to ``args.out``; print one line about it (and the
    reader's notes, such as a cut last line)."""
    try:
        done = convert_log(args.source, args.out)
    except (LogError, McapError) as e:
        print(f"boxfish: {e}", file=sys.stderr)
        return 2
    size_mb = os.path.getsize(done.path) / 1e6
    actions = f", {done.actions} operator actions" if done.actions else ""
    print(f"{done.source} -> {done.path}: {done.ticks} ticks{actions}, {size_mb:.2f} MB")
    if done.redecided < done.ticks:
        print(
            f"  {done.ticks - done.redecided} ticks without paths and regions: the "
            f"re-decision could not make them (the episode ended early or the controller raised)"
        )
    if done.mismatches:
        print(
            f"  {done.mismatches} ticks were re-decided differently from the log (the control "
            f"code or its config changed since): their scene shows the recomputed geometry"
        )
    for note in done.notes:
        print(f"  note: {note}")
    return 0
