"""Measure how often each radio codec accepts a frame nobody sent (docs/radio.md).

    .venv/bin/python tools/radio_integrity.py [--cases 20000] [--noise-bytes 1000000]
                                              [--seed 22]

Prints, for ``xor8`` and ``crc16``: random k-bit errors (k = 1, 2, 3) anywhere in a
frame that is followed by the next good frame; the same bit flipped in two body bytes;
every 1-, 2- and 3-bit error of a few frames (exhaustive); a frame cut after 1..size-1
bytes and followed by the next frame, in one read and with the next frame byte by byte;
and two kinds of noise (uniform random bytes, and protocol-looking noise: headers with
in-range fields and a random check), decoded and then fed to the emulator's receive
rules. "wrong" counts cases in which the decoder put out a frame that differs from every
frame sent; "lost" counts cases in which the frame after the damage did not come out.
The figures are deterministic for a seed; docs/radio.md quotes the defaults' output.
"""

from __future__ import annotations

import argparse
import itertools
import random
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from core.config import Config  # noqa: E402
from hw.emulator import FishEmulator  # noqa: E402
from hw.gears import Gears  # noqa: E402
from hw.radio import Crc16Codec, DefaultCodec, FrameCodec, RadioFrame  # noqa: E402

CODECS: dict[str, FrameCodec] = {"xor8": DefaultCodec(), "crc16": Crc16Codec()}


def random_frame(rng: random.Random) -> tuple[int, Gears, int]:
    return (
        rng.randrange(256),
        Gears(rng.randrange(16), rng.randrange(15), rng.randrange(2)),
        rng.randrange(256),
    )


def _decode(codec: FrameCodec, chunks: list[bytes]) -> list[RadioFrame]:
    dec = codec.decoder()
    out: list[RadioFrame] = []
    for c in chunks:
        out.extend(dec.feed(c))
    return out


def _flip(raw: bytes, bits: tuple[int, ...]) -> bytes:
    b = bytearray(raw)
    for k in bits:
        b[k // 8] ^= 0x80 >> (k % 8)
    return bytes(b)


def bit_errors(codec: FrameCodec, k: int, cases: int, rng: random.Random) -> tuple[int, int]:
    """(wrong, lost) over ``cases`` random frames with ``k`` random distinct bits flipped."""
    wrong = lost = 0
    for _ in range(cases):
        a, b = random_frame(rng), random_frame(rng)
        raw = codec.encode(*a)
        bits = tuple(rng.sample(range(8 * len(raw)), k))
        got = _decode(codec, [_flip(raw, bits) + codec.encode(*b)])
        wrong += any(f not in (RadioFrame(*a), RadioFrame(*b)) for f in got)
        lost += RadioFrame(*b) not in got
    return wrong, lost


def same_bit_pairs(codec: FrameCodec, cases: int, rng: random.Random) -> int:
    """Cases (of ``cases``) where one bit flipped in two body bytes gave a wrong frame."""
    wrong = 0
    for _ in range(cases):
        a = random_frame(rng)
        raw = codec.encode(*a)
        i, j = rng.sample(range(2, len(raw)), 2)
        bit = rng.randrange(8)
        got = _decode(codec, [_flip(raw, (8 * i + bit, 8 * j + bit))])
        wrong += any(f != RadioFrame(*a) for f in got)
    return wrong


def exhaustive(codec: FrameCodec, k: int, frames: int, rng: random.Random) -> tuple[int, int]:
    """(wrong, patterns): every ``k``-bit error of each of ``frames`` random frames."""
    wrong = patterns = 0
    for _ in range(frames):
        a, b = random_frame(rng), random_frame(rng)
        raw, nxt = codec.encode(*a), codec.encode(*b)
        sent = (RadioFrame(*a), RadioFrame(*b))
        for bits in itertools.combinations(range(8 * len(raw)), k):
            got = _decode(codec, [_flip(raw, bits) + nxt])
            wrong += any(f not in sent for f in got)
            patterns += 1
    return wrong, patterns


def truncations(
    codec: FrameCodec, cases: int, rng: random.Random, *, bytewise: bool
) -> tuple[int, int]:
    """(wrong, lost): a frame cut after 1..size-1 bytes, then the next whole frame, fed
    in one read (or the next frame byte by byte)."""
    wrong = lost = 0
    for _ in range(cases):
        a, b = random_frame(rng), random_frame(rng)
        raw = codec.encode(*a)
        cut = raw[: rng.randrange(1, len(raw))]
        nxt = codec.encode(*b)
        chunks = [cut, *(nxt[i : i + 1] for i in range(len(nxt)))] if bytewise else [cut + nxt]
        got = _decode(codec, chunks)
        # the cut frame itself can come out (cut before a last byte 0xAA, which the next
        # header supplies): it was sent, so it is not wrong, but then the next is lost
        wrong += any(f not in (RadioFrame(*a), RadioFrame(*b)) for f in got)
        lost += RadioFrame(*b) not in got
    return wrong, lost


class _World:
    """Counts the emulator's commands."""

    def __init__(self) -> None:
        self.acts = 0

    def act(self, _commands: Any) -> None:
        self.acts += 1


class _Silent:
    def read(self, size: int = 1) -> bytes:
        return b""


def protocol_noise(codec: FrameCodec, n: int, rng: random.Random) -> bytes:
    """``n`` bytes of pieces that look like frames: the header, in-range fields (fish id
    0, 1, 255 or any), a random check; or 1-8 random bytes."""
    size = len(codec.encode(0, Gears(0, 7, 0), 0))
    parts: list[bytes] = []
    total = 0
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


def noise(codec: FrameCodec, data: bytes) -> dict[str, Any]:
    """Decode ``data`` and apply it as the emulator would (one 4096-byte read at a time,
    a clock that does not move, so only the id and window rules act)."""
    cfg = Config.default()
    world = _World()
    emu = FishEmulator(cfg, world, _Silent(), codec=codec, clock=lambda: 0.0)
    dec = codec.decoder()
    frames = 0
    for i in range(0, len(data), 4096):
        got = dec.feed(data[i : i + 4096])
        frames += len(got)
        emu.apply(got)
    s = emu.stats
    return {
        "frames": frames,
        "unknown_id": s.unknown_fish,
        "stale": s.stale,
        "applied": frames - s.unknown_fish - s.stale,
        "acts": world.acts,
        "gears": [f"{g.speed_gear}/{g.direction_gear}/{g.turn_mode}" for g in s.gears],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    p.add_argument("--cases", type=int, default=20_000)
    p.add_argument("--pairs", type=int, default=3_000)
    p.add_argument("--exhaustive-frames", type=int, default=2)
    p.add_argument("--noise-bytes", type=int, default=1_000_000)
    p.add_argument("--seed", type=int, default=22)
    a = p.parse_args(argv)
    n = a.cases
    for name, codec in CODECS.items():
        rng = random.Random(a.seed)
        print(f"{name}:")
        for k in (1, 2, 3):
            w, lost = bit_errors(codec, k, n, rng)
            print(f"  {k}-bit errors, random:     wrong {w} of {n} ({100 * w / n:.2f} %), "
                  f"next frame lost {lost}")  # fmt: skip
        w = same_bit_pairs(codec, a.pairs, rng)
        print(f"  same bit in 2 body bytes:  wrong {w} of {a.pairs} ({100 * w / a.pairs:.1f} %)")
        for k in (1, 2, 3):
            w, pats = exhaustive(codec, k, a.exhaustive_frames, rng)
            print(f"  every {k}-bit error of {a.exhaustive_frames} frames: wrong {w} of {pats}")
        for bytewise in (False, True):
            w, lost = truncations(codec, n, rng, bytewise=bytewise)
            how = "next frame byte by byte" if bytewise else "one read"
            print(f"  truncated + next frame ({how}): wrong {w} of {n}, next frame lost {lost}")
        m = a.noise_bytes
        print(f"  {m} uniform random bytes: {noise(codec, rng.randbytes(m))}")
        print(f"  {m} protocol-looking bytes: {noise(codec, protocol_noise(codec, m, rng))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
