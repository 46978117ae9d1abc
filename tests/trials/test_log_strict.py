"""Trial logs are read strictly (issue 22, section 4).

Every line is checked: a JSON object, of a known type, with the keys the format gives
it and of the right types; a header first; ticks strictly later one after another;
at most one result, last. A bad line is a :class:`LogError` (a ValueError) whose
message starts ``file:line:``. The one thing recovered is an incomplete last line, as a
killed writer leaves it (no line end after it), with a note.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from console.cli import main
from core.config import Config
from core.scenarios import paper
from trials.episode import run_trial
from trials.log import LogError, parse_log_lines, read_log

TRIAL_S = 2.0


@pytest.fixture(scope="module")
def log_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("strict") / "run.jsonl"
    run_trial(Config.default(), paper(), seed=0, time_limit_s=TRIAL_S, log_path=path)
    return path


@pytest.fixture(scope="module")
def lines(log_path: Path) -> list[str]:
    out = log_path.read_text().splitlines()
    assert json.loads(out[0])["type"] == "header" and json.loads(out[-1])["type"] == "result"
    assert len(out) == 2 + round(TRIAL_S * Config().control.rate_hz)
    return out


def _tick(lines: list[str], k: int, change: Callable[[dict[str, Any]], Any]) -> str:
    """Tick ``k`` (line k + 2) changed by ``change``."""
    rec = json.loads(lines[k + 1])
    change(rec)
    return json.dumps(rec)


def _cases(lines: list[str]) -> dict[str, tuple[list[str], int, str]]:
    """name: (the file's lines, the bad line's number, what the message says)."""
    head, ticks, result = lines[:1], lines[1:-1], lines[-1:]

    def with_tick(k: int, change: Callable[[dict[str, Any]], Any]) -> list[str]:
        return [*head, *ticks[:k], _tick(lines, k, change), *ticks[k + 1 :], *result]

    def header(change: Callable[[dict[str, Any]], Any]) -> list[str]:
        rec = json.loads(lines[0])
        change(rec)
        return [json.dumps(rec), *lines[1:]]

    return {
        # the issue's: a JSON array line, a tick line {}, duplicated ticks
        "an array": ([*head, *ticks[:3], "[1, 2]", *ticks[3:], *result], 5, "a JSON array"),
        "{}": ([*head, *ticks[:3], "{}", *ticks[3:], *result], 5, "no 'type'"),
        "an empty tick": (
            [*head, *ticks[:3], '{"type": "tick"}', *ticks[3:], *result],
            5,
            "malformed tick",
        ),
        "a duplicated tick": (
            [*head, *ticks[:3], ticks[2], *ticks[3:], *result],
            5,
            "a second tick at 0.2 s (line 4",
        ),  # fmt: skip
        "ticks out of order": (
            [*head, ticks[0], ticks[2], ticks[1], *ticks[3:], *result],
            4,
            "time goes back",
        ),  # fmt: skip
        "a string line": ([*head, '"tick"', *ticks, *result], 2, "a JSON string"),
        "a number line": ([*head, *ticks, "7", *result], len(lines), "a JSON number"),
        "an unknown type": ([*head, '{"type": "note"}', *ticks, *result], 2, "unknown record"),
        "two results": ([*lines, *result], len(lines) + 1, "a record after the result"),
        "a tick after the result": ([*lines, ticks[-1]], len(lines) + 1, "after the result"),
        "a second header": ([*head, *head, *ticks], 2, "a second header"),
        "NaN time": (with_tick(4, lambda r: r.update(t=float("nan"))), 6, "t is not finite"),
        "a negative time": (with_tick(0, lambda r: r.update(t=-1.0)), 2, "t is negative"),
        "a string time": (with_tick(4, lambda r: r.update(t="0.4")), 6, "t is not a number"),
        "a boolean frame": (
            with_tick(4, lambda r: r["obs"].update(frame=True)),
            6,
            "obs frame is not a whole",
        ),
        "an infinite pose": (
            with_tick(4, lambda r: r["obs"]["fish"][0].__setitem__(0, float("inf"))),
            6,
            "obs fish 0[0] is not finite",
        ),
        "one fish": (with_tick(4, lambda r: r["obs"]["fish"].pop()), 6, "obs fish has 1"),
        "a string pose": (
            with_tick(4, lambda r: r["truth"]["box"].__setitem__(1, "1.0")),
            6,
            "truth box[1]",
        ),
        "obs not an object": (with_tick(4, lambda r: r.update(obs=[])), 6, "'obs' is not an"),
        "a numeric role": (
            with_tick(4, lambda r: r["decision"]["fish"][0].update(role=7)),
            6,
            "fish 0 role is not a string",
        ),
        "gears of floats": (
            with_tick(4, lambda r: r["decision"]["fish"][1].update(gears=[1.5, 7, 0])),
            6,
            "fish 1 gears is not a whole number",
        ),
        "a goal_reached string": (
            with_tick(4, lambda r: r["decision"].update(goal_reached="no")),
            6,
            "goal_reached",
        ),
        "a result without success": (
            [*head, *ticks, '{"type": "result", "time_s": 2.0}'],
            len(lines),
            "malformed result",
        ),
        "a header without seed": (header(lambda r: r.pop("seed")), 1, "no 'seed'"),
        "a header without config": (header(lambda r: r.pop("config")), 1, "no 'config'"),
        "a boolean seed": (header(lambda r: r.update(seed=True)), 1, "seed is not a whole"),
        "a NaN time limit": (
            header(lambda r: r.update(time_limit_s=float("nan"))),
            1,
            "time_limit_s is not",
        ),
        "a physics_hz that would hang a re-run": (
            header(lambda r: r["config"]["sim"].update(physics_hz=1e308)),
            1,
            "config: sim.physics_hz: must be in",
        ),
        "an ended bad last line": (
            [*lines, '{"type": "tick", "t": 9'],
            len(lines) + 1,
            "not JSON",
        ),  # fmt: skip
        "bytes that are not UTF-8": ([*head, "\udce9\udcff", *ticks], 2, "not UTF-8"),
    }


def _write(path: Path, lines: list[str], *, end: str = "\n") -> Path:
    path.write_bytes(("\n".join(lines) + end).encode("utf-8", "surrogateescape"))
    return path


def test_every_bad_line_is_a_log_error_naming_file_and_line(
    lines: list[str], tmp_path: Path
) -> None:
    cases = _cases(lines)
    for name, (text, line, message) in cases.items():
        path = _write(tmp_path / f"{name.replace(' ', '_')}.jsonl", text)
        with pytest.raises(LogError) as e:
            read_log(path)
        assert isinstance(e.value, ValueError)
        assert str(e.value).startswith(f"{path}:{line}: "), (name, str(e.value))
        assert message in str(e.value), (name, str(e.value))
    assert len(cases) >= 25


def test_the_log_the_writer_writes_reads_back_whole(log_path: Path, lines: list[str]) -> None:
    log = read_log(log_path)
    assert log.notes == () and log.result is not None and log.result["time_s"] == TRIAL_S
    assert len(log.ticks) == len(lines) - 2
    assert [t.line for t in log.ticks] == list(range(2, len(lines)))
    times = [t.time_s for t in log.ticks]
    assert all(a < b for a, b in zip(times, times[1:]))


def test_a_killed_writers_last_line_is_the_one_thing_recovered(
    lines: list[str], tmp_path: Path
) -> None:
    half = lines[10][: len(lines[10]) // 2]
    cut = _write(tmp_path / "killed.jsonl", [*lines[:10], half], end="")
    log = read_log(cut)
    assert len(log.ticks) == 9 and log.result is None
    assert log.notes == (
        "line 11 is incomplete (the run stopped while writing it): read up to line 10",
        "no result line: the run did not finish",
    )
    # cut inside a multi-byte character, as a kill can: still just the last line
    broken = _write(tmp_path / "killed_bytes.jsonl", [*lines[:10]], end="\n")
    broken.write_bytes(broken.read_bytes() + b'{"type": "tick", "note": "\xc3')
    assert len(read_log(broken).ticks) == 9
    # the same half line ended by a line end was written whole: that is no kill
    ended = _write(tmp_path / "ended.jsonl", [*lines[:10], half])
    with pytest.raises(LogError, match=rf"^{ended}:11: not JSON"):
        read_log(ended)
    # blank lines after the last record are no records
    blank = _write(tmp_path / "blank.jsonl", [*lines, "", ""])
    assert read_log(blank).notes == ()


def test_parse_log_lines_without_knowing_the_end_keeps_the_old_rule() -> None:
    records, skipped = parse_log_lines([b'{"a": 1}', b'{"b":'], "x.jsonl")
    assert records == [(1, {"a": 1})] and skipped == 2
    with pytest.raises(LogError, match=r"^x\.jsonl:2: not JSON"):
        parse_log_lines([b'{"a": 1}', b'{"b":'], "x.jsonl", ends_with_newline=True)
    with pytest.raises(LogError, match=r"^x\.jsonl:1: not a log record \(nested too deep\)"):
        parse_log_lines([b"[" * 100_000, b"{}"], "x.jsonl")


def test_a_log_of_the_version_before_the_time_limit_moved_still_reads(
    lines: list[str], tmp_path: Path
) -> None:
    header = json.loads(lines[0])
    config = header["config"]
    config["sim"]["time_limit_s"] = config.pop("episode")["time_limit_s"]
    config["control"]["hold_gain"] = 1.0  # a key removed since
    old = _write(tmp_path / "old.jsonl", [json.dumps(header), *lines[1:]])
    log = read_log(old)
    assert log.config == Config.default() and len(log.ticks) == len(lines) - 2


def test_files_that_are_not_logs_fail_in_one_line(tmp_path: Path) -> None:
    folder = tmp_path / "folder.jsonl"
    folder.mkdir()
    binary = tmp_path / "binary.jsonl"
    binary.write_bytes(b"\xe9\xff\n")
    for path, message in (
        (folder, "a directory"),
        (tmp_path / "missing.jsonl", "no such file"),
        (binary, ":1: not UTF-8 text"),
        (_write(tmp_path / "empty.jsonl", [], end=""), "empty"),
    ):
        with pytest.raises(LogError) as e:
            read_log(path)
        assert str(e.value).startswith(str(path)) and message in str(e.value), str(e.value)


def test_the_replay_command_prints_the_line_not_a_traceback(
    lines: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for name, (text, line, message) in _cases(lines).items():
        if name not in ("an array", "{}", "a duplicated tick"):
            continue
        path = _write(tmp_path / "bad.jsonl", text)
        assert main(["console", "--replay", str(path)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"{path}:{line}: " in err[0] and message in err[0], err
