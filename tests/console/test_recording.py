"""Every console run recorded: the runs folder, the writer thread, operator actions, a
killed console's file, the retention limits and the list the Replay folder shows.

Real sessions on the real simulator, real files; every wait is for a snapshot the
session publishes (``conftest.snapshot``, :meth:`Session.flush`).
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import pytest
from conftest import GUARD_S, snapshot, wait_until

from console.commands import Origin, Pause, Reset, SetGoal, SetSpeed, Start, StopAll
from console.recorder import Recorder, RunsFolder, describe
from console.session import Session
from console.snapshot import RunState, Speed
from core.config import Config
from trials.log import LogWriter, read_log
from trials.redecide import redecide

CONFIG = Config.default()
OPERATOR = Origin(7, "operator 127.0.0.9")


def _session(tmp_path: Path, **kw) -> Session:
    s = Session(CONFIG, runs=RunsFolder(tmp_path / "runs", keep=50, max_mb=100.0), **kw)
    s.start()
    snapshot(s, lambda snap: snap.decision is not None, "the first decision")
    return s


def _finished(s: Session) -> None:
    wait_until(
        lambda: (r := s.flush(GUARD_S).recording) is not None and r.closed,
        "the recording written out and closed",
        seen=lambda: s.latest.recording,
    )


def test_a_run_is_recorded_with_every_tick_and_each_operator_action(tmp_path: Path) -> None:
    s = _session(tmp_path, log_file=str(tmp_path / "also.jsonl"))
    try:
        assert s.latest.recording is None  # nothing is recorded before a run starts
        s.submit(SetSpeed(Speed.MAX), OPERATOR)  # before the run: not in any recording
        s.submit(Start(), OPERATOR)
        s.submit(SetGoal(3.0, 1.0), OPERATOR)
        snap = snapshot(s, lambda x: x.state is RunState.SUCCESS, "the goal reached")
        _finished(s)
        rec = s.flush(GUARD_S).recording
        assert rec is not None and rec.dropped == 0 and rec.errors == ()
    finally:
        s.close()
    log = read_log(rec.path)
    assert log.header["world"] == "sim" and isinstance(log.header["started"], str)
    assert log.result is not None and log.result["success"] is True
    assert log.result["time_s"] == pytest.approx(snap.success_time_s)
    assert len(log.ticks) == snap.ticks  # every control tick
    [goal] = [a for a in log.actions if a.what == "goal"]
    assert goal.who == "operator 127.0.0.9" and goal.detail["x"] == 3.0
    assert [a.what for a in log.actions] == ["goal"]  # Start opened it: it is the header
    # the --log copy holds the same records
    assert Path(tmp_path / "also.jsonl").read_bytes() == Path(rec.path).read_bytes()
    # and the recording replays: the same decisions again
    assert redecide(log).matches


def test_the_folder_lists_recordings_newest_first_and_keeps_its_limits(tmp_path: Path) -> None:
    runs = RunsFolder(tmp_path / "runs", keep=3, max_mb=100.0)
    made = []
    for k in range(5):
        p = runs.new_path(f"scen{k}")
        w = LogWriter(p, CONFIG)
        w.write({"type": "header", "scenario": {"name": f"scen{k}"}, "world": "hil"})
        w.write({"type": "tick", "t": 1.5 * k})
        w.close()
        made.append(p)
        runs.prune(keep_also=p)
    assert runs.files() == made[2:]  # the oldest two went
    listed = runs.list()
    assert [r.scenario for r in listed] == ["scen4", "scen3", "scen2"]
    assert listed[0].world == "hil" and listed[0].outcome == "unfinished"
    assert listed[0].duration_s == 6.0
    # by size: a limit smaller than two files keeps the newest only (and the one written)
    small = RunsFolder(tmp_path / "runs", keep=100, max_mb=1e-6)
    small.prune(keep_also=made[4])
    assert small.files() == [made[4]]


def test_a_full_queue_drops_and_counts_records_and_never_blocks(tmp_path: Path) -> None:
    gate = threading.Event()

    class Slow(LogWriter):
        def write(self, record):  # the disk hangs until the test lets it go
            gate.wait(GUARD_S)
            super().write(record)

    rec = Recorder([Slow(tmp_path / "slow.jsonl", CONFIG)], CONFIG, capacity=4)
    for k in range(20):
        rec.action(float(k), "console", "goal", {"x": k})  # returns at once, full or not
    assert rec.dropped >= 20 - 4 - 1  # 4 queued, at most 1 taken by the blocked thread
    gate.set()
    rec.close()
    assert rec.wait_closed(GUARD_S)
    lines = (tmp_path / "slow.jsonl").read_text().splitlines()
    assert len(lines) == 20 - rec.dropped


def test_a_writer_that_fails_is_reported_and_the_others_go_on(tmp_path: Path) -> None:
    class Broken(LogWriter):
        def write(self, record):
            raise OSError(28, "No space left on device")

    good = tmp_path / "good.jsonl"
    rec = Recorder([Broken(tmp_path / "bad.jsonl", CONFIG), LogWriter(good, CONFIG)], CONFIG)
    rec.action(0.0, "console", "stop", {})
    rec.action(1.0, "console", "stop", {})
    rec.close()
    assert rec.wait_closed(GUARD_S)
    assert len(rec.errors) == 1 and "No space left on device" in rec.errors[0]
    assert len(good.read_text().splitlines()) == 2


def test_stop_reset_and_actions_end_up_in_the_run_they_belong_to(tmp_path: Path) -> None:
    s = _session(tmp_path)
    try:
        s.submit(SetSpeed(Speed.X10))
        s.submit(Start(), OPERATOR)
        snapshot(s, lambda x: x.ticks >= 3, "three ticks")
        s.submit(Pause(), OPERATOR)
        s.submit(StopAll("STOP pressed"), OPERATOR)
        first = s.flush(GUARD_S).recording
        assert first is not None
        s.submit(Reset(), OPERATOR)  # logged into the run it ends, which it closes
        snap = s.flush(GUARD_S)
        assert snap.recording is None and snap.state is RunState.READY
    finally:
        s.close()
    log = read_log(first.path)
    assert [a.what for a in log.actions] == ["pause", "stop", "reset"]
    assert log.result is None and any("did not finish" in n for n in log.notes)
    assert describe(first.path).outcome == "unfinished"


def test_a_killed_console_leaves_a_recording_that_reads_to_its_last_tick(tmp_path: Path) -> None:
    """A console process killed mid-run (SIGKILL: nothing is closed): the recording reads
    back up to the last tick the writer thread wrote."""
    runs = tmp_path / "runs"
    script = textwrap.dedent(
        f"""
        import sys
        from console.commands import SetSpeed, Start
        from console.recorder import RunsFolder
        from console.session import Session
        from console.snapshot import Speed
        from core.config import Config
        s = Session(Config.default(), runs=RunsFolder({str(runs)!r}, 10, 100.0))
        s.start()
        s.submit(SetSpeed(Speed.X10))
        s.submit(Start())
        s.wait_for(lambda x: x.recording is not None and x.recording.written >= 20, 60)
        print("recording", flush=True)
        sys.stdin.readline()  # killed while it waits here, the run still going
        """
    )
    env = {**os.environ, "PYTHONPATH": os.getcwd()}
    p = subprocess.Popen(
        [sys.executable, "-c", script], stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env
    )
    try:
        assert p.stdout is not None
        assert p.stdout.readline().strip() == b"recording"
        p.kill()
    finally:
        p.wait(GUARD_S)
    [path] = RunsFolder(runs, 10, 100.0).files()
    log = read_log(path)
    assert len(log.ticks) >= 19 and log.result is None
    assert log.header["world"] == "sim"


def test_recordings_are_json_lines_a_person_can_read(tmp_path: Path) -> None:
    s = _session(tmp_path)
    try:
        s.submit(SetSpeed(Speed.MAX))
        s.submit(Start(), OPERATOR)
        snapshot(s, lambda x: x.state is RunState.SUCCESS, "the goal reached")
        _finished(s)
        path = s.flush(GUARD_S).recording.path
    finally:
        s.close()
    first = json.loads(Path(path).read_text().splitlines()[0])
    assert first["type"] == "header" and first["config"]["console"]["runs_dir"] == "runs"
    assert dataclasses.asdict(describe(path))["outcome"] == "success"


def test_the_overhead_benchmark_runs_and_reports() -> None:
    """``tools/recording_overhead.py`` runs and reports every figure (it judges none)."""
    out = subprocess.run(
        [
            sys.executable,
            "tools/recording_overhead.py",
            "--rounds",
            "1",
            "--layouts",
            "1",
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=GUARD_S * 10,
        env={**os.environ, "PYTHONPATH": os.getcwd()},
        check=True,
    )
    got = json.loads(out.stdout)
    for key in ("median_ms_off", "median_ms_on", "p99_ms_off", "p99_ms_on", "median_ratio_on_off"):
        assert got[key] > 0, got
    assert got["steps_on"] > 0 and got["steps_off"] > 0 and got["records_written"] > 10
