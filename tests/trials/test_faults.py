"""Faults injected into the simulator and the hardware-in-the-loop world: the spec, what
each kind does, the guard stopping the fish within ``radio.watchdog_s`` of a blinding
fault (world time), the trial JSON's ``faults`` and ``batch --random-faults``."""

from __future__ import annotations

import json
import pickle
import subprocess
import sys

import pytest

from core.config import Config
from core.scenarios import resolve
from core.world import STOP
from hw.faults import BLINDING, FAULT_KINDS, Fault, FaultyWorld, parse_fault, random_faults
from hw.gears import STOP_GEARS
from hw.sim.world import SimWorld
from trials.batch import TrialTask, run_batch
from trials.episode import Episode, default_controller, run_trial

CFG = Config.default()
W = CFG.radio.watchdog_s
SCENARIO = resolve("paper", CFG, 0)
BOXFISH = [sys.executable, "-m", "console.cli"]


# ----------------------------------------------------------------------- the spec


def test_parse_fault_round_trip() -> None:
    f = parse_fault("camera-blackout:10:2")
    assert f == Fault("camera-blackout", 10.0, 2.0, None) and f.end_s == 12.0
    assert parse_fault("marker-lost:3.5:0.25:1") == Fault("marker-lost", 3.5, 0.25, 1)
    for kind in FAULT_KINDS:
        assert parse_fault(Fault(kind, 1.0, 0.5).spec) == Fault(kind, 1.0, 0.5)
    assert pickle.loads(pickle.dumps(f)) == f  # crosses to worker processes


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("camera-melt:1:2", "unknown fault kind 'camera-melt'"),
        ("camera-blackout:1:-2", "duration must be > 0"),
        ("camera-blackout:1:0", "duration must be > 0"),
        ("latency:-1:2", "start must be >= 0"),
        ("marker-lost:1:2:2", "fish must be 0 or 1"),
        ("marker-lost:1:2:x", "FISH must be 0 or 1"),
        ("camera-freeze:1:2:0", "takes no fish"),
        ("radio-loss:a:2", "must be numbers"),
        ("radio-loss:1", "expected KIND:START_S:DURATION_S[:FISH]"),
        ("radio-loss:1:2:0:9", "expected KIND:START_S:DURATION_S[:FISH]"),
    ],
)
def test_parse_fault_errors_name_what_is_wrong(text: str, says: str) -> None:
    with pytest.raises(ValueError, match=None) as e:
        parse_fault(text)
    msg = str(e.value)
    assert says in msg and text in msg and "\n" not in msg


def test_random_faults_are_seeded_valid_and_apart() -> None:
    a = random_faults(50_000)
    assert a == random_faults(50_000)
    kinds: set[str] = set()
    for seed in range(200):
        fs = random_faults(seed, horizon_s=60.0)
        assert 1 <= len(fs) <= 3
        for f, g in zip(fs, fs[1:], strict=False):
            assert g.start_s >= f.end_s + 2.0 - 1e-9
        kinds |= {f.kind for f in fs}
    assert kinds == set(FAULT_KINDS)


# ------------------------------------------------------------- each kind, simulator


def _episode(faults: list[Fault], limit: float = 12.0) -> tuple[Episode, FaultyWorld, list]:
    """Run the paper layout with ``faults``; the world, and per tick (time, observation,
    gears of the simulated fish after the tick's commands)."""
    sim = SimWorld(CFG, seed=0)
    world = FaultyWorld(sim, faults, watchdog_s=W, own=True)
    ep = Episode(world, default_controller(CFG), CFG, time_limit_s=limit, record_trace=False)
    ep.reset(SCENARIO, 0)
    ticks = []
    while True:
        obs = ep.observation if ep.observation is not None else ep.observe()
        t = world.time_s
        if ep.control() is None:
            break
        ticks.append((t, obs, sim.gears))
        ep.advance(ep.period_s)
    return ep, world, ticks


def _moving(gears) -> bool:
    return any(g != STOP_GEARS for g in gears)


@pytest.mark.parametrize(
    "fault",
    [
        Fault("camera-blackout", 4.0, 2.0),
        Fault("camera-freeze", 4.0, 2.0),
        Fault("marker-lost", 4.0, 2.0, 1),
        Fault("marker-lost", 4.03, 2.0),
        Fault("latency", 4.0, 1.5),
    ],
    ids=lambda f: f.spec,
)
def test_blinding_fault_stops_the_fish_within_the_watchdog_time(fault: Fault) -> None:
    ep, world, ticks = _episode([fault])
    rep = ep.result().faults[0]
    assert rep["blinding"] and rep["violations"] == 0
    assert fault.start_s <= rep["detected_s"] <= fault.start_s + W + 1e-9
    assert rep["stopped_s"] == rep["detected_s"]
    # measured on the simulated fish: no gear but stop from start + W until it clears
    for t, _, gears in ticks:
        if fault.start_s + W - 1e-9 <= t < fault.end_s:
            assert not _moving(gears), f"fish moving at {t:.1f} s"
    assert any(_moving(g) for t, _, g in ticks if t >= fault.end_s)  # and it went on
    assert rep["recovered"] is True


def test_without_the_guard_a_blackout_is_a_violation() -> None:
    # the same fault, the controller driving the world directly (no guard): the fish are
    # commanded on blind, and the report counts it (so the test above can fail)
    fault = Fault("camera-blackout", 4.0, 2.0)
    world = FaultyWorld(SimWorld(CFG, seed=0), [fault], watchdog_s=W, own=True)
    ctl = default_controller(CFG)
    obs = world.reset(SCENARIO, seed=0)
    while world.time_s < 8.0:
        world.act(ctl.step(obs).commands)
        world.advance(0.1)
        obs = world.observe()
    rep = world.report(world.time_s)[0]
    assert rep["detected_s"] is None and rep["violations"] > 0
    world.close()


def test_camera_faults_as_the_controller_sees_them() -> None:
    _, _, ticks = _episode([Fault("camera-blackout", 3.0, 1.0), Fault("camera-freeze", 6.0, 1.0)])
    black = [o for t, o, _ in ticks if 3.0 <= t < 4.0]
    assert len({(o.frame, o.time_s) for o in black}) == 1  # the last frame, again
    assert black[0].time_s < 3.0
    frozen = [(t, o) for t, o, _ in ticks if 6.0 <= t < 7.0]
    assert len({o.frame for _, o in frozen}) == 1  # the same frame ...
    assert all(t - o.time_s < 0.1 for t, o in frozen)  # ... re-stamped fresh


def test_marker_lost_hides_one_fish() -> None:
    _, _, ticks = _episode([Fault("marker-lost", 3.0, 1.0, 0)])
    during = [o for t, o, _ in ticks if 3.0 <= t < 4.0]
    assert all(o.fish[0] is not None and o.fish[0].lost for o in during)
    assert all(o.fish[1] is not None and not o.fish[1].lost for o in during[:3])
    assert len({o.frame for o in during}) == len(during)  # the camera goes on


def test_latency_delays_the_observations() -> None:
    _, _, ticks = _episode([Fault("latency", 3.0, 0.3)])
    during = [(t, o) for t, o, _ in ticks if 3.0 <= t < 3.3]
    assert len(during) == 3 and all(t - o.time_s >= 0.3 for t, o in during)
    frames = [o.frame for _, o in during]
    assert frames == sorted(set(frames))  # the frame numbers move on
    after = [(t, o) for t, o, _ in ticks if 3.3 <= t < 4.0]
    assert after and all(t - o.time_s < 0.1 for t, o in after)
    # 0.3 s is not blinding (shorter than the watchdog): the fish may go on
    assert not Fault("latency", 3.0, 0.3).blinding(W)


def test_radio_loss_keeps_the_last_gears_and_fish_dead_has_no_thrust() -> None:
    ep, _, ticks = _episode([Fault("radio-loss", 3.0, 1.0, 1), Fault("fish-dead", 6.0, 1.0, 0)])
    lost = [g for t, _, g in ticks if 3.0 <= t < 4.0]
    assert len({g[1] for g in lost}) == 1  # fish 1 keeps the gears it had at 3 s
    dead = [g for t, _, g in ticks if 6.0 <= t < 7.0]
    assert all(g[0] == STOP_GEARS for g in dead) and any(g[1] != STOP_GEARS for g in dead)
    for r in ep.result().faults:
        assert not r["blinding"] and r["detected_s"] is None and r["violations"] == 0
        assert r["recovered"] is True


def test_a_trial_recovers_after_a_short_blackout() -> None:
    clean = run_trial(CFG, SCENARIO, seed=0, record_trace=False)
    r = run_trial(
        CFG, SCENARIO, seed=0, record_trace=False, faults=[parse_fault("camera-blackout:5:1")]
    )
    assert clean.success and r.success
    (f,) = r.to_json()["faults"]
    assert set(f) == {
        "kind",
        "start_s",
        "duration_s",
        "fish",
        "blinding",
        "detected_s",
        "stopped_s",
        "recovered",
        "violations",
    }
    assert f["recovered"] is True and f["violations"] == 0
    assert clean.faults == () and clean.to_json()["faults"] == []


def test_fault_that_outlasts_the_run_has_recovered_none() -> None:
    ep, _, _ = _episode([Fault("camera-blackout", 4.0, 100.0)], limit=6.0)
    (f,) = ep.result().faults
    assert f["recovered"] is None and f["violations"] == 0 and f["stopped_s"] is not None


def test_tasks_with_faults_are_picklable_and_batches_pair_the_seeds() -> None:
    task = TrialTask(CFG, 5, 3.0, faults=random_faults(5))
    assert pickle.loads(pickle.dumps(task)) == task
    b = run_batch(CFG, 2, seed=50_000, workers=1, time_limit_s=20.0, inject_faults=True)
    fig = b.faults
    assert fig is not None and fig["trials"] == 2 and fig["violations"] == 0
    assert fig["paired"]["trials"] == 2
    assert [r.seed for r in b.results] == [50_000, 50_001]
    assert all(r.faults for r in b.results)


# ------------------------------------------------------------------ the real CLI


def test_trial_cli_fault_json_and_text() -> None:
    args = [*BOXFISH, "trial", "--time-limit", "8", "--fault", "camera-blackout:2:1"]
    out = subprocess.run(
        [*args, "--fault", "marker-lost:5:1:1", "--json"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert out.returncode in (0, 1), out.stderr
    faults = json.loads(out.stdout)["faults"]
    assert [f["kind"] for f in faults] == ["camera-blackout", "marker-lost"]
    assert all(f["violations"] == 0 and f["stopped_s"] - f["start_s"] <= W for f in faults)
    text = subprocess.run(args, capture_output=True, text=True, check=False).stdout
    assert "fault camera-blackout at 2 s for 1 s (every fish): detected +0." in text
    bad = subprocess.run(
        [*BOXFISH, "trial", "--fault", "camera-blackout:2:1:0"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert bad.returncode == 2 and "takes no fish" in bad.stderr
    assert "Traceback" not in bad.stderr


def test_batch_cli_random_faults_reports_the_figures() -> None:
    args = [*BOXFISH, "batch", "--trials", "3", "--seed", "50000", "--workers", "1"]
    out = subprocess.run(
        [*args, "--random-faults", "--json"], capture_output=True, text=True, check=False
    )
    assert out.returncode == 0, out.stderr
    fig = json.loads(out.stdout)["faults"]
    assert fig["trials"] == 3 and fig["faults"] >= 3 and fig["violations"] == 0
    assert sum(fig["by_kind"].values()) == fig["faults"]
    for key in ("detected_after_s", "stopped_after_s"):
        d = fig[key]
        assert d["n"] == 0 or d["max"] <= W
    assert 0.0 <= fig["success_rate_with_faults"] <= 1.0
    assert 0.0 <= fig["success_rate_without_faults"] <= 1.0
    text = subprocess.run(
        [*args, "--random-faults"], capture_output=True, text=True, check=False
    ).stdout
    assert "violations 0" in text and "success with faults" in text


# ------------------------------------------------------------- hardware in the loop


def test_hil_blackout_stop_frames_on_the_pty_within_the_watchdog_time() -> None:
    from hw.hil import HilWorld

    fault = Fault("camera-blackout", 2.0, 1.0)
    hil = HilWorld(CFG, seed=0)
    world = FaultyWorld(hil, [fault], watchdog_s=W)
    try:
        ep = Episode(
            world, default_controller(hil.config), hil.config, time_limit_s=4.0, record_trace=False
        )
        ep.reset(SCENARIO, 0)
        on_pty = []  # (time, the gears the emulator decoded from the pty)
        while ep.control() is not None:
            on_pty.append((world.time_s, hil.emulator.gears))
            ep.advance(ep.period_s)
    finally:
        hil.close()
    stopped = [t for t, g in on_pty if t >= fault.start_s and not _moving(g)]
    assert stopped and stopped[0] - fault.start_s <= W + 1e-9
    assert not [t for t, g in on_pty if fault.start_s + W < t < fault.end_s and _moving(g)]
    assert any(_moving(g) for t, g in on_pty if t >= fault.end_s)
    assert ep.result().faults[0]["violations"] == 0


def test_blinding_kinds_are_the_camera_ones() -> None:
    assert set(BLINDING) == {"camera-blackout", "camera-freeze", "marker-lost", "latency"}
    assert STOP.speed == 0.0
