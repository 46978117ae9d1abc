"""``boxfish fit``: excite -> fit -> validate from the command line; bad input is one line.

The logs are made by ``boxfish excite`` itself (a shortened plan, the simulator's default
fish, noisy camera), one per fish.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from console import cli
from core.config import Config, load_config


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    folder = tmp_path_factory.mktemp("fitcli")
    out = []
    for fish in (0, 1):
        log = folder / f"ex{fish}.jsonl"
        # the first two minutes of the plan, each step held 3 time constants
        args = ["excite", "--fish", str(fish), "--seed", str(fish + 1), "--hold-scale", "0.6"]
        assert cli.main([*args, "--time-limit", "120", "--log", str(log)]) == 1
        out.append(log)
    return out


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def test_one_fish_text_png_and_out_into_the_shared_model(
    logs: list[Path], capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    png = tmp_path / "fit.png"
    lab = tmp_path / "lab.toml"
    lab.write_text('[radio]\nport = "loop://"\n')
    capsys.readouterr()
    args = ["fit", str(logs[1]), "--fish", "1", "--png", str(png), "--out", str(lab)]
    assert cli.main(args) == 0
    out = capsys.readouterr().out
    assert "fish 1: " in out and "fish 0: " not in out
    assert "speed_tau_s " in out and "sharp-turn factor" in out
    assert "open-loop replay" in out and "fitted " in out and "start " in out
    assert f"wrote the fitted [fish] values into {lab}" in out
    assert png.read_bytes()[:4] == b"\x89PNG"
    text = lab.read_text()
    assert 'port = "loop://"' in text and "[fish]" in text  # one fish: the shared model
    back = load_config(lab)
    assert back.radio.port == "loop://"
    assert back.fish.speed_tau_s == pytest.approx(Config().fish.speed_tau_s, rel=0.2)


def test_json_of_both_fish_recovers_the_default_fish_and_out_per_fish(
    logs: list[Path], capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    lab = tmp_path / "lab.toml"
    capsys.readouterr()
    assert cli.main(["fit", *map(str, logs), "--json", "--out", str(lab)]) == 0
    d = json.loads(capsys.readouterr().out)
    assert set(d) == {"fish", "validation"} and set(d["fish"]) == {"0", "1"}
    true = Config().fish
    for f in d["fish"].values():
        assert len(f["speed_table_mm_s"]) == 16 and len(f["turn_table_rad_s"]) == 15
        assert set(f["uncertainty"]) >= {"speed_table_mm_s", "speed_tau_s", "turn_tau_s"}
        assert f["speed_tau_s"] == pytest.approx(true.speed_tau_s, rel=0.2)
        assert f["turn_tau_s"] == pytest.approx(true.turn_tau_s, rel=0.2)
        # the short holds (3 time constants) leave the slowest gears' few mm/s to the
        # noise; the ground-truth recovery is tests/trials/test_fit.py's
        for g, v in enumerate(f["speed_table_mm_s"]):
            if v is not None and true.speed_table_mm_s[g] >= 50.0:
                assert v == pytest.approx(true.speed_table_mm_s[g], rel=0.05), g
    v = d["validation"]["fish"]["0"]
    assert set(v) == {"fitted", "start"} and set(v["fitted"]) == {"2", "5", "10"}
    text = lab.read_text()
    assert "[fish.0]" in text and "[fish.1]" in text  # two fish: each its own table
    back = load_config(lab)
    for i in (0, 1):
        assert back.fish_for(i).speed_tau_s == pytest.approx(
            d["fish"][str(i)]["speed_tau_s"], rel=1e-3
        )


def test_a_broken_out_file_is_refused_and_left_alone(
    logs: list[Path], capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    lab = tmp_path / "broken.toml"
    lab.write_text("[fish\n")
    capsys.readouterr()
    assert cli.main(["fit", str(logs[0]), "--out", str(lab)]) == 2
    assert "broken.toml" in _one_line(capsys.readouterr().err)
    assert lab.read_text() == "[fish\n"


def test_bad_input_is_one_line_and_exit_2(
    logs: list[Path], capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    lines = logs[0].read_bytes().splitlines(keepends=True)
    # the ticks of speed gear 1 alone
    one = tmp_path / "one.jsonl"
    gear1 = [ln for ln in lines[1:] if b'"gears":[1,7,0]' in ln]
    assert gear1
    one.write_bytes(lines[0] + b"".join(gear1))
    cut = tmp_path / "cut.jsonl"
    cut.write_bytes(lines[0][:100])
    big = tmp_path / "big.toml"
    big.write_text("[tank]\nlength_m = 8.0\nwidth_m = 6.0\n")
    cases = [
        ([str(logs[0]), "--fish", "1"], "ex0.jsonl: no commands"),
        ([str(one)], "one gear only (1, 7, 0)"),
        ([str(cut)], "cut.jsonl:1: not a boxfish trial log"),
        (
            [str(logs[0]), "--config", str(big)],
            "recorded in a 3.2 x 2.2 m tank, not the config's 8",
        ),
        ([str(tmp_path / "nope.jsonl")], "nope.jsonl: no such file"),
        ([str(logs[0]), "--fish", "x"], "--fish x: not a fish"),
        ([str(logs[0]), "--fish", "5"], "fish 5: the logs have fish 0-1"),
    ]
    capsys.readouterr()
    for args, want in cases:
        assert cli.main(["fit", *args]) == 2, args
        line = _one_line(capsys.readouterr().err)
        assert want in line, (args, line)
