"""Camera capture in its own thread, keeping only the newest frame.

A control loop at 10 Hz must never process a queue of stale frames from a 25 Hz camera:
the capture thread grabs continuously and overwrites one slot (frame, capture time,
frame number); readers take the newest. A failing source (unplugged camera, dropped
stream, end of a video file) is reopened after a pause, and :attr:`Capture.status`
says so.

Sources: a device index (``0`` or ``"0"``), a stream URL or a video file (through
``cv2.VideoCapture``), or a callable returning a frame (the hardware-in-the-loop run's
rendered camera).
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from hw.radio import HardwareError

__all__ = ["Capture", "Frame", "FrameSource"]

FrameSource = Callable[[], np.ndarray | tuple[np.ndarray, float] | None]
"""A callable camera: returns an image, ``(image, capture_time_s)``, or None when no
frame is ready (it may block a little while waiting for one); raising means failure."""


@dataclass(frozen=True, eq=False, slots=True)
class Frame:
    """One captured image.

    Attributes:
        image: BGR uint8, read-only.
        time_s: capture time [s]: ``time.monotonic()`` at grab, or the time a callable
            source supplied (a simulated camera's clock).
        number: frame number since the capture started (1, 2, ...).
        received_s: ``time.monotonic()`` when the frame was grabbed [s], whatever the
            source's clock; frame-to-radio latency is measured from here.
    """

    image: np.ndarray
    time_s: float
    number: int
    received_s: float


def _parse_source(source: str | int) -> str | int:
    if isinstance(source, str) and source.strip().isdigit():
        return int(source.strip())
    return source


class Capture:
    """Grabs frames from ``source`` on a background thread.

    Args:
        source: device index, URL, video file path, or a :data:`FrameSource` callable.
        reconnect_s: pause before reopening a failed source [s].
        pace_files: play a video file at its own frame rate (as a camera would)
            instead of as fast as it decodes.
    """

    def __init__(
        self,
        source: str | int | FrameSource,
        *,
        reconnect_s: float = 1.0,
        pace_files: bool = True,
    ) -> None:
        self._source = source if callable(source) else _parse_source(source)
        self._reconnect_s = reconnect_s
        self._pace = pace_files
        self._cond = threading.Condition()
        self._latest: Frame | None = None
        self._number = 0
        self._status = "not started"
        self._failures = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._cap: Any = None

    @property
    def source_name(self) -> str:
        return "callable" if callable(self._source) else str(self._source)

    # ----------------------------------------------------------------- lifecycle
    def start(self) -> Capture:
        """Open the source and start grabbing; returns self.

        Raises:
            HardwareError: a camera/URL/file that cannot be opened, naming it.
        """
        if self._thread is not None:
            return self
        if not callable(self._source):
            self._cap = self._open()
            if self._cap is None:
                raise HardwareError(f"cannot open camera source {self._source!r}")
        self._set_status("running")
        self._thread = threading.Thread(target=self._run, name="boxfish-capture", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop reading and release the source.

        The reader thread owns the source once started and releases it as it ends:
        releasing it from here while the thread is still inside ``read()`` aborts the
        process in FFmpeg (seen as "Fatal Python error: Aborted" in a test run). A read
        that has not returned within the join leaves the release to the thread.
        """
        self._stop.set()
        thread = self._thread
        if thread is not None:
            thread.join(timeout=2.0)
            self._thread = None
        elif self._cap is not None:
            self._cap.release()
            self._cap = None
        self._set_status("closed")
        with self._cond:
            self._cond.notify_all()

    def __enter__(self) -> Capture:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------- readers
    @property
    def status(self) -> str:
        """``"running"``, or what went wrong and that it is reconnecting."""
        with self._cond:
            return self._status

    @property
    def failures(self) -> int:
        """Times the source failed and was reopened."""
        with self._cond:
            return self._failures

    def latest(self) -> Frame | None:
        """The newest frame, or None before the first."""
        with self._cond:
            return self._latest

    def wait_for(self, number: int, timeout_s: float) -> Frame | None:
        """Block until a frame numbered ``number`` or later exists; return the newest
        (None on timeout)."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._latest is None or self._latest.number < number:
                left = deadline - time.monotonic()
                if left <= 0 or self._stop.is_set():
                    return None
                self._cond.wait(left)
            return self._latest

    # -------------------------------------------------------------------- thread
    def _set_status(self, status: str) -> None:
        with self._cond:
            self._status = status

    def _open(self) -> Any:
        cap = cv2.VideoCapture(self._source)  # type: ignore[arg-type]
        if not cap.isOpened():
            cap.release()
            return None
        return cap

    def _publish(self, image: np.ndarray, time_s: float | None) -> None:
        now = time.monotonic()
        image.setflags(write=False)
        with self._cond:
            self._number += 1
            self._latest = Frame(image, now if time_s is None else time_s, self._number, now)
            self._cond.notify_all()

    def _fail(self, why: str) -> None:
        with self._cond:
            self._failures += 1
            self._status = (
                f"camera {self.source_name}: {why}; reconnecting in {self._reconnect_s:g} s"
            )
        if self._cap is not None:
            self._cap.release()
            self._cap = None
        self._stop.wait(self._reconnect_s)

    def _run(self) -> None:
        try:
            self._read_until_stopped()
        finally:
            if self._cap is not None:  # the thread owns the source: see close()
                self._cap.release()
                self._cap = None

    def _read_until_stopped(self) -> None:
        src = self._source
        if callable(src):
            while not self._stop.is_set():
                try:
                    out = src()
                except Exception as e:  # a failing source must not kill the thread
                    self._fail(f"source failed ({e})")
                    continue
                if out is None:
                    continue
                image, t = out if isinstance(out, tuple) else (out, None)
                self._publish(image, t)
                if self.status != "running":
                    self._set_status("running")
            return
        period = 0.0
        next_t = time.monotonic()
        while not self._stop.is_set():
            if self._cap is None:
                self._cap = self._open()
                if self._cap is None:
                    self._fail("cannot open")
                    continue
                self._set_status("running")
            # pace only files: a live stream or camera already delivers at its own rate,
            # and sleeping after its reads would let frames queue up in its buffer
            if self._pace and isinstance(src, str) and period == 0.0 and os.path.isfile(src):
                fps = float(self._cap.get(cv2.CAP_PROP_FPS) or 0.0)
                period = 1.0 / fps if 0 < fps < 1000 else 0.0
            ok, image = self._cap.read()
            if not ok or image is None:
                self._fail("read failed (unplugged, stream dropped or end of file)")
                continue
            self._publish(image, None)
            if period > 0.0:
                next_t = max(next_t + period, time.monotonic() - period)
                self._stop.wait(max(0.0, next_t - time.monotonic()))
