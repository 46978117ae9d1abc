"""``boxfish excite``: runs a (shortened) plan on the simulator; bad input is one line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from console import cli
from trials.log import read_log


def test_it_runs_the_plan_records_it_and_says_what_it_visited(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / "ex.jsonl"
    args = ["excite", "--fish", "0", "--seed", "3", "--hold-scale", "0.3", "--log", str(log)]
    assert cli.main(args) == 0
    out = capsys.readouterr().out
    assert "excitation of fish 0 on the sim world: 84 steps" in out
    assert "not in the plan: speed gear 15:" in out
    assert "  step 1/84 (speed gear 1)" in out and "step 84/84" in out
    assert "done: 84/84 steps" in out
    assert "speed gears visited: 0-14" in out
    assert "direction gears visited: 0-14; sharp: 0-1, 13-14" in out
    assert "closest approach of the head to a wall:" in out
    got = read_log(log)
    assert got.result is not None and got.scenario.name == "excite-fish0"


def test_json_and_the_default_log_in_the_recordings_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    args = ["excite", "--fish", "1", "--hold-scale", "0.2", "--json", "--time-limit", "30"]
    assert cli.main(args) == 1  # the time limit came first
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert out["outcome"] == "time limit" and out["fish"] == 1
    assert out["closest_wall_m"] >= 0.6
    runs = sorted((tmp_path / "runs").iterdir())
    assert len(runs) == 1 and runs[0].name.endswith("-excite-fish1.jsonl")
    assert out["log"] == str(Path("runs") / runs[0].name)
    assert "step 1/84" in captured.err  # progress goes to stderr with --json
    assert read_log(runs[0]).result is not None


@pytest.mark.parametrize(
    ("extra", "says"),
    [
        (["--fish", "2"], "boxfish excite: --fish 2: no such fish (0 or 1)"),
        (["--fish", "x"], "boxfish excite: --fish x: not a fish index (0 or 1)"),
        (["--fish", "0", "--world", "moon"], "boxfish excite: --world moon: not a world"),
        (["--fish", "0", "--config", "/nonexistent/lab.toml"], "boxfish: config error:"),
        (["--fish", "0", "--margin", "1.5"], "boxfish excite: --margin 1.5: must leave water"),
        (["--fish", "0", "--hold-scale", "0"], "boxfish excite: --hold-scale 0.0: must be in"),
        (["--fish", "0", "--log", "/proc/nope/x.jsonl"], "boxfish excite: --log /proc/nope/x"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(
    extra: list[str],
    says: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.chdir(tmp_path)
    assert cli.main(["excite", *extra]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(says), err
    assert not captured.out
    assert not (tmp_path / "runs").exists()  # nothing half-written


def test_it_runs_on_the_hardware_in_the_loop_world(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Rendered camera images, vision, the radio over a pty: the world the console opens
    for ``--world hil``; the fish keeps its margin on what the vision sees."""
    from console.session import hardware_available

    if not hardware_available():
        pytest.skip("hw.tank does not import here")
    log = tmp_path / "hil.jsonl"
    args = ["excite", "--fish", "1", "--world", "hil", "--hold-scale", "0.3"]
    assert cli.main([*args, "--time-limit", "20", "--json", "--log", str(log)]) == 1
    out = json.loads(capsys.readouterr().out)
    assert out["outcome"] == "time limit" and out["steps_done"] >= 5
    assert out["closest_wall_m"] >= 0.6
    got = read_log(log)
    assert got.result is not None and got.header["excite"]["fish"] == 1
    # the observations are the vision's (noisy), not the simulator's truth
    tick = got.ticks[-1]
    seen, true = tick.observation.fish[1], tick.truth[2] if tick.truth else None
    assert seen is not None and true is not None and (seen.pose.x, seen.pose.y) != (true.x, true.y)
