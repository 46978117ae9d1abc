"""A fish emulator: radio frames in on a serial port, simulated fish swimming out.

It stands where the fish's radio receiver would: it reads bytes from a port (a pty, a
USB serial adapter, ``loop://``), decodes frames with the same codec the radio writes
(counting and ignoring malformed ones), and hands each fish's gears to a
:class:`hw.sim.world.SimWorld`. A fish keeps its last gears until the next frame for it,
as the real fish do.

:func:`open_pty` makes a pseudo-terminal pair whose slave path the radio opens; the
emulator reads the master end.
"""

from __future__ import annotations

import errno
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from core.config import Config
from core.world import MotionCommand
from hw.gears import STOP_GEARS, Gears, steady_values
from hw.radio import ALL_FISH, DefaultCodec, FrameCodec, RadioFrame

__all__ = ["EmulatorStats", "FishEmulator", "PtyMaster", "ReadablePort", "open_pty"]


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
        unknown_fish: good frames for a fish id not in ``radio.fish_ids``.
        missed: frames missing from each fish's sequence (gaps in seq numbers).
        gears: each fish's current gears.
    """

    frames: int
    malformed: int
    skipped_bytes: int
    unknown_fish: int
    missed: tuple[int, ...]
    gears: tuple[Gears, ...]


class FishEmulator:
    """Decodes radio frames from ``port`` and drives the fish of ``world`` with them.

    Args:
        config: ``radio.fish_ids`` (frame id -> fish index) and the fish tables.
        world: the simulator (``act`` is fed each fish's gears' steady values, which
            ``to_gears`` maps back to the same gears).
        port: where the bytes come from.
        codec: frame format; default :class:`hw.radio.DefaultCodec`.
    """

    def __init__(
        self,
        config: Config,
        world: Any,
        port: ReadablePort,
        *,
        codec: FrameCodec | None = None,
    ) -> None:
        self._config = config
        self._world = world
        self._port = port
        self._decoder = (codec if codec is not None else DefaultCodec()).decoder()
        self._index = {fid: i for i, fid in enumerate(config.radio.fish_ids)}
        n = len(config.radio.fish_ids)
        self._gears: list[Gears] = [STOP_GEARS] * n
        self._last_seq: list[int | None] = [None] * n
        self._missed = [0] * n
        self._unknown = 0

    @property
    def stats(self) -> EmulatorStats:
        dec = self._decoder
        return EmulatorStats(
            frames=getattr(dec, "frames", 0),
            malformed=dec.malformed,
            skipped_bytes=getattr(dec, "skipped_bytes", 0),
            unknown_fish=self._unknown,
            missed=tuple(self._missed),
            gears=tuple(self._gears),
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
        them to the world."""
        changed = False
        for fr in frames:
            if fr.fish_id == ALL_FISH:
                targets = range(len(self._gears))
            elif fr.fish_id in self._index:
                targets = (self._index[fr.fish_id],)
                i = targets[0]
                last = self._last_seq[i]
                if last is not None:
                    self._missed[i] += (fr.seq - last - 1) % 256
                self._last_seq[i] = fr.seq
            else:
                self._unknown += 1
                continue
            for i in targets:
                if self._gears[i] != fr.gears:
                    self._gears[i] = fr.gears
                    changed = True
        if changed:
            fish = self._config.fish
            self._world.act([MotionCommand(*steady_values(g, fish)) for g in self._gears])
