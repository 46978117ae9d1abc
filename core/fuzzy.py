"""The paper's two fuzzy controllers (Section III-D), built from specs held as data.

The fuzzy sets and rules are :class:`~core.fuzzy_spec.ControllerSpec` data (the
configuration's ``[fuzzy.sync]`` and ``[fuzzy.push]``), checked by
:func:`core.fuzzy_spec.validate_spec`; this module turns a spec into a
:class:`FuzzyController` and evaluates it:

- ``"centre_average"`` (default) is the paper's eq. (4): each rule fires with strength
  mu_k = min over its antecedents (AND = min; the spec's ``and_method`` may make it the
  product), times the rule's weight (1 in the paper), and every output is
  ``sum(mu_k * peak(then_k)) / sum(mu_k)``. The paper calls this "centroid", but it is
  the weighted average of the output sets' centres; it runs as plain Python over a
  precomputed rule table (a few microseconds).
- ``"centroid"`` is Mamdani inference: each rule clips its output set at its strength,
  the clipped sets are aggregated by max, and the output is the centroid of the
  aggregate sampled on ``centroid_resolution`` points over the output universe. The
  centroid is scikit-fuzzy's ``defuzz(x, mf, "centroid")`` (exact area and moment of the
  piecewise-linear aggregate), written as two dot products with weights precomputed at
  construction; a test checks it against ``skfuzzy.defuzz`` and ``skfuzzy.control``.

Conventions:

- Inputs saturate: an input outside its universe is clamped to the nearest edge before
  fuzzification, so a shoulder set (a trapezoid with ``a == b == lo`` or
  ``c == d == hi``) keeps membership 1 beyond the edge. Inside the universe the sets
  follow scikit-fuzzy's ``trimf``/``trapmf`` (a vertical edge ``a == b`` has
  membership 1 at ``x == a`` and 0 left of it): :func:`core.fuzzy_spec.trapezoid_membership`.
- A set's peak (its centre, used by eq. (4)) is ``b`` for a triangle, the midpoint of
  the flat top ``(b + c) / 2`` for a trapezoid, shoulders included, and the mean of a
  Gaussian (:func:`core.fuzzy_spec.peak`).
- The paper's controllers (piecewise-linear sets, AND = min, every weight 1) run one
  inlined loop; any Gaussian set, product AND or weight below 1 runs a general one
  (a test checks both against scikit-fuzzy).
- If no rule fires (impossible for a validated spec whose rules cover every set
  combination, but a hand-written rule table may leave holes), every output is the
  lowest value of its universe: for speeds that is the slowest, safest command.

The scikit-fuzzy build of the same controller, the test oracle and the peer in
``boxfish bench``, is :func:`core.fuzzy_reference.skfuzzy_reference`; this module does
not import scikit-fuzzy.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from operator import itemgetter, mul
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from core.config import Config, ConfigError
from core.decision import FuzzyTrace
from core.fuzzy_spec import (
    POINT_COUNT,
    ControllerSpec,
    SetSpec,
    VariableSpec,
    as_trapezoid,
    copy_spec,
    dotted_key,
    gaussian_membership,
    trapezoid_membership,
    validate_spec,
)

__all__ = [
    "DEFUZZ_METHODS",
    "FuzzyController",
    "MembershipFunction",
    "Rule",
    "Variable",
    "push_controller",
    "surface",
    "sync_controller",
]

Defuzz = Literal["centre_average", "centroid"]
DEFUZZ_METHODS: tuple[str, ...] = ("centre_average", "centroid")


# ------------------------------------------------------------------- membership


def _mu_array(
    x: NDArray[np.float64], a: float, b: float, c: float, d: float
) -> NDArray[np.float64]:
    """Vectorised :func:`~core.fuzzy_spec.trapezoid_membership` over a grid (same
    vertical-edge convention)."""
    rise = (x - a) / (b - a) if b > a else (x >= a).astype(np.float64)
    fall = (d - x) / (d - c) if d > c else (x <= d).astype(np.float64)
    return np.clip(np.minimum(rise, fall), 0.0, 1.0)


def _gauss_array(x: NDArray[np.float64], mean: float, sigma: float) -> NDArray[np.float64]:
    """Vectorised :func:`~core.fuzzy_spec.gaussian_membership`."""
    z = (x - mean) / sigma
    return np.exp(-0.5 * z * z)


# -------------------------------------------------------------- sets and variables


@dataclass(frozen=True, slots=True)
class MembershipFunction:
    """One fuzzy set: a triangle (a, b, c), trapezoid (a, b, c, d) or Gaussian
    (mean, sigma) over a universe.

    Calling it gives the membership in [0, 1]. With ``universe`` set, ``x`` is first
    clamped into it (inputs saturate), so a shoulder (``a == b == lo`` or
    ``c == d == hi``) stays at 1 beyond the edge; without it there is no clamping.
    """

    label: str
    shape: Literal["triangle", "trapezoid", "gaussian"]
    points: tuple[float, ...]
    universe: tuple[float, float] | None = None
    """Clamp range for ``x`` [same unit as the points]; None = no clamping."""
    _abcd: tuple[float, float, float, float] = field(init=False, repr=False, compare=False)
    """The trapezoid; for a Gaussian its support (:func:`~core.fuzzy_spec.as_trapezoid`)."""
    _sigma: float = field(init=False, repr=False, compare=False)
    """A Gaussian's sigma; 0 for the piecewise-linear shapes."""

    def __post_init__(self) -> None:
        n = POINT_COUNT.get(self.shape)
        if n is None or len(self.points) != n:
            raise ValueError(f"set {self.label!r}: bad shape/points {self.shape!r} {self.points!r}")
        if self.shape == "gaussian" and not (
            math.isfinite(self.points[0]) and math.isfinite(self.points[1]) and self.points[1] > 0
        ):
            raise ValueError(f"set {self.label!r}: a gaussian needs a finite mean and sigma > 0")
        abcd = as_trapezoid(self.shape, self.points)
        if not all(math.isfinite(p) for p in abcd) or any(abcd[i] > abcd[i + 1] for i in range(3)):
            raise ValueError(f"set {self.label!r}: points must be finite and ordered {self.points}")
        object.__setattr__(self, "_abcd", abcd)
        object.__setattr__(self, "_sigma", self.points[1] if self.shape == "gaussian" else 0.0)

    @classmethod
    def from_spec(
        cls, label: str, spec: SetSpec, universe: tuple[float, float] | None = None
    ) -> MembershipFunction:
        return cls(label, spec.shape, tuple(float(p) for p in spec.points), universe)

    def __call__(self, x: float) -> float:
        """Membership of ``x`` in [0, 1]. Raises ValueError for NaN."""
        if x != x:
            raise ValueError(f"set {self.label!r}: membership of NaN")
        u = self.universe
        if u is not None:
            x = u[0] if x < u[0] else u[1] if x > u[1] else x
        if self._sigma > 0.0:
            return gaussian_membership(x, self._abcd[1], self._sigma)
        return trapezoid_membership(x, *self._abcd)

    @property
    def peak(self) -> float:
        """Centre of the set: b (triangle), the middle of the flat top (b + c) / 2
        (trapezoid, shoulders included) or the mean (Gaussian). Eq. (4) uses it as the
        rule's output value."""
        _, b, c, _ = self._abcd
        return (b + c) / 2.0

    @property
    def centre(self) -> float:
        """Alias of :attr:`peak`."""
        return self.peak

    @property
    def support(self) -> tuple[float, float]:
        """(a, last point): where the membership can be > 0 (a Gaussian's: where it is
        at least 1e-304)."""
        return (self._abcd[0], self._abcd[3])

    def sample(self, x: NDArray[np.float64] | Sequence[float]) -> NDArray[np.float64]:
        """Membership over an array of points (clamped like ``__call__``), for plots."""
        xa = np.asarray(x, dtype=np.float64)
        if self.universe is not None:
            xa = np.clip(xa, *self.universe)
        if self._sigma > 0.0:
            return _gauss_array(xa, self._abcd[1], self._sigma)
        return _mu_array(xa, *self._abcd)


@dataclass(frozen=True, slots=True)
class Variable:
    """A linguistic variable: a universe [lo, hi] and its labelled sets."""

    name: str
    universe: tuple[float, float]
    terms: dict[str, MembershipFunction]

    @classmethod
    def from_spec(cls, name: str, spec: VariableSpec) -> Variable:
        u = (float(spec.universe[0]), float(spec.universe[1]))
        return cls(
            name, u, {lab: MembershipFunction.from_spec(lab, s, u) for lab, s in spec.sets.items()}
        )

    def memberships(self, x: float) -> dict[str, float]:
        """Membership of ``x`` (clamped into the universe) in every set, by label."""
        if x != x:
            raise ValueError(f"variable {self.name!r}: membership of NaN")
        return {label: mf(x) for label, mf in self.terms.items()}

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(self.terms)


@dataclass(frozen=True, slots=True)
class Rule:
    """IF every ``when`` variable is in its set THEN each ``then`` output is in its set,
    with the firing strength scaled by ``weight``."""

    when: dict[str, str]
    then: dict[str, str]
    weight: float = 1.0


# -------------------------------------------------------------------- controller


def _centroid_weights(x: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Weights (A, B) with area = A @ y and moment = B @ y for the piecewise-linear
    function through (x_i, y_i): the same exact trapezoid sums as skfuzzy's centroid."""
    dx = np.diff(x)
    area = np.zeros_like(x)
    area[:-1] += dx / 2.0
    area[1:] += dx / 2.0
    moment = np.zeros_like(x)
    moment[:-1] += dx * (2.0 * x[:-1] + x[1:]) / 6.0
    moment[1:] += dx * (x[:-1] + 2.0 * x[1:]) / 6.0
    return area, moment


class FuzzyController:
    """A validated fuzzy controller, ready to evaluate.

    Construction validates the spec and precomputes flat tables (well under 1 ms), so
    retuning at run time means building a new controller; an instance never changes.

    Args:
        name: Controller name carried into traces (``"sync"`` or ``"push"``).
        spec: Sets and rules.
        defuzz: ``"centre_average"`` (eq. (4)) or ``"centroid"`` (Mamdani).
        centroid_resolution: Grid points over each output universe (centroid mode).

    Raises:
        ConfigError: the spec is invalid (names the variable and set), or ``defuzz`` or
            ``centroid_resolution`` is bad.
    """

    __slots__ = (
        "_name",
        "_spec",
        "_defuzz",
        "_resolution",
        "_inputs",
        "_outputs",
        "_input_keys",
        "_in_table",
        "_arity",
        "_ants",
        "_out_table",
        "_fallback",
        "_simple",
        "_product",
        "_weights",
        "_g_table",
        "_g_ants",
        "_variables",
        "_rules",
        "_c_then",
        "_c_nsets",
        "_c_mf",
        "_c_starts",
        "_c_area",
        "_c_moment",
        "_c_lo",
        "_c_hi",
    )

    def __init__(
        self,
        name: str,
        spec: ControllerSpec,
        defuzz: Defuzz = "centre_average",
        centroid_resolution: int = 201,
    ) -> None:
        if defuzz not in DEFUZZ_METHODS:
            raise ConfigError(
                dotted_key(name, "defuzz"), f"must be one of {DEFUZZ_METHODS}, got {defuzz!r}"
            )
        if (
            isinstance(centroid_resolution, bool)
            or not isinstance(centroid_resolution, int)
            or (centroid_resolution < 2)
        ):
            raise ConfigError(
                dotted_key(name, "centroid_resolution"),
                f"must be an integer >= 2, got {centroid_resolution!r}",
            )
        validate_spec(spec, name)
        self._name = name
        self._spec = copy_spec(spec)  # callers may not mutate what we were built from
        self._defuzz: Defuzz = defuzz
        self._resolution = centroid_resolution
        spec = self._spec

        self._inputs = tuple(spec.inputs)
        self._outputs = tuple(spec.outputs)
        self._input_keys = frozenset(self._inputs)
        variables = {n: Variable.from_spec(n, v) for n, v in spec.inputs.items()}
        variables.update({n: Variable.from_spec(n, v) for n, v in spec.outputs.items()})
        self._variables = variables
        self._rules = tuple(Rule(dict(r.when), dict(r.then), float(r.weight)) for r in spec.rules)

        # Input table: (name, lo, hi, ((a, b, c, d), ...)); memberships land in one flat
        # list, set j of input i at offset[i] + j.
        flat_index: dict[tuple[str, str], int] = {}
        in_table = []
        for n in self._inputs:
            var = variables[n]
            for label in var.terms:
                flat_index[(n, label)] = len(flat_index)
            sets = tuple(mf._abcd for mf in var.terms.values())
            in_table.append((n, var.universe[0], var.universe[1], sets))
        self._in_table = tuple(in_table)
        ants: list[tuple[int, ...]] = [
            tuple(flat_index[(v, lab)] for v, lab in r.when.items()) for r in self._rules
        ]
        # the general evaluation (Gaussians, product AND, weights): per input its
        # (lo, hi, ((sigma, a, b, c, d), ...)); per rule its membership indices
        self._product = spec.and_method == "product"
        self._weights = tuple(r.weight for r in self._rules)
        self._g_table = tuple(
            (n, lo, hi, tuple((mf._sigma, *mf._abcd) for mf in variables[n].terms.values()))
            for n, lo, hi, _ in in_table
        )
        self._g_ants = tuple(ants)
        self._simple = (
            not self._product
            and all(w == 1.0 for w in self._weights)
            and all(mf._sigma == 0.0 for n in self._inputs for mf in variables[n].terms.values())
        )
        arities = {len(a) for a in ants}
        self._arity = arities.pop() if len(arities) == 1 else 0  # 0 = mixed
        if self._arity == 1:
            self._ants: tuple = tuple(a[0] for a in ants)
        elif self._arity == 2:
            self._ants = tuple(ants)
        else:
            # itemgetter of one index returns a scalar, of two a tuple: repeat singletons
            self._ants = tuple(itemgetter(*(a if len(a) > 1 else a * 2)) for a in ants)

        # Output table for eq. (4): (name, lo, hi, peak of each rule's consequent).
        self._out_table = tuple(
            (
                o,
                variables[o].universe[0],
                variables[o].universe[1],
                tuple(variables[o].terms[r.then[o]].peak for r in self._rules),
            )
            for o in self._outputs
        )
        self._fallback = tuple((o, variables[o].universe[0]) for o in self._outputs)

        if defuzz == "centroid":
            self._build_centroid(variables)

    def _build_centroid(self, variables: dict[str, Variable]) -> None:
        # All output sets stacked in one (n_sets, resolution) array; rule r clips set
        # _c_then[r][k] (a row index) for output k.
        rows: list[NDArray[np.float64]] = []
        starts: list[int] = []
        areas: list[NDArray[np.float64]] = []
        moments: list[NDArray[np.float64]] = []
        row_of: dict[tuple[str, str], int] = {}
        for o in self._outputs:
            var = variables[o]
            x = np.linspace(var.universe[0], var.universe[1], self._resolution)
            starts.append(len(rows))
            for label, mf in var.terms.items():
                row_of[(o, label)] = len(rows)
                rows.append(mf.sample(x))
            a, m = _centroid_weights(x)
            areas.append(a)
            moments.append(m)
        self._c_then = tuple(
            tuple(row_of[(o, r.then[o])] for o in self._outputs) for r in self._rules
        )
        self._c_nsets = len(rows)
        self._c_mf = np.array(rows)
        self._c_starts = np.array(starts, dtype=np.intp)
        self._c_area = np.array(areas)
        self._c_moment = np.array(moments)
        self._c_lo = tuple(variables[o].universe[0] for o in self._outputs)
        self._c_hi = tuple(variables[o].universe[1] for o in self._outputs)

    # ------------------------------------------------------------------ properties

    @property
    def name(self) -> str:
        return self._name

    @property
    def spec(self) -> ControllerSpec:
        """The spec this controller was built from (a private copy)."""
        return self._spec

    @property
    def defuzz(self) -> Defuzz:
        return self._defuzz

    @property
    def centroid_resolution(self) -> int:
        return self._resolution

    @property
    def inputs(self) -> tuple[str, ...]:
        """Input variable names, in spec order (the axis order of :func:`surface`)."""
        return self._inputs

    @property
    def outputs(self) -> tuple[str, ...]:
        return self._outputs

    @property
    def rules(self) -> tuple[Rule, ...]:
        return self._rules

    def variable(self, name: str) -> Variable:
        """An input or output variable by name. Raises KeyError naming it."""
        try:
            return self._variables[name]
        except KeyError:
            raise KeyError(
                f"{self._name}: no variable {name!r} (known: {', '.join(self._variables)})"
            ) from None

    def with_spec(self, spec: ControllerSpec) -> FuzzyController:
        """A new controller with the same name and defuzzification over ``spec``."""
        return FuzzyController(self._name, spec, self._defuzz, self._resolution)

    def __repr__(self) -> str:
        return (
            f"FuzzyController({self._name!r}, inputs={self._inputs}, outputs={self._outputs}, "
            f"rules={len(self._rules)}, defuzz={self._defuzz!r})"
        )

    # ------------------------------------------------------------------ evaluation

    def _bad_inputs(self, given: Mapping[str, object]) -> TypeError:
        unknown = sorted(set(given) - self._input_keys)
        missing = [n for n in self._inputs if n not in given]
        parts = []
        if unknown:
            parts.append(f"unknown input(s) {', '.join(map(repr, unknown))}")
        if missing:
            parts.append(f"missing input(s) {', '.join(map(repr, missing))}")
        return TypeError(f"{self._name}.evaluate(): {'; '.join(parts)}")

    @property
    def and_method(self) -> str:
        """``"min"`` (the paper's) or ``"product"``."""
        return "product" if self._product else "min"

    def firing(self, **inputs: float) -> list[float]:
        """Firing strength of each rule in [0, 1], in rule order (AND = min or product,
        times the rule's weight)."""
        return self._fire(inputs)

    def _fire_general(self, inputs: dict[str, float]) -> list[float]:
        """:meth:`_fire` for any spec (Gaussians, product AND, weights)."""
        mu: list[float] = []
        for name, lo, hi, sets in self._g_table:
            x = float(inputs[name])
            if x != x:
                raise ValueError(f"{self._name}: input {name!r} is NaN")
            x = lo if x < lo else hi if x > hi else x
            for sigma, a, b, c, d in sets:
                if sigma > 0.0:
                    mu.append(gaussian_membership(x, b, sigma))
                else:
                    mu.append(trapezoid_membership(x, a, b, c, d))
        out: list[float] = []
        for ant, weight in zip(self._g_ants, self._weights, strict=True):
            if self._product:
                w = 1.0
                for i in ant:
                    w *= mu[i]
            else:
                w = min(mu[i] for i in ant)
            out.append(w * weight)
        return out

    def _fire(self, inputs: dict[str, float]) -> list[float]:
        if inputs.keys() != self._input_keys:
            raise self._bad_inputs(inputs)
        if not self._simple:
            return self._fire_general(inputs)
        mu: list[float] = []
        append = mu.append
        for name, lo, hi, sets in self._in_table:
            x = float(inputs[name])
            if x != x:
                raise ValueError(f"{self._name}: input {name!r} is NaN")
            if x < lo:
                x = lo
            elif x > hi:
                x = hi
            for a, b, c, d in sets:  # trapezoid_membership inlined: the hot path
                if x < a or x > d:
                    append(0.0)
                elif x < b:
                    append((x - a) / (b - a))
                elif x <= c:
                    append(1.0)
                else:
                    append((d - x) / (d - c))
        arity = self._arity
        if arity == 2:
            return [mu[i] if mu[i] < mu[j] else mu[j] for i, j in self._ants]
        if arity == 1:
            return [mu[i] for i in self._ants]
        return [min(g(mu)) for g in self._ants]

    def _centre_average(self, w: list[float]) -> dict[str, float]:
        den = sum(w)
        if den <= 0.0:
            return dict(self._fallback)
        out: dict[str, float] = {}
        for name, lo, hi, peaks in self._out_table:
            v = sum(map(mul, w, peaks)) / den
            # a weighted mean of peaks in [lo, hi]; the clamp only absorbs rounding
            out[name] = lo if v < lo else hi if v > hi else v
        return out

    def _centroid(self, w: list[float]) -> dict[str, float]:
        strength = [0.0] * self._c_nsets
        for wr, rows in zip(w, self._c_then, strict=True):
            for row in rows:
                if wr > strength[row]:
                    strength[row] = wr
        clipped = np.minimum(self._c_mf, np.array(strength)[:, None])
        agg = np.maximum.reduceat(clipped, self._c_starts, axis=0)  # (n_outputs, res)
        area = np.einsum("ij,ij->i", agg, self._c_area)
        moment = np.einsum("ij,ij->i", agg, self._c_moment)
        out: dict[str, float] = {}
        for k, name in enumerate(self._outputs):
            lo, hi = self._c_lo[k], self._c_hi[k]
            if area[k] <= 0.0:
                out[name] = lo  # nothing fired: slowest = safest
                continue
            v = float(moment[k] / area[k])
            out[name] = lo if v < lo else hi if v > hi else v
        return out

    def evaluate(self, **inputs: float) -> dict[str, float]:
        """Crisp outputs for crisp inputs, e.g. ``evaluate(WL=1.0, WR=0.5)``.

        Args:
            **inputs: One value per input variable, in its unit ([m] for W, [rad] for
                theta); values outside the universe saturate at its edge.

        Returns:
            One value per output variable, inside its universe ([m/s] for speeds).

        Raises:
            TypeError: an input is unknown or missing (names them).
            ValueError: an input is NaN.
        """
        w = self._fire(inputs)
        if self._defuzz == "centroid":
            return self._centroid(w)
        return self._centre_average(w)

    def evaluate_trace(self, **inputs: float) -> FuzzyTrace:
        """Like :meth:`evaluate`, also recording the inputs as given and each rule's
        firing strength (rule order), for the console."""
        w = self._fire(inputs)
        out = self._centroid(w) if self._defuzz == "centroid" else self._centre_average(w)
        return FuzzyTrace(
            controller=self._name,
            inputs={n: float(inputs[n]) for n in self._inputs},
            outputs=out,
            firing=tuple(w),
        )


def sync_controller(config: Config) -> FuzzyController:
    """The synchronising controller (WL, WR [m] -> VL, VR [m/s]) of Section III-D-1."""
    f = config.fuzzy
    return FuzzyController("sync", f.sync, f.defuzz, f.centroid_resolution)


def push_controller(config: Config) -> FuzzyController:
    """The pushing controller (theta [rad] -> VL, VR [m/s]) of Section III-D-2."""
    f = config.fuzzy
    return FuzzyController("push", f.push, f.defuzz, f.centroid_resolution)


# ------------------------------------------------------------------- surface


def surface(
    controller: FuzzyController, grid: Mapping[str, Sequence[float] | NDArray[np.float64]]
) -> dict[str, NDArray[np.float64]]:
    """Outputs over the cartesian grid of the inputs.

    Args:
        controller: The controller.
        grid: One sequence of values per input (exactly the controller's inputs).

    Returns:
        Per output an array of shape ``tuple(len(grid[n]) for n in controller.inputs)``
        whose entry ``[i, j, ...]`` is ``evaluate(n0=grid[n0][i], n1=grid[n1][j], ...)``
        (for sync: ``[i, j]`` at ``WL[i], WR[j]``; for push a 1-D array).

    Raises:
        TypeError: ``grid`` names unknown inputs or misses some.
    """
    names = controller.inputs
    if set(grid) != set(names):
        raise TypeError(f"surface(): grid must give exactly the inputs {names}, got {tuple(grid)}")
    axes = [[float(v) for v in grid[n]] for n in names]
    shape = tuple(len(a) for a in axes)
    out = {o: np.empty(shape, dtype=np.float64) for o in controller.outputs}
    evaluate = controller.evaluate
    for idx in np.ndindex(*shape):
        point = {n: axes[k][i] for k, (n, i) in enumerate(zip(names, idx, strict=True))}
        values = evaluate(**point)
        for o, v in values.items():
            out[o][idx] = v
    return out
