"""Every console run recorded: a writer thread behind a bounded queue, and the folder.

When a run starts the session opens a :class:`Recorder` on the episode
(:meth:`trials.episode.Episode.attach_log`): the episode hands it the header, every
tick and the result, the session every operator action (who did what), as the
records of :mod:`trials.log`. The recorder only puts each record on a bounded queue;
its own thread writes them to one or more writers (the recording in the runs folder,
JSON lines, and ``boxfish console --log FILE`` in the format its suffix asks for). The
session thread never waits on a disk: when the queue is full a record is dropped and
counted (:attr:`Recorder.dropped`, shown in the status). The JSON-lines writer flushes
every line and the thread writes every :data:`BATCH_S`, so a console that is killed
leaves a recording that reads up to the tick it wrote last, at most that long before
(:func:`trials.log.read_log` skips a cut last line).

:class:`RunsFolder` names the recordings, keeps the folder within its limits (count
and size, oldest first, never the one being written) and lists them for the Replay
folder: date, scenario, world, outcome and duration, read from each file's first and
last lines only.

Public names: :class:`Recorder`, :class:`RunsFolder`, :class:`Recording`,
:data:`QUEUE_RECORDS`, :data:`BATCH_S`.
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
import os
import queue
import re
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from core.config import Config
from core.decision import Decision
from trials.log import RecordWriter

__all__ = ["BATCH_S", "QUEUE_RECORDS", "Recorder", "Recording", "RunsFolder"]

logger = logging.getLogger(__name__)

QUEUE_RECORDS = 4096
"""Records the queue holds before it drops (about 7 minutes of ticks at 10 Hz)."""
BATCH_S = 0.1
"""The writer thread writes what has queued up every this often [s]."""

_CLOSE = object()


@dataclass(frozen=True, slots=True)
class _Tick:
    """A queued tick record with the decision it was built from."""

    record: Mapping[str, Any]
    decision: Decision


class Recorder(RecordWriter):
    """A :class:`trials.log.RecordWriter` that queues records for its own thread.

    Args:
        writers: where the thread writes each record, in order (each one's ``write``
            and ``close``); a writer that fails is reported once and dropped, the
            others go on.
        config: the run's configuration (the records are built with it).
        capacity: queue length before records are dropped.
    """

    def __init__(
        self, writers: Sequence[RecordWriter], config: Config, capacity: int = QUEUE_RECORDS
    ) -> None:
        super().__init__(config)
        self._writers = list(writers)
        self._queue: queue.Queue[object] = queue.Queue(maxsize=capacity)
        self._lock = threading.Lock()
        self._dropped = 0
        self._written = 0
        self._errors: list[str] = []
        self._closed = False
        self._wake = threading.Event()
        self._thread = threading.Thread(target=self._run, name="boxfish-recorder", daemon=True)
        self._thread.start()

    # --- the session's side (never blocks) ------------------------------------------
    def write(self, record: Mapping[str, Any] | _Tick) -> None:  # type: ignore[override]
        if self._closed:
            return
        try:
            self._queue.put_nowait(record)
        except queue.Full:
            with self._lock:
                self._dropped += 1

    def close(self) -> None:
        """Write what is queued, then close the writers and end the thread; returns
        at once (:meth:`wait_closed` waits for it)."""
        if self._closed:
            return
        self._closed = True
        self._wake.set()
        try:
            self._queue.put_nowait(_CLOSE)
        except queue.Full:
            pass  # the thread ends once it has emptied the queue

    def wait_closed(self, timeout: float = 5.0) -> bool:
        """Wait until everything queued is written and the writers are closed."""
        self._thread.join(timeout)
        return not self._thread.is_alive()

    def write_tick(self, record: Mapping[str, Any], decision: Decision) -> None:
        # the decision goes along (frozen: safe on the other thread) for the writers
        # that draw its geometry (MCAP)
        self.write(_Tick(record, decision))

    @property
    def finished(self) -> bool:
        """Closed, and everything queued written and the writers closed."""
        return self._closed and not self._thread.is_alive()

    @property
    def dropped(self) -> int:
        """Records dropped because the writer thread fell behind."""
        with self._lock:
            return self._dropped

    @property
    def written(self) -> int:
        """Records written so far."""
        with self._lock:
            return self._written

    @property
    def errors(self) -> tuple[str, ...]:
        """One line per writer that failed (and was dropped)."""
        with self._lock:
            return tuple(self._errors)

    # --- the writer thread ----------------------------------------------------------------
    def _run(self) -> None:
        # In batches, BATCH_S apart: a thread that woke for every record would take
        # the GIL from the session thread at every tick (measured: 1.8-2.9 times its
        # median step time on a loaded machine); a killed console loses at most the
        # last batch. Between records the GIL goes back to the session thread: without
        # that a batch doubled the session's 99th-percentile step at full speed
        # (docs/experiments/2026-12-22-recording-overhead.md).
        done = False
        while not done:
            try:
                batch = [self._queue.get(timeout=BATCH_S)]
            except queue.Empty:
                if self._closed:
                    break
                continue
            while True:
                try:
                    batch.append(self._queue.get_nowait())
                except queue.Empty:
                    break
            if _CLOSE in batch:
                batch = batch[: batch.index(_CLOSE)]
                done = True
            for w in list(self._writers):
                try:
                    for record in batch:
                        if isinstance(record, _Tick):
                            w.write_tick(record.record, record.decision)
                        else:
                            assert isinstance(record, Mapping)
                            w.write(record)
                        time.sleep(0)  # the GIL to the session thread between records
                except Exception as e:  # the thread's boundary: a full disk must not end the run
                    self._fail(w, f"recording: writing failed ({e}); that file is incomplete")
            with self._lock:
                self._written += len(batch)
            if not done and not self._closed:
                self._wake.wait(BATCH_S)
        for w in self._writers:
            try:
                w.close()
            except Exception as e:  # as above
                self._fail(w, f"recording: closing failed ({e})")

    def _fail(self, w: RecordWriter, line: str) -> None:
        logger.error("%s", line)
        with self._lock:
            self._errors.append(line)
        if w in self._writers:
            self._writers.remove(w)


@dataclass(frozen=True, slots=True)
class Recording:
    """One recording in the runs folder, as the Replay folder lists it.

    Attributes:
        path: the file.
        started: when the run started (local time, from the file name or header).
        scenario: the scenario's name.
        world: ``sim``, ``hil`` or ``hw`` (``?`` in a log without it).
        outcome: ``success``, ``time limit`` or ``unfinished`` (no result line: reset,
            closed or killed before the end).
        duration_s: world time of its last tick [s].
        size_bytes: its size.
    """

    path: str
    started: str
    scenario: str
    world: str
    outcome: str
    duration_s: float
    size_bytes: int

    def label(self) -> str:
        """``2026-12-22 05:31:02 · paper · sim · success · 37.5 s``."""
        return (
            f"{self.started} · {self.scenario} · {self.world} · {self.outcome} · "
            f"{self.duration_s:.1f} s"
        )


_NAME = re.compile(r"^(\d{8}-\d{6})(?:-\d+)?-[A-Za-z0-9_.-]+\.jsonl$")


class RunsFolder:
    """The folder of console recordings, kept within a count and a size.

    Args:
        path: the folder (made when the first recording is written).
        keep: at most this many recordings (the oldest go first).
        max_mb: and at most this many megabytes in all.
    """

    def __init__(self, path: str | os.PathLike[str], keep: int, max_mb: float) -> None:
        self.path = Path(path)
        self.keep = keep
        self.max_bytes = int(max_mb * 1e6)

    def new_path(self, scenario: str, now: _dt.datetime | None = None) -> Path:
        """A fresh file for a recording of ``scenario`` starting ``now`` (created empty).

        Raises:
            OSError: the folder cannot be made or written.
        """
        now = now or _dt.datetime.now()
        stem = now.strftime("%Y%m%d-%H%M%S")
        safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", Path(scenario).stem)[:40] or "run"
        self.path.mkdir(parents=True, exist_ok=True)
        n = 0
        while True:  # reserved by creating it: two consoles on one folder never share one
            p = self.path / (f"{stem}-{safe}.jsonl" if n == 0 else f"{stem}-{n}-{safe}.jsonl")
            try:
                with open(p, "x", encoding="utf-8"):
                    return p
            except FileExistsError:
                n += 1

    def files(self) -> list[Path]:
        """The recordings, oldest first (by name: the name starts with the time)."""
        if not self.path.is_dir():
            return []
        return sorted(p for p in self.path.iterdir() if p.is_file() and _NAME.match(p.name))

    def prune(self, keep_also: Path | None = None) -> list[Path]:
        """Remove the oldest recordings beyond the limits; ``keep_also`` (the one being
        written) is never removed. Returns what was removed."""
        files = [p for p in self.files() if p != keep_also]
        sizes = {}
        for p in files:
            try:
                sizes[p] = p.stat().st_size
            except OSError:
                sizes[p] = 0
        extra = 1 if keep_also is not None else 0
        total = sum(sizes.values()) + (
            keep_also.stat().st_size if keep_also is not None and keep_also.exists() else 0
        )
        removed = []
        while files and (len(files) + extra > self.keep or total > self.max_bytes):
            p = files.pop(0)
            try:
                p.unlink()
            except OSError as e:
                logger.warning("recordings: cannot remove %s (%s)", p, e)
                continue
            total -= sizes[p]
            removed.append(p)
        return removed

    def list(self) -> list[Recording]:
        """The recordings, newest first, each read from its first and last lines."""
        out = []
        for p in reversed(self.files()):
            rec = describe(p)
            if rec is not None:
                out.append(rec)
        return out


def describe(path: str | os.PathLike[str]) -> Recording | None:
    """What a recording holds, from its header and its last lines (None when the file
    is not a recording: no JSON header)."""
    p = Path(path)
    try:
        size = p.stat().st_size
        with open(p, "rb") as fh:
            first = fh.readline()
            fh.seek(max(0, size - 65536))
            tail = fh.read().splitlines()
    except OSError:
        return None
    try:
        header = json.loads(first)
    except (ValueError, UnicodeDecodeError):
        return None
    if not isinstance(header, dict) or header.get("type") != "header":
        return None
    scenario = header.get("scenario")
    name = scenario.get("name") if isinstance(scenario, dict) else None
    outcome, duration = "unfinished", 0.0
    for raw in reversed(tail):
        try:
            rec = json.loads(raw)
        except (ValueError, UnicodeDecodeError):
            continue  # a cut last line, or the middle of a line at the window's start
        if not isinstance(rec, dict):
            continue
        if rec.get("type") == "result" and outcome == "unfinished":
            outcome = "success" if rec.get("success") is True else "time limit"
            t = rec.get("time_s")
            if isinstance(t, int | float):
                duration = float(t)
                break
        if rec.get("type") == "tick" and isinstance(rec.get("t"), int | float):
            duration = float(rec["t"])
            break
    started = header.get("started")
    if not isinstance(started, str):
        m = _NAME.match(p.name)
        started = _dt.datetime.strptime(m.group(1), "%Y%m%d-%H%M%S").isoformat(" ") if m else "?"
    world = header.get("world")
    return Recording(
        path=str(p),
        started=started,
        scenario=name if isinstance(name, str) else "?",
        world=world if isinstance(world, str) else "?",
        outcome=outcome,
        duration_s=duration,
        size_bytes=size,
    )
