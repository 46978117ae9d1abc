"""The fuzzy controllers built with scikit-fuzzy: the oracle of :mod:`core.fuzzy`.

:func:`skfuzzy_reference` builds the controller a :class:`~core.fuzzy_spec.ControllerSpec`
describes with ``skfuzzy.control`` (Mamdani, min/max, centroid). The tests check the
engine's centroid mode against it, and ``boxfish bench`` times it as the engine's peer
(about 10 ms per call, too slow for the control loop). It sits beside the engine, not in
it: the control loop never imports it, and scikit-fuzzy is imported only when a reference
is built.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from core.fuzzy_spec import ControllerSpec, SetSpec, validate_spec

__all__ = ["skfuzzy_reference"]


def skfuzzy_reference(
    spec: ControllerSpec, resolution: int = 201
) -> Callable[..., dict[str, float]]:
    """The same controller built with ``skfuzzy.control`` (Mamdani, min/max, centroid).

    The spec's extensions map onto scikit-fuzzy's own: a Gaussian set is ``gaussmf``,
    product AND is the rules' ``and_func=np.multiply``, and a rule's weight is the
    weighted consequent ``term % weight`` (its activation is firing strength x weight).

    Output universes are ``np.linspace(lo, hi, resolution)``, as in centroid mode. Input
    universes are that grid plus every breakpoint, so skfuzzy's interpolated fuzzification
    is exact for sets without interior vertical edges. Inputs outside a universe are
    clipped (``clip_to_bounds``), as here.

    Args:
        spec: A spec (validated here).
        resolution: Grid points over each universe.

    Returns:
        ``f(**inputs) -> {output: value}``. It reuses one ``ControlSystemSimulation``, so
        it is not thread-safe; about 10 ms per call.
    """
    validate_spec(spec, "")
    import skfuzzy as fuzz  # type: ignore[import-untyped]
    from skfuzzy import control as ctrl  # type: ignore[import-untyped]

    def mf_on(x: NDArray[np.float64], s: SetSpec) -> NDArray[np.float64]:
        if s.shape == "triangle":
            return fuzz.trimf(x, list(s.points))
        if s.shape == "gaussian":
            return fuzz.gaussmf(x, float(s.points[0]), float(s.points[1]))
        return fuzz.trapmf(x, list(s.points))

    terms: dict[str, dict[str, object]] = {}
    for n, v in spec.inputs.items():
        lo, hi = float(v.universe[0]), float(v.universe[1])
        pts = [float(p) for s in v.sets.values() for p in s.points]
        x = np.union1d(np.linspace(lo, hi, resolution), np.clip(pts, lo, hi))
        ant = ctrl.Antecedent(x, n)
        for label, s in v.sets.items():
            ant[label] = mf_on(x, s)
        terms[n] = {label: ant[label] for label in v.sets}
    for n, v in spec.outputs.items():
        x = np.linspace(float(v.universe[0]), float(v.universe[1]), resolution)
        con = ctrl.Consequent(x, n, defuzzify_method="centroid")
        for label, s in v.sets.items():
            con[label] = mf_on(x, s)
        terms[n] = {label: con[label] for label in v.sets}

    and_func = np.multiply if spec.and_method == "product" else np.fmin
    rules = []
    for r in spec.rules:
        clauses = [terms[n][label] for n, label in r.when.items()]
        antecedent = clauses[0]
        for c in clauses[1:]:
            antecedent = antecedent & c  # type: ignore[operator]
        weight = float(r.weight)
        then = [terms[o][r.then[o]] for o in spec.outputs]
        if weight != 1.0:
            then = [t % weight for t in then]  # type: ignore[operator]
        rules.append(ctrl.Rule(antecedent, then, and_func=and_func))
    sim = ctrl.ControlSystemSimulation(ctrl.ControlSystem(rules), clip_to_bounds=True)
    input_names = tuple(spec.inputs)
    output_names = tuple(spec.outputs)

    def reference(**inputs: float) -> dict[str, float]:
        if set(inputs) != set(input_names):
            raise TypeError(f"reference(): needs exactly the inputs {input_names}")
        for n in input_names:
            sim.input[n] = float(inputs[n])
        sim.compute()
        return {o: float(sim.output[o]) for o in output_names}

    return reference
