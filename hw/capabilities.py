"""Optional capabilities of the hardware worlds, as small protocols (no device imports).

:class:`HasCamera` is a world seen through the tank's camera and vision code (the tank
and the hardware-in-the-loop world). It lives here rather than in :mod:`hw.tank` so
that testing a world for it does not import OpenCV. The capabilities every kind of
world may have (truth, posing by hand, wall contacts, a latched stop) are in
:mod:`core.world`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

if TYPE_CHECKING:
    from hw.tank import TankWorld

__all__ = ["HasCamera"]


@runtime_checkable
class HasCamera(Protocol):
    """A world whose ``camera`` gives the live image, the detections, the calibration
    and the vision settings in force, and retunes them (:class:`hw.tank.TankWorld`)."""

    @property
    def camera(self) -> TankWorld: ...
