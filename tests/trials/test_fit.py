"""trials.fit: the fish's model recovered from logs alone, checked open-loop, and refused
when the logs cannot identify it.

Ground truth from the simulator: two fish that differ from the starting model (fish 0:
speed table x0.8 and bent, turn table x1.2, sharp factor 1.7, both lags doubled) and from
each other (fish 1 in its own ``[fish.1]`` table), swum with the camera's noise, latency
and drops, the disturbance and the wakes on (the simulator's defaults), one log per fish.

The logs are made by a small test-local controller (:class:`GearSequence`) through the
one runner, :class:`trials.episode.Episode`: each step's gears held, the fish brought
back to the middle of the tank before a straight step and turned away from a wall near
it. It swims in an 8 x 6 m tank so that a straight step at top speed is held to steady
state (the excitation of :mod:`trials.excite` keeps a fish in the lab's 3.2 x 2.2 m tank
with its own safety logic; the CLI tests fit such logs). The fit is given only the logs
and the starting model (the same tank).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from core.config import Config, ConfigError, FishConfig, config_from_dict, config_to_dict
from core.decision import Decision, unplanned
from core.geometry import Pose, wrap_angle
from core.world import STOP, MotionCommand, Observation, Scenario
from hw.gears import STRAIGHT, Gears, steady_values, to_gears
from hw.sim.world import SimWorld
from trials.episode import Episode
from trials.fit import FitError, FitResult, Validation, fit_logs, validate, write_fit

BIG_TANK = (8.0, 6.0)


def bent(base: FishConfig, speed: float, bend: float, turn: float) -> dict[str, list[float]]:
    """A fish unlike ``base``: speeds times ``speed`` and bent by ``bend`` (most in the
    middle gears), turn rates times ``turn``."""
    return {
        "speed_table_mm_s": [
            speed * v * (1.0 + bend * math.sin(math.pi * g / 15))
            for g, v in enumerate(base.speed_table_mm_s)
        ],
        "turn_table_rad_s": [turn * v for v in base.turn_table_rad_s],
    }


def true_config(base: Config) -> Config:
    """The fish as they really are: fish 0 in ``[fish]``, fish 1 its own ``[fish.1]``."""
    b = base.fish
    data = config_to_dict(base)
    data["fish"].update(
        bent(b, 0.8, 0.15, 1.2),
        sharp_turn_factor=1.7,
        speed_tau_s=2.0 * b.speed_tau_s,
        turn_tau_s=2.0 * b.turn_tau_s,
    )
    data["fish"]["1"] = {
        **bent(b, 0.9, -0.1, 0.85),
        "sharp_turn_factor": 1.4,
        "speed_tau_s": 1.5 * b.speed_tau_s,
        "turn_tau_s": 2.5 * b.turn_tau_s,
    }
    data["episode"]["time_limit_s"] = 1200.0
    return config_from_dict(data)


def big_tank(config: Config) -> Config:
    data = config_to_dict(config)
    data["tank"].update(length_m=BIG_TANK[0], width_m=BIG_TANK[1])
    return config_from_dict(data)


def full_plan() -> list[tuple[Gears, float]]:
    """Every speed gear straight (slow gears longer: their few mm/s need it), glides,
    every direction gear at speed gear 5 (the gentlest longer), the sharp turns a
    command can ask for."""
    plan: list[tuple[Gears, float]] = []
    for s in range(1, 16):
        plan.append((Gears(s, STRAIGHT, 0), {1: 16.0, 2: 10.0, 3: 8.0}.get(s, 5.0)))
        if s % 5 == 0:
            plan.append((Gears(0, STRAIGHT, 0), 5.0))
    for d in range(15):
        if d != STRAIGHT:
            plan.append((Gears(5, d, 0), 10.0 if d in (5, 6, 8, 9) else 4.0))
    for d in (0, 1, 13, 14):
        plan.append((Gears(5, d, 1), 4.0))
    plan += [(Gears(12, STRAIGHT, 0), 4.0), (Gears(0, STRAIGHT, 0), 5.0)]
    return plan


class GearSequence:
    """Fish ``fish`` through ``steps`` of held gears; the other fish stopped.

    Before a straight step the fish swims back to the middle of the tank (turn on the
    spot, then straight); near a wall and heading out it turns back (sharpest turn at a
    slow gear). Those gears are logged like the rest: more data.
    """

    def __init__(
        self,
        config: Config,
        fish: int,
        steps: list[tuple[Gears, float]],
        margin_m: float = 0.6,
        home: bool = True,
    ) -> None:
        self.config = config
        self.fish = fish
        self.model = config.fish_for(fish)
        self.steps = steps
        self.margin = margin_m
        self.home = home
        self.reset()

    def _homes_before(self, k: int) -> bool:
        if not self.home or k >= len(self.steps):
            return False
        g = self.steps[k][0]
        return g.direction_gear == STRAIGHT and g.speed_gear > 0

    def reset(self) -> None:
        self.k = 0
        self.t_step: float | None = None
        self.recover = False
        self.homing = self._homes_before(0)

    @property
    def done(self) -> bool:
        return self.k >= len(self.steps)

    def _command(self, g: Gears) -> MotionCommand:
        cmd = MotionCommand(*steady_values(g, self.model))
        assert to_gears(cmd, self.model) == g  # the world sends gears
        return cmd

    def _gears(self, obs: Observation) -> Gears:
        tank = self.config.tank
        tr = obs.fish[self.fish]
        cx, cy = tank.length_m / 2.0, tank.width_m / 2.0
        if tr is not None:
            p = tr.pose
            near = min(p.x, p.y, tank.length_m - p.x, tank.width_m - p.y) < self.margin
            err = wrap_angle(math.atan2(cy - p.y, cx - p.x) - p.heading)
            if near and abs(err) > math.radians(60.0):
                self.recover = True
            if self.recover:
                if abs(err) < math.radians(20.0) or (not near and abs(err) < math.radians(60.0)):
                    self.recover = False
                else:
                    return Gears(3, 0 if err > 0 else 14, 1)
            if self.homing and not self.done:
                if math.hypot(cx - p.x, cy - p.y) >= 0.3:
                    if abs(err) > math.radians(15.0):
                        return Gears(2, 0 if err > 0 else 14, 1)
                    return Gears(6, STRAIGHT, 0)
                self.homing = False
                self.t_step = obs.time_s
        if self.done:
            return Gears(0, STRAIGHT, 0)
        g, hold = self.steps[self.k]
        if self.t_step is None:
            self.t_step = obs.time_s
        if obs.time_s - self.t_step >= hold:
            self.k += 1
            self.t_step = obs.time_s
            self.homing = self._homes_before(self.k)
            return self._gears(obs)
        return g

    def step(self, obs: Observation) -> Decision:
        g = self._gears(obs)
        mine = [i == self.fish for i in range(len(obs.fish))]
        return unplanned(
            obs,
            self.config.comfortable_radius,
            [self._command(g) if m else STOP for m in mine],
            ["gear sequence" if m else "held stopped" for m in mine],
        )

    def preview(self, obs: Observation) -> Decision:
        return self.step(obs)


def swim(  # noqa: PLR0913
    world,  # noqa: ANN001 (a World)
    config: Config,
    fish: int,
    steps: list[tuple[Gears, float]],
    path: Path,
    seed: int,
    home: bool = True,
) -> Path:
    """One log of ``steps`` for ``fish``: the other fish and the box parked in corners."""
    L, W = config.tank.length_m, config.tank.width_m
    me, other = Pose(0.3 * L, 0.5 * W, 0.0), Pose(L - 0.3, 0.3, math.pi / 2.0)
    scenario = Scenario(
        name=f"fit-fish{fish}",
        box=Pose(0.35, W - 0.3, 0.0),
        goal=(L - 0.5, W - 0.5),
        fish=(me, other) if fish == 0 else (other, me),
    )
    ctl = GearSequence(config, fish, steps, home=home)
    episode = Episode(world, ctl, config, log_path=path)
    episode.reset(scenario, seed)
    while not ctl.done and episode.control() is not None:
        episode.advance(episode.period_s)
    episode.close()
    assert ctl.done, "the gear sequence did not finish before the time limit"
    return path


@pytest.fixture(scope="module")
def sim_case(tmp_path_factory: pytest.TempPathFactory) -> tuple[Config, Config, list[Path]]:
    """(the starting model, the truth, one log per fish)."""
    start = big_tank(Config())
    true = true_config(start)
    assert true.sim.position_noise_m > 0 and true.sim.drop_probability > 0
    folder = tmp_path_factory.mktemp("fit")
    logs = [
        swim(SimWorld(true, seed=10 + i), true, i, full_plan(), folder / f"fish{i}.jsonl", 10 + i)
        for i in (0, 1)
    ]
    return start, true, logs


@pytest.fixture(scope="module")
def sim_fit(sim_case: tuple[Config, Config, list[Path]]) -> FitResult:
    start, _, logs = sim_case
    return fit_logs(logs, base=start)


@pytest.fixture(scope="module")
def sim_validation(sim_case: tuple[Config, Config, list[Path]], sim_fit: FitResult) -> Validation:
    start, _, logs = sim_case
    return validate(logs, sim_fit.config(start), start, stride_s=10.0)


def check_recovery(fit, true: FishConfig, *, min_speed: int, min_turn: int) -> None:  # noqa: ANN001
    speed = [(g, v) for g, v in enumerate(fit.speed_table_mm_s) if v is not None and g > 0]
    turn = [(g, v) for g, v in enumerate(fit.turn_table_rad_s) if v is not None and g != STRAIGHT]
    assert len(speed) >= min_speed and len(turn) >= min_turn, (speed, turn)
    for g, v in speed:
        assert v == pytest.approx(true.speed_table_mm_s[g], rel=0.05), f"speed gear {g}"
    for g, v in turn:
        assert v == pytest.approx(true.turn_table_rad_s[g], rel=0.10), f"direction gear {g}"
    assert fit.speed_tau_s == pytest.approx(true.speed_tau_s, rel=0.20)
    assert fit.turn_tau_s == pytest.approx(true.turn_tau_s, rel=0.20)
    if fit.sharp_turn_factor is not None:
        assert fit.sharp_turn_factor == pytest.approx(true.sharp_turn_factor, rel=0.10)


def _recovers_both_fish_from_noisy_simulated_logs(
    sim_case: tuple[Config, Config, list[Path]], sim_fit: FitResult
) -> None:
    start, true, _ = sim_case
    assert [f.index for f in sim_fit.fish] == [0, 1]
    for f in sim_fit.fish:
        # every gear was held: all 15 speed gears, all 14 turning direction gears
        check_recovery(f, true.fish_for(f.index), min_speed=15, min_turn=14)
        assert f.sharp_turn_factor is not None
        # and the start was far off: the fit moved every value it recovered
        s = start.fish_for(f.index)
        assert f.speed_tau_s is not None and f.turn_tau_s is not None
        assert abs(f.speed_tau_s - s.speed_tau_s) > 0.25 * s.speed_tau_s
        # every fitted value has a finite, positive uncertainty
        u = f.uncertainty
        for g, v in enumerate(f.speed_table_mm_s):
            if v is not None and g > 0:
                assert 0.0 < u["speed_table_mm_s"][g] < math.inf
        assert 0.0 < u["speed_tau_s"] < math.inf and 0.0 < u["turn_tau_s"] < math.inf
    # the two fish came out different, as they are
    f0, f1 = sim_fit.fish
    assert f0.sharp_turn_factor > f1.sharp_turn_factor + 0.2  # type: ignore[operator]


def _fitted_config_holds_each_fish_its_own_model(
    sim_case: tuple[Config, Config, list[Path]], sim_fit: FitResult
) -> None:
    start, true, _ = sim_case
    fitted = sim_fit.config(start)
    for i in (0, 1):
        m, t = fitted.fish_for(i), true.fish_for(i)
        assert m.speed_tau_s == pytest.approx(t.speed_tau_s, rel=0.2)
        assert np.allclose(m.turn_table_rad_s, t.turn_table_rad_s, rtol=0.1, atol=1e-3)
    assert fitted.fish.speed_table_mm_s == start.fish.speed_table_mm_s  # the shared model kept
    assert fitted.fish_for(0).speed_table_mm_s != fitted.fish_for(1).speed_table_mm_s


def _json_has_the_documented_shape(sim_fit: FitResult) -> None:
    d = json.loads(json.dumps(sim_fit.to_json()))
    assert set(d) == {"fish"} and set(d["fish"]) == {"0", "1"}
    keys = {
        "speed_table_mm_s",
        "turn_table_rad_s",
        "sharp_turn_factor",
        "speed_tau_s",
        "turn_tau_s",
    }
    for f in d["fish"].values():
        assert keys | {"uncertainty", "visited"} <= set(f)
        assert len(f["speed_table_mm_s"]) == 16 and len(f["turn_table_rad_s"]) == 15
        assert keys <= set(f["uncertainty"])
        assert f["speed_table_mm_s"][0] == 0.0 and f["turn_table_rad_s"][STRAIGHT] == 0.0


def _fitted_model_replays_the_logs_closer_than_the_start(sim_validation: Validation) -> None:
    assert [f.index for f in sim_validation.fish] == [0, 1]
    for fv in sim_validation.fish:
        assert len(fv.windows) >= 15
        for h in ("2", "5", "10"):
            fitted, start = fv.errors["fitted"][h], fv.errors["start"][h]
            assert fitted["windows"] >= 8
            for key in ("position_m", "heading_deg"):
                assert fitted[key]["median"] < start[key]["median"], (fv.index, h, key)
                assert fitted[key]["p90"] < start[key]["p90"], (fv.index, h, key)
        # the paths a plot overlays: recorded and both replays at the same times
        w = fv.windows[0]
        assert w.recorded.shape == w.fitted.shape == w.start_model.shape == (len(w.times), 3)
        assert w.fitted[0, :2] == pytest.approx(w.recorded[0, :2], abs=1e-3)
    assert json.loads(json.dumps(sim_validation.to_json()))["horizons_s"] == [2.0, 5.0, 10.0]


def _validation_png_overlays_the_paths(sim_validation: Validation, tmp_path: Path) -> None:
    from trials.plot import plot_validation

    out = plot_validation(sim_validation, BIG_TANK, tmp_path / "fit.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_fit_through_the_hardware_chain(tmp_path: Path) -> None:
    """Rendered images -> the real vision -> the log -> the fit: a shorter sequence in
    the lab's tank (speed steps, turns both ways, sharp turns), recovered as well."""
    from hw.hil import HilWorld

    start = Config()
    true = true_config(start)
    world = HilWorld(true, seed=5)
    steps = (
        [(Gears(s, STRAIGHT, 0), 6.0) for s in (2, 5, 8)]
        + [(Gears(0, STRAIGHT, 0), 6.0)]
        + [(Gears(4, d, 0), 6.0) for d in (0, 3, 11, 14)]
        + [(Gears(4, d, 1), 5.0) for d in (0, 14)]
        + [(Gears(0, STRAIGHT, 0), 5.0)]
    )
    try:
        log = swim(world, world.config, 0, steps, tmp_path / "hil.jsonl", 5)
    finally:
        world.close()
    result = fit_logs([log], base=start)
    assert [f.index for f in result.fish] == [0]  # fish 1 was held stopped
    assert "no commands" in result.skipped[1]
    check_recovery(result.fish[0], true.fish_for(0), min_speed=3, min_turn=4)


def test_ground_truth_fit_validate_and_write(
    sim_case: tuple[Config, Config, list[Path]],
    sim_fit: FitResult,
    sim_validation: Validation,
    tmp_path: Path,
) -> None:
    """One test over the one expensive fixture (so that two xdist workers do not both
    build it): recovery, the config it makes, the JSON, the open-loop check, the PNG,
    writing it into a config file."""
    _recovers_both_fish_from_noisy_simulated_logs(sim_case, sim_fit)
    _fitted_config_holds_each_fish_its_own_model(sim_case, sim_fit)
    _json_has_the_documented_shape(sim_fit)
    _fitted_model_replays_the_logs_closer_than_the_start(sim_validation)
    _validation_png_overlays_the_paths(sim_validation, tmp_path)
    _write_fit_merges_into_a_config_file_keeping_the_rest(sim_case, sim_fit, tmp_path)


# ------------------------------------------------------------------------ refusals


def _short_log(
    tmp_path: Path, name: str, steps: list[tuple[Gears, float]], config: Config | None = None
) -> Path:
    """A few seconds from the middle of the tank, no homing: just these gears."""
    config = config or Config()
    world = SimWorld(config, seed=1)
    return swim(world, config, 0, steps, tmp_path / name, 1, home=False)


def test_refuses_a_log_without_commands(tmp_path: Path) -> None:
    log = _short_log(tmp_path, "stopped.jsonl", [(Gears(0, STRAIGHT, 0), 3.0)])
    with pytest.raises(FitError, match=r"stopped\.jsonl: no commands") as e:
        fit_logs([log])
    assert "\n" not in str(e.value)


def test_refuses_one_gear_only(tmp_path: Path) -> None:
    log = _short_log(tmp_path, "one.jsonl", [(Gears(1, STRAIGHT, 0), 3.0)])
    with pytest.raises(FitError, match=r"one\.jsonl: one gear only \(1, 7, 0\)") as e:
        fit_logs([log], fish=0)
    assert "\n" not in str(e.value)


def test_refuses_a_truncated_log(tmp_path: Path) -> None:
    log = _short_log(tmp_path, "full.jsonl", [(Gears(3, STRAIGHT, 0), 2.0)])
    lines = log.read_bytes().splitlines(keepends=True)
    cut = tmp_path / "cut.jsonl"
    cut.write_bytes(lines[0][: len(lines[0]) // 2])  # killed while writing the header
    with pytest.raises(FitError, match=r"cut\.jsonl:1: not a boxfish trial log") as e:
        fit_logs([cut])
    assert "\n" not in str(e.value)
    after = tmp_path / "after.jsonl"
    after.write_bytes(lines[0] + lines[1][:20])  # killed in the first tick
    with pytest.raises(FitError, match=r"after\.jsonl: no ticks.*incomplete") as e:
        fit_logs([after])
    assert "\n" not in str(e.value)


def test_refuses_logs_of_another_tank(tmp_path: Path) -> None:
    log = _short_log(tmp_path, "big.jsonl", [(Gears(3, STRAIGHT, 0), 2.0)], big_tank(Config()))
    with pytest.raises(
        FitError, match=r"big\.jsonl: recorded in a 8 x 6 m tank, not the config's 3\.2 x 2\.2 m"
    ):
        fit_logs([log])
    small = _short_log(tmp_path, "small.jsonl", [(Gears(3, STRAIGHT, 0), 2.0)])
    with pytest.raises(FitError, match=r"big\.jsonl: recorded in a 8 x 6 m tank"):
        fit_logs([small, log])  # and two logs of different tanks


def test_refuses_a_log_that_cannot_be_read(tmp_path: Path) -> None:
    bad = tmp_path / "bad.jsonl"
    bad.write_text("not json\n")
    with pytest.raises(FitError, match=r"bad\.jsonl:1: "):
        fit_logs([bad])
    with pytest.raises(FitError, match=r"missing\.jsonl: no such file"):
        fit_logs([tmp_path / "missing.jsonl"])


# -------------------------------------------------------------------- writing it


def _write_fit_merges_into_a_config_file_keeping_the_rest(
    sim_case: tuple[Config, Config, list[Path]], sim_fit: FitResult, tmp_path: Path
) -> None:
    from core.config import load_config

    start, true, _ = sim_case
    lab = tmp_path / "lab.toml"
    lab.write_text('[tank]\nlength_m = 8.0\nwidth_m = 6.0\n\n[radio]\nport = "loop://"\n')
    written = write_fit(sim_fit, lab, Config())
    text = lab.read_text()
    assert 'port = "loop://"' in text and "[fish.0]" in text and "[fish.1]" in text
    back = load_config(lab)
    assert back == written and back.radio.port == "loop://"
    for i in (0, 1):
        assert back.fish_for(i).turn_tau_s == pytest.approx(true.fish_for(i).turn_tau_s, rel=0.2)
    # a broken file is refused, not overwritten
    lab.write_text("[fish]\nspeed_tau_s = -1\n")
    with pytest.raises(ConfigError, match="speed_tau_s"):
        write_fit(sim_fit, lab, Config())
    assert lab.read_text() == "[fish]\nspeed_tau_s = -1\n"


def test_a_lag_no_gear_excited_is_null_and_the_config_keeps_the_start(tmp_path: Path) -> None:
    steps = [
        (Gears(3, STRAIGHT, 0), 4.0),
        (Gears(6, STRAIGHT, 0), 4.0),
        (Gears(0, STRAIGHT, 0), 4.0),
    ]
    log = _short_log(tmp_path, "straight.jsonl", steps)
    result = fit_logs([log], fish=0)
    (f,) = result.fish
    assert f.speed_tau_s is not None and f.turn_tau_s is None  # straight only: no turn lag
    assert f.sharp_turn_factor is None
    assert all(v is None for g, v in enumerate(f.turn_table_rad_s) if g != STRAIGHT)
    assert f.speed_table_mm_s[3] is not None and f.speed_table_mm_s[1] is None
    d = result.to_json()["fish"]["0"]
    assert d["turn_tau_s"] is None and d["uncertainty"]["turn_tau_s"] is None
    fitted = result.config(Config())
    assert fitted.fish.turn_tau_s == Config().fish.turn_tau_s
    assert fitted.fish.turn_table_rad_s == Config().fish.turn_table_rad_s
