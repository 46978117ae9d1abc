"""A trial through the whole hardware chain, without the tank.

:func:`run_hil_trial` runs one :class:`trials.episode.Episode` on a
:class:`hw.hil.HilWorld` — simulator, rendered overhead image, the real vision code,
the controller, radio frames over a pseudo-terminal, the fish emulator — and reports
the trial's metrics with the chain's own figures (:class:`HilResult`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

from core.config import Config
from core.world import Scenario
from hw.faults import Fault
from hw.hil import HilWorld
from trials.episode import run_trial
from trials.results import TrialResult

__all__ = ["HilResult", "run_hil_trial"]


@dataclass(frozen=True)
class HilResult:
    """A hardware-in-the-loop trial: the trial's metrics plus the chain's own.

    Attributes:
        trial: the same metrics as a simulated trial.
        vision_error_mm: median distance between detections and the true poses [mm].
        vision_heading_error_deg: median heading error of the detections [deg].
        frame_to_radio_ms: capture -> radio write latency, p50 and p99 [ms].
        vision_ms: detection time per frame, p50 and p99 [ms].
        malformed_frames: frames the emulator rejected.
        radio_frames: good frames the emulator decoded.
        frames: camera frames rendered and processed.
        mode: vision mode (``aruco`` or ``colour``).
    """

    trial: TrialResult
    vision_error_mm: float
    vision_heading_error_deg: float
    frame_to_radio_ms: dict[str, float]
    vision_ms: dict[str, float]
    malformed_frames: int
    radio_frames: int
    frames: int
    mode: str

    @property
    def success(self) -> bool:
        return self.trial.success

    def to_json(self) -> dict[str, Any]:
        """The trial's JSON plus ``hil``, ``vision_error_mm``, ``frame_to_radio_ms``,
        ``malformed_frames`` and the other chain figures."""
        return {
            **self.trial.to_json(),
            "hil": True,
            "vision_mode": self.mode,
            "vision_error_mm": self.vision_error_mm,
            "vision_heading_error_deg": self.vision_heading_error_deg,
            "frame_to_radio_ms": dict(self.frame_to_radio_ms),
            "vision_ms": dict(self.vision_ms),
            "malformed_frames": self.malformed_frames,
            "radio_frames": self.radio_frames,
            "camera_frames": self.frames,
        }


def run_hil_trial(
    config: Config,
    scenario: Scenario,
    seed: int = 0,
    *,
    time_limit_s: float | None = None,
    mode: Literal["aruco", "colour"] | None = None,
    log_path: str | None = None,
    record_trace: bool = False,
    faults: Sequence[Fault] = (),
) -> HilResult:
    """One trial through the whole hardware chain (see the module docstring).

    Args:
        config: the configuration.
        scenario: the starting layout.
        seed: seeds the simulator and the camera noise.
        time_limit_s: simulated time limit [s]; default ``config.episode.time_limit_s``.
        mode: vision mode; default ``config.vision.mode``.
        log_path: JSON-lines log of every tick, as for simulated trials.
        record_trace: keep the poses for :func:`trials.plot.plot_trial`.
        faults: inject these between the hardware world and the controller
            (:class:`hw.faults.FaultyWorld`): what the controller observes and the
            commands that reach the radio; the stop commands go out as radio frames.
    """
    world = HilWorld(config, seed=seed, mode=mode)
    try:
        result = run_trial(
            world.config,
            scenario,
            seed=seed,
            world=world,
            time_limit_s=time_limit_s,
            log_path=log_path,
            record_trace=record_trace,
            faults=faults,
        )
        fig = world.figures()
    finally:
        world.close()
    return HilResult(
        trial=result,
        vision_error_mm=fig["vision_error_mm"],
        vision_heading_error_deg=fig["vision_heading_error_deg"],
        frame_to_radio_ms=fig["frame_to_radio_ms"],
        vision_ms=fig["vision_ms"],
        malformed_frames=fig["malformed_frames"],
        radio_frames=fig["radio_frames"],
        frames=fig["frames"],
        mode=world.config.vision.mode,
    )
