"""Radio integrity (issue 22, section 1): the crc16 codec rejects every error of up to
3 bits, a truncated frame followed by the next one never yields a frame nobody sent, the
emulator keeps the receive rules (sequence window, unknown ids, stop frames), and the
xor8 codec's known limits are the ones docs/radio.md states."""

from __future__ import annotations

import itertools
import random
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import hw.radio as radio
from core.config import Config, RadioConfig
from hw.emulator import FishEmulator
from hw.gears import STOP_GEARS, Gears
from hw.radio import DefaultCodec, Radio, RadioFrame

CFG = Config.default()
XOR8 = DefaultCodec()
ALL_GEARS = [Gears(s, d, m) for s, d, m in itertools.product(range(16), range(15), range(2))]


def _crc16() -> Any:
    return radio.Crc16Codec()  # looked up at call time: a missing codec fails its tests only


def _codecs() -> list[Any]:
    return [XOR8, _crc16()]


def _frame(rng: random.Random) -> tuple[int, Gears, int]:
    return (rng.randrange(256), rng.choice(ALL_GEARS), rng.randrange(256))


def _flip(raw: bytes, bits: tuple[int, ...]) -> bytes:
    b = bytearray(raw)
    for k in bits:
        b[k // 8] ^= 0x80 >> (k % 8)
    return bytes(b)


def _decode(codec: Any, *chunks: bytes) -> list[RadioFrame]:
    dec = codec.decoder()
    return [f for c in chunks for f in dec.feed(c)]


# ------------------------------------------------------------------ crc16 codec


def test_crc16_is_ccitt_false_and_the_frame_is_header_body_crc() -> None:
    assert radio.crc16_ccitt_false(b"123456789") == 0x29B1  # the catalogue's check value
    raw = _crc16().encode(3, Gears(12, 2, 1), 200)
    crc = radio.crc16_ccitt_false(bytes([3, 12, 2, 1, 200]))
    assert raw == bytes([0xAA, 0x55, 3, 12, 2, 1, 200, crc >> 8, crc & 0xFF])


def test_crc16_round_trip_over_every_field_value() -> None:
    codec = _crc16()
    frames = [
        (fid, g, i % 256) for i, (fid, g) in enumerate(itertools.product(range(256), ALL_GEARS))
    ]
    dec = codec.decoder()
    assert dec.feed(b"".join(codec.encode(*f) for f in frames)) == [RadioFrame(*f) for f in frames]
    assert dec.malformed == 0
    with pytest.raises(ValueError, match="out of range"):
        codec.encode(0, Gears(16, 7, 0), 0)


def test_codec_for_follows_radio_codec_and_radio_uses_it() -> None:
    assert isinstance(radio.codec_for(RadioConfig(codec="xor8")), DefaultCodec)
    assert radio.Xor8Codec is DefaultCodec
    crc_cfg = RadioConfig(port="loop://", codec="crc16")
    assert isinstance(radio.codec_for(crc_cfg), radio.Crc16Codec)
    r = Radio(crc_cfg).open()
    try:
        assert r.send([Gears(4, 7, 0), Gears(5, 6, 1)])
        raw = r.port.read(100)
    finally:
        r.close()
    assert len(raw) == 18  # two 9-byte frames
    assert _decode(_crc16(), raw) == [
        RadioFrame(0, Gears(4, 7, 0), 0),
        RadioFrame(1, Gears(5, 6, 1), 0),
    ]


def test_crc16_detects_every_error_pattern_of_up_to_3_bits_whatever_the_data() -> None:
    # the CRC is affine: crc(d ^ e) = crc(d) ^ crc0(e), crc0 the CRC with initial value 0,
    # so an error pattern is caught for every frame iff it is caught for one; check every
    # pattern of 1-3 bits over the 56 body and CRC bits against that linear part
    def crc0(e: bytes) -> int:
        return radio.crc16_ccitt_false(e) ^ radio.crc16_ccitt_false(bytes(len(e)))

    for k in (1, 2, 3):
        for bits in itertools.combinations(range(56), k):
            e = _flip(bytes(7), bits)
            assert crc0(e[:5]) != int.from_bytes(e[5:], "big"), bits


def test_crc16_decoder_accepts_no_frame_with_any_error_of_up_to_3_bits() -> None:
    # every 1-, 2-, 3-bit error anywhere in one frame (header included, 62,268 patterns),
    # followed by the next frame: out comes the next frame at most, never another
    codec = _crc16()
    a, b = (7, Gears(9, 3, 1), 77), (1, Gears(2, 11, 0), 78)
    raw, nxt = codec.encode(*a), codec.encode(*b)
    for k in (1, 2, 3):
        for bits in itertools.combinations(range(72), k):
            got = codec.decoder().feed(_flip(raw, bits) + nxt)
            assert all(f == RadioFrame(*b) for f in got), (bits, got)


@settings(max_examples=400, deadline=None, derandomize=True)
@given(
    st.tuples(st.integers(0, 255), st.sampled_from(ALL_GEARS), st.integers(0, 255)),
    st.lists(st.integers(0, 71), min_size=1, max_size=3, unique=True),
    st.binary(max_size=20),
    st.tuples(st.integers(0, 255), st.sampled_from(ALL_GEARS), st.integers(0, 255)),
)
def test_crc16_never_accepts_a_corrupted_frame_among_garbage(
    frame: tuple[int, Gears, int], bits: list[int], garbage: bytes, after: tuple[int, Gears, int]
) -> None:
    codec = _crc16()
    stream = garbage + _flip(codec.encode(*frame), tuple(bits)) + codec.encode(*after)
    got = codec.decoder().feed(stream)
    assert all(f == RadioFrame(*after) for f in got)


# ------------------------------------------------------------------- truncation


@pytest.mark.parametrize("name", ["xor8", "crc16"])
def test_a_truncated_frame_then_the_next_yields_exactly_the_next_frame(name: str) -> None:
    # 20,000 cuts after 1..size-1 bytes, then the next frame in the same read; xor8 used
    # to splice 6- and 7-byte cuts with the next header into a frame nobody sent (21 of
    # 20,000) and lose the real one
    codec = XOR8 if name == "xor8" else _crc16()
    rng = random.Random(22)
    bad = []
    for _ in range(20_000):
        a, b = _frame(rng), _frame(rng)
        raw = codec.encode(*a)
        cut = raw[: rng.randrange(1, len(raw))]
        got = _decode(codec, cut + codec.encode(*b))
        if got != [RadioFrame(*b)]:
            bad.append((cut.hex(), codec.encode(*b).hex(), got))
    assert bad == []


def test_the_xor8_splice_of_issue_22_is_refused() -> None:
    # a 6-byte cut of a frame for fish 255 with s ^ d ^ m == 0 (so f^s^d^m == 0xFF),
    # then the next header: the 8 bytes AA 55 FF 03 02 01 AA 55 pass the XOR
    a = XOR8.encode(255, Gears(3, 2, 1), 4)
    b = XOR8.encode(0, Gears(8, 7, 0), 5)
    spliced = a[:6] + b[:2]
    assert _decode(XOR8, spliced) == [RadioFrame(255, Gears(3, 2, 1), 0xAA)]  # valid alone
    dec = XOR8.decoder()
    assert dec.feed(a[:6] + b) == [RadioFrame(0, Gears(8, 7, 0), 5)]
    assert dec.spliced == 1


def test_crc16_truncations_with_the_next_frame_byte_by_byte_yield_no_frame_nobody_sent() -> None:
    # when the next frame trickles in, the decoder cannot see it inside the candidate in
    # time; the CRC still refuses the splice (a cut frame whose last byte is 0xAA may come
    # out whole, completed by the next header: it was sent, and the next one is lost)
    codec = _crc16()
    rng = random.Random(23)
    for _ in range(5_000):
        a, b = _frame(rng), _frame(rng)
        raw, nxt = codec.encode(*a), codec.encode(*b)
        got = _decode(codec, raw[: rng.randrange(1, len(raw))], *(bytes([x]) for x in nxt))
        assert all(f in (RadioFrame(*a), RadioFrame(*b)) for f in got)


# ------------------------------------------------------------ xor8 known limits


def test_xor8_known_limits_are_what_docs_radio_md_says() -> None:
    # docs/radio.md: random 2-bit errors anywhere in the frame are accepted as another
    # frame ~2.9 % of the time, the same bit in two body bytes ~45 %; 1- and 3-bit
    # errors never (the XOR has odd-weight detection). This reproduces the weakness.
    rng = random.Random(24)
    n = 5_000
    wrong = {1: 0, 2: 0, 3: 0}
    for k in wrong:
        for _ in range(n):
            a, b = _frame(rng), _frame(rng)
            raw = XOR8.encode(*a)
            got = _decode(XOR8, _flip(raw, tuple(rng.sample(range(64), k))) + XOR8.encode(*b))
            wrong[k] += any(f not in (RadioFrame(*a), RadioFrame(*b)) for f in got)
    # the issue's example: two flips of bit 3 (fish id and check) read as fish 121
    assert _decode(XOR8, bytes.fromhex("aa557108 07018cf3")) == [
        RadioFrame(113, Gears(8, 7, 1), 0x8C)
    ]
    assert _decode(XOR8, bytes.fromhex("aa557908 070184f3")) == [
        RadioFrame(121, Gears(8, 7, 1), 0x84)
    ]
    assert wrong[1] == 0 and wrong[3] == 0
    assert 0.020 < wrong[2] / n < 0.038, wrong
    pairs = 0
    for _ in range(1_000):
        a = _frame(rng)
        i, j = rng.sample(range(2, 8), 2)
        bit = rng.randrange(8)
        got = _decode(XOR8, _flip(XOR8.encode(*a), (8 * i + bit, 8 * j + bit)))
        pairs += any(f != RadioFrame(*a) for f in got)
    assert 0.38 < pairs / 1_000 < 0.52, pairs


# ------------------------------------------------------------------------ noise


class _World:
    def __init__(self) -> None:
        self.acts = 0

    def act(self, _commands: Any) -> None:
        self.acts += 1


class _Port:
    def __init__(self) -> None:
        self.data = bytearray()

    def read(self, size: int = 1) -> bytes:
        out = bytes(self.data[:size])
        del self.data[:size]
        return out


def _protocol_noise(codec: Any, n: int, rng: random.Random) -> bytes:
    """Headers with in-range fields (fish 0, 1, 255 or any) and a random check, mixed
    with short runs of random bytes (the tool's noise, tools/radio_integrity.py)."""
    size = len(codec.encode(0, STOP_GEARS, 0))
    parts, total = [], 0
    while total < n:
        if rng.random() < 0.5:
            fid = rng.choice((0, 1, 255, rng.randrange(256)))
            body = bytes((fid, rng.randrange(16), rng.randrange(15), rng.randrange(2)))
            p = b"\xaa\x55" + body + rng.randbytes(size - 6)
        else:
            p = rng.randbytes(rng.randint(1, 8))
        parts.append(p)
        total += len(p)
    return b"".join(parts)[:n]


def _emulate(codec: Any, data: bytes, clock: Any = lambda: 0.0) -> tuple[FishEmulator, _World]:
    world, port = _World(), _Port()
    emu = FishEmulator(CFG, world, port, codec=codec, clock=clock)
    port.data.extend(data)
    emu.poll()
    return emu, world


def test_crc16_noise_yields_no_frame_and_the_fish_do_not_move() -> None:
    rng = random.Random(25)
    codec = _crc16()
    for data in (rng.randbytes(100_000), _protocol_noise(codec, 100_000, rng)):
        emu, world = _emulate(codec, data)
        assert emu.stats.frames == 0 and world.acts == 0
        assert emu.gears == (STOP_GEARS, STOP_GEARS)


def test_xor8_protocol_noise_is_mostly_dropped_by_the_id_and_window_rules() -> None:
    # xor8 lets 1 in 256 such candidates through; the emulator ignores the unknown ids
    # and the stale seqs among them (it acted on every one before issue 22)
    emu, world = _emulate(XOR8, _protocol_noise(XOR8, 100_000, random.Random(26)))
    s = emu.stats
    assert s.frames > 10
    assert s.unknown_fish + s.stale >= 0.7 * s.frames
    assert world.acts <= 0.3 * s.frames


# --------------------------------------------------------------- receive rules


def _frames(codec: Any, *frames: tuple[int, Gears, int]) -> bytes:
    return b"".join(codec.encode(*f) for f in frames)


GO = Gears(9, 7, 0)
TURN = Gears(12, 2, 1)


@pytest.mark.parametrize("name", ["xor8", "crc16"])
def test_duplicate_replayed_and_old_frames_are_dropped_and_counted(name: str) -> None:
    codec = XOR8 if name == "xor8" else _crc16()
    world, port = _World(), _Port()
    emu = FishEmulator(CFG, world, port, codec=codec, clock=lambda: 0.0)
    port.data.extend(_frames(codec, (0, GO, 10), (0, TURN, 10)))  # a duplicate seq
    emu.poll()
    assert emu.gears[0] == GO
    port.data.extend(_frames(codec, (0, TURN, 5), (0, TURN, 200)))  # old, far out of order
    emu.poll()
    assert emu.gears[0] == GO
    assert emu.stats.stale == 3
    port.data.extend(_frames(codec, (0, TURN, 11)))  # the next one is obeyed
    emu.poll()
    assert emu.gears[0] == TURN and emu.stats.stale == 3


def test_unknown_fish_ids_are_ignored_and_counted() -> None:
    emu, world = _emulate(XOR8, _frames(XOR8, (42, GO, 0), (254, GO, 1)))
    assert emu.stats.unknown_fish == 2 and world.acts == 0
    assert emu.gears == (STOP_GEARS, STOP_GEARS)


def test_a_stop_frame_is_obeyed_even_outside_the_window() -> None:
    world, port = _World(), _Port()
    emu = FishEmulator(CFG, world, port, codec=XOR8, clock=lambda: 0.0)
    port.data.extend(_frames(XOR8, (0, GO, 100), (1, GO, 100)))
    emu.poll()
    port.data.extend(_frames(XOR8, (0, STOP_GEARS, 100), (1, STOP_GEARS, 3)))  # dup, old
    emu.poll()
    assert emu.gears == (STOP_GEARS, STOP_GEARS)
    assert emu.stats.stale == 0
    port.data.extend(_frames(XOR8, (0, GO, 101), (1, GO, 101)))  # the window did not move
    emu.poll()
    assert emu.gears == (GO, GO)


def test_the_window_resyncs_after_silence_and_on_a_restarted_count() -> None:
    t = [0.0]
    world, port = _World(), _Port()
    emu = FishEmulator(CFG, world, port, codec=XOR8, clock=lambda: t[0])
    port.data.extend(_frames(XOR8, (0, GO, 100)))
    emu.poll()
    # a sender restarted at once (count back at 0): the third frame in a row resyncs
    for seq in (0, 1):
        port.data.extend(_frames(XOR8, (0, TURN, seq)))
        emu.poll()
        assert emu.gears[0] == GO
    port.data.extend(_frames(XOR8, (0, TURN, 2)))
    emu.poll()
    assert emu.gears[0] == TURN and emu.stats.resyncs == 1
    # after a second without frames for it, any seq is accepted
    t[0] = 1.5
    port.data.extend(_frames(XOR8, (0, GO, 150)))
    emu.poll()
    assert emu.gears[0] == GO and emu.stats.resyncs == 2
    assert emu.stats.stale == 2


def test_a_restarted_radio_s_stop_burst_and_frames_reach_the_fish() -> None:
    # the real Radio over a pty: frames, a stop burst (distinct seqs, none dropped), then
    # a new Radio counting from 0 again: its stop burst is obeyed and its frames follow
    from hw.emulator import open_pty

    master, slave = open_pty()
    world = _World()
    emu = FishEmulator(CFG, world, master)
    cfg = RadioConfig(port=slave)
    try:
        r = Radio(cfg).open()
        for _ in range(40):
            r.send([GO, TURN])
        r.stop_all("test")
        r.send([GO, GO])
        emu.poll()
        assert emu.gears == (GO, GO) and emu.stats.stale == 0
        r.close()
        r2 = Radio(cfg).open()
        r2.stop_all("restart")
        emu.poll()
        assert emu.gears == (STOP_GEARS, STOP_GEARS)
        r2.send([TURN, TURN])
        emu.poll()
        assert emu.gears == (TURN, TURN)  # the burst's run moved the window
        r2.close()
    finally:
        master.close()


def test_a_hil_trial_runs_on_crc16_end_to_end() -> None:
    # radio.codec = "crc16": the HIL chain's Radio and emulator both take it from the
    # config (codec_for), every frame arrives, none malformed or stale
    import dataclasses

    from core.scenarios import paper
    from trials.hil import run_hil_trial

    cfg = dataclasses.replace(CFG, radio=dataclasses.replace(CFG.radio, codec="crc16"))
    j = run_hil_trial(cfg, paper(), 3, time_limit_s=2.0).to_json()
    assert j["malformed_frames"] == 0
    assert j["radio_frames"] >= 2 * round(2.0 * CFG.control.rate_hz)
