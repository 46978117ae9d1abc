"""Trial logs as MCAP for Foxglove (issue 21, section 3).

Real trials on the simulator are written as MCAP by ``boxfish trial --log x.mcap``,
by :class:`trials.mcap.McapWriter` directly and by ``boxfish convert``, and read back
with the ``mcap`` package (the scene decoded with its protobuf support): the schemas,
the topics, exactly one scene message per tick, log times in order and equal to the
ticks' world times, the per-fish fields against the JSON-lines log of the same run,
the scene's entities, and the live file against the converted one (the re-decision
draws the same geometry). ``docs/foxglove-layout.json`` is checked the way the app
checks an imported layout, and against the fields a written file holds.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from console.cli import main
from core.config import Config
from core.scenarios import paper
from trials.episode import run_trial
from trials.log import action_record, read_log
from trials.mcap import (
    ACTIONS_TOPIC,
    BOX_TOPIC,
    DECISION_TOPIC,
    FRAME,
    HEADER_TOPIC,
    RESULT_TOPIC,
    SCENE_TOPIC,
    McapError,
    McapWriter,
    convert_log,
    fish_topic,
)
from trials.redecide import redecide

TRIAL_S = 3.0
CONFIG = Config.default()
TICKS = round(TRIAL_S * CONFIG.control.rate_hz)
TICK_TOPICS = {SCENE_TOPIC, fish_topic(0), fish_topic(1), BOX_TOPIC, DECISION_TOPIC}
ENTITIES = {
    "tank",
    "goal",
    "box",
    "fish/0",
    "fish/1",
    "plan/0",
    "plan/1",
    "side/left",
    "side/right",
}
LAYOUT = Path(__file__).resolve().parents[2] / "docs" / "foxglove-layout.json"


def _no_nan(token: str) -> float:
    raise AssertionError(f"a JSON message holds {token}")


def read_mcap(path: Path) -> dict[str, Any]:
    """Everything a file holds: schemas and channels, and its messages in file order
    as ``(topic, log_time, payload)`` (JSON decoded; scenes as protobuf objects)."""
    protobuf = DecoderFactory()
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None  # a writer that closed wrote its summary
        messages = []
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert schema is not None
            if channel.message_encoding == "json":
                decoded = json.loads(message.data, parse_constant=_no_nan)
            else:
                decode = protobuf.decoder_for(channel.message_encoding, schema)
                assert decode is not None
                decoded = decode(message.data)
            messages.append((channel.topic, message.log_time, decoded, message.data))
    return {
        "schemas": {s.name: s.encoding for s in summary.schemas.values()},
        "channels": {c.topic: c.message_encoding for c in summary.channels.values()},
        "schema_of": {
            c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()
        },
        "messages": messages,
    }


def of_topic(data: dict[str, Any], topic: str) -> list[Any]:
    return [m[2] for m in data["messages"] if m[0] == topic]


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The same trial (paper scenario, seed 0, 3 s) logged as JSON lines and as MCAP by
    ``boxfish trial``, and the JSON-lines log converted by ``boxfish convert``."""
    d = tmp_path_factory.mktemp("mcap")
    out = {"jsonl": d / "run.jsonl", "live": d / "sub" / "live.mcap", "converted": d / "conv.mcap"}
    for key in ("jsonl", "live"):
        code = main(
            ["trial", "--scenario", "paper", "--time-limit", str(TRIAL_S), "--log", str(out[key])]
        )
        assert code in (0, 1)  # 1: the goal is not reached in 3 s
    assert main(["convert", str(out["jsonl"]), str(out["converted"])]) == 0
    return out


@pytest.fixture(scope="module")
def live(runs: dict[str, Path]) -> dict[str, Any]:
    return read_mcap(runs["live"])


def test_a_trial_logged_as_mcap_has_its_schemas_and_topics(live: dict[str, Any]) -> None:
    assert live["schemas"]["foxglove.SceneUpdate"] == "protobuf"
    assert live["schema_of"][SCENE_TOPIC] == "foxglove.SceneUpdate"
    assert live["channels"] == {
        SCENE_TOPIC: "protobuf",
        fish_topic(0): "json",
        fish_topic(1): "json",
        BOX_TOPIC: "json",
        DECISION_TOPIC: "json",
        HEADER_TOPIC: "json",
        RESULT_TOPIC: "json",
    }
    assert live["schema_of"][fish_topic(1)] == "boxfish.Fish"
    assert live["schema_of"][BOX_TOPIC] == "boxfish.Box"
    assert {live["schemas"][n] for n in live["schema_of"].values() if n.startswith("boxfish")} == {
        "jsonschema"
    }


def test_one_scene_message_per_tick_at_its_world_time_in_order(
    runs: dict[str, Path], live: dict[str, Any]
) -> None:
    log = read_log(runs["jsonl"])
    assert len(log.ticks) == TICKS
    tick_ns = [round(t.time_s * 1e9) for t in log.ticks]
    for topic in TICK_TOPICS:
        assert [m[1] for m in live["messages"] if m[0] == topic] == tick_ns, topic
    times = [m[1] for m in live["messages"]]
    assert times == sorted(times)  # in file order, not only by the index
    topics = [m[0] for m in live["messages"]]
    assert topics[0] == HEADER_TOPIC and topics[-1] == RESULT_TOPIC
    assert topics.count(HEADER_TOPIC) == topics.count(RESULT_TOPIC) == 1
    assert times[0] == tick_ns[0]  # the header starts the timeline at the first tick
    (header,) = of_topic(live, HEADER_TOPIC)
    assert header["seed"] == 0 and header["scenario"]["name"] == "paper"
    (result,) = of_topic(live, RESULT_TOPIC)
    assert result["time_s"] == pytest.approx(TRIAL_S) and result["success"] is False


def test_each_fish_channel_says_what_the_log_says(
    runs: dict[str, Path], live: dict[str, Any]
) -> None:
    log = read_log(runs["jsonl"])
    for i in (0, 1):
        msgs = of_topic(live, fish_topic(i))
        for tick, m in zip(log.ticks, msgs, strict=True):
            lf = tick.fish[i]
            assert m["t"] == tick.time_s
            assert (m["role"], m["situation"]) == (lf.role.value, lf.situation.value)
            assert (m["speed_cmd"], m["turn_cmd"]) == (lf.command.speed, lf.command.turn_rate)
            assert lf.gears is not None
            g = lf.gears
            assert (m["gear_speed"], m["gear_direction"], m["gear_turn"]) == (
                g.speed_gear,
                g.direction_gear,
                g.turn_mode,
            )
            assert m["speed"] == tick.speeds[i]
            assert tick.truth is not None
            pose = tick.truth[1 + i]
            assert (m["x"], m["y"], m["heading"]) == (pose.x, pose.y, pose.heading)
            assert m["manual"] is False and m["behaviour"] == lf.behaviour
            assert isinstance(m["W"], float) and m["W"] > 0.0
            # the live writer has the decision: the fish's fuzzy speed (VL or VR)
            assert m["fuzzy"] in ("sync", "push") and isinstance(m["V"], float)
    for tick, b in zip(log.ticks, of_topic(live, BOX_TOPIC), strict=True):
        assert tick.truth is not None
        box = tick.truth[0]
        gx, gy = tick.observation.goal
        assert b["distance_m"] == pytest.approx(math.hypot(box.x - gx, box.y - gy))
        assert b["theta"] == tick.theta
        assert b["theta_deg"] == pytest.approx(math.degrees(tick.theta))
    decisions = of_topic(live, DECISION_TOPIC)
    assert {f["controller"] for d in decisions for f in d["fuzzy"]} <= {"sync", "push"}
    assert all(len(d["fish"]) == 2 and "WL" in d and "WR" in d for d in decisions)


def test_every_scene_is_complete_in_the_tank_frame(
    runs: dict[str, Path], live: dict[str, Any]
) -> None:
    log = read_log(runs["jsonl"])
    decisions = redecide(log).decisions  # what the live controller decided, again
    scenes = [(m[1], m[2]) for m in live["messages"] if m[0] == SCENE_TOPIC]
    r_goal = CONFIG.cca.goal_radius_m
    for (ns, scene), tick, decision in zip(scenes, log.ticks, decisions, strict=True):
        assert decision is not None
        entities = {e.id: e for e in scene.entities}
        assert set(entities) == ENTITIES
        for e in scene.entities:
            assert e.frame_id == FRAME
            assert e.timestamp.seconds * 1_000_000_000 + e.timestamp.nanos == ns
        assert tick.truth is not None
        (cube,) = entities["box"].cubes
        assert (cube.pose.position.x, cube.pose.position.y) == tick.truth[0].xy
        (goal,) = entities["goal"].cylinders
        assert (goal.pose.position.x, goal.pose.position.y) == tick.observation.goal
        assert goal.size.x == pytest.approx(2 * r_goal)
        for i in (0, 1):
            (arrow,) = entities[f"fish/{i}"].arrows
            assert arrow.shaft_length + arrow.head_length == pytest.approx(CONFIG.fish.length_m)
            (label,) = entities[f"fish/{i}"].texts
            assert tick.fish[i].situation.value in label.text
            lines = entities[f"plan/{i}"].lines
            assert len(lines) in (2, 3)  # two comfortable circles, and the path if any
            fd = decision.fish[i]
            assert len(lines) == 2 + (fd.path is not None)  # comfortable circles, path
            for line, c in zip(lines, fd.comfortable):  # each at its radius
                for q in line.points:
                    assert math.hypot(q.x - c.cx, q.y - c.cy) == pytest.approx(c.radius, abs=1e-3)
            if fd.path is not None:  # from the path's start to its end
                ends = lines[2].points[0], lines[2].points[-1]
                for q, want in zip(ends, (fd.path.start, fd.path.end)):
                    assert math.hypot(q.x - want.x, q.y - want.y) < 1e-3
        assert decision.sides is not None
        for s in decision.sides:
            (point,) = entities[f"side/{s.role.value.lower()}"].spheres
            assert (point.pose.position.x, point.pose.position.y) == s.point.xy
            assert len(entities[f"side/{s.role.value.lower()}"].triangles) == 1


def test_a_converted_log_is_the_live_file_again(
    runs: dict[str, Path], live: dict[str, Any]
) -> None:
    converted = read_mcap(runs["converted"])
    assert converted["channels"] == live["channels"]
    assert len(converted["messages"]) == len(live["messages"])
    for a, b in zip(live["messages"], converted["messages"], strict=True):
        assert (a[0], a[1]) == (b[0], b[1])
        if a[0] == RESULT_TOPIC:  # the wall-clock figures differ between the two runs
            assert {k: v for k, v in a[2].items() if k != "realtime_factor"} == {
                k: v for k, v in b[2].items() if k != "realtime_factor"
            }
        else:  # the re-decision draws the live geometry, number for number
            assert a[3] == b[3], a[0]


def test_the_writer_writes_records_it_is_handed(tmp_path: Path, runs: dict[str, Path]) -> None:
    """McapWriter directly: records without decision objects (no geometry), an
    operator action, NaN as null, a file replaced, its folder made."""
    raw = [json.loads(line) for line in runs["jsonl"].read_text().splitlines()]
    path = tmp_path / "new" / "folder" / "direct.mcap"
    path.parent.mkdir(parents=True)
    path.write_bytes(b"not an MCAP file")
    writer = McapWriter(path, CONFIG)
    ticks = [r for r in raw if r["type"] == "tick"]
    writer.write(raw[0])
    writer.write(ticks[0])
    writer.action(ticks[0]["t"], "operator 127.0.0.1", "goal", {"goal": [1.2, 0.8]})
    bad = json.loads(json.dumps(ticks[1]))
    bad["decision"]["fish"][0]["cost"] = math.nan
    writer.write(bad)
    writer.write(raw[-1])
    writer.close()
    writer.close()  # a second close does nothing
    with pytest.raises(ValueError, match="closed"):
        writer.write(ticks[2])
    data = read_mcap(path)
    topics = [m[0] for m in data["messages"]]
    assert topics.count(SCENE_TOPIC) == 2 and topics.count(ACTIONS_TOPIC) == 1
    (action,) = of_topic(data, ACTIONS_TOPIC)
    assert (action["who"], action["what"], action["detail"]) == (
        "operator 127.0.0.1",
        "goal",
        {"goal": [1.2, 0.8]},
    )
    assert [m[1] for m in data["messages"]] == sorted(m[1] for m in data["messages"])
    assert of_topic(data, fish_topic(0))[1]["W"] is None
    assert all(m["V"] is None for m in of_topic(data, fish_topic(0)))  # no decision, no V
    for scene in of_topic(data, SCENE_TOPIC):
        entities = {e.id: e for e in scene.entities}
        assert set(entities) == ENTITIES
        assert not entities["plan/0"].lines and not entities["side/left"].triangles
        assert entities["box"].cubes and entities["fish/1"].arrows


def test_a_place_an_mcap_log_cannot_go_is_one_error_naming_it(tmp_path: Path) -> None:
    (tmp_path / "afile").write_text("x")
    for path in (tmp_path, tmp_path / "afile" / "x.mcap"):
        with pytest.raises(McapError) as e:
            McapWriter(path, CONFIG)
        assert str(e.value).startswith(f"{path}: cannot write an MCAP log there (")


def test_convert_with_operator_actions_and_through_the_function(
    tmp_path: Path, runs: dict[str, Path]
) -> None:
    lines = runs["jsonl"].read_text().splitlines()
    t = json.loads(lines[5])["t"]
    act = action_record(t, "operator 127.0.0.1", "stop", {"text": "stopped"})
    src = tmp_path / "console.jsonl"
    src.write_text("\n".join([*lines[:6], json.dumps(act), *lines[6:]]) + "\n")
    out = tmp_path / "console.mcap"
    done = convert_log(src, out)
    assert (done.ticks, done.actions, done.redecided, done.mismatches) == (TICKS, 1, TICKS, 0)
    data = read_mcap(out)
    (stamp,) = [m[1] for m in data["messages"] if m[0] == ACTIONS_TOPIC]
    assert stamp == round(t * 1e9)
    topics = [m[0] for m in data["messages"]]
    assert topics.index(ACTIONS_TOPIC) == topics.index(SCENE_TOPIC) + 5 * len(TICK_TOPICS)


def _one_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


def test_convert_refuses_bad_input_in_one_line_and_leaves_nothing(
    tmp_path: Path, runs: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out.mcap"
    missing = tmp_path / "missing.jsonl"
    assert main(["convert", str(missing), str(out)]) == 2
    assert _one_line(capsys) == f"boxfish: {missing}: no such file"

    lines = runs["jsonl"].read_text().splitlines()
    bad = tmp_path / "bad.jsonl"
    bad.write_text("\n".join([*lines[:2], "{not json", *lines[3:]]) + "\n")
    out.write_bytes(b"the old file")
    assert main(["convert", str(bad), str(out)]) == 2
    assert _one_line(capsys).startswith(f"boxfish: {bad}:3: not JSON")
    assert out.read_bytes() == b"the old file"  # untouched

    text = tmp_path / "out.txt"
    assert main(["convert", str(runs["jsonl"]), str(text)]) == 2
    assert f"{text}: the output must end in .mcap" in _one_line(capsys)
    assert not text.exists()

    assert main(["convert", str(runs["jsonl"]), str(tmp_path / "afile" / "x.mcap")]) == 0
    folder = tmp_path / "folder.mcap"
    folder.mkdir()
    assert main(["convert", str(runs["jsonl"]), str(folder)]) == 2
    assert _one_line(capsys).startswith(f"boxfish: {folder}: cannot write an MCAP log there (")
    (tmp_path / "blocker").write_text("x")
    assert main(["convert", str(runs["jsonl"]), str(tmp_path / "blocker" / "x.mcap")]) == 2
    assert f"{tmp_path / 'blocker' / 'x.mcap'}: cannot write" in _one_line(capsys)
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


def test_a_conversion_that_fails_while_writing_leaves_the_old_file(
    tmp_path: Path, runs: dict[str, Path]
) -> None:
    """A real write failure: the process may write 200 kB at most (RLIMIT_FSIZE), the
    MCAP is larger; the old file stays, no temporary is left, the error is one line."""
    import resource
    import signal
    import subprocess
    import sys

    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of a kill
        resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000))

    big = tmp_path / "long.jsonl"
    run_trial(CONFIG, paper(), seed=0, time_limit_s=20.0, log_path=big)
    out = tmp_path / "out.mcap"
    out.write_bytes(b"the old file")
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "console.cli",
            "--log-level",
            "error",
            "convert",
            str(big),
            str(out),
        ],
        preexec_fn=limit,
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert proc.returncode == 2, proc.stderr
    err = [line for line in proc.stderr.splitlines() if line.startswith("boxfish:")]
    assert err == [f"boxfish: {out}: writing the MCAP log failed (File too large)"], proc.stderr
    assert "Traceback" not in proc.stderr
    assert out.read_bytes() == b"the old file"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([big.name, out.name])


def _leaves(node: Any) -> list[str]:
    if isinstance(node, str):
        return [node]
    return _leaves(node["first"]) + _leaves(node["second"])


def test_the_foxglove_layout_imports_and_shows_what_the_files_hold(
    live: dict[str, Any],
) -> None:
    """What the app's "Import from file" requires of a layout (validateLayoutData: an
    object with configById, globalVariables and playbackConfig.speed; userNodes an
    object; layout a panel id or a split), every panel of the split configured, and
    every topic and field the panels name present in a written file."""
    layout = json.loads(LAYOUT.read_text())
    assert isinstance(layout["configById"], dict) and isinstance(layout["globalVariables"], dict)
    assert isinstance(layout["playbackConfig"]["speed"], int | float)
    assert isinstance(layout.get("userNodes", {}), dict)
    panels = _leaves(layout["layout"])
    assert sorted(panels) == sorted(layout["configById"])
    kinds = {p.split("!")[0] for p in panels}
    assert kinds == {"3D", "Plot", "RawMessages"}
    three_d = layout["configById"]["3D!tank"]
    assert three_d["followTf"] == FRAME and three_d["topics"][SCENE_TOPIC]["visible"] is True
    assert three_d["cameraState"]["perspective"] is False  # the top view
    assert layout["configById"]["RawMessages!decision"]["topicPath"] == DECISION_TOPIC
    fields = {
        topic: set(of_topic(live, topic)[0])
        for topic in live["channels"]
        if live["channels"][topic] == "json"
    }
    plotted = [
        s["value"]
        for p in panels
        if p.startswith("Plot!")
        for s in layout["configById"][p]["paths"]
    ]
    assert len(plotted) >= 6
    for value in plotted:
        topic, field = value.split(".", 1)
        assert field in fields[topic], value
    # the plots the issue asks for: per-fish speeds and W, box theta and distance to goal
    for want in ("/fish/0.speed_cmd", "/fish/1.speed", "/fish/0.W", "/box.theta_deg",
                 "/box.distance_m"):  # fmt: skip
        assert want in plotted


def test_a_console_recording_to_mcap_draws_the_live_geometry(tmp_path: Path) -> None:
    """``boxfish console --log x.mcap``: the recorder's thread hands the MCAP writer
    each tick's live decision, so the scenes have the plans (comfortable circles and
    paths), one scene per tick of the run's JSON-lines recording."""
    from console.commands import SetSpeed, Start
    from console.recorder import RunsFolder
    from console.session import Session
    from console.snapshot import RunState, Speed

    out = tmp_path / "live.mcap"
    s = Session(CONFIG, runs=RunsFolder(tmp_path / "runs", 10, 100.0), log_file=str(out))
    s.start()
    try:
        s.wait_for(lambda x: x.decision is not None, 60.0)
        s.submit(SetSpeed(Speed.MAX))
        s.submit(Start())
        s.wait_for(lambda x: x.state is RunState.SUCCESS, 120.0)
        snap = s.flush(60.0)
        while not (snap.recording is not None and snap.recording.closed):
            snap = s.flush(60.0)  # each flush publishes the recorder's state anew
        assert snap.recording.errors == ()
        jsonl = snap.recording.path
    finally:
        s.close()
    data = read_mcap(out)
    scenes = of_topic(data, SCENE_TOPIC)
    log = read_log(jsonl)
    assert len(scenes) == len(log.ticks) > 100
    with_paths = 0
    for scene in scenes:
        entities = {e.id: e for e in scene.entities}
        for i in (0, 1):
            lines = entities[f"plan/{i}"].lines
            assert len(lines) >= 2  # the comfortable circles, live
            with_paths += len(lines) == 3
        assert len(entities["side/left"].spheres) == 1
    assert with_paths > 0  # the approach's paths are drawn too
