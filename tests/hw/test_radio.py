"""The radio: codec, streaming decoder, the serial link over loop:// and a real pty, and
the watchdog's stop logic."""

from __future__ import annotations

import itertools
import os
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.config import RadioConfig
from hw.gears import STOP_GEARS, Gears
from hw.radio import DefaultCodec, HardwareError, Radio, RadioFrame, Watchdog

CODEC = DefaultCodec()
ALL_GEARS = [Gears(s, d, m) for s, d, m in itertools.product(range(16), range(15), range(2))]


def _read_all(fd: int) -> bytes:
    os.set_blocking(fd, False)
    chunks = []
    while True:
        try:
            chunk = os.read(fd, 65536)
        except BlockingIOError:
            break
        if not chunk:
            break
        chunks.append(chunk)
    return b"".join(chunks)


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


# ------------------------------------------------------------------------- codec


def test_frame_layout_is_the_issue_6_frame() -> None:
    raw = CODEC.encode(3, Gears(12, 2, 1), 200)
    assert raw == bytes([0xAA, 0x55, 3, 12, 2, 1, 200, 3 ^ 12 ^ 2 ^ 1 ^ 200])


def test_codec_round_trip_over_every_field_value() -> None:
    # every fish id (0-255) x every gear combination; seq walks through 0-255 and wraps
    frames = [
        (fid, g, i % 256) for i, (fid, g) in enumerate(itertools.product(range(256), ALL_GEARS))
    ]
    stream = b"".join(CODEC.encode(f, g, q) for f, g, q in frames)
    dec = CODEC.decoder()
    got = dec.feed(stream)
    assert got == [RadioFrame(f, g, q) for f, g, q in frames]
    assert dec.malformed == 0


@pytest.mark.parametrize(
    ("fish_id", "gears"),
    [
        (256, Gears(0, 7, 0)),
        (-1, Gears(0, 7, 0)),
        (0, Gears(16, 7, 0)),
        (0, Gears(-1, 7, 0)),
        (0, Gears(0, 15, 0)),
        (0, Gears(0, 7, 2)),
    ],
)
def test_encode_rejects_out_of_range_fields(fish_id: int, gears: Gears) -> None:
    with pytest.raises(ValueError, match="out of range"):
        CODEC.encode(fish_id, gears, 0)


def test_out_of_range_fields_with_good_checksum_are_malformed() -> None:
    dec = CODEC.decoder()
    for body in ([0, 16, 7, 0, 1], [0, 3, 15, 0, 1], [0, 3, 7, 2, 1]):
        raw = bytes([0xAA, 0x55, *body, body[0] ^ body[1] ^ body[2] ^ body[3] ^ body[4]])
        assert dec.feed(raw) == []
    assert dec.malformed == 3


frames_st = st.builds(
    lambda f, g, q: (f, g, q),
    st.integers(0, 255),
    st.sampled_from(ALL_GEARS),
    st.integers(0, 255),
)


def _chunks(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts})
    edges = [0, *points, len(data)]
    return [data[a:b] for a, b in itertools.pairwise(edges)]


def _valid_windows(stream: bytes) -> set[bytes]:
    out = set()
    for i in range(len(stream) - 7):
        w = stream[i : i + 8]
        if w[:2] != b"\xaa\x55":
            continue
        f, s, d, m, q, c = w[2:]
        if s <= 15 and d <= 14 and m <= 1 and c == f ^ s ^ d ^ m ^ q:
            out.add(bytes(w))
    return out


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600), st.lists(st.integers(0, 10_000), max_size=20))
def test_decoder_never_raises_and_only_accepts_real_frames(data: bytes, cuts: list[int]) -> None:
    dec = CODEC.decoder()
    got: list[RadioFrame] = []
    for chunk in _chunks(data, cuts):
        got.extend(dec.feed(chunk))
    windows = _valid_windows(data)
    for fr in got:
        assert CODEC.encode(fr.fish_id, fr.gears, fr.seq) in windows


# garbage without 0xAA cannot open a false header, so every embedded frame must come out
clean_garbage = st.binary(max_size=40).map(lambda b: b.replace(b"\xaa", b"\x00"))


@settings(max_examples=300, deadline=None)
@given(
    st.lists(st.tuples(clean_garbage, frames_st), max_size=12),
    clean_garbage,
    st.lists(st.integers(0, 10_000), max_size=20),
)
def test_decoder_recovers_frames_embedded_in_garbage(
    parts: list[tuple[bytes, tuple[int, Gears, int]]], tail: bytes, cuts: list[int]
) -> None:
    stream = b"".join(g + CODEC.encode(*f) for g, f in parts) + tail
    dec = CODEC.decoder()
    got: list[RadioFrame] = []
    for chunk in _chunks(stream, cuts):
        got.extend(dec.feed(chunk))
    assert got == [RadioFrame(*f) for _, f in parts]


@settings(max_examples=300, deadline=None)
@given(
    frames_st,
    st.integers(0, 7),
    st.integers(1, 255),
    st.binary(max_size=30),
    frames_st,
)
def test_decoder_never_accepts_a_corrupted_frame(
    frame: tuple[int, Gears, int],
    pos: int,
    flip: int,
    garbage: bytes,
    after: tuple[int, Gears, int],
) -> None:
    good = CODEC.encode(*frame)
    bad = bytearray(good)
    bad[pos] ^= flip  # a single damaged byte: the XOR checksum always catches it
    stream = garbage + bytes(bad) + CODEC.encode(*after)
    dec = CODEC.decoder()
    got = dec.feed(stream)
    assert RadioFrame(*frame) not in got or RadioFrame(*frame) == RadioFrame(*after)
    windows = _valid_windows(stream)
    assert all(CODEC.encode(f.fish_id, f.gears, f.seq) in windows for f in got)
    if pos >= 2 and not garbage:
        assert dec.malformed >= 1


def test_decoder_resynchronises_after_a_truncated_frame() -> None:
    dec = CODEC.decoder()
    a = CODEC.encode(1, Gears(5, 3, 0), 9)
    b = CODEC.encode(2, Gears(9, 11, 1), 10)
    assert dec.feed(a[:5] + b) == [RadioFrame(2, Gears(9, 11, 1), 10)]
    assert dec.malformed >= 1


# ------------------------------------------------------------------------- radio


def _cfg(port: str, **kw: object) -> RadioConfig:
    return RadioConfig(port=port, **kw)  # type: ignore[arg-type]


def test_radio_over_loop_url_sends_one_frame_per_fish_with_sequence_numbers() -> None:
    radio = Radio(_cfg("loop://", fish_ids=(4, 7))).open()
    dec = CODEC.decoder()
    for tick in range(300):
        assert radio.send([Gears(tick % 16, 7, 0), Gears(3, tick % 15, 1)])
        got = dec.feed(radio.port.read(4096))
        assert [f.fish_id for f in got] == [4, 7]
        assert [f.seq for f in got] == [tick % 256, tick % 256]
        assert got[0].gears == Gears(tick % 16, 7, 0)
        assert got[1].gears == Gears(3, tick % 15, 1)
    assert radio.frames_sent == 600
    radio.close()


def test_stop_all_sends_stop_frames_stop_repeat_times_per_fish() -> None:
    radio = Radio(_cfg("loop://", stop_repeat=4)).open()
    assert radio.stop_all("test")
    got = CODEC.decoder().feed(radio.port.read(4096))
    assert len(got) == 8
    assert all(f.gears == STOP_GEARS == Gears(0, 7, 0) for f in got)
    assert sorted(f.fish_id for f in got) == [0, 0, 0, 0, 1, 1, 1, 1]
    assert radio.last_stop_reason == "test"


def test_radio_over_a_real_pty() -> None:
    master, slave = os.openpty()
    try:
        radio = Radio(_cfg(os.ttyname(slave))).open()
        dec = CODEC.decoder()
        frames: list[RadioFrame] = []
        for k in range(50):
            assert radio.send([Gears(k % 16, 2, 0), Gears(1, 12, 1)])
            frames.extend(dec.feed(_read_all(master)))
        assert len(frames) == 100 and dec.malformed == 0
        assert frames[-1] == RadioFrame(1, Gears(1, 12, 1), 49)
        radio.close()
    finally:
        os.close(master)
        os.close(slave)


def test_a_write_that_went_out_counts_however_late_its_writer_runs(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A loaded machine can deschedule the writer past ``write_timeout_s`` right after
    the bytes went out (pyserial's own write then raises a timeout): the frames still
    count as sent and the link stays up, so the fish's frames and the count agree."""
    import time

    import serial

    master, slave = os.openpty()
    try:
        radio = Radio(_cfg(os.ttyname(slave), write_timeout_s=0.2)).open()
        real = time.monotonic
        late = [0.0]

        def descheduled() -> float:  # every look at the clock is a second later
            late[0] += 1.0
            return real() + late[0]

        monkeypatch.setattr(time, "monotonic", descheduled)
        monkeypatch.setattr(serial.serialutil.Timeout, "TIME", staticmethod(descheduled))
        for k in range(20):
            assert radio.send([Gears(k % 16, 7, 0), Gears(3, 7, 0)]), radio.link_reason
        assert radio.stop_all("test"), radio.link_reason
        monkeypatch.undo()
        got = CODEC.decoder().feed(_read_all(master))
        assert radio.link_up and radio.frames_sent == len(got) == 40 + 10
        radio.close()
    finally:
        os.close(master)
        os.close(slave)


def test_a_port_with_no_room_takes_the_link_down_and_counts_only_whole_frames() -> None:
    """Nobody reads the pty: once its buffer is full the write waits ``write_timeout_s``
    for room, then the link goes down; what was counted is what the far end can read."""
    master, slave = os.openpty()
    try:
        radio = Radio(_cfg(os.ttyname(slave), write_timeout_s=0.05)).open()
        burst = [Gears(5, 7, 0)] * 2
        for _ in range(100_000):  # a pty holds a few kB: this ends long before
            if not radio.send(burst):
                break
        assert not radio.link_up and "no room to write for 0.05 s" in radio.link_reason
        got = CODEC.decoder().feed(_read_all(master))
        assert radio.frames_sent == len(got) > 0
        radio.close()
    finally:
        os.close(master)
        os.close(slave)


def test_missing_port_is_a_hardware_error_naming_the_port() -> None:
    with pytest.raises(HardwareError, match="/dev/no-such-radio"):
        Radio(_cfg("/dev/no-such-radio")).open()


def test_pty_unplugged_then_replugged_reconnects_and_sends_stop_first(tmp_path: Path) -> None:
    # The port is a symlink, like /dev/serial/by-id/...: unplugging the dongle closes
    # the pty; plugging it back in gives a new pty behind the same name.
    link = tmp_path / "radio"
    m1, s1 = os.openpty()
    link.symlink_to(os.ttyname(s1))
    clock = FakeClock()
    radio = Radio(_cfg(str(link), stop_repeat=3), clock=clock, backoff_s=(0.1, 1.0)).open()
    assert radio.send([Gears(10, 7, 0), Gears(10, 7, 0)])
    os.close(m1)
    os.close(s1)
    assert not radio.send([Gears(10, 7, 0), Gears(10, 7, 0)])  # write fails: link down
    assert not radio.link_up
    assert str(link) in radio.link_reason and "Input/output error" in radio.link_reason
    # still unplugged: a reconnect attempt fails, is reported, and backs off
    clock.t += 0.2
    assert not radio.send([Gears(10, 7, 0), Gears(10, 7, 0)])
    assert "reconnect failed" in radio.link_reason
    m2, s2 = os.openpty()
    try:
        link.unlink()
        link.symlink_to(os.ttyname(s2))
        clock.t += 0.1  # inside the (doubled) backoff: no attempt yet
        assert not radio.send([Gears(10, 7, 0), Gears(10, 7, 0)])
        clock.t += 0.5
        assert radio.send([Gears(10, 7, 0), Gears(11, 7, 0)])
        assert radio.link_up and radio.link_reason == "" and radio.reconnects == 1
        got = CODEC.decoder().feed(_read_all(m2))
        assert [f.gears for f in got[:6]] == [STOP_GEARS] * 6
        assert [f.gears for f in got[6:]] == [Gears(10, 7, 0), Gears(11, 7, 0)]
        radio.close()
    finally:
        os.close(m2)
        os.close(s2)


# ---------------------------------------------------------------------- watchdog


def test_watchdog_stops_on_stale_observation_and_recovers() -> None:
    wd = Watchdog(0.5)
    assert wd.check(10.0, last_observation_s=9.6) == ""
    assert wd.check(10.0, last_observation_s=9.5) == ""  # exactly at the limit: fine
    reason = wd.check(10.2, last_observation_s=9.6)
    assert reason.startswith("stale observation") and wd.stopped
    assert wd.check(10.3, last_observation_s=10.25) == ""


def test_watchdog_reasons() -> None:
    wd = Watchdog(0.5)
    assert wd.check(0.0, last_observation_s=None) == "no observation yet"
    assert wd.check(1.0, last_observation_s=1.0, lost_fish=[1]) == "lost: fish 1"
    r = wd.check(1.0, last_observation_s=1.0, link_up=False, link_reason="EIO")
    assert r == "radio link down: EIO"


def test_watchdog_stop_latches_until_resume() -> None:
    wd = Watchdog(0.5)
    wd.press_stop()
    assert wd.check(1.0, last_observation_s=1.0) == "operator pressed STOP"
    assert wd.check(2.0, last_observation_s=2.0) == "operator pressed STOP"
    wd.resume()
    assert wd.check(3.0, last_observation_s=3.0) == ""


def test_watchdog_rejects_nonpositive_timeout() -> None:
    with pytest.raises(ValueError):
        Watchdog(0.0)
