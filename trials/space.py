"""What ``boxfish tune`` may change, within which bounds, and how a candidate becomes a
configuration.

A :class:`Space` is a list of :class:`Param`. Each continuous parameter is searched in
a unit coordinate ``u`` in [-1, 1] with ``u = 0`` at the baseline's value (the search
starts from the configuration in force) and ``u = -1`` / ``+1`` at the lower / upper
bound, linear on each side — except for a baseline on a bound (the paper's 0 for a gain
it does not have), where u spans the range linearly and the baseline is u = -1 or +1,
so no half of u is flat; a discrete one (a boolean ``[control]`` key) is a choice.

**The fuzzy sets** (``fuzzy`` space). Every distinct breakpoint strictly inside a
variable's universe is one parameter; the breakpoints on the universe's edges stay
there (a shoulder stays a shoulder). A breakpoint shared by several sets (the speed
set S ends where M peaks) stays shared, and variables that are equal in the baseline
move together (``WL`` and ``WR``, ``VL`` and ``VR``: left and right are roles, not
different fish), as does the mirror image of an input that is symmetric about 0 (the
push controller's ``theta``). Each breakpoint may move at most 45 % of the way to
each neighbouring breakpoint, so the order of all breakpoints never changes: every
candidate has the same shape, ordering and coverage as the baseline, and none is
refused by :func:`core.fuzzy_spec.validate_spec` (the property tests check it).
A parameter is named after the first set point that holds it, points lettered
``a b c d``: ``fuzzy.push.theta.PS.b`` (0.2 rad in the defaults; it also moves
``NS.b``, ``PM.a`` and ``NM.c``). A Gaussian set (the Fuzzy tab can make one) is left
as it is: its mean and sigma are not breakpoints.

**The control gains** (``control`` space): the keys the schema declares with a
``tune=(lo, hi)`` range (:func:`core.config.extension`).

**A space file** (``--space FILE.toml``) picks parameters of both and narrows their
bounds::

    [tune]
    "control.heading_gain" = [1.0, 3.0]
    "fuzzy.push.theta.PS.b" = [0.16, 0.28]
    "control.make_room" = [false, true]     # a boolean [control] key: a choice

Bounds must lie within what the declaration allows (the 45 % rule, the schema's range,
widened to the value in force when that lies outside it) and include the value in
force; a boolean ``[control]`` extension key may be a choice. Anything else is refused
with one line naming the key.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from core.config import Config, ConfigError, FuzzyConfig, extensions, tune_range, with_key
from core.fuzzy_spec import ControllerSpec, SetSpec, VariableSpec, validate_spec
from core.tomlfile import read_toml

__all__ = ["MOVE", "SPACES", "Param", "Space", "load_space"]

MOVE = 0.45
"""The most a breakpoint moves toward a neighbouring breakpoint, as a fraction of the
gap between them (< 0.5, so two neighbours never meet)."""

SPACES = ("fuzzy", "control", "all")
"""The named spaces of ``--space``."""

_LETTERS = "abcd"


@dataclass(frozen=True)
class Param:
    """One searched value.

    Attributes:
        name: the parameter's name (a config key, or ``fuzzy.<controller>.<variable>.
            <set>.<point>`` for a breakpoint).
        lo, hi: its bounds (in the key's units); for a choice, the choices.
        base: the baseline's value (``u = 0``).
        kind: ``"float"`` or ``"choice"``.
        moves: for a breakpoint, every (controller, role, variable, set, point index,
            sign) it sets: the value times ``sign`` (-1 for a mirror image).
    """

    name: str
    lo: Any
    hi: Any
    base: Any
    kind: str = "float"
    moves: tuple[tuple[str, str, str, str, int, int], ...] = ()

    @property
    def _on_bound(self) -> bool:
        """The baseline sits on a bound (the paper's 0 for a gain it does not have)."""
        return self.lo < self.hi and self.base in (self.lo, self.hi)

    def value(self, u: Any) -> Any:
        """The value of unit coordinate ``u`` (a choice: ``u`` is the value).

        Linear on each side of the baseline (u = 0); a baseline on a bound would leave
        one side of u flat, so then u spans [lo, hi] linearly instead (the baseline is
        u = -1 or +1)."""
        if self.kind == "choice":
            return u
        u = min(1.0, max(-1.0, float(u)))
        if self._on_bound:
            return self.lo + (u + 1.0) / 2.0 * (self.hi - self.lo)
        pivot = self.base  # within [lo, hi]: the declaration and the space file see to it
        return pivot + u * ((pivot - self.lo) if u < 0 else (self.hi - pivot))

    def unit(self, value: Any) -> Any:
        """The unit coordinate of ``value`` (the inverse of :meth:`value`)."""
        if self.kind == "choice":
            return value
        if self._on_bound:
            return 2.0 * (value - self.lo) / (self.hi - self.lo) - 1.0
        pivot = self.base
        if value < pivot:
            return -(pivot - value) / (pivot - self.lo) if pivot > self.lo else 0.0
        return (value - pivot) / (self.hi - pivot) if self.hi > pivot else 0.0

    def describe(self) -> dict[str, Any]:
        """A JSON-ready description (what a study and a preset record)."""
        if self.kind == "choice":  # lists: what a JSON round trip (a study's record) gives
            return {"lo": list(self.lo), "hi": list(self.hi), "base": self.base, "choice": True}
        return {"lo": self.lo, "hi": self.hi, "base": self.base}


@dataclass(frozen=True)
class Space:
    """A search space over a baseline configuration.

    Attributes:
        name: ``fuzzy``, ``control``, ``all`` or the space file's path.
        params: what is searched, in a fixed order.
    """

    name: str
    params: tuple[Param, ...]

    @property
    def has_choices(self) -> bool:
        return any(p.kind == "choice" for p in self.params)

    def baseline_units(self) -> dict[str, Any]:
        """The unit coordinates of the baseline (0, or -1/+1 for one on a bound)."""
        return {p.name: p.unit(p.base) for p in self.params}

    def values(self, units: Mapping[str, Any]) -> dict[str, Any]:
        """Parameter values of a candidate given in unit coordinates."""
        return {p.name: p.value(units[p.name]) for p in self.params}

    def apply(self, config: Config, values: Mapping[str, Any]) -> Config:
        """``config`` with the candidate's ``values`` (by parameter name) in force.

        Raises:
            ConfigError: a value the schema refuses (never for a value within bounds).
        """
        fuzzy = config.fuzzy
        specs = {"sync": fuzzy.sync, "push": fuzzy.push}
        moved: dict[tuple[str, str, str, str], list[float]] = {}
        for p in self.params:
            v = values[p.name]
            if not p.moves:
                config = with_key(config, p.name, v)
                continue
            for ctl, role, var, label, i, sign in p.moves:
                spec = specs[ctl]
                pts = moved.setdefault(
                    (ctl, role, var, label),
                    list(getattr(spec, role)[var].sets[label].points),
                )
                pts[i] = sign * float(v)
        if moved:
            for ctl in ("sync", "push"):
                specs[ctl] = _with_points(specs[ctl], ctl, moved)
            fuzzy = dataclasses.replace(fuzzy, sync=specs["sync"], push=specs["push"])
            config = dataclasses.replace(config, fuzzy=fuzzy).validate()
        return config

    def describe(self) -> dict[str, Any]:
        """The space as JSON-ready data: what a study is checked against on resume."""
        return {"name": self.name, "params": {p.name: p.describe() for p in self.params}}

    def fingerprint(self) -> str:
        return hashlib.sha256(json.dumps(self.describe(), sort_keys=True).encode()).hexdigest()

    def difference(self, recorded: Mapping[str, Any]) -> str | None:
        """What differs between this space and a recorded :meth:`describe`, in words, or
        None when they are the same."""
        mine = self.describe()["params"]
        theirs = dict(recorded.get("params", {}))
        if set(mine) != set(theirs):
            extra = sorted(set(theirs) - set(mine))
            missing = sorted(set(mine) - set(theirs))
            what = (
                f"it tunes {extra[0]}, this one does not"
                if extra
                else (f"this one tunes {missing[0]}, it does not")
            )
            return (
                f"it is space {recorded.get('name')!r} ({len(theirs)} parameters), this is "
                f"{self.name!r} ({len(mine)}): {what}"
            )
        for name, d in mine.items():
            t = theirs[name]
            for k in ("lo", "hi", "base"):
                if t.get(k) != d.get(k):
                    what = {"lo": "lower bound", "hi": "upper bound", "base": "baseline value"}
                    return f"{name}: its {what[k]} is {t.get(k)!r}, here {d.get(k)!r}"
        return None


def _with_points(
    spec: ControllerSpec, ctl: str, moved: Mapping[tuple[str, str, str, str], list[float]]
) -> ControllerSpec:
    tables: dict[str, dict[str, VariableSpec]] = {}
    for role in ("inputs", "outputs"):
        table = dict(getattr(spec, role))
        for var, v in table.items():
            sets = dict(v.sets)
            for label, s in v.sets.items():
                pts = moved.get((ctl, role, var, label))
                if pts is not None:
                    sets[label] = SetSpec(s.shape, tuple(pts))
            table[var] = VariableSpec(v.universe, sets)
        tables[role] = table
    return dataclasses.replace(spec, inputs=tables["inputs"], outputs=tables["outputs"])


# ------------------------------------------------------------------ the fuzzy space


def _mirror(var: VariableSpec) -> bool:
    """The variable's universe and sets are symmetric about 0."""
    lo, hi = var.universe
    if lo != -hi:
        return False
    shapes = {(s.shape, tuple(s.points)) for s in var.sets.values()}
    return all((sh, tuple(-p for p in reversed(pts))) in shapes for sh, pts in shapes)


def _variable_params(ctl: str, role: str, group: Sequence[str], var: VariableSpec) -> list[Param]:
    lo, hi = var.universe
    mirror = role == "inputs" and _mirror(var)
    # a Gaussian's (mean, sigma) are not breakpoints: such a set stays as it is
    pointed = {label: s for label, s in var.sets.items() if s.shape != "gaussian"}
    values = sorted(
        {p for s in pointed.values() for p in s.points if lo < p < hi and (p > 0 or not mirror)}
    )
    edges = [0.0 if mirror else lo, *values, hi]
    out = []
    for k, v in enumerate(values):
        left, right = edges[k], edges[k + 2]
        holders: list[tuple[str, str, str, str, int, int]] = []
        first = None
        for label, s in pointed.items():
            for i, p in enumerate(s.points):
                for name in group:
                    if p == v:
                        holders.append((ctl, role, name, label, i, 1))
                    elif mirror and p == -v:
                        holders.append((ctl, role, name, label, i, -1))
                if p == v and first is None:
                    first = (label, i)
        assert first is not None
        label, i = first
        out.append(
            Param(
                name=f"fuzzy.{ctl}.{group[0]}.{label}.{_LETTERS[i]}",
                lo=v - MOVE * (v - left),
                hi=v + MOVE * (right - v),
                base=v,
                moves=tuple(holders),
            )
        )
    return out


def fuzzy_params(fuzzy: FuzzyConfig) -> list[Param]:
    """Every breakpoint of the sync and push controllers' sets (module docstring)."""
    out: list[Param] = []
    for ctl in ("sync", "push"):
        spec: ControllerSpec = getattr(fuzzy, ctl)
        for role in ("inputs", "outputs"):
            table: Mapping[str, VariableSpec] = getattr(spec, role)
            seen: list[str] = []
            for name, var in table.items():
                if name in seen:
                    continue
                group = [n for n, v in table.items() if n not in seen and v == var]
                seen.extend(group)
                out.extend(_variable_params(ctl, role, group, var))
    return out


def control_params(config: Config) -> list[Param]:
    """The keys the schema declares tunable, with their ranges."""
    out = []
    for ext in extensions(config):
        section, _, name = ext.key.partition(".")
        r = tune_range(type(getattr(config, section)), name)
        if r is not None:
            # a baseline outside the range (the paper's 0 for a gain it does not have)
            # widens it: the search starts from the configuration in force
            base = float(ext.default)
            out.append(Param(ext.key, min(float(r[0]), base), max(float(r[1]), base), base))
    return out


# ------------------------------------------------------------------ loading


def load_space(which: str | os.PathLike[str], config: Config) -> Space:
    """The space ``--space`` names, over the baseline ``config``.

    Args:
        which: ``fuzzy``, ``control``, ``all`` or a space file (``.toml``).
        config: the baseline (the breakpoints' and keys' values at ``u = 0``).

    Raises:
        ConfigError: an unknown space, or a bad space file (naming the key).
    """
    fz = fuzzy_params(config.fuzzy)
    ct = control_params(config)
    if str(which) == "fuzzy":
        params = fz
    elif str(which) == "control":
        params = ct
    elif str(which) == "all":
        params = fz + ct
    elif str(which).endswith(".toml") or os.sep in str(which):
        params = _from_file(Path(which), config, {p.name: p for p in fz + ct})
    else:
        raise ConfigError(
            "space", f"unknown space {str(which)!r} (known: {', '.join(SPACES)}, or a .toml file)"
        )
    space = Space(str(which), tuple(params))
    _check(space, config)
    return space


def _from_file(path: Path, config: Config, declared: Mapping[str, Param]) -> list[Param]:
    data = read_toml(path, "space", key="space")
    unknown = set(data) - {"tune"}
    if unknown:
        raise ConfigError(sorted(unknown)[0], f"unknown table in space file {path} (known: tune)")
    table = data.get("tune")
    if not isinstance(table, Mapping) or not table:
        raise ConfigError("tune", f"space file {path} has no [tune] table of key = [lo, hi]")
    # the booleans of [control]: what a preset carries besides the fuzzy sets
    booleans = {
        e.key: e
        for e in extensions(config)
        if isinstance(e.default, bool) and e.key.startswith("control.")
    }
    out: list[Param] = []
    for key, bounds in table.items():
        where = f"in space file {path}"
        if key in booleans:
            if not (
                isinstance(bounds, list)
                and len(bounds) >= 2
                and all(isinstance(b, bool) for b in bounds)
                and len(set(bounds)) == len(bounds)
            ):
                raise ConfigError(key, f"a boolean key takes [false, true] ({where})")
            out.append(
                Param(key, tuple(bounds), tuple(bounds), booleans[key].default, kind="choice")
            )
            continue
        if key not in declared:
            raise ConfigError(
                key,
                "not a tunable key: the fuzzy breakpoints and the keys with a tune range "
                f"are (`boxfish tune --space all --list-space` lists them; {where})",
            )
        d = declared[key]
        if not (
            isinstance(bounds, list)
            and len(bounds) == 2
            and all(isinstance(b, int | float) and not isinstance(b, bool) for b in bounds)
            and all(_finite(b) for b in bounds)
        ):
            raise ConfigError(key, f"bounds must be [lo, hi], two finite numbers ({where})")
        lo, hi = float(bounds[0]), float(bounds[1])
        if not lo < hi:
            raise ConfigError(key, f"bounds need lo < hi, got [{lo:g}, {hi:g}] ({where})")
        if lo < d.lo - 1e-12 or hi > d.hi + 1e-12:
            why = (
                "a breakpoint may not pass the neighbouring ones"
                if d.moves
                else "the schema's tune range"
            )
            raise ConfigError(
                key,
                f"bounds [{lo:g}, {hi:g}] outside what is allowed, "
                f"[{d.lo:.6g}, {d.hi:.6g}] ({why}; {where})",
            )
        if not lo <= d.base <= hi:
            raise ConfigError(
                key,
                f"bounds [{lo:g}, {hi:g}] leave out the value in force, {d.base:g}: the "
                f"search starts from it ({where})",
            )
        out.append(dataclasses.replace(d, lo=lo, hi=hi))
    return out


def _finite(number: float) -> bool:
    """A finite number (an integer too large for a float is not: it would overflow)."""
    try:
        return math.isfinite(number)
    except OverflowError:
        return False


def _check(space: Space, config: Config) -> None:
    """Both ends of every parameter (the others at the baseline) give a valid
    configuration: a guard on the declaration itself."""
    if not space.params:
        raise ConfigError("space", f"space {space.name!r} has nothing to tune")
    base = space.values(space.baseline_units())
    for p in space.params:
        if p.kind == "choice":
            continue
        for u in (-1.0, 1.0):
            try:
                space.apply(config, {**base, p.name: p.value(u)})
            except ConfigError as e:
                raise ConfigError(p.name, f"bound {p.value(u):g} is refused: {e}") from None
    for spec, key in ((config.fuzzy.sync, "fuzzy.sync"), (config.fuzzy.push, "fuzzy.push")):
        validate_spec(spec, key)
