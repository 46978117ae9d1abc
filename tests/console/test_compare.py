"""``boxfish compare``: two batch JSONs on the same seeds, paired; bad files refused."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from console.cli import main
from trials.modes import MODES


def batch(path: Path, outcomes: list[tuple[bool, float]], seed: int = 100) -> str:
    per = [{"seed": seed + i, "success": ok, "time_s": t} for i, (ok, t) in enumerate(outcomes)]
    path.write_text(json.dumps({"per_trial": per}))
    return str(path)


def test_paired_counts_and_mcnemar(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    base = batch(tmp_path / "a.json", [(True, 50.0)] * 8 + [(False, 180.0)] * 12)
    new = batch(
        tmp_path / "b.json", [(True, 40.0)] * 8 + [(True, 60.0)] * 10 + [(False, 180.0)] * 2
    )
    assert main(["compare", base, new, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["trials"] == 20 and out["successes"] == 18 and out["base"]["successes"] == 8
    assert out["only_variant"] == 10 and out["only_defaults"] == 0
    assert out["p_success"] == pytest.approx(2 * 0.5**10)
    assert out["variant_faster"] == 8 and out["median_time_change_s"] == -10.0
    assert out["base"]["median_time_s"] == 50.0 and out["p90_time_s"] == pytest.approx(60.0)
    assert main(["compare", base, new]) == 0
    text = capsys.readouterr().out
    assert "only new won 10" in text and "McNemar p = 0.00195" in text


def test_modes_side_by_side_from_real_batches(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "short.toml"
    cfg.write_text("[episode]\ntime_limit_s = 6.0\n")
    args = ["batch", "--config", str(cfg), "--trials", "2", "--workers", "1", "--seed", "20000"]
    assert main([*args, "--diagnose", "--json"]) == 0
    (tmp_path / "a.json").write_text(capsys.readouterr().out)
    a = str(tmp_path / "a.json")
    assert main(["compare", a, a]) == 0
    text = capsys.readouterr().out
    assert "McNemar p = 1" in text and "failure modes (base -> new)" in text
    assert main(["compare", a, a, "--json"]) == 0
    modes = json.loads(capsys.readouterr().out)["modes"]
    assert sum(modes["failed"][m][0] for m in MODES) == 2


def test_bad_files_are_one_line_naming_the_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    good = batch(tmp_path / "good.json", [(True, 10.0)] * 3)
    other = batch(tmp_path / "other.json", [(True, 10.0)] * 3, seed=500)
    (tmp_path / "broken.json").write_text('{"per_trial": [\n')
    (tmp_path / "plain.json").write_text('{"trials": 3}')
    (tmp_path / "short.json").write_text('{"per_trial": [{"seed": 1}]}')
    cases = {
        str(tmp_path / "missing.json"): "missing.json: cannot read it",
        str(tmp_path / "broken.json"): "broken.json: not JSON (line 2",
        str(tmp_path / "plain.json"): "plain.json: no 'per_trial' list",
        str(tmp_path / "short.json"): "short.json: per_trial[0] lacks seed, success or time_s",
        other: "different seeds",
    }
    for path, message in cases.items():
        assert main(["compare", good, path]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
