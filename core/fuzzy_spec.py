"""The fuzzy controllers as data: sets, variables and rules, the paper's tables, and
their validation and editing.

A :class:`ControllerSpec` is what the configuration holds (``[fuzzy.sync]``,
``[fuzzy.push]`` in :mod:`core.config`) and what :mod:`core.fuzzy` builds a controller
from. This module defines the specs and what a set means (its membership function),
gives the paper's sets and rules (Section III-D, Figs. 8-9), checks a spec
(:func:`validate_spec`, which names the variable and set at fault) and edits one into a
new, validated spec (:func:`replace_set`, :func:`replace_universe`,
:func:`replace_consequent`, :func:`replace_antecedent`, :func:`replace_weight`,
:func:`replace_and`, :func:`reshape_set`, :func:`add_set`, :func:`remove_set`, used by
the console's fuzzy workbench).

Beyond the paper's triangles and trapezoids (shoulders are trapezoids whose flat top
reaches an edge), a set may be a Gaussian (``points = (mean, sigma)``), a rule may carry
a weight in [0, 1] that scales its firing strength (MATLAB's and scikit-fuzzy's rule
weight), and a controller's AND may be ``"min"`` (the paper's) or ``"product"``. The
defaults are the paper's: every weight 1, AND = min.

Pure data and the standard library: it imports nothing else of ``core`` but
:class:`~core.errors.ConfigError`, so the schema and the engine can both import it.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

from core.errors import ConfigError

__all__ = [
    "AND_METHODS",
    "POINT_COUNT",
    "SHAPES",
    "ControllerSpec",
    "RuleSpec",
    "SetSpec",
    "VariableSpec",
    "add_set",
    "as_trapezoid",
    "copy_spec",
    "default_push_spec",
    "default_sync_spec",
    "dotted_key",
    "gaussian_membership",
    "membership",
    "paper_push_rules",
    "paper_sync_rules",
    "peak",
    "remove_set",
    "replace_and",
    "replace_antecedent",
    "replace_consequent",
    "replace_set",
    "replace_universe",
    "replace_weight",
    "reshape_set",
    "shoulder_side",
    "trapezoid_membership",
    "validate_spec",
]

POINT_COUNT = {"triangle": 3, "trapezoid": 4, "gaussian": 2}
"""How many points each set shape takes (a Gaussian's are its mean and sigma)."""
SHAPES = ("triangle", "trapezoid", "shoulder", "gaussian")
"""The shapes :func:`reshape_set` makes; a shoulder is a trapezoid (see :class:`SetSpec`)."""
AND_METHODS = ("min", "product")
"""How a rule's antecedents combine: the paper's min, or the product."""
_GAUSS_SPAN = math.sqrt(2.0 * 700.0)
"""A Gaussian's support, in sigmas either side of its mean: its membership there is at
least exp(-700), about 1e-304, and it underflows to 0.0 a little beyond (38.6 sigmas)."""


# ----------------------------------------------------------------------- the specs


@dataclass(frozen=True)
class SetSpec:
    """A membership function as data.

    ``shape`` is ``"triangle"`` (points a <= b <= c), ``"trapezoid"`` (a <= b <= c <= d) or
    ``"gaussian"`` (mean, sigma > 0: ``exp(-(x - mean)**2 / (2 sigma**2))``); a shoulder
    is a trapezoid whose flat top reaches the universe edge (a == b == min or
    c == d == max).
    """

    shape: Literal["triangle", "trapezoid", "gaussian"]
    points: tuple[float, ...]


@dataclass(frozen=True)
class VariableSpec:
    universe: tuple[float, float]
    sets: dict[str, SetSpec]


@dataclass(frozen=True)
class RuleSpec:
    when: dict[str, str]
    then: dict[str, str]
    weight: float = 1.0
    """Scales the rule's firing strength, in [0, 1] (the paper's rules all weigh 1)."""


@dataclass(frozen=True)
class ControllerSpec:
    inputs: dict[str, VariableSpec]
    outputs: dict[str, VariableSpec]
    rules: tuple[RuleSpec, ...]
    and_method: Literal["min", "product"] = "min"
    """How a rule's antecedents combine into its firing strength (the paper: min)."""


# ---------------------------------------------------------------- what a set means


def as_trapezoid(shape: str, points: Sequence[float]) -> tuple[float, float, float, float]:
    """Triangle (a, b, c) as the trapezoid (a, b, b, c); trapezoid unchanged; a Gaussian
    (mean, sigma) as the triangle (m - z, m, m, m + z) over its support (``z`` about 37
    sigmas, beyond which it is below 1e-304: for plots and the coverage check)."""
    if shape == "gaussian":
        m, sigma = float(points[0]), float(points[1])
        z = _GAUSS_SPAN * sigma
        return (m - z, m, m, m + z)
    if shape == "triangle":
        a, b, c = points
        return (float(a), float(b), float(b), float(c))
    a, b, c, d = points
    return (float(a), float(b), float(c), float(d))


def trapezoid_membership(x: float, a: float, b: float, c: float, d: float) -> float:
    """Membership of ``x`` in the trapezoid (a, b, c, d) (triangle: b == c), no clamping.

    A vertical edge (``a == b`` or ``c == d``) has membership 1 on it and 0 beyond it,
    as scikit-fuzzy's ``trapmf``. :mod:`core.fuzzy` evaluates the same function (inlined
    in its hot loop, vectorised for grids).
    """
    if x < a or x > d:
        return 0.0
    if x < b:  # here a <= x < b, so b > a
        return (x - a) / (b - a)
    if x <= c:
        return 1.0
    return (d - x) / (d - c)  # here c < x <= d, so d > c


def gaussian_membership(x: float, mean: float, sigma: float) -> float:
    """Membership of ``x`` in the Gaussian (mean, sigma), as scikit-fuzzy's ``gaussmf``."""
    z = (x - mean) / sigma
    return math.exp(-0.5 * z * z)


def membership(s: SetSpec, x: float) -> float:
    """Membership of ``x`` in set ``s`` (no clamping)."""
    if s.shape == "gaussian":
        return gaussian_membership(x, float(s.points[0]), float(s.points[1]))
    return trapezoid_membership(x, *as_trapezoid(s.shape, s.points))


def peak(s: SetSpec) -> float:
    """A set's centre, eq. (4)'s output value: b of a triangle, the middle of a
    trapezoid's flat top (b + c) / 2 (shoulders included), a Gaussian's mean."""
    if s.shape == "gaussian":
        return float(s.points[0])
    _, b, c, _ = as_trapezoid(s.shape, s.points)
    return (b + c) / 2.0


def shoulder_side(s: SetSpec, universe: tuple[float, float]) -> str | None:
    """``"left"`` or ``"right"`` when ``s`` is a shoulder of ``universe`` (a trapezoid
    whose flat top reaches that edge), else None."""
    if s.shape != "trapezoid":
        return None
    a, b, c, d = s.points
    if a == b == universe[0]:
        return "left"
    if c == d == universe[1]:
        return "right"
    return None


# ------------------------------------------------------- the paper's sets and rules


def _tri(a: float, b: float, c: float) -> SetSpec:
    return SetSpec("triangle", (a, b, c))


def _trap(a: float, b: float, c: float, d: float) -> SetSpec:
    return SetSpec("trapezoid", (a, b, c, d))


def _speed_variable() -> VariableSpec:
    # Fig. 9: SLOW, MEDIUM, FAST over the fish's useful speeds [m/s].
    return VariableSpec(
        (0.0, 0.20),
        {
            "S": _tri(0.0, 0.03, 0.08),
            "M": _tri(0.03, 0.08, 0.13),
            "F": _trap(0.08, 0.13, 0.20, 0.20),
        },
    )


def _cost_variable() -> VariableSpec:
    # Fig. 8: SMALL, MEDIUM, LARGE over the approach cost W [m of path].
    return VariableSpec(
        (0.0, 3.0),
        {
            "S": _trap(0.0, 0.0, 0.3, 0.9),
            "M": _tri(0.3, 0.9, 1.8),
            "L": _trap(0.9, 1.8, 3.0, 3.0),
        },
    )


def _r(when: dict[str, str], then: dict[str, str]) -> RuleSpec:
    return RuleSpec(when, then)


def paper_sync_rules() -> tuple[RuleSpec, ...]:
    """The nine rules of Section III-D-1, in the paper's order."""
    table = [
        ("L", "L", "F", "F"),
        ("L", "M", "F", "M"),
        ("L", "S", "F", "S"),
        ("M", "L", "M", "F"),
        ("M", "M", "F", "F"),
        ("M", "S", "F", "S"),
        ("S", "L", "S", "F"),
        ("S", "M", "S", "F"),
        ("S", "S", "M", "M"),
    ]
    return tuple(_r({"WL": wl, "WR": wr}, {"VL": vl, "VR": vr}) for wl, wr, vl, vr in table)


def paper_push_rules() -> tuple[RuleSpec, ...]:
    """The seven rules of Section III-D-2, in the paper's order."""
    table = [
        ("PB", "F", "S"),
        ("PM", "M", "S"),
        ("PS", "M", "S"),
        ("Z", "M", "M"),
        ("NS", "S", "M"),
        ("NM", "S", "M"),
        ("NB", "S", "F"),
    ]
    return tuple(_r({"theta": t}, {"VL": vl, "VR": vr}) for t, vl, vr in table)


def default_sync_spec() -> ControllerSpec:
    """The synchronising controller of Section III-D-1: costs WL, WR [m] -> speeds VL, VR
    [m/s] over the sets of Figs. 8-9 and :func:`paper_sync_rules`."""
    return ControllerSpec(
        inputs={"WL": _cost_variable(), "WR": _cost_variable()},
        outputs={"VL": _speed_variable(), "VR": _speed_variable()},
        rules=paper_sync_rules(),
    )


def default_push_spec() -> ControllerSpec:
    """The pushing controller of Section III-D-2: the box's heading error theta [rad] ->
    pushing speeds VL, VR [m/s], with :func:`paper_push_rules`."""
    pi = math.pi
    theta = VariableSpec(
        (-pi, pi),
        {
            "NB": _trap(-pi, -pi, -0.9, -0.5),
            "NM": _tri(-0.9, -0.5, -0.2),
            "NS": _tri(-0.45, -0.2, 0.0),
            "Z": _tri(-0.15, 0.0, 0.15),
            "PS": _tri(0.0, 0.2, 0.45),
            "PM": _tri(0.2, 0.5, 0.9),
            "PB": _trap(0.5, 0.9, pi, pi),
        },
    )
    return ControllerSpec(
        inputs={"theta": theta},
        outputs={"VL": _push_speed_variable(), "VR": _push_speed_variable()},
        rules=paper_push_rules(),
    )


def _push_speed_variable() -> VariableSpec:
    # Pushing speeds [m/s]: SLOW must still keep the head on the box while it turns.
    return VariableSpec(
        (0.0, 0.16),
        {
            "S": _tri(0.0, 0.01, 0.05),
            "M": _tri(0.045, 0.08, 0.115),
            "F": _trap(0.08, 0.115, 0.16, 0.16),
        },
    )


# ------------------------------------------------------------------- validation


def dotted_key(*parts: str) -> str:
    """The dotted key of the non-empty ``parts`` (``"fuzzy.sync", "inputs"`` ->
    ``"fuzzy.sync.inputs"``)."""
    return ".".join(p for p in parts if p)


def _var_key(key: str, role: str, name: str) -> str:
    return dotted_key(key, role, name)


def _check_universe(vkey: str, vname: str, universe: object) -> tuple[float, float]:
    if not isinstance(universe, tuple | list) or len(universe) != 2:
        raise ConfigError(
            dotted_key(vkey, "universe"), f"variable {vname!r}: universe must be (lo, hi)"
        )
    lo, hi = universe
    for v in (lo, hi):
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ConfigError(
                dotted_key(vkey, "universe"),
                f"variable {vname!r}: universe bounds must be finite numbers, got {universe!r}",
            )
    if not lo < hi:
        raise ConfigError(
            dotted_key(vkey, "universe"),
            f"variable {vname!r}: universe needs lo < hi, got ({lo!r}, {hi!r})",
        )
    return float(lo), float(hi)


def _check_set(skey: str, vname: str, label: str, s: object, lo: float, hi: float) -> None:
    where = f"variable {vname!r}, set {label!r}"
    if not isinstance(s, SetSpec):
        raise ConfigError(skey, f"{where}: expected a SetSpec, got {type(s).__name__}")
    if s.shape not in POINT_COUNT:
        raise ConfigError(
            dotted_key(skey, "shape"),
            f"{where}: shape must be 'triangle', 'trapezoid' or 'gaussian', got {s.shape!r}",
        )
    n = POINT_COUNT[s.shape]
    pkey = dotted_key(skey, "points")
    pts = s.points
    if not isinstance(pts, tuple | list) or len(pts) != n:
        got = len(pts) if isinstance(pts, tuple | list) else type(pts).__name__
        raise ConfigError(pkey, f"{where}: a {s.shape} needs {n} points, got {got}")
    for p in pts:
        if isinstance(p, bool) or not isinstance(p, int | float) or not math.isfinite(p):
            raise ConfigError(pkey, f"{where}: points must be finite numbers, got {tuple(pts)!r}")
    if s.shape == "gaussian":
        mean, sigma = pts
        if not sigma > 0:
            raise ConfigError(
                pkey, f"{where}: a gaussian's points are (mean, sigma > 0), got {tuple(pts)!r}"
            )
        if not lo <= mean <= hi:
            raise ConfigError(
                pkey, f"{where}: mean {mean!r} lies outside the universe [{lo!r}, {hi!r}]"
            )
        return
    if any(pts[i] > pts[i + 1] for i in range(n - 1)):
        order = "a <= b <= c" if n == 3 else "a <= b <= c <= d"
        raise ConfigError(pkey, f"{where}: points must satisfy {order}, got {tuple(pts)!r}")
    if pts[0] < lo or pts[-1] > hi:
        raise ConfigError(
            pkey, f"{where}: points {tuple(pts)!r} lie outside the universe [{lo!r}, {hi!r}]"
        )


def _check_coverage(vkey: str, vname: str, var: VariableSpec, lo: float, hi: float) -> None:
    """Every x in [lo, hi] must belong to some set with membership > 0.

    Each piecewise-linear membership function is linear between consecutive breakpoints
    (of all sets), so a zero of their maximum inside such an interval makes them all
    zero on the whole interval: checking the breakpoints and the midpoints between them
    is exhaustive. A Gaussian counts as covering its :func:`as_trapezoid` support (where
    it is at least 1e-304) and nothing beyond, which keeps the check exhaustive and
    errs on the side of calling a near-zero stretch a gap.
    """
    shapes = {label: as_trapezoid(s.shape, s.points) for label, s in var.sets.items()}
    xs = sorted({lo, hi, *(min(max(p, lo), hi) for abcd in shapes.values() for p in abcd)})
    probes = [*xs, *((u + v) / 2.0 for u, v in itertools.pairwise(xs))]
    gauss = {lab for lab, s in var.sets.items() if s.shape == "gaussian"}

    def covers(label: str, x: float) -> bool:
        a, _, _, d = shapes[label]
        if label in gauss:
            return a <= x <= d
        return trapezoid_membership(x, *shapes[label]) > 0.0

    for x in sorted(probes):
        if any(covers(label, x) for label in shapes):
            continue
        # Every set is 0 here, so each lies wholly left (d <= x) or right (a >= x) of x.
        left = [(abcd[3], lab) for lab, abcd in shapes.items() if abcd[3] <= x]
        right = [(abcd[0], lab) for lab, abcd in shapes.items() if abcd[0] >= x]
        parts = []
        if left:
            parts.append(f"after set {max(left)[1]!r}")
        if right:
            parts.append(f"before set {min(right)[1]!r}")
        raise ConfigError(
            dotted_key(vkey, "sets"),
            f"variable {vname!r}: no set covers x = {x:g} ({' and '.join(parts)}); "
            "a gap (or sets touching at a point where both are 0) leaves inputs there "
            "without any firing rule",
        )


def _check_variable(vkey: str, vname: str, var: object, *, coverage: bool) -> None:
    if not isinstance(var, VariableSpec):
        raise ConfigError(vkey, f"variable {vname!r}: expected a VariableSpec")
    lo, hi = _check_universe(vkey, vname, var.universe)
    if not isinstance(var.sets, Mapping) or not var.sets:
        raise ConfigError(dotted_key(vkey, "sets"), f"variable {vname!r}: needs at least one set")
    for label, s in var.sets.items():
        _check_set(dotted_key(vkey, "sets", label), vname, label, s, lo, hi)
    if coverage:
        _check_coverage(vkey, vname, var, lo, hi)


def _check_rule(rkey: str, i: int, rule: object, spec: ControllerSpec) -> None:
    if not isinstance(rule, RuleSpec):
        raise ConfigError(rkey, f"rule {i}: expected a RuleSpec")
    if not rule.when:
        raise ConfigError(dotted_key(rkey, "when"), f"rule {i}: needs at least one antecedent")
    for part, table, role in (("when", spec.inputs, "input"), ("then", spec.outputs, "output")):
        clauses: Mapping[str, str] = getattr(rule, part)
        for vname, label in clauses.items():
            ckey = dotted_key(rkey, part, vname)
            if vname not in table:
                known = ", ".join(map(repr, table))
                raise ConfigError(
                    ckey, f"rule {i}: unknown {role} variable {vname!r} (known: {known})"
                )
            if label not in table[vname].sets:
                known = ", ".join(map(repr, table[vname].sets))
                raise ConfigError(
                    ckey, f"rule {i}: {role} {vname!r} has no set {label!r} (known: {known})"
                )
    missing = [o for o in spec.outputs if o not in rule.then]
    if missing:
        raise ConfigError(
            dotted_key(rkey, "then"),
            f"rule {i}: gives no set for output(s) {', '.join(map(repr, missing))}",
        )
    w = rule.weight
    if isinstance(w, bool) or not isinstance(w, int | float) or not 0.0 <= w <= 1.0:
        raise ConfigError(
            dotted_key(rkey, "weight"), f"rule {i}: weight must be in [0, 1], got {w!r:.40}"
        )


def validate_spec(spec: ControllerSpec, key: str) -> None:
    """Check a controller spec; raise on the first problem.

    Checks every variable (a finite universe with lo < hi, at least one set, each set with
    the right number of ordered points inside the universe, a Gaussian's mean inside it
    and its sigma > 0), that the sets of each input cover its universe with no gap, the
    AND method, and that every rule names known variables and sets, gives every output
    and weighs in [0, 1]. Output variables are not required to cover their universe:
    they are never fuzzified, and a gap there only means no output lands in it (the
    default speed set S is 0 at 0 m/s).

    Args:
        spec: The controller spec.
        key: Dotted prefix for error keys (e.g. ``"fuzzy.sync"``).

    Raises:
        ConfigError: naming the variable and set (or the rule) at fault, with ``key`` the
            dotted path to it (``fuzzy.sync.inputs.WL.sets.S.points``).
    """
    if not isinstance(spec, ControllerSpec):
        raise ConfigError(key, f"expected a ControllerSpec, got {type(spec).__name__}")
    for role, table in (("inputs", spec.inputs), ("outputs", spec.outputs)):
        if not isinstance(table, Mapping) or not table:
            raise ConfigError(dotted_key(key, role), f"needs at least one {role[:-1]} variable")
    both = sorted(set(spec.inputs) & set(spec.outputs))
    if both:
        raise ConfigError(
            dotted_key(key, "outputs", both[0]),
            f"variable {both[0]!r} is both an input and an output",
        )
    for vname, var in spec.inputs.items():
        _check_variable(_var_key(key, "inputs", vname), vname, var, coverage=True)
    for vname, var in spec.outputs.items():
        _check_variable(_var_key(key, "outputs", vname), vname, var, coverage=False)
    if spec.and_method not in AND_METHODS:
        raise ConfigError(
            dotted_key(key, "and_method"),
            f"must be one of {', '.join(map(repr, AND_METHODS))}, got {spec.and_method!r:.40}",
        )
    if not spec.rules:
        raise ConfigError(dotted_key(key, "rules"), "needs at least one rule")
    for i, rule in enumerate(spec.rules):
        _check_rule(f"{dotted_key(key, 'rules')}[{i}]", i, rule, spec)


# ------------------------------------------------------------------- editing


def _copy_variable(v: VariableSpec) -> VariableSpec:
    return VariableSpec((v.universe[0], v.universe[1]), dict(v.sets))


def copy_spec(spec: ControllerSpec) -> ControllerSpec:
    """A copy whose tables share nothing mutable with ``spec`` (sets are frozen)."""
    return ControllerSpec(
        inputs={n: _copy_variable(v) for n, v in spec.inputs.items()},
        outputs={n: _copy_variable(v) for n, v in spec.outputs.items()},
        rules=tuple(RuleSpec(dict(r.when), dict(r.then), r.weight) for r in spec.rules),
        and_method=spec.and_method,
    )


def _role_of(spec: ControllerSpec, variable: str, key: str) -> str:
    if variable in spec.inputs:
        return "inputs"
    if variable in spec.outputs:
        return "outputs"
    known = ", ".join(map(repr, [*spec.inputs, *spec.outputs]))
    raise ConfigError(dotted_key(key, variable), f"no variable {variable!r} (known: {known})")


def _with_table(spec: ControllerSpec, role: str, table: dict[str, VariableSpec]) -> ControllerSpec:
    if role == "inputs":
        return dataclasses.replace(spec, inputs=table)
    return dataclasses.replace(spec, outputs=table)


def replace_set(
    spec: ControllerSpec, variable: str, label: str, new: SetSpec, *, key: str = ""
) -> ControllerSpec:
    """A new, validated spec with set ``label`` of ``variable`` replaced by ``new``.

    Raises:
        ConfigError: unknown variable or label, or the result is invalid (names the
            variable and set). ``spec`` is never modified.
    """
    role = _role_of(spec, variable, key)
    table: dict[str, VariableSpec] = getattr(spec, role)
    var = table[variable]
    if label not in var.sets:
        raise ConfigError(
            dotted_key(key, role, variable, "sets", label),
            f"variable {variable!r} has no set {label!r} (known: {', '.join(map(repr, var.sets))})",
        )
    sets = dict(var.sets)
    sets[label] = SetSpec(new.shape, tuple(new.points))
    new_table = dict(table)
    new_table[variable] = VariableSpec(var.universe, sets)
    out = _with_table(spec, role, new_table)
    validate_spec(out, key)
    return out


def replace_universe(
    spec: ControllerSpec,
    variable: str,
    universe: tuple[float, float],
    *,
    key: str = "",
    follow_edges: bool = False,
) -> ControllerSpec:
    """A new, validated spec with the universe of ``variable`` set to (lo, hi).

    With ``follow_edges`` the breakpoints on the old universe's edges move to the new
    edges (a shoulder stays a shoulder, so widening an input's universe leaves no
    gap); the other breakpoints stay where they are.

    Raises:
        ConfigError: unknown variable, bad universe, or a set falls outside it (names
            the variable and set). ``spec`` is never modified.
    """
    role = _role_of(spec, variable, key)
    table: dict[str, VariableSpec] = getattr(spec, role)
    lo, hi = universe
    old = table[variable]
    sets = dict(old.sets)
    if follow_edges:
        old_lo, old_hi = old.universe

        def follow(p: float) -> float:
            return lo if p == old_lo else hi if p == old_hi else p

        sets = {
            label: SetSpec(s.shape, tuple(follow(p) for p in s.points)) for label, s in sets.items()
        }
    new_table = dict(table)
    new_table[variable] = VariableSpec((lo, hi), sets)
    out = _with_table(spec, role, new_table)
    validate_spec(out, key)
    return out


def replace_consequent(
    spec: ControllerSpec, rule_index: int, output: str, label: str, *, key: str = ""
) -> ControllerSpec:
    """A new, validated spec where rule ``rule_index`` (0-based) sets ``output`` to
    ``label``.

    Raises:
        ConfigError: no such rule, output or label. ``spec`` is never modified.
    """
    rkey = _rule_key(spec, rule_index, key)
    if output not in spec.outputs:
        known = ", ".join(map(repr, spec.outputs))
        raise ConfigError(
            dotted_key(rkey, "then", output), f"unknown output variable {output!r} (known: {known})"
        )
    old = spec.rules[rule_index]
    then = dict(old.then)
    then[output] = label
    return _with_rule(spec, rule_index, dataclasses.replace(old, then=then), key)


def _rule_key(spec: ControllerSpec, rule_index: int, key: str) -> str:
    rkey = f"{dotted_key(key, 'rules')}[{rule_index}]"
    if not 0 <= rule_index < len(spec.rules):
        raise ConfigError(rkey, f"no rule {rule_index} (there are {len(spec.rules)})")
    return rkey


def _with_rule(spec: ControllerSpec, rule_index: int, rule: RuleSpec, key: str) -> ControllerSpec:
    rules = list(spec.rules)
    rules[rule_index] = rule
    out = dataclasses.replace(spec, rules=tuple(rules))
    validate_spec(out, key)
    return out


def replace_antecedent(
    spec: ControllerSpec, rule_index: int, variable: str, label: str | None, *, key: str = ""
) -> ControllerSpec:
    """A new, validated spec where rule ``rule_index`` (0-based) asks ``variable`` to be
    in set ``label``, or (None) does not ask about ``variable`` at all.

    Raises:
        ConfigError: no such rule, input or label, or the rule would ask about nothing.
            ``spec`` is never modified.
    """
    rkey = _rule_key(spec, rule_index, key)
    if variable not in spec.inputs:
        known = ", ".join(map(repr, spec.inputs))
        raise ConfigError(
            dotted_key(rkey, "when", variable),
            f"unknown input variable {variable!r} (known: {known})",
        )
    old = spec.rules[rule_index]
    # the clauses stay in the inputs' order, whatever order they were set in
    when: dict[str, str] = {}
    for n in spec.inputs:
        if n == variable:
            if label is not None:
                when[n] = label
        elif n in old.when:
            when[n] = old.when[n]
    return _with_rule(spec, rule_index, dataclasses.replace(old, when=when), key)


def replace_weight(
    spec: ControllerSpec, rule_index: int, weight: float, *, key: str = ""
) -> ControllerSpec:
    """A new, validated spec where rule ``rule_index`` (0-based) weighs ``weight`` in
    [0, 1] (its firing strength is scaled by it; 0 switches the rule off).

    Raises:
        ConfigError: no such rule, or the weight is not a number in [0, 1].
    """
    _rule_key(spec, rule_index, key)
    old = spec.rules[rule_index]
    return _with_rule(spec, rule_index, dataclasses.replace(old, weight=weight), key)


def replace_and(spec: ControllerSpec, method: str, *, key: str = "") -> ControllerSpec:
    """A new, validated spec whose rules AND their antecedents with ``method``
    (:data:`AND_METHODS`: ``"min"``, the paper's, or ``"product"``).

    Raises:
        ConfigError: an unknown method (names ``and_method``).
    """
    out = dataclasses.replace(spec, and_method=method)  # type: ignore[arg-type]
    validate_spec(out, key)
    return out


def reshape_set(
    spec: ControllerSpec, variable: str, label: str, shape: str, *, key: str = ""
) -> ControllerSpec:
    """A new, validated spec where set ``label`` of ``variable`` has another shape
    (:data:`SHAPES`) over about the same place: same centre (:func:`peak`) and support.

    A triangle (a, b, c) becomes the trapezoid (a, b - w, b + w, c) with w half the
    shorter flank; anything becomes the triangle (a, centre, d) of its support; a
    shoulder reaches the nearer edge of the universe with its flat top (left:
    (lo, lo, centre, d)); a Gaussian has the centre as its mean and a quarter of the
    support as its sigma (a Gaussian's support here is mean +- 2 sigma). A set
    already of that shape is unchanged.

    Raises:
        ConfigError: unknown variable, set or shape, or the result is invalid (a gap a
            narrower Gaussian leaves in an input, say), naming the variable and set.
    """
    role = _role_of(spec, variable, key)
    var: VariableSpec = getattr(spec, role)[variable]
    skey = dotted_key(key, role, variable, "sets", label)
    if label not in var.sets:
        known = ", ".join(map(repr, var.sets))
        raise ConfigError(skey, f"variable {variable!r} has no set {label!r} (known: {known})")
    if shape not in SHAPES:
        raise ConfigError(
            dotted_key(skey, "shape"),
            f"variable {variable!r}, set {label!r}: shape must be one of "
            f"{', '.join(map(repr, SHAPES))}, got {shape!r:.40}",
        )
    return replace_set(spec, variable, label, _reshaped(var.sets[label], shape, var), key=key)


def _reshaped(s: SetSpec, shape: str, var: VariableSpec) -> SetSpec:
    lo, hi = float(var.universe[0]), float(var.universe[1])
    if s.shape == "gaussian":
        m, sigma = float(s.points[0]), float(s.points[1])
        a, d = max(lo, m - 2.0 * sigma), min(hi, m + 2.0 * sigma)
    else:
        a, _, _, d = as_trapezoid(s.shape, s.points)
    centre = min(max(peak(s), a), d)
    side = shoulder_side(s, (lo, hi))
    if shape == "triangle":
        return s if s.shape == "triangle" else SetSpec("triangle", (a, centre, d))
    if shape == "trapezoid":
        if s.shape == "trapezoid":
            return s
        w = min(centre - a, d - centre) / 2.0
        return SetSpec("trapezoid", (a, centre - w, centre + w, d))
    if shape == "shoulder":
        if side is not None:
            return s
        if centre - lo <= hi - centre:
            return SetSpec("trapezoid", (lo, lo, centre, d))
        return SetSpec("trapezoid", (a, centre, hi, hi))
    if s.shape == "gaussian":
        return s
    return SetSpec("gaussian", (centre, max((d - a) / 4.0, 1e-3 * (hi - lo))))


_LABEL = re.compile(r"^[A-Za-z0-9_]{1,16}$")


def add_set(
    spec: ControllerSpec,
    variable: str,
    label: str,
    new: SetSpec | None = None,
    *,
    key: str = "",
) -> tuple[ControllerSpec, tuple[int, ...]]:
    """A new, validated spec with set ``label`` added to ``variable``, and the indices
    of the rules added for it.

    Without ``new`` the set is a triangle over the widest stretch between two
    neighbouring sets' centres (or a centre and an edge), peaking in its middle. For an
    input the rule table grows with it: every rule asking for the set whose centre is
    nearest the new one's is copied once, asking for the new set instead (same other
    antecedents, consequents and weight), appended in order; those are the rules
    returned (new rules an operator should review). An output's new set adds no rule.

    Raises:
        ConfigError: unknown variable, a label taken or not letters, digits and _ (up
            to 16), or the result is invalid (names the variable and set).
    """
    role = _role_of(spec, variable, key)
    table: dict[str, VariableSpec] = getattr(spec, role)
    var = table[variable]
    skey = dotted_key(key, role, variable, "sets", label)
    if not isinstance(label, str) or not _LABEL.match(label):
        raise ConfigError(
            skey, f"variable {variable!r}: a set's name is letters, digits and _ (up to 16)"
        )
    if label in var.sets:
        raise ConfigError(skey, f"variable {variable!r} already has a set {label!r}")
    lo, hi = float(var.universe[0]), float(var.universe[1])
    if new is None:
        centres = sorted({lo, hi, *(min(max(peak(s), lo), hi) for s in var.sets.values())})
        u, v = max(itertools.pairwise(centres), key=lambda uv: uv[1] - uv[0])
        new = SetSpec("triangle", (u, (u + v) / 2.0, v))
    new_peak = peak(new)
    sets = dict(var.sets)
    sets[label] = SetSpec(new.shape, tuple(new.points))
    new_table = dict(table)
    new_table[variable] = VariableSpec(var.universe, sets)
    out = _with_table(spec, role, new_table)
    added: list[int] = []
    if role == "inputs":
        nearest = min(var.sets, key=lambda lab: abs(peak(var.sets[lab]) - new_peak))
        copies = [
            dataclasses.replace(r, when={**r.when, variable: label})
            for r in spec.rules
            if r.when.get(variable) == nearest
        ]
        added = list(range(len(spec.rules), len(spec.rules) + len(copies)))
        out = dataclasses.replace(out, rules=(*spec.rules, *copies))
    validate_spec(out, key)
    return out, tuple(added)


def remove_set(
    spec: ControllerSpec, variable: str, label: str, *, key: str = ""
) -> tuple[ControllerSpec, tuple[int, ...]]:
    """A new, validated spec without set ``label`` of ``variable``, and the indices of
    the rules that changed for it.

    For an input the rule table shrinks with it: the rules asking for the set go (none
    is returned). For an output each rule that gave the set gives the remaining set
    with the nearest centre instead; those rules are returned (for review).

    Raises:
        ConfigError: unknown variable or set, the last set of a variable, or the result
            is invalid (a gap the set alone covered, no rule left), naming the key.
    """
    role = _role_of(spec, variable, key)
    table: dict[str, VariableSpec] = getattr(spec, role)
    var = table[variable]
    skey = dotted_key(key, role, variable, "sets", label)
    if label not in var.sets:
        known = ", ".join(map(repr, var.sets))
        raise ConfigError(skey, f"variable {variable!r} has no set {label!r} (known: {known})")
    if len(var.sets) == 1:
        raise ConfigError(skey, f"variable {variable!r}: its last set cannot be removed")
    gone = var.sets[label]
    sets = {lab: s for lab, s in var.sets.items() if lab != label}
    new_table = dict(table)
    new_table[variable] = VariableSpec(var.universe, sets)
    out = _with_table(spec, role, new_table)
    changed: list[int] = []
    if role == "inputs":
        rules = tuple(r for r in spec.rules if r.when.get(variable) != label)
    else:
        heir = min(sets, key=lambda lab: abs(peak(sets[lab]) - peak(gone)))
        kept = []
        for i, r in enumerate(spec.rules):
            if r.then.get(variable) == label:
                r = dataclasses.replace(r, then={**r.then, variable: heir})
                changed.append(i)
            kept.append(r)
        rules = tuple(kept)
    out = dataclasses.replace(out, rules=rules)
    validate_spec(out, key)
    return out, tuple(changed)
