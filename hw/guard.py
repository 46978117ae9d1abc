"""The staleness rule every world is held to: stop the fish before what the controller
sees is older than ``radio.watchdog_s``.

:class:`ObservationGuard` follows the observations an episode decides on and says,
through :class:`hw.radio.Watchdog`, when every fish must stop:

- the newest *fresh* frame is too old: a frame is fresh when its frame number moved on,
  so a camera that goes dark (the last frame handed back again, with its capture time)
  and one that freezes (the same frame re-stamped with a fresh time) are both caught;
- a fish has not been seen (a detection with confidence > 0) for too long.

"Too old" is judged one control period ahead: the fish are stopped at the last check at
which the data is still younger than ``timeout_s``, if by the next check it would be
older. So stop commands go out *within* ``timeout_s`` of the fault (the last fresh frame,
the last sighting), not one period after it. Pure: the time comes in as an argument.
"""

from __future__ import annotations

from core.world import Observation
from hw.radio import Watchdog

__all__ = ["ObservationGuard"]


class ObservationGuard:
    """Decides from the observations alone when the fish must stop.

    Args:
        timeout_s: the promise: the oldest data the fish may move on [s]
            (``radio.watchdog_s``).
        period_s: time between two checks [s] (the control period); the check looks that
            far ahead.

    Raises:
        ValueError: ``timeout_s`` not > 0 or ``period_s`` negative.
    """

    def __init__(self, timeout_s: float, period_s: float) -> None:
        if not period_s >= 0.0:
            raise ValueError(f"guard period must be >= 0 s, got {period_s!r}")
        self._watchdog = Watchdog(timeout_s)
        self._period_s = period_s
        self._frame: int | None = None
        self._fresh_s: float | None = None
        self._seen_s: list[float] = []

    @property
    def timeout_s(self) -> float:
        return self._watchdog.timeout_s

    @property
    def reason(self) -> str:
        """Why the fish must stop ("" when they may move), from the last check."""
        return self._watchdog.reason

    def reset(self, obs: Observation) -> None:
        """Start over at ``obs`` (the episode's first observation): every fish counts as
        seen at its capture time, so a detection dropped in the first frame is no fault."""
        self._frame = obs.frame
        self._fresh_s = obs.time_s
        self._seen_s = [obs.time_s] * len(obs.fish)

    def check(self, now_s: float, obs: Observation) -> str:
        """Fold in ``obs`` (the observation decided on at ``now_s``) and judge.

        Args:
            now_s: the world's time now [s], the clock of ``obs.time_s``.
            obs: the observation the controller decides on now.

        Returns:
            The stop reason, or "" when the fish may move.
        """
        if self._fresh_s is None or len(self._seen_s) != len(obs.fish):
            self.reset(obs)
        elif obs.frame != self._frame:
            self._frame = obs.frame
            self._fresh_s = obs.time_s
            for i, f in enumerate(obs.fish):
                if f is not None and f.confidence > 0.0:
                    self._seen_s[i] = obs.time_s
        ahead = now_s + self._period_s
        limit = self._watchdog.timeout_s
        unseen = [i for i, s in enumerate(self._seen_s) if ahead - s > limit]
        reason = self._watchdog.check(ahead, last_observation_s=self._fresh_s, lost_fish=unseen)
        return reason
