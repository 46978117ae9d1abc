"""A fish emulator: radio frames in on a serial port, simulated fish swimming out.

It stands where the fish's radio receiver would: it reads bytes from a port (a pty, a
USB serial adapter, ``loop://``), decodes frames with the same codec the radio writes
(counting and ignoring malformed ones), and hands each fish's gears to a
:class:`hw.sim.world.SimWorld`. A fish keeps its last gears until the next frame for it,
as the real fish do.

It keeps the receive rules docs/radio.md sets for fish firmware (:class:`SeqWindow`):
frames for a fish id not in ``radio.fish_ids`` (nor 255) are ignored; a frame whose
sequence number is not 1..``SEQ_WINDOW`` ahead of the last one accepted for its id
(a duplicate, a replay, an old or out-of-order frame, or noise) is dropped, except
that a stop frame is always obeyed, and the window resynchronises on the first frame
after ``RESYNC_SILENCE_S`` of silence or on ``RESYNC_RUN`` frames in a row that follow
each other outside it (a sender that restarted its count).

:func:`open_pty` makes a pseudo-terminal pair whose slave path the radio opens; the
emulator reads the master end.
"""

from __future__ import annotations

import errno
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from core.config import Config
from core.world import MotionCommand
from hw.gears import STOP_GEARS, Gears, steady_values
from hw.radio import ALL_FISH, FrameCodec, RadioFrame, codec_for

__all__ = [
    "RESYNC_RUN",
    "RESYNC_SILENCE_S",
    "SEQ_WINDOW",
    "EmulatorStats",
    "FishEmulator",
    "PtyMaster",
    "ReadablePort",
    "SeqWindow",
    "open_pty",
]

SEQ_WINDOW = 64
"""A frame is fresh if its seq is 1..SEQ_WINDOW ahead (mod 256) of the last accepted one:
up to 63 frames may be lost in a row, and a quarter of the seq space is ever fresh."""
RESYNC_SILENCE_S = 1.0
"""After this long without a frame for an id the next frame is accepted whatever its seq
[s] (twice the default watchdog: after a pause this long the sender may have restarted;
a frame that is in the window is accepted anyway)."""
RESYNC_RUN = 3
"""This many frames in a row outside the window, each seq one more than the last, move
the window to them (the last is accepted): a sender restarted without a pause."""


class ReadablePort(Protocol):
    def read(self, size: int = 1) -> bytes:
        """Up to ``size`` bytes that are available now (never blocks long)."""
        ...


class PtyMaster:
    """The master end of a pty as a non-blocking :class:`ReadablePort`.

    Reading while no process holds the slave open gives EIO on Linux; that is "no data
    yet", not an error (the radio may be reconnecting).
    """

    def __init__(self, master_fd: int, slave_fd: int | None = None) -> None:
        self._fd = master_fd
        self._slave = slave_fd
        os.set_blocking(master_fd, False)

    @property
    def fd(self) -> int:
        return self._fd

    def read(self, size: int = 1) -> bytes:
        try:
            return os.read(self._fd, size)
        except BlockingIOError:
            return b""
        except OSError as e:
            if e.errno == errno.EIO:
                return b""
            raise

    def close(self) -> None:
        for fd in (self._fd, self._slave):
            if fd is None:
                continue
            try:
                os.close(fd)
            except OSError:
                pass


def open_pty() -> tuple[PtyMaster, str]:
    """A new pty pair: the master as a port to read, and the slave's path for the radio.

    The slave descriptor stays open inside the returned master so the pair survives the
    radio closing and reopening the slave.
    """
    master, slave = os.openpty()
    return PtyMaster(master, slave), os.ttyname(slave)


@dataclass(frozen=True, slots=True)
class EmulatorStats:
    """What the emulator has seen.

    Attributes:
        frames: good frames decoded.
        malformed: frames with a header but a bad checksum or field (ignored).
        skipped_bytes: bytes outside any frame.
        unknown_fish: good frames for a fish id not in ``radio.fish_ids`` (ignored).
        missed: frames missing from each fish's sequence (gaps in seq numbers).
        gears: each fish's current gears.
        stale: good frames dropped by the sequence window (duplicate, replayed, old,
            out of order); stop frames are obeyed and not counted here.
        resyncs: times a window moved to a sender's new count (silence or a run).
    """

    frames: int
    malformed: int
    skipped_bytes: int
    unknown_fish: int
    missed: tuple[int, ...]
    gears: tuple[Gears, ...]
    stale: int = 0
    resyncs: int = 0


class SeqWindow:
    """The sequence-number rule for one fish id (pure: time comes in as an argument).

    Args:
        window: how far ahead (mod 256) a fresh seq may be, 1-255.
        resync_silence_s: silence [s] after which any seq is accepted.
        resync_run: frames in a row, consecutive among themselves but outside the window,
            that move it.
    """

    def __init__(
        self,
        window: int = SEQ_WINDOW,
        resync_silence_s: float = RESYNC_SILENCE_S,
        resync_run: int = RESYNC_RUN,
    ) -> None:
        if not 1 <= window <= 255:
            raise ValueError("sequence window must be 1-255")
        self._window = window
        self._silence_s = resync_silence_s
        self._run_needed = resync_run
        self._last: int | None = None
        self._last_s = 0.0
        self._run: list[int] = []
        self.missed = 0
        self.resyncs = 0

    def accept(self, seq: int, now_s: float) -> bool:
        """Whether a frame with ``seq`` arriving at ``now_s`` [s] is fresh; updates the
        window if it is."""
        last = self._last
        if last is None:
            return self._take(seq, now_s, resync=False)
        ahead = (seq - last) % 256
        if 1 <= ahead <= self._window:
            self.missed += ahead - 1
            return self._take(seq, now_s, resync=False)
        if now_s - self._last_s >= self._silence_s:
            return self._take(seq, now_s, resync=True)
        if self._run and (seq - self._run[-1]) % 256 == 1:
            self._run.append(seq)
        else:
            self._run = [seq]
        if len(self._run) >= self._run_needed:
            return self._take(seq, now_s, resync=True)
        return False

    def _take(self, seq: int, now_s: float, *, resync: bool) -> bool:
        self._last, self._last_s, self._run = seq, now_s, []
        self.resyncs += resync
        return True


class FishEmulator:
    """Decodes radio frames from ``port`` and drives the fish of ``world`` with them.

    Args:
        config: ``radio.fish_ids`` (frame id -> fish index) and the fish tables.
        world: the simulator (``act`` is fed each fish's gears' steady values, which
            ``to_gears`` maps back to the same gears).
        port: where the bytes come from.
        codec: frame format; default the one ``config.radio.codec`` names.
        clock: monotonic time source [s] for the windows' silence rule.
    """

    def __init__(
        self,
        config: Config,
        world: Any,
        port: ReadablePort,
        *,
        codec: FrameCodec | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._config = config
        self._world = world
        self._port = port
        self._decoder = (codec if codec is not None else codec_for(config.radio)).decoder()
        self._clock = clock
        self._index = {fid: i for i, fid in enumerate(config.radio.fish_ids)}
        n = len(config.radio.fish_ids)
        self._gears: list[Gears] = [STOP_GEARS] * n
        # one window per id the radio numbers separately: each fish's, and 255's
        self._windows = {fid: SeqWindow() for fid in (*config.radio.fish_ids, ALL_FISH)}
        self._unknown = 0
        self._stale = 0

    @property
    def stats(self) -> EmulatorStats:
        dec = self._decoder
        return EmulatorStats(
            frames=getattr(dec, "frames", 0),
            malformed=dec.malformed,
            skipped_bytes=getattr(dec, "skipped_bytes", 0),
            unknown_fish=self._unknown,
            missed=tuple(self._windows[fid].missed for fid in self._config.radio.fish_ids),
            gears=tuple(self._gears),
            stale=self._stale,
            resyncs=sum(w.resyncs for w in self._windows.values()),
        )

    @property
    def gears(self) -> tuple[Gears, ...]:
        return tuple(self._gears)

    def poll(self) -> list[RadioFrame]:
        """Read everything available, apply it, and return the good frames."""
        frames: list[RadioFrame] = []
        while True:
            data = self._port.read(4096)
            if not data:
                break
            frames.extend(self._decoder.feed(data))
        if frames:
            self.apply(frames)
        return frames

    def apply(self, frames: Sequence[RadioFrame]) -> None:
        """Update each addressed fish's gears (the last frame for a fish wins) and pass
        them to the world, keeping the receive rules (module docstring).

        A stop frame (:data:`hw.gears.STOP_GEARS`) is obeyed even outside the window:
        obeying a stale stop costs at most one tick of stopping, ignoring a real one (a
        restarted radio's stop burst, whose count starts again at 0) would leave a fish
        swimming. It still moves the window only as any frame would.
        """
        changed = False
        now_s = self._clock()
        for fr in frames:
            window = self._windows.get(fr.fish_id)
            if window is None:
                self._unknown += 1
                continue
            fresh = window.accept(fr.seq, now_s)
            if not fresh and fr.gears != STOP_GEARS:
                self._stale += 1
                continue
            if fr.fish_id == ALL_FISH:
                targets: Sequence[int] = range(len(self._gears))
            else:
                targets = (self._index[fr.fish_id],)
            for i in targets:
                if self._gears[i] != fr.gears:
                    self._gears[i] = fr.gears
                    changed = True
        if changed:
            cfg = self._config
            self._world.act(
                [
                    MotionCommand(*steady_values(g, cfg.fish_for(i)))
                    for i, g in enumerate(self._gears)
                ]
            )
