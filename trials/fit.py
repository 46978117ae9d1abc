"""Fit the simulator's fish to recorded runs, and check the fit open-loop (issue 23).

The model (what :mod:`hw.sim.world` swims and the config keys mean)
    A fish on gears ``(speed_gear, direction_gear, turn_mode)`` approaches the gears'
    steady values (:func:`hw.gears.steady_values`: ``fish.speed_table_mm_s[speed_gear]``
    and ``fish.turn_table_rad_s[direction_gear]``, times ``fish.sharp_turn_factor`` in
    sharp mode) through first-order lags: forward speed ``v`` with ``fish.speed_tau_s``
    (after a stop it glides on with the same lag) and turn rate ``w`` with
    ``fish.turn_tau_s``. The head point moves along the heading at ``v`` and the
    heading turns at ``w``::

        dv/dt = (V[g(t - d_v)] - v) / tau_v        x' = v cos h,  y' = v sin h
        dw/dt = (W[g(t - d_w)] - w) / tau_w        h' = w

    ``d_v`` and ``d_w`` are dead times (the radio, the drive servo); they are fitted and
    reported but the simulator has no such key.

How it is fitted
    From any trial log (``boxfish trial --log``, console recordings, excitation logs):
    each tick's commanded gears (held until the next tick) and the camera's observed
    head poses at their capture timestamps (``obs.t``; not the tick times). Frames seen
    twice and lost detections (confidence 0: the camera repeats the last pose) are
    dropped; samples near the box, the other fish or a wall (contact changes the
    motion) are left out and split the data into chunks, as are gaps and every
    :data:`CHUNK_S` seconds. Positions and headings are not differentiated: the model is
    integrated and fitted to them by robust least squares (``soft_l1`` loss, so outliers
    of the vision count little), with a free heading (and position) offset per chunk and
    a free deviation of the speed and turn rate from the model's at each chunk's start
    (decaying with the lag). For fixed lags the model is linear in the
    table values, so the gears' columns are integrated once per evaluation on a
    :data:`GRID_S` grid. First the heading (turn table, sharp factor, ``turn_tau_s``),
    then the positions along that heading (speed table, ``speed_tau_s``).

Uncertainty
    Standard errors from the Jacobian at the solution, ``s^2 (J' W J)^-1`` with the
    robust loss's weights ``W``, inflated by the residuals' serial correlation (the
    Bartlett sum of their autocorrelation over a second: the body wave and integrated
    model errors make neighbouring residuals alike, and ignoring it would claim too
    much).

Validation (:func:`validate`)
    Each logged gear sequence is replayed open-loop through the real simulator (one fish
    alone, the box outside the tank, camera noise, drops, disturbance and wakes off),
    from many start points along the log (the logged pose, and the speed and turn rate
    measured there), with the fitted model and with the model it started from; the
    position and heading errors against the recorded poses after 2, 5 and 10 s, median
    and p90 over the windows.

Pure: numpy, scipy and the simulator; nothing here imports the console.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.signal import lfilter

from core.config import (
    Config,
    ConfigError,
    FishConfig,
    FishModels,
    config_from_dict,
    config_to_dict,
)
from core.geometry import Pose, wrap_angle
from core.world import Scenario
from hw.gears import STOP_GEARS, STRAIGHT, Gears, to_gears
from trials.log import LogError, TrialLog, read_log

__all__ = [
    "CHUNK_S",
    "GRID_S",
    "HORIZONS_S",
    "MIN_DWELL_S",
    "FishFit",
    "FitError",
    "FitResult",
    "FishValidation",
    "Validation",
    "ValidationWindow",
    "fit_logs",
    "load_logs",
    "validate",
    "write_fit",
]

GRID_S = 0.02
"""Step of the grid the model is integrated on [s] (the simulator drives at 50 Hz)."""
CHUNK_S = 20.0
"""Longest stretch of samples fitted with one heading and position offset [s]."""
GAP_S = 1.0
"""A longer gap between usable samples starts a new chunk [s]."""
MIN_DWELL_S = 1.0
"""A gear is fitted when the fish spent at least this long in it in free water [s]; it
is reported (not null) when that is also at least two of the fitted time constants."""
HORIZONS_S = (2.0, 5.0, 10.0)
"""Validation horizons [s]."""
_MIN_CHUNK = 5
"""Fewer usable samples than this in a chunk: not fitted."""
_ACF_S = 1.0
"""Span of the residuals' autocorrelation in the uncertainty's inflation [s]."""

_wrap = np.vectorize(wrap_angle, otypes=[float])
N_SPEED, N_TURN = 16, 15


class FitError(ValueError):
    """The logs cannot identify what was asked; the message is one line naming the file
    (or the fish) and what is missing."""


# ---------------------------------------------------------------------------- the data


@dataclass(frozen=True)
class _Track:
    """One fish in one log, ready to fit.

    Attributes:
        path: the log.
        t: capture times of the usable samples [s].
        x, y, h: observed head poses [m, m, rad].
        chunk: chunk number of each sample (0, 1, ... within this track).
        cmd_t: tick times [s] (the gears hold from one to the next).
        cmd_g: gears at each tick, ``(n, 3)`` ints.
        t0: start of the model's time (the first tick or sample) [s].
    """

    path: str
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    h: np.ndarray
    chunk: np.ndarray
    cmd_t: np.ndarray
    cmd_g: np.ndarray
    t0: float

    @property
    def n_chunks(self) -> int:
        return int(self.chunk.max()) + 1 if len(self.chunk) else 0


def load_logs(logs: Iterable[str | os.PathLike[str] | TrialLog]) -> list[TrialLog]:
    """The logs read (paths) or as given; the reader's own error is one line.

    Raises:
        FitError: no logs, or one cannot be read (the reader's message: file:line).
    """
    out: list[TrialLog] = []
    for item in logs:
        if isinstance(item, TrialLog):
            out.append(item)
            continue
        try:
            out.append(read_log(item))
        except LogError as e:
            raise FitError(str(e)) from None
    if not out:
        raise FitError("no logs to fit")
    return out


def _check_tanks(logs: Sequence[TrialLog], base: Config) -> None:
    want = (base.tank.length_m, base.tank.width_m)
    for log in logs:
        got = (log.config.tank.length_m, log.config.tank.width_m)
        if not np.allclose(got, want, atol=1e-6):
            raise FitError(
                f"{log.path}: recorded in a {got[0]:g} x {got[1]:g} m tank, not the config's "
                f"{want[0]:g} x {want[1]:g} m (fit logs of one tank with its config)"
            )


def _near(head: tuple[float, float], log: TrialLog, obs_box: Any, others: Sequence[Any]) -> bool:
    """True when the head is near enough the box, another fish or a wall to touch it."""
    cfg = log.config
    fl = cfg.fish.length_m
    x, y = head
    # the head is the pose; the body behind it swings out by up to a length
    if min(x, y, cfg.tank.length_m - x, cfg.tank.width_m - y) < fl:
        return True
    if obs_box is not None:
        reach = 0.5 * math.hypot(cfg.box.length_m, cfg.box.width_m) + fl
        if math.hypot(x - obs_box.pose.x, y - obs_box.pose.y) < reach:
            return True
    for o in others:
        if o is not None and math.hypot(x - o.pose.x, y - o.pose.y) < 2.0 * fl:
            return True
    return False


def _track(log: TrialLog, i: int) -> _Track | str:
    """Fish ``i`` of ``log`` as a track, or why it has nothing to fit (a sentence)."""
    if not log.ticks:
        cut = f" ({log.notes[0]})" if log.notes and "incomplete" in log.notes[0] else ""
        return f"no ticks: the log ends after its header{cut}"
    if i >= len(log.scenario.fish):
        return f"the log has {len(log.scenario.fish)} fish"
    model = log.config.fish_for(i)
    cmd_t, cmd_g = [], []
    ts, xs, ys, hs, near = [], [], [], [], []
    frames: set[int] = set()
    last_t = -math.inf
    for tick in log.ticks:
        fd = tick.fish[i] if i < len(tick.fish) else None
        if fd is not None:
            g = fd.gears if fd.gears is not None else to_gears(fd.command, model)
            cmd_t.append(tick.time_s)
            cmd_g.append((g.speed_gear, g.direction_gear, g.turn_mode))
        ob = tick.observation
        tr = ob.fish[i] if i < len(ob.fish) else None
        if tr is None or tr.lost or ob.frame in frames or not ob.time_s > last_t:
            continue  # never seen, a repeated last pose, a frame seen before
        if not all(math.isfinite(v) for v in (tr.pose.x, tr.pose.y, tr.pose.heading)):
            continue
        frames.add(ob.frame)
        last_t = ob.time_s
        ts.append(ob.time_s)
        xs.append(tr.pose.x)
        ys.append(tr.pose.y)
        hs.append(tr.pose.heading)
        others = [f for j, f in enumerate(ob.fish) if j != i]
        near.append(_near((tr.pose.x, tr.pose.y), log, ob.box, others))
    if not cmd_t:
        return "no commands (no gears logged)"
    g_arr = np.array(cmd_g, dtype=int)
    stop = (STOP_GEARS.speed_gear, STOP_GEARS.direction_gear, STOP_GEARS.turn_mode)
    if np.all((g_arr == stop).all(axis=1)):
        return "no commands: it was told to stop at every tick"
    t = np.array(ts)
    keep = ~np.array(near, dtype=bool)
    if len(t) < _MIN_CHUNK:
        return f"no motion to fit: {len(t)} usable camera samples"
    xa, ya = np.array(xs), np.array(ys)
    if math.hypot(np.ptp(xa), np.ptp(ya)) < 0.01 and np.ptp(np.unwrap(hs)) < 0.1:
        return "no motion: the camera saw it move less than 1 cm and turn less than 6 deg"
    # chunks: split at left-out samples, gaps and every CHUNK_S
    chunk = np.full(len(t), -1)
    c, start, prev = -1, -math.inf, -math.inf
    for k in range(len(t)):
        if not keep[k]:
            prev = -math.inf
            continue
        if t[k] - prev > GAP_S or t[k] - start > CHUNK_S:
            c += 1
            start = t[k]
        chunk[k] = c
        prev = t[k]
    ok = chunk >= 0
    # drop chunks too short to fit, and renumber
    ids, counts = np.unique(chunk[ok], return_counts=True)
    good = set(ids[counts >= _MIN_CHUNK].tolist())
    ok &= np.isin(chunk, list(good))
    if not ok.any():
        return "no stretch of free swimming: every sample is near the box, a fish or a wall"
    remap = {old: new for new, old in enumerate(sorted(good))}
    chunk = np.array([remap[c] for c in chunk[ok]])
    ct = np.array(cmd_t)
    return _Track(
        path=log.path,
        t=t[ok],
        x=xa[ok],
        y=ya[ok],
        h=np.array(hs)[ok],
        chunk=chunk,
        cmd_t=ct,
        cmd_g=g_arr,
        t0=float(min(ct[0], t[0])),
    )


# ---------------------------------------------------------------------- the lag model


class _Grid:
    """A track's model time grid and the gears' occupancy on it."""

    def __init__(self, tr: _Track) -> None:
        self.tr = tr
        self.t0 = tr.t0 - GRID_S
        n = int(math.ceil((tr.t[-1] - self.t0) / GRID_S)) + 2
        self.tg = self.t0 + GRID_S * np.arange(n)
        # where the samples fall on the grid (linear interpolation)
        pos = (tr.t - self.t0) / GRID_S
        self.idx = np.clip(np.floor(pos).astype(int), 0, n - 2)
        self.frac = pos - self.idx
        # the chunk of each grid point (the nearest sample's)
        k = np.clip(np.searchsorted(tr.t, self.tg), 0, len(tr.t) - 1)
        km = np.clip(k - 1, 0, len(tr.t) - 1)
        pick = np.where(np.abs(tr.t[km] - self.tg) < np.abs(tr.t[k] - self.tg), km, k)
        self.gchunk = tr.chunk[pick]

    def at_samples(self, cols: np.ndarray) -> np.ndarray:
        """Grid columns ``(n_grid, k)`` interpolated at the sample times."""
        f = self.frac[:, None]
        return cols[self.idx] * (1.0 - f) + cols[self.idx + 1] * f

    def lagged(self, codes: np.ndarray, n_codes: int, tau: float, delay: float) -> np.ndarray:
        """First-order lags (``tau`` [s]) of the indicator of each state code, the
        commands delayed by ``delay`` [s], on the grid: ``(n_grid, n_codes + 1)``; the
        last column is the state held before the first command (starting at 1)."""
        tr = self.tr
        knots = np.concatenate(([self.t0], tr.cmd_t + delay, [self.tg[-1] + 1.0]))
        knots = np.maximum.accumulate(knots)
        states = np.concatenate(([n_codes], codes))  # before the first tick: "init"
        dur = np.diff(knots)
        onehot = np.zeros((len(states), n_codes + 1))
        onehot[np.arange(len(states)), states] = dur
        cum = np.vstack((np.zeros((1, n_codes + 1)), np.cumsum(onehot, axis=0)))
        # the cumulative occupancy is piecewise linear between the knots
        j = np.clip(np.searchsorted(knots, self.tg, side="right") - 1, 0, len(dur) - 1)
        into = np.clip(self.tg - knots[j], 0.0, dur[j])
        occ = cum[j] + (into / np.where(dur[j] > 0.0, dur[j], 1.0))[:, None] * onehot[j]
        u = np.diff(occ, axis=0) / GRID_S  # each cell's share of each state
        a = math.exp(-GRID_S / tau)
        x0 = np.zeros(n_codes + 1)
        x0[-1] = 1.0
        y, _ = lfilter([1.0 - a], [1.0, -a], u, axis=0, zi=(a * x0)[None, :])
        return np.vstack((x0[None, :], y))

    def occupancy(self, codes: np.ndarray, n_codes: int) -> np.ndarray:
        """Seconds spent in each state code inside the fitted chunks (no delay)."""
        tr = self.tr
        out = np.zeros(n_codes)
        ends = np.append(tr.cmd_t[1:], np.inf)
        for c in range(tr.n_chunks):
            sel = tr.t[tr.chunk == c]
            a, b = sel[0], sel[-1]
            lo, hi = np.maximum(tr.cmd_t, a), np.minimum(ends, b)
            np.add.at(out, codes, np.clip(hi - lo, 0.0, None))
        return out


def _cumtrapz(cols: np.ndarray) -> np.ndarray:
    out = np.zeros_like(cols)
    out[1:] = np.cumsum(0.5 * GRID_S * (cols[1:] + cols[:-1]), axis=0)
    return out


def _speed_codes(tr: _Track) -> np.ndarray:
    return tr.cmd_g[:, 0]


def _turn_codes(tr: _Track) -> np.ndarray:
    """Direction gear + 15 x turn mode: 0-14 normal, 15-29 sharp."""
    return tr.cmd_g[:, 1] + N_TURN * tr.cmd_g[:, 2]


# -------------------------------------------------------------------------- the fit


@dataclass(frozen=True)
class FishFit:
    """What the logs say about one fish.

    Attributes:
        index: the fish.
        speed_table_mm_s: steady speed per speed gear 0-15 [mm/s] (gear 0 is 0 by
            definition), None where the fish did not spend :data:`MIN_DWELL_S` in it.
        turn_table_rad_s: steady turn rate per direction gear 0-14 [rad/s, + left]
            (gear 7 is 0), None where not visited.
        sharp_turn_factor: sharp mode's factor, None when no gear was seen both ways.
        speed_tau_s, turn_tau_s: the lags [s]; None when no speed (direction) gear
            was visited.
        speed_delay_s, turn_delay_s: the fitted dead times [s] (no config key).
        uncertainty: standard errors under the same keys (lists with None).
        dwell_s: seconds spent per speed gear (``speed``), direction gear in normal
            (``turn``) and in sharp mode (``sharp``).
        samples: camera samples fitted.
        rms_position_mm, rms_heading_deg: robust RMS of the residuals (1.4826 MAD).
        logs: the logs that held this fish's data.
    """

    index: int
    speed_table_mm_s: tuple[float | None, ...]
    turn_table_rad_s: tuple[float | None, ...]
    sharp_turn_factor: float | None
    speed_tau_s: float | None
    turn_tau_s: float | None
    speed_delay_s: float
    turn_delay_s: float
    uncertainty: Mapping[str, Any]
    dwell_s: Mapping[str, tuple[float, ...]]
    samples: int
    rms_position_mm: float
    rms_heading_deg: float
    logs: tuple[str, ...]

    def to_json(self) -> dict[str, Any]:
        return {
            "speed_table_mm_s": list(self.speed_table_mm_s),
            "turn_table_rad_s": list(self.turn_table_rad_s),
            "sharp_turn_factor": self.sharp_turn_factor,
            "speed_tau_s": self.speed_tau_s,
            "turn_tau_s": self.turn_tau_s,
            "uncertainty": {
                k: (list(v) if isinstance(v, tuple) else v) for k, v in self.uncertainty.items()
            },
            "visited": {k: list(v) for k, v in self.dwell_s.items()},
            "delay_s": {"speed": self.speed_delay_s, "turn": self.turn_delay_s},
            "samples": self.samples,
            "rms": {"position_mm": self.rms_position_mm, "heading_deg": self.rms_heading_deg},
        }

    def model(self, base: FishConfig) -> FishConfig:
        """``base`` with the fitted values over it (unvisited gears keep base's)."""
        speed = tuple(
            (b if v is None else max(float(v), 0.0))
            for v, b in zip(self.speed_table_mm_s, base.speed_table_mm_s, strict=True)
        )
        speed = (0.0, *speed[1:])
        turn = []
        for g, (v, b) in enumerate(zip(self.turn_table_rad_s, base.turn_table_rad_s, strict=True)):
            val = b if v is None else float(v)
            # the schema's signs: 0-6 left (>= 0), 8-14 right (<= 0), 7 straight
            val = 0.0 if g == STRAIGHT else (max(val, 0.0) if g < STRAIGHT else min(val, 0.0))
            turn.append(val)
        factor = (
            base.sharp_turn_factor
            if self.sharp_turn_factor is None
            else max(1.0, self.sharp_turn_factor)
        )
        return dataclasses.replace(
            base,
            speed_table_mm_s=speed,
            turn_table_rad_s=tuple(turn),
            sharp_turn_factor=factor,
            speed_tau_s=base.speed_tau_s if self.speed_tau_s is None else self.speed_tau_s,
            turn_tau_s=base.turn_tau_s if self.turn_tau_s is None else self.turn_tau_s,
        )


def _model_items(model: FishConfig) -> dict[str, Any]:
    return {
        "speed_table_mm_s": [round(v, 2) for v in model.speed_table_mm_s],
        "turn_table_rad_s": [round(v, 5) for v in model.turn_table_rad_s],
        "sharp_turn_factor": round(model.sharp_turn_factor, 4),
        "speed_tau_s": round(model.speed_tau_s, 4),
        "turn_tau_s": round(model.turn_tau_s, 4),
    }


@dataclass(frozen=True)
class FitResult:
    """The fitted fish (those the logs could identify) and what was left out.

    Attributes:
        fish: one :class:`FishFit` per fitted fish, by index.
        base: the configuration the fit started from (its models fill unvisited gears).
        logs: the logs fitted.
        skipped: fish not fitted and why.
    """

    fish: tuple[FishFit, ...]
    base: Config
    logs: tuple[str, ...]
    skipped: Mapping[int, str] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """``{"fish": {"0": {...}, "1": {...}}}`` for the fitted fish."""
        return {"fish": {str(f.index): f.to_json() for f in self.fish}}

    def tables(self, base: Config | None = None) -> dict[str, Any]:
        """The ``[fish]`` table to merge into a config file: with one fitted fish its
        values as the shared model (every fish without a table of its own swims it), with
        two each in its own ``[fish.N]`` table."""
        base = base or self.base
        if len(self.fish) == 1:
            f = self.fish[0]
            return _model_items(f.model(base.fish_for(f.index)))
        return {str(f.index): _model_items(f.model(base.fish_for(f.index))) for f in self.fish}

    def config(self, base: Config | None = None) -> Config:
        """``base`` (default: the one the fit started from) with the fitted values:
        unvisited gears keep its values; per-fish tables when two fish were fitted."""
        base = base or self.base
        data = config_to_dict(base)
        fish = dict(data.get("fish", {}))
        tables = self.tables(base)
        if len(self.fish) == 1:
            # the shared model; a [fish.N] table of the base would still override it
            fish.update(tables)
            own = fish.get(str(self.fish[0].index))
            if isinstance(own, Mapping):
                fish[str(self.fish[0].index)] = {**own, **tables}
        else:
            for k, v in tables.items():
                fish[k] = {**fish.get(k, {}), **v}
        data["fish"] = fish
        return config_from_dict(data)


def _robust_scale(r: np.ndarray) -> float:
    r = r[np.isfinite(r)]
    if len(r) == 0:
        return 1.0
    return float(1.4826 * np.median(np.abs(r - np.median(r)))) or 1e-6


def _inflation(r: np.ndarray, chunks: np.ndarray, n_lag: int) -> float:
    """1 + 2 sum of the residuals' Bartlett-weighted autocorrelation within chunks."""
    num = np.zeros(n_lag + 1)
    for c in np.unique(chunks):
        rc = r[chunks == c]
        rc = rc - rc.mean()
        for lag in range(min(n_lag, len(rc) - 1) + 1):
            num[lag] += float(np.dot(rc[: len(rc) - lag], rc[lag:]))
    if num[0] <= 0.0:
        return 1.0
    rho = num[1:] / num[0]
    w = 1.0 - np.arange(1, n_lag + 1) / (n_lag + 1)
    return float(np.clip(1.0 + 2.0 * np.sum(w * rho), 1.0, 100.0))


def _covariance(
    J: np.ndarray, r: np.ndarray, scale: float, chunks: np.ndarray, n_lag: int
) -> np.ndarray:
    z = (r / scale) ** 2
    w = 1.0 / np.sqrt(1.0 + z)  # soft_l1's IRLS weights
    m, n = J.shape
    s2 = float(np.sum(w * r * r)) / max(float(np.sum(w)) - n, 1.0)
    M = J.T @ (J * w[:, None])
    cov = np.linalg.pinv(M) * s2
    return cov * _inflation(r * np.sqrt(w), chunks, n_lag)


def _soft_l1(r: np.ndarray, scale: float) -> float:
    """The soft_l1 cost ``sum 2 s^2 (sqrt(1 + (r/s)^2) - 1)``."""
    return float(np.sum(2.0 * scale * scale * (np.sqrt(1.0 + (r / scale) ** 2) - 1.0)))


def _levenberg_marquardt(
    residual: Any,
    jacobian: Any,
    p: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    scale: float,
    max_iter: int = 40,
) -> np.ndarray:
    """Minimise the soft_l1 cost of ``residual(p)`` within ``[lo, hi]``: Levenberg-
    Marquardt on the reweighted normal equations (``J' W J`` is one matrix product;
    the SVD a general solver does per step costs ten times more on these tall ``J``)."""
    r = residual(p)
    cost = _soft_l1(r, scale)
    lam = 1e-3
    for _ in range(max_iter):
        J = jacobian(p)
        w = 1.0 / np.sqrt(1.0 + (r / scale) ** 2)  # soft_l1's IRLS weights
        A = J.T @ (J * w[:, None])
        g = J.T @ (w * r)
        d = np.maximum(np.diag(A), 1e-12)
        improved = False
        while lam < 1e10:
            try:
                step = np.linalg.solve(A + lam * np.diag(d), -g)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            q = np.clip(p + step, lo, hi)
            rq = residual(q)
            cq = _soft_l1(rq, scale)
            if cq < cost:
                improved = True
                done = cost - cq < 1e-7 * cost or np.all(np.abs(q - p) <= 1e-8 * (1.0 + np.abs(p)))
                p, r, cost = q, rq, cq
                lam = max(lam / 3.0, 1e-9)
                break
            lam *= 4.0
        if not improved or done:
            break
    return p


class _Problem:
    """One stage of the fit (turn, then speed) over all tracks of one fish.

    The prediction is ``sum_k table_k * column_k(tau, delay)`` plus, per chunk, an
    offset (heading, or x and y) and a deviation of the state from the model's at the
    chunk's start that decays with the lag (a fish just freed from the box or a wall,
    or a log that starts mid-run). ``table`` holds the visited gears' values (the others
    are fixed at the base's); the turn stage also fits the sharp factor.
    """

    def __init__(
        self,
        grids: Sequence[_Grid],
        kind: str,
        base: FishConfig,
        visited: np.ndarray,
        fit_factor: bool,
        headings: Sequence[np.ndarray] | None = None,
    ) -> None:
        self.grids = grids
        self.kind = kind
        self.base = base
        self.visited = visited  # gear indices fitted
        self.fit_factor = fit_factor
        self.headings = headings  # the speed stage: the grid heading of each track
        if kind == "turn":
            self.n_codes = 2 * N_TURN
            self.n_table = N_TURN
            self.fixed = np.array(base.turn_table_rad_s)
        else:
            self.n_codes = N_SPEED
            self.n_table = N_SPEED
            self.fixed = np.array(base.speed_table_mm_s) / 1000.0
        self.dims = 1 if kind == "turn" else 2
        self.chunk_base = np.cumsum([0] + [g.tr.n_chunks for g in grids])
        self.n_chunks = int(self.chunk_base[-1])
        self.n_nl = 2 + (1 if fit_factor else 0)
        self.n_lin = len(visited) + self.n_chunks + self.dims * self.n_chunks
        self.obs = np.concatenate(
            [g.tr.h if kind == "turn" else np.concatenate((g.tr.x, g.tr.y)) for g in grids]
        )
        # the chunk of each residual row (x and y rows apart), for the correlation
        self.row_chunk = np.concatenate(
            [
                g.tr.chunk + self.chunk_base[k] + self.n_chunks * d
                for k, g in enumerate(grids)
                for d in range(self.dims)
            ]
        )
        # the global chunk of each row (x and y rows alike)
        self.row_global = np.concatenate(
            [np.tile(g.tr.chunk + self.chunk_base[k], self.dims) for k, g in enumerate(grids)]
        )
        self.row_dim = np.concatenate([np.repeat(np.arange(self.dims), len(g.tr.t)) for g in grids])
        self._cache: tuple[tuple[float, float, float], np.ndarray] | None = None

    # columns --------------------------------------------------------------------
    def grid_columns(self, g: _Grid, k: int, tau: float, delay: float, factor: float) -> np.ndarray:
        """The model's columns on the grid, ``(n_grid, n_table + 1)``: each gear's unit
        value lagged (the turn stage: sharp mode times ``factor``), and the decaying
        deviation from each chunk's start last; integrated (turn) or not (speed)."""
        tr = g.tr
        starts = np.array([tr.t[tr.chunk == c][0] for c in range(tr.n_chunks)])
        age = g.tg - starts[g.gchunk]
        dev = np.where(age >= 0.0, np.exp(-np.clip(age, 0.0, None) / tau), 0.0)
        if self.kind == "turn":
            lag = g.lagged(_turn_codes(tr), self.n_codes, tau, delay)
            rate = lag[:, :N_TURN] + factor * lag[:, N_TURN : 2 * N_TURN]
            return _cumtrapz(np.hstack((rate, dev[:, None])))
        lag = g.lagged(_speed_codes(tr), self.n_codes, tau, delay)
        return np.hstack((lag[:, :N_SPEED], dev[:, None]))

    def _columns(self, g: _Grid, k: int, tau: float, delay: float, factor: float) -> np.ndarray:
        """The columns at the samples, ``(rows, n_table + 1)`` (speed: x rows, y rows)."""
        cols = self.grid_columns(g, k, tau, delay, factor)
        if self.kind == "turn":
            return g.at_samples(cols)
        assert self.headings is not None
        hg = self.headings[k]
        cx = g.at_samples(_cumtrapz(cols * np.cos(hg)[:, None]))
        cy = g.at_samples(_cumtrapz(cols * np.sin(hg)[:, None]))
        return np.vstack((cx, cy))

    def split(
        self, p: np.ndarray
    ) -> tuple[float, float, float, np.ndarray, np.ndarray, np.ndarray]:
        """``(tau, delay, factor, visited values, chunk deviations, chunk offsets)``."""
        tau, delay = float(p[0]), float(p[1])
        factor = float(p[2]) if self.fit_factor else self.base.sharp_turn_factor
        i = self.n_nl
        nv = len(self.visited)
        vals = p[i : i + nv]
        dev = p[i + nv : i + nv + self.n_chunks]
        offs = p[i + nv + self.n_chunks :]
        return tau, delay, factor, vals, dev, offs

    def table(self, vals: np.ndarray) -> np.ndarray:
        t = self.fixed.copy()
        t[self.visited] = vals
        return t

    def _blocks(self, tau: float, delay: float, factor: float) -> np.ndarray:
        key = (tau, delay, factor)
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        cols = np.vstack(
            [self._columns(g, k, tau, delay, factor) for k, g in enumerate(self.grids)]
        )
        self._cache = (key, cols)
        return cols

    def predict(self, p: np.ndarray, cols: np.ndarray | None = None) -> np.ndarray:
        tau, delay, factor, vals, dev, offs = self.split(p)
        if cols is None:
            cols = self._blocks(tau, delay, factor)
        pred = cols[:, : self.n_table] @ self.table(vals)
        pred += cols[:, -1] * dev[self.row_global]
        pred += offs[self.row_global + self.n_chunks * self.row_dim]
        return pred

    def residual(self, p: np.ndarray) -> np.ndarray:
        d = self.predict(p) - self.obs
        return _wrap(d) if self.kind == "turn" else d

    def design(self, cols: np.ndarray) -> np.ndarray:
        """The columns of the parameters the prediction is linear in (the visited gears'
        values, the chunks' deviations and offsets), ``(rows, n_lin)``."""
        rows = len(self.obs)
        nv = len(self.visited)
        A = np.zeros((rows, self.n_lin))
        A[:, :nv] = cols[:, self.visited]
        r = np.arange(rows)
        A[r, nv + self.row_global] = cols[:, -1]
        A[r, nv + self.n_chunks + self.row_global + self.n_chunks * self.row_dim] = 1.0
        return A

    def jacobian(self, p: np.ndarray) -> np.ndarray:
        tau, delay, factor, *_ = self.split(p)
        cols = self._blocks(tau, delay, factor)
        J = np.zeros((len(self.obs), len(p)))
        # the lags and the factor: forward differences of the whole prediction (the
        # columns are smooth in them; one evaluation each)
        here = self.predict(p, cols)
        steps = [max(1e-4, 1e-3 * tau), 1e-3] + ([1e-3] if self.fit_factor else [])
        for j, hstep in enumerate(steps):
            hi = p.copy()
            hi[j] += hstep
            tau_h, delay_h, factor_h, *_ = self.split(hi)
            cols_h = np.vstack(
                [self._columns(g, k, tau_h, delay_h, factor_h) for k, g in enumerate(self.grids)]
            )
            J[:, j] = (self.predict(hi, cols_h) - here) / hstep
        J[:, self.n_nl :] = self.design(cols)
        return J

    def initial(self, tau: float, delay: float) -> np.ndarray:
        """A start: the base's lags and factor, the linear values by least squares."""
        nl = [tau, delay] + ([self.base.sharp_turn_factor] if self.fit_factor else [])
        p = np.concatenate((nl, np.zeros(self.n_lin)))
        nv = len(self.visited)
        p[self.n_nl : self.n_nl + nv] = self.fixed[self.visited]
        lin = self.jacobian(p)[:, self.n_nl :]
        fixed_part = self.predict(p) - lin @ p[self.n_nl :]
        y = self.obs.copy()
        if self.kind == "turn":
            for c in np.unique(self.row_global):  # unwrapped per chunk for this start
                sel = self.row_global == c
                y[sel] = np.unwrap(y[sel])
        sol, *_ = np.linalg.lstsq(lin, y - fixed_part, rcond=None)
        p[self.n_nl :] = sol
        return p

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.full(self.n_nl + self.n_lin, -np.inf)
        hi = np.full(self.n_nl + self.n_lin, np.inf)
        lo[0], hi[0] = 0.02, 20.0
        lo[1], hi[1] = 0.0, 1.0
        if self.fit_factor:
            lo[2], hi[2] = 1.0, 10.0
        return lo, hi

    def solve(self, tau0: float, delay0: float) -> tuple[np.ndarray, np.ndarray, float]:
        """The fitted parameters, their covariance and the residuals' robust scale (two
        passes, the second with the robust scale of the first's residuals)."""
        p = self.initial(tau0, delay0)
        lo, hi = self.bounds()
        p = np.clip(p, lo + 1e-9, hi - 1e-9)
        scale = 3.0 * _robust_scale(self.residual(p))
        for _ in range(2):
            p = _levenberg_marquardt(self.residual, self.jacobian, p, lo, hi, scale)
            scale = 3.0 * _robust_scale(self.residual(p))
        r = self.residual(p)
        t0 = self.grids[0].tr.t
        dt = float(np.median(np.diff(t0))) if len(t0) > 1 else 0.1
        n_lag = max(1, int(round(_ACF_S / max(dt, 1e-3))))
        cov = _covariance(self.jacobian(p), r, scale, self.row_chunk, n_lag)
        return p, cov, _robust_scale(r)

    def grid_values(self, p: np.ndarray) -> list[np.ndarray]:
        """The fitted model on each track's grid (the turn stage: its heading)."""
        tau, delay, factor, vals, dev, offs = self.split(p)
        table = self.table(vals)
        out = []
        for k, g in enumerate(self.grids):
            cols = self.grid_columns(g, k, tau, delay, factor)
            c = g.gchunk + self.chunk_base[k]
            out.append(cols[:, : self.n_table] @ table + cols[:, -1] * dev[c] + offs[c])
        return out


def fit_logs(
    logs: Iterable[str | os.PathLike[str] | TrialLog],
    fish: int | None = None,
    base: Config | None = None,
    *,
    min_dwell_s: float = MIN_DWELL_S,
) -> FitResult:
    """Fit each fish's gear tables and lags to the logs (see the module docstring).

    Args:
        logs: trial logs (paths or read logs) that carry poses and commanded gears.
        fish: fit only this fish; default every fish the logs can identify.
        base: the starting model (its tank must be the logs'; it fills unvisited gears
            and seeds the fit); default the built-in configuration.
        min_dwell_s: a gear is fitted when the fish spent this long in it [s].

    Raises:
        FitError: nothing to fit, one line naming the file or fish and what is missing
            (no commands, no motion, one gear only, an unreadable or truncated log,
            another tank size).
    """
    base = base or Config()
    read = load_logs(logs)
    _check_tanks(read, base)
    n_fish = max(len(log.scenario.fish) for log in read)
    wanted = [fish] if fish is not None else list(range(n_fish))
    if fish is not None and not 0 <= fish < n_fish:
        raise FitError(f"fish {fish}: the logs have fish 0-{n_fish - 1}")
    fits: list[FishFit] = []
    skipped: dict[int, str] = {}
    for i in wanted:
        tracks: list[_Track] = []
        why: list[str] = []
        for log in read:
            tr = _track(log, i)
            if isinstance(tr, str):
                why.append(f"{log.path}: {tr}")
            else:
                tracks.append(tr)
        if not tracks:
            skipped[i] = "; ".join(why)
            continue
        held = _held_gears(tracks)
        long_ones = [g for g, t in held.items() if t >= min_dwell_s]
        if len(long_ones) < 2:
            most = max(held, key=lambda g: held[g])
            skipped[i] = (
                f"{', '.join(tr.path for tr in tracks)}: one gear only {most} for fish {i} "
                f"(held {held[most]:.1f} s; no other for {min_dwell_s:g} s): a fit needs steps "
                f"between gears"
            )
            continue
        fits.append(_fit_fish(i, tracks, base.fish_for(i), min_dwell_s))
    if not fits:
        if len(skipped) == 1:
            ((i, why_one),) = skipped.items()
            raise FitError(f"fish {i}: {why_one}" if "fish" not in why_one else why_one)
        raise FitError(
            "nothing to fit: " + " | ".join(f"fish {i}: {w}" for i, w in skipped.items())
        )
    return FitResult(
        fish=tuple(fits),
        base=base,
        logs=tuple(log.path for log in read),
        skipped=skipped,
    )


def _held_gears(tracks: Sequence[_Track]) -> dict[tuple[int, int, int], float]:
    """Seconds each gear triple was commanded (each tick's gears until the next)."""
    held: dict[tuple[int, int, int], float] = {}
    for tr in tracks:
        ends = np.append(tr.cmd_t[1:], tr.t[-1])
        for g, a, b in zip(tr.cmd_g.tolist(), tr.cmd_t, ends, strict=True):
            key = (int(g[0]), int(g[1]), int(g[2]))
            held[key] = held.get(key, 0.0) + max(float(b - a), 0.0)
    return held


def _fit_fish(i: int, tracks: list[_Track], base: FishConfig, min_dwell: float) -> FishFit:
    grids = [_Grid(tr) for tr in tracks]
    speed_dwell = sum(g.occupancy(_speed_codes(g.tr), N_SPEED) for g in grids)
    turn_dwell = sum(g.occupancy(_turn_codes(g.tr), 2 * N_TURN) for g in grids)
    assert isinstance(speed_dwell, np.ndarray) and isinstance(turn_dwell, np.ndarray)
    normal, sharp = turn_dwell[:N_TURN], turn_dwell[N_TURN:]
    fit_factor = bool(
        np.any((normal >= min_dwell) & (sharp >= min_dwell) & (np.arange(N_TURN) != STRAIGHT))
    )
    turn_vis = np.array(
        [
            g
            for g in range(N_TURN)
            if g != STRAIGHT and (normal[g] >= min_dwell or (fit_factor and sharp[g] >= min_dwell))
        ],
        dtype=int,
    )
    speed_vis = np.array([g for g in range(1, N_SPEED) if speed_dwell[g] >= min_dwell], dtype=int)
    if len(turn_vis) == 0 and len(speed_vis) == 0:
        raise FitError(
            f"fish {i}: no gear held for {min_dwell:g} s in free water in "
            f"{', '.join(tr.path for tr in tracks)}"
        )
    # the heading first
    turn = _Problem(grids, "turn", base, turn_vis, fit_factor)
    pt, cov_t, sd_h = turn.solve(base.turn_tau_s, 0.05)
    tau_w, d_w, factor, wvals, _, _ = turn.split(pt)
    se_t = np.sqrt(np.clip(np.diag(cov_t), 0.0, None))
    headings = turn.grid_values(pt)  # the heading on each grid, for the positions
    speed = _Problem(grids, "speed", base, speed_vis, False, headings)
    ps, cov_s, sd_p = speed.solve(base.speed_tau_s, 0.1)
    tau_v, d_v, _, vvals, _, _ = speed.split(ps)
    se_s = np.sqrt(np.clip(np.diag(cov_s), 0.0, None))

    speed_tab: list[float | None] = [None] * N_SPEED
    speed_se: list[float | None] = [None] * N_SPEED
    speed_tab[0], speed_se[0] = 0.0, 0.0
    # a gear counts when held (in all) for two of the fitted time constants too: in a
    # shorter visit its value is read off the lag's start and rests on the lag
    long_v = max(min_dwell, 2.0 * tau_v)
    long_w = max(min_dwell, 2.0 * tau_w)
    held_w = normal + (sharp if fit_factor else 0.0)
    for j, g in enumerate(speed_vis.tolist()):
        if speed_dwell[g] < long_v:
            continue
        speed_tab[g] = float(vvals[j] * 1000.0)
        speed_se[g] = float(se_s[speed.n_nl + j] * 1000.0)
    turn_tab: list[float | None] = [None] * N_TURN
    turn_se: list[float | None] = [None] * N_TURN
    turn_tab[STRAIGHT], turn_se[STRAIGHT] = 0.0, 0.0
    for j, g in enumerate(turn_vis.tolist()):
        if held_w[g] < long_w:
            continue
        turn_tab[g] = float(wvals[j])
        turn_se[g] = float(se_t[turn.n_nl + j])
    uncertainty = {
        "speed_table_mm_s": tuple(speed_se),
        "turn_table_rad_s": tuple(turn_se),
        "sharp_turn_factor": float(se_t[2]) if fit_factor else None,
        "speed_tau_s": float(se_s[0]) if len(speed_vis) else None,
        "turn_tau_s": float(se_t[0]) if len(turn_vis) else None,
        "speed_delay_s": float(se_s[1]),
        "turn_delay_s": float(se_t[1]) if len(turn_vis) else None,
    }
    return FishFit(
        index=i,
        speed_table_mm_s=tuple(speed_tab),
        turn_table_rad_s=tuple(turn_tab),
        sharp_turn_factor=float(factor) if fit_factor else None,
        speed_tau_s=float(tau_v) if len(speed_vis) else None,
        turn_tau_s=float(tau_w) if len(turn_vis) else None,
        speed_delay_s=float(d_v),
        turn_delay_s=float(d_w),
        uncertainty=uncertainty,
        dwell_s={
            "speed": tuple(round(float(v), 2) for v in speed_dwell),
            "turn": tuple(round(float(v), 2) for v in normal),
            "sharp": tuple(round(float(v), 2) for v in sharp),
        },
        samples=int(sum(len(tr.t) for tr in tracks)),
        rms_position_mm=float(sd_p * 1000.0),
        rms_heading_deg=float(math.degrees(sd_h)),
        logs=tuple(dict.fromkeys(tr.path for tr in tracks)),
    )


# ------------------------------------------------------------------------ writing it


def write_fit(
    result: FitResult, path: str | os.PathLike[str], base: Config | None = None
) -> Config:
    """Merge the fitted ``[fish]`` values into the config file at ``path`` atomically,
    keeping the rest of the file as written (created when missing).

    Returns:
        The configuration the file now holds (over ``base``, default the fit's base).

    Raises:
        ConfigError: the existing file is not a valid config (it is left as it is).
    """
    from core.tomlfile import in_file, read_toml, write_toml_atomic

    p = Path(path)
    base = base or result.base
    raw = read_toml(p, "config file") if p.exists() else {}
    try:
        config_from_dict(raw, base)  # refuse a broken file before writing anything
    except ConfigError as e:
        raise in_file(e, p) from None
    fish = dict(raw.get("fish", {}))
    tables = result.tables(base)
    if len(result.fish) == 1:
        own = str(result.fish[0].index)
        if isinstance(fish.get(own), Mapping):
            fish[own] = {**fish[own], **tables}
        else:
            fish.update(tables)
    else:
        for k, v in tables.items():
            fish[k] = {**(fish.get(k) or {}), **v}
    merged = {**raw, "fish": fish}
    try:
        config = config_from_dict(merged, base)
    except ConfigError as e:
        raise in_file(e, p) from None
    write_toml_atomic(merged, p)
    return config


# ---------------------------------------------------------------------- validation


@dataclass(frozen=True)
class ValidationWindow:
    """One open-loop replay: the recorded path and the two simulated ones.

    Attributes:
        log: the log.
        start_s: capture time of the start sample [s].
        times: sample times from the start [s].
        recorded: recorded head poses ``(n, 3)`` (x, y, heading).
        fitted: the simulator with the fitted model, at the same times.
        start_model: the simulator with the starting model.
    """

    log: str
    start_s: float
    times: np.ndarray
    recorded: np.ndarray
    fitted: np.ndarray
    start_model: np.ndarray


@dataclass(frozen=True)
class FishValidation:
    """The open-loop errors of one fish: ``errors[model][horizon]`` =
    ``{"position_m": {"median", "p90"}, "heading_deg": {...}, "windows": n}``."""

    index: int
    errors: Mapping[str, Mapping[str, Mapping[str, Any]]]
    windows: tuple[ValidationWindow, ...]


@dataclass(frozen=True)
class Validation:
    """The open-loop check of a fit, per fish."""

    fish: tuple[FishValidation, ...]
    horizons_s: tuple[float, ...] = HORIZONS_S

    def to_json(self) -> dict[str, Any]:
        return {
            "horizons_s": list(self.horizons_s),
            "fish": {str(f.index): f.errors for f in self.fish},
        }


def _replay_config(config: Config, i: int) -> Config:
    """A one-fish simulator of fish ``i``'s model, noise and disturbances off."""
    # fish i's own model as the one fish's shared model (the replay swims one fish)
    model = dataclasses.replace(config.fish_for(i), per_fish=FishModels())
    sim = dataclasses.replace(
        config.sim,
        position_noise_m=0.0,
        heading_noise_deg=0.0,
        drop_probability=0.0,
        disturbance=False,
        waves=False,
    )
    return config.replace(fish=model, sim=sim)


class _Replayer:
    """The simulator replaying one fish's gears open-loop."""

    def __init__(self, config: Config) -> None:
        from hw.sim.world import SimWorld

        self.config = config
        self.world = SimWorld(config, seed=0)
        L, W = config.tank.length_m, config.tank.width_m
        # the box far outside the tank: out of the way
        self.scenario = Scenario(
            name="replay",
            box=Pose(-10.0 * L, -10.0 * W, 0.0),
            goal=(-10.0 * L, -10.0 * W),
            fish=(Pose(0.5 * L, 0.5 * W, 0.0),),
        )
        self.world.reset(self.scenario, seed=0)

    def start(self, pose: Pose, speed: float, turn_rate: float) -> None:
        w = self.world
        w.reset(self.scenario, seed=0)
        w.set_pose(0, pose, speed=speed, turn_rate=turn_rate)

    def gears(self, g: Gears) -> None:
        self.world.set_gears(0, g)

    def pose(self) -> tuple[float, float, float]:
        p = self.world.truth().fish[0].pose
        return (p.x, p.y, p.heading)

    def close(self) -> None:
        self.world.close()


def _local_rates(tr: _Track, k: int) -> tuple[float, float]:
    """Speed along the heading and turn rate at sample ``k``, by a straight-line fit of
    the chunk's samples within 0.3 s (model-free: the same start for both models)."""
    sel = (tr.chunk == tr.chunk[k]) & (np.abs(tr.t - tr.t[k]) <= 0.3)
    t = tr.t[sel] - tr.t[k]
    if len(t) < 3:
        return 0.0, 0.0
    h = np.unwrap(tr.h[sel])
    vx = np.polyfit(t, tr.x[sel], 1)[0]
    vy = np.polyfit(t, tr.y[sel], 1)[0]
    w = np.polyfit(t, h, 1)[0]
    hk = tr.h[k]
    return max(0.0, float(vx * math.cos(hk) + vy * math.sin(hk))), float(w)


def _replay(rep: _Replayer, tr: _Track, k: int, until_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Replay from sample ``k`` for ``until_s`` seconds: sample times (relative) and the
    simulated poses at them."""
    t0 = tr.t[k]
    sel = np.nonzero((tr.t >= t0) & (tr.t <= t0 + until_s + 1e-9))[0]
    speed, rate = _local_rates(tr, k)
    rep.start(Pose(tr.x[k], tr.y[k], tr.h[k]), speed, rate)
    j = int(np.searchsorted(tr.cmd_t, t0, side="right")) - 1
    if j >= 0:
        rep.gears(Gears(*tr.cmd_g[j].tolist()))
    else:
        rep.gears(STOP_GEARS)
    events = [(tt, "gear", jj) for jj, tt in enumerate(tr.cmd_t) if t0 < tt <= t0 + until_s]
    events += [(tr.t[s], "sample", s) for s in sel]
    events.sort(key=lambda e: (e[0], 0 if e[1] == "gear" else 1))
    now = t0
    out = []
    for tt, what, idx in events:
        if tt > now:
            rep.world.advance(tt - now)
            now = tt
        if what == "gear":
            rep.gears(Gears(*tr.cmd_g[idx].tolist()))
        else:
            out.append(rep.pose())
    return tr.t[sel] - t0, np.array(out)


def validate(
    logs: Iterable[str | os.PathLike[str] | TrialLog],
    fitted: Config,
    start: Config,
    *,
    fish: Sequence[int] | None = None,
    stride_s: float = 5.0,
    horizons_s: Sequence[float] = HORIZONS_S,
) -> Validation:
    """Replay the logged gears open-loop through the simulator with ``fitted`` and with
    ``start`` (see the module docstring).

    Args:
        logs: the logs (paths or read logs).
        fitted: the configuration with the fitted models (``FitResult.config``).
        start: the configuration the fit started from.
        fish: the fish to check; default every fish with commands in the logs.
        stride_s: one window every this many seconds of usable samples [s].
        horizons_s: where the errors are taken [s].

    Raises:
        FitError: a log cannot be read.
    """
    read = load_logs(logs)
    horizon = max(horizons_s)
    n_fish = max(len(log.scenario.fish) for log in read)
    out: list[FishValidation] = []
    for i in fish if fish is not None else range(n_fish):
        tracks = [tr for log in read if not isinstance(tr := _track(log, i), str)]
        if not tracks:
            continue
        reps = {
            "fitted": _Replayer(_replay_config(fitted, i)),
            "start": _Replayer(_replay_config(start, i)),
        }
        errs: dict[str, dict[float, list[tuple[float, float]]]] = {
            m: {h: [] for h in horizons_s} for m in reps
        }
        windows: list[ValidationWindow] = []
        try:
            for tr in tracks:
                next_t = -math.inf
                for k in range(len(tr.t)):
                    if tr.t[k] < next_t:
                        continue
                    # the window: the same chunk (free swimming) far enough ahead
                    same = tr.chunk == tr.chunk[k]
                    end = tr.t[same].max()
                    if end - tr.t[k] < min(horizons_s) - 0.05:
                        continue
                    next_t = tr.t[k] + stride_s
                    paths = {}
                    times = np.empty(0)
                    for m, rep in reps.items():
                        times, paths[m] = _replay(rep, tr, k, min(horizon, end - tr.t[k]))
                    sel = (tr.t >= tr.t[k]) & (tr.t <= tr.t[k] + times[-1] + 1e-9)
                    rec = np.column_stack((tr.x[sel], tr.y[sel], tr.h[sel]))
                    windows.append(
                        ValidationWindow(
                            tr.path, float(tr.t[k]), times, rec, paths["fitted"], paths["start"]
                        )
                    )
                    for h in horizons_s:
                        j = int(np.argmin(np.abs(times - h)))
                        if abs(times[j] - h) > 0.15:
                            continue
                        for m in reps:
                            sim = paths[m][j]
                            e_pos = math.hypot(sim[0] - rec[j, 0], sim[1] - rec[j, 1])
                            e_h = abs(math.degrees(wrap_angle(sim[2] - rec[j, 2])))
                            errs[m][h].append((e_pos, e_h))
        finally:
            for rep in reps.values():
                rep.close()
        table: dict[str, dict[str, dict[str, Any]]] = {}
        for m in reps:
            table[m] = {}
            for h in horizons_s:
                e = np.array(errs[m][h]) if errs[m][h] else np.empty((0, 2))
                stat = {
                    "windows": int(len(e)),
                    "position_m": _stats(e[:, 0]) if len(e) else None,
                    "heading_deg": _stats(e[:, 1]) if len(e) else None,
                }
                table[m][f"{h:g}"] = stat
        out.append(FishValidation(i, table, tuple(windows)))
    return Validation(tuple(out), tuple(horizons_s))


def _stats(a: np.ndarray) -> dict[str, float]:
    return {"median": float(np.median(a)), "p90": float(np.percentile(a, 90))}
