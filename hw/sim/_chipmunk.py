"""Chipmunk's C functions for the simulator's inner loop, without pymunk's Python layer.

Each pymunk property (``body.velocity = ...``, ``spring.damping = ...``) is a Python
mixin ``__setattr__``, a property and an assert around one C call, about a microsecond;
a paper trial makes some 25,000 of them and 7,440 ``Space.step`` calls, whose Python
bookkeeping (deferred adds and removes, post-step callbacks) the simulator never uses.
:class:`SimWorld` builds its space with pymunk's objects as usual and then drives the
same C functions those properties call, on the same C objects, so the numbers are the
same to the last bit (``tests/hw/test_chipmunk.py`` checks each accessor against its
pymunk property, and the trial figures are unchanged).

This leans on pymunk internals (``pymunk._chipmunk_cffi.lib`` and the ``_body``,
``_constraint`` and ``_space`` handles), so pyproject pins pymunk's major version and
the test above fails loudly if a release moves them.
"""

from __future__ import annotations

from typing import Any

import pymunk
from pymunk._chipmunk_cffi import lib  # type: ignore[attr-defined]
from pymunk.constraints import Constraint

__all__ = [
    "Handle",
    "body",
    "constraint",
    "get_angle",
    "get_angular_velocity",
    "get_position",
    "get_velocity",
    "pose",
    "set_angle",
    "set_angular_velocity",
    "set_damping",
    "set_position",
    "set_velocity",
    "space",
    "step",
]

Handle = Any
"""A cffi pointer to a Chipmunk object."""


def body(b: pymunk.Body) -> Handle:
    """The C body behind a pymunk body (kept alive by the pymunk object)."""
    return b._body


def constraint(c: Constraint) -> Handle:
    """The C constraint behind a pymunk constraint."""
    return c._constraint


def space(s: pymunk.Space) -> Handle:
    """The C space behind a pymunk space."""
    return s._space


step = lib.cpSpaceStep
"""``step(space, dt)``: one physics step (``Space.step`` minus its Python bookkeeping)."""
get_position = lib.cpBodyGetPosition
"""``get_position(body)``: a cpVect with ``.x`` and ``.y``."""
set_position = lib.cpBodySetPosition
get_velocity = lib.cpBodyGetVelocity
"""``get_velocity(body)``: a cpVect with ``.x`` and ``.y``."""
set_velocity = lib.cpBodySetVelocity
"""``set_velocity(body, (vx, vy))``."""
get_angle = lib.cpBodyGetAngle
set_angle = lib.cpBodySetAngle
get_angular_velocity = lib.cpBodyGetAngularVelocity
set_angular_velocity = lib.cpBodySetAngularVelocity
set_damping = lib.cpDampedSpringSetDamping
"""``set_damping(damped_spring, c)`` (a ``DampedSpring``, not a rotary one)."""


def pose(b: Handle) -> tuple[float, float, float]:
    """``(x, y, angle)`` of a C body: its centre of gravity's position and its angle."""
    p = get_position(b)
    return p.x, p.y, get_angle(b)
