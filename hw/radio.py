"""The fish radio: frame codecs, serial link with reconnect, and the safety watchdog.

Frames go out over anything :func:`serial.serial_for_url` opens (``/dev/ttyUSB0``, a
pty path, ``loop://``). The byte layout lives in one small codec class behind the
:class:`FrameCodec` protocol, so a lab whose firmware speaks another format writes only
a codec. ``radio.codec`` picks one of two (:func:`codec_for`); docs/radio.md has both
layouts, the receive rules for firmware and the measured error acceptance of each.

``xor8`` (:class:`Xor8Codec`, also called :class:`DefaultCodec`), the frame today's
fish firmware speaks, 8 bytes per fish per tick::

    0xAA 0x55 | fish id | speed gear | direction gear | turn mode | seq | xor

``crc16`` (:class:`Crc16Codec`), 9 bytes, the same header and body and a CRC-16/CCITT-FALSE
(polynomial 0x1021, initial value 0xFFFF, no reflection, no final XOR) of the five body
bytes, high byte first::

    0xAA 0x55 | fish id | speed gear | direction gear | turn mode | seq | crc hi | crc lo

fish id 0-254 (255 = all fish), speed gear 0-15, direction gear 0-14 (7 straight, below
7 left), turn mode 0 normal / 1 sharp, seq 0-255 wrapping (one counter per fish id).

The XOR lets through errors that flip the same bit in two bytes (a known limit, measured
in docs/radio.md); the CRC rejects every error of up to 3 bits. Both decoders resynchronise
after a bad candidate by dropping one byte, and both prefer a whole valid frame whose
header lies inside an accepted candidate, so a truncated frame followed by the next one
yields the next one and not a spliced frame nobody sent.

:class:`Watchdog` is pure logic (time comes in as an argument): it says *stop* when no
fresh observation arrived for ``watchdog_s``, a fish is lost, the link is down, or an
operator pressed STOP, and it names the reason.
"""

from __future__ import annotations

import os
import select
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import serial

from core.config import RadioConfig
from hw.gears import STOP_GEARS, Gears

__all__ = [
    "ALL_FISH",
    "Crc16Codec",
    "Crc16Decoder",
    "DefaultCodec",
    "DefaultDecoder",
    "FrameCodec",
    "FrameDecoder",
    "HardwareError",
    "Radio",
    "RadioFrame",
    "Watchdog",
    "Xor8Codec",
    "codec_for",
    "crc16_ccitt_false",
    "open_serial",
    "write_all",
]

ALL_FISH = 255
"""Fish id that addresses every fish at once."""


class HardwareError(RuntimeError):
    """A device (camera, radio port) is missing or failed; the message names it."""


@dataclass(frozen=True, slots=True)
class RadioFrame:
    """One decoded radio frame: which fish, which gears, which sequence number."""

    fish_id: int
    gears: Gears
    seq: int


class FrameDecoder(Protocol):
    """Streaming decoder: bytes in, whole frames out, garbage skipped, never raises."""

    @property
    def malformed(self) -> int:
        """Frames that started with a header but failed the checksum or a range check."""
        ...

    def feed(self, data: bytes) -> list[RadioFrame]:
        """Consume ``data`` (any chunking); return the frames completed by it."""
        ...


class FrameCodec(Protocol):
    """A radio frame format: how one fish's gears become bytes, and back."""

    def encode(self, fish_id: int, gears: Gears, seq: int) -> bytes:
        """Bytes of one frame. Raises ValueError if a field is out of range."""
        ...

    def decoder(self) -> FrameDecoder:
        """A fresh streaming decoder for this format."""
        ...


class DefaultCodec:
    """The 8-byte ``xor8`` frame of issue 6 (see the module docstring); also
    :data:`Xor8Codec`."""

    HEADER = b"\xaa\x55"
    SIZE = 8

    def encode(self, fish_id: int, gears: Gears, seq: int) -> bytes:
        """Encode one frame.

        Args:
            fish_id: 0-254, or 255 for all fish.
            gears: speed gear 0-15, direction gear 0-14, turn mode 0/1.
            seq: sequence number; taken modulo 256 so callers may just count.

        Raises:
            ValueError: a field is out of range (a frame the fish would reject).
        """
        body = _body(fish_id, gears, seq)
        return self.HEADER + body + bytes((_xor(body),))

    def decoder(self) -> DefaultDecoder:
        return DefaultDecoder()


def _xor(values: Sequence[int]) -> int:
    c = 0
    for v in values:
        c ^= v
    return c


def _body(fish_id: int, gears: Gears, seq: int) -> bytes:
    """The body both codecs share: fish id, speed, direction, turn mode, seq mod 256.

    Raises:
        ValueError: a field is out of range (a frame the fish would reject).
    """
    fields = (fish_id, gears.speed_gear, gears.direction_gear, gears.turn_mode, seq % 256)
    if not _fields_ok(*fields):
        raise ValueError(f"radio frame field out of range: fish {fish_id}, {gears}")
    return bytes(fields)


def _fields_ok(fish_id: int, speed: int, direction: int, mode: int, seq: int) -> bool:
    return (
        0 <= fish_id <= 255
        and 0 <= speed <= 15
        and 0 <= direction <= 14
        and mode in (0, 1)
        and 0 <= seq <= 255
    )


class _StreamDecoder:
    """Streaming decoder of ``HEADER | 5 body bytes | check`` frames (shared by both codecs).

    It scans for the ``0xAA 0x55`` header; a candidate frame whose check or fields are
    wrong counts as malformed and only its first byte is dropped, so a real frame that
    starts inside a false candidate is still found (resynchronisation). A candidate that
    passes but has a header inside it (or straddling its end) whose whole frame, already
    received, passes too is dropped in favour of that inner frame: a frame cut short and
    followed by the next one would otherwise splice into a frame nobody sent and swallow
    the real one. Two whole frames in a row never look like that (the inner candidate
    would read ``0xAA``/``0x55`` as a fish id and speed gear, and 0x55 is no speed gear),
    so the rule loses no frame that was sent whole; it waits for no byte that has not
    arrived, so it adds no latency.
    """

    HEADER = b"\xaa\x55"
    SIZE = 8

    def __init__(self) -> None:
        self._buf = bytearray()
        self._malformed = 0
        self._spliced = 0
        self._skipped = 0
        self._frames = 0

    @property
    def malformed(self) -> int:
        return self._malformed

    @property
    def spliced(self) -> int:
        """Candidates that passed but were dropped for a valid frame starting inside them
        (counted in :attr:`malformed` too)."""
        return self._spliced

    @property
    def skipped_bytes(self) -> int:
        """Bytes discarded outside any frame (line noise, partial frames)."""
        return self._skipped

    @property
    def frames(self) -> int:
        """Good frames decoded so far."""
        return self._frames

    def _check_ok(self, candidate: bytes | bytearray) -> bool:
        raise NotImplementedError

    def _parse(self, candidate: bytes | bytearray) -> RadioFrame | None:
        fid, speed, direction, mode, seq = candidate[2:7]
        if not (_fields_ok(fid, speed, direction, mode, seq) and self._check_ok(candidate)):
            return None
        return RadioFrame(fid, Gears(speed, direction, mode), seq)

    def _inner_frame(self, buf: bytearray) -> bool:
        """Whether a whole valid frame starts inside the candidate at ``buf[0]``."""
        size = self.SIZE
        j = buf.find(self.HEADER, 2, size + 1)
        while j >= 0:
            if len(buf) >= j + size and self._parse(buf[j : j + size]) is not None:
                return True
            j = buf.find(self.HEADER, j + 1, size + 1)
        return False

    def feed(self, data: bytes) -> list[RadioFrame]:
        buf = self._buf
        buf.extend(data)
        out: list[RadioFrame] = []
        size = self.SIZE
        while True:
            start = buf.find(self.HEADER)
            if start < 0:
                # keep a trailing 0xAA: it may be the first half of a header
                keep = 1 if buf[-1:] == b"\xaa" else 0
                self._skipped += len(buf) - keep
                del buf[: len(buf) - keep]
                break
            if start:
                self._skipped += start
                del buf[:start]
            if len(buf) < size:
                break
            frame = self._parse(buf[:size])
            if frame is not None and self._inner_frame(buf):
                self._spliced += 1
                frame = None
            if frame is not None:
                out.append(frame)
                self._frames += 1
                del buf[:size]
            else:
                self._malformed += 1
                del buf[:1]
        return out


class DefaultDecoder(_StreamDecoder):
    """Streaming decoder of :class:`Xor8Codec` frames (see :class:`_StreamDecoder`)."""

    SIZE = 8

    def _check_ok(self, candidate: bytes | bytearray) -> bool:
        return candidate[7] == _xor(candidate[2:7])


class Crc16Codec:
    """The 9-byte frame: the xor8 header and body, then CRC-16/CCITT-FALSE of the body.

    Every error of up to 3 bits in a frame is rejected (the polynomial's Hamming
    distance is 4 at this length); see docs/radio.md for the measured figures.
    """

    HEADER = b"\xaa\x55"
    SIZE = 9

    def encode(self, fish_id: int, gears: Gears, seq: int) -> bytes:
        """Encode one frame.

        Args:
            fish_id: 0-254, or 255 for all fish.
            gears: speed gear 0-15, direction gear 0-14, turn mode 0/1.
            seq: sequence number; taken modulo 256 so callers may just count.

        Raises:
            ValueError: a field is out of range (a frame the fish would reject).
        """
        body = _body(fish_id, gears, seq)
        return self.HEADER + body + crc16_ccitt_false(body).to_bytes(2, "big")

    def decoder(self) -> Crc16Decoder:
        return Crc16Decoder()


class Crc16Decoder(_StreamDecoder):
    """Streaming decoder of :class:`Crc16Codec` frames (see :class:`_StreamDecoder`)."""

    SIZE = 9

    def _check_ok(self, candidate: bytes | bytearray) -> bool:
        crc = crc16_ccitt_false(candidate[2:7])
        return candidate[7] == crc >> 8 and candidate[8] == crc & 0xFF


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        c = byte << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x1021) if c & 0x8000 else (c << 1)
        table.append(c & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _crc_table()  # immutable: a constant, not module state


def crc16_ccitt_false(data: bytes | bytearray) -> int:
    """CRC-16/CCITT-FALSE: polynomial 0x1021, init 0xFFFF, not reflected, no final XOR.

    ``crc16_ccitt_false(b"123456789") == 0x29B1`` (the catalogue's check value).
    """
    crc = 0xFFFF
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ _CRC_TABLE[(crc >> 8) ^ b]
    return crc


Xor8Codec = DefaultCodec
"""The ``xor8`` codec by its config name (the same class as :class:`DefaultCodec`)."""


def codec_for(config: RadioConfig) -> FrameCodec:
    """The frame codec ``radio.codec`` names (``"xor8"`` or ``"crc16"``).

    Raises:
        ValueError: an unknown codec name.
    """
    if config.codec == "xor8":
        return DefaultCodec()
    if config.codec == "crc16":
        return Crc16Codec()
    raise ValueError(f"radio.codec: unknown codec {config.codec!r} (xor8 or crc16)")


def open_serial(port: str, baudrate: int, *, write_timeout_s: float = 0.2) -> Any:
    """Open ``port`` with :func:`serial.serial_for_url` (non-blocking reads).

    pyserial checks ``write_timeout_s`` even after a write completed, so a thread
    descheduled for that long on a loaded machine gets a ``SerialTimeoutException`` for
    bytes that went out; :class:`Radio` therefore writes to a POSIX port's descriptor
    itself (:func:`write_all`) and uses pyserial's write only where there is none.

    Raises:
        HardwareError: the port does not exist or cannot be opened; names the port.
    """
    try:
        return serial.serial_for_url(
            port, baudrate=baudrate, timeout=0, write_timeout=write_timeout_s
        )
    except (serial.SerialException, OSError, ValueError) as e:
        raise HardwareError(f"cannot open radio port {port!r}: {e}") from None


def write_all(port: Any, data: bytes, timeout_s: float) -> int:
    """Write ``data`` to an open serial port; how many bytes went out.

    A POSIX port (one with a descriptor, which pyserial keeps non-blocking) is written
    directly, waiting for room at most ``timeout_s`` in all: the timeout counts only
    while the port has no room, never after the bytes are out, so a loaded machine
    cannot turn a complete write into a timeout (pyserial's own write does, when the
    writer is descheduled past its ``write_timeout``). Ports without a descriptor
    (``loop://``) go through pyserial's write.

    Raises:
        serial.SerialException, OSError: the port failed.
    """
    try:
        fd = port.fileno()
    except (AttributeError, OSError, ValueError):
        fd = None
    if not isinstance(fd, int):
        port.write(data)
        return len(data)
    view = memoryview(data)
    done = 0
    deadline = time.monotonic() + timeout_s
    while done < len(view):
        try:
            done += os.write(fd, view[done:])
            continue
        except BlockingIOError:
            pass  # no room now: wait for some, within the timeout
        left = deadline - time.monotonic()
        if left <= 0 or not select.select([], [fd], [], left)[1]:
            break
    return done


class Radio:
    """The serial link to the fish: one frame per fish per tick, stop bursts, reconnect.

    A write that fails (``SerialException``/``OSError``, or no room on the port for
    ``write_timeout_s``) takes the link down and records why, and only the frames that
    went out whole count in :attr:`frames_sent`; later calls try to reopen the port with
    exponential backoff and, once it is back, send stop frames to every fish before
    anything else (the fish may have kept swimming on their last command while the link
    was down).

    Not thread-safe: one session thread owns it.

    Args:
        config: port, baud rate, fish ids and ``stop_repeat``.
        codec: frame format; default the one ``config.codec`` names (:func:`codec_for`).
        clock: monotonic time source [s] for the backoff.
        backoff_s: first and largest reconnect delay [s].
    """

    def __init__(
        self,
        config: RadioConfig,
        *,
        codec: FrameCodec | None = None,
        clock: Callable[[], float] = time.monotonic,
        backoff_s: tuple[float, float] = (0.05, 2.0),
    ) -> None:
        self._config = config
        self._codec: FrameCodec = codec if codec is not None else codec_for(config)
        self._clock = clock
        self._backoff = backoff_s
        self._port: Any = None
        self._seq = dict.fromkeys(config.fish_ids, 0)
        self._link_reason = "not opened"
        self._retry_error = ""
        self._next_attempt_s = 0.0
        self._delay_s = backoff_s[0]
        self._reconnects = 0
        self._frames_sent = 0
        self._last_write_s: float | None = None
        self._last_stop_reason = ""

    # ------------------------------------------------------------------ link state
    @property
    def config(self) -> RadioConfig:
        return self._config

    @property
    def link_up(self) -> bool:
        return self._port is not None

    @property
    def link_reason(self) -> str:
        """Why the link is down ("" while it is up), with the last reconnect error."""
        if self._port is not None:
            return ""
        if self._retry_error:
            return f"{self._link_reason} (reconnect failed: {self._retry_error})"
        return self._link_reason

    @property
    def reconnects(self) -> int:
        """Successful reopenings after a failure."""
        return self._reconnects

    @property
    def frames_sent(self) -> int:
        return self._frames_sent

    @property
    def last_write_s(self) -> float | None:
        """Clock time [s] right after the last successful write."""
        return self._last_write_s

    @property
    def port(self) -> Any:
        """The open serial object, or None while the link is down (for diagnostics and
        loop:// tests; do not write to it behind the radio's back)."""
        return self._port

    @property
    def last_stop_reason(self) -> str:
        return self._last_stop_reason

    def open(self) -> Radio:
        """Open the port now. Raises HardwareError naming the port; returns self."""
        self._port = self._open()
        self._link_reason = self._retry_error = ""
        return self

    def _open(self) -> Any:
        c = self._config
        return open_serial(c.port, c.baudrate, write_timeout_s=c.write_timeout_s)

    def close(self) -> None:
        port, self._port = self._port, None
        self._link_reason = "closed"
        if port is not None:
            try:
                port.close()
            except (serial.SerialException, OSError):
                pass

    def _fail(self, reason: str) -> None:
        port, self._port = self._port, None
        self._link_reason = reason
        self._retry_error = ""
        self._next_attempt_s = self._clock() + self._delay_s
        self._delay_s = min(self._delay_s * 2.0, self._backoff[1])
        if port is not None:
            try:
                port.close()
            except (serial.SerialException, OSError):
                pass

    def ensure_link(self) -> bool:
        """Reconnect if the link is down and the backoff has passed; True if up.

        After a successful reconnect the stop burst goes out first.
        """
        if self._port is not None:
            return True
        if self._clock() < self._next_attempt_s:
            return False
        try:
            self._port = self._open()
        except HardwareError as e:
            self._retry_error = str(e)
            self._next_attempt_s = self._clock() + self._delay_s
            self._delay_s = min(self._delay_s * 2.0, self._backoff[1])
            return False
        self._reconnects += 1
        self._delay_s = self._backoff[0]
        self._link_reason = self._retry_error = ""
        return self._write_stops()

    # --------------------------------------------------------------------- sending
    def _write(self, frames: Sequence[bytes]) -> bool:
        if self._port is None:
            return False
        data = b"".join(frames)
        try:
            written = write_all(self._port, data, self._config.write_timeout_s)
        except (serial.SerialException, OSError) as e:
            self._fail(f"radio link failed on {self._config.port!r}: {e}")
            return False
        whole, end = 0, 0
        for f in frames:  # the frames that went out whole
            end += len(f)
            if end > written:
                break
            whole += 1
        self._frames_sent += whole
        if written < len(data):
            self._fail(
                f"radio link failed on {self._config.port!r}: no room to write for "
                f"{self._config.write_timeout_s:g} s ({written} of {len(data)} bytes went out)"
            )
            return False
        self._last_write_s = self._clock()
        return True

    def _frame(self, fish_id: int, gears: Gears) -> bytes:
        seq = self._seq.get(fish_id, 0)
        self._seq[fish_id] = (seq + 1) % 256
        return self._codec.encode(fish_id, gears, seq)

    def _write_stops(self) -> bool:
        # Interleaved by fish (0 1 0 1 ...) so a short dropout cannot starve one fish.
        frames = [
            self._frame(fid, STOP_GEARS)
            for _ in range(self._config.stop_repeat)
            for fid in self._config.fish_ids
        ]
        return self._write(frames)

    def send(self, gears: Sequence[Gears]) -> bool:
        """Send one frame per fish (in ``config.fish_ids`` order) in a single write.

        Returns:
            True if the bytes went out; False if the link is down (the failure is
            recorded in :attr:`link_reason` and a reconnect is scheduled).
        """
        if len(gears) != len(self._config.fish_ids):
            raise ValueError(f"need {len(self._config.fish_ids)} gear sets, got {len(gears)}")
        if not self.ensure_link():
            return False
        pairs = zip(self._config.fish_ids, gears, strict=True)
        return self._write([self._frame(fid, g) for fid, g in pairs])

    def stop_all(self, reason: str = "stop") -> bool:
        """Send stop frames (speed 0, direction 7, mode 0) ``stop_repeat`` times per fish.

        Args:
            reason: why (kept as :attr:`last_stop_reason` for the console).

        Returns:
            True if they went out (False: link down; they follow on reconnect).
        """
        self._last_stop_reason = reason
        if not self.ensure_link():
            return False
        return self._write_stops()


class Watchdog:
    """Decides when every fish must stop, and says why. Pure: time is passed in.

    Causes, checked in this order: operator STOP (latched until :meth:`resume`), the
    radio link down, no fresh observation for ``timeout_s``, a fish lost. All but STOP
    clear themselves once the cause is gone.

    Args:
        timeout_s: longest tolerated age of the latest observation [s].
    """

    def __init__(self, timeout_s: float) -> None:
        if not timeout_s > 0:
            raise ValueError("watchdog timeout must be > 0 s")
        self._timeout_s = timeout_s
        self._operator: str = ""
        self._reason: str = ""

    @property
    def timeout_s(self) -> float:
        return self._timeout_s

    @property
    def reason(self) -> str:
        """Why the fish are stopped ("" when they may move), from the last check."""
        return self._operator or self._reason

    @property
    def stopped(self) -> bool:
        return bool(self.reason)

    def press_stop(self, reason: str = "operator pressed STOP") -> None:
        self._operator = reason or "operator pressed STOP"

    def resume(self) -> None:
        """Release an operator STOP (the other causes clear on their own)."""
        self._operator = ""

    def check(
        self,
        now_s: float,
        *,
        last_observation_s: float | None,
        lost_fish: Sequence[int] = (),
        link_up: bool = True,
        link_reason: str = "",
    ) -> str:
        """Evaluate the stop conditions at ``now_s``.

        Args:
            now_s: current time [s], same clock as ``last_observation_s``.
            last_observation_s: capture time of the newest observation [s]; None if
                there has been none yet.
            lost_fish: indices of fish the tracker reports lost (or never saw).
            link_up: whether the radio link is up.
            link_reason: why it is down.

        Returns:
            The stop reason, or "" when the fish may move.
        """
        if not link_up:
            self._reason = f"radio link down: {link_reason}" if link_reason else "radio link down"
        elif last_observation_s is None:
            self._reason = "no observation yet"
        elif now_s - last_observation_s > self._timeout_s:
            age = now_s - last_observation_s
            self._reason = f"stale observation: none for {age:.2f} s (limit {self._timeout_s:g} s)"
        elif lost_fish:
            self._reason = "lost: " + ", ".join(f"fish {i}" for i in lost_fish)
        else:
            self._reason = ""
        return self.reason
