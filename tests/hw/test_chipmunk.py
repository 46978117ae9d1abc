"""hw.sim._chipmunk calls the same C functions as pymunk's properties, on the same objects.

If a pymunk release renames its internals these fail first, before the simulator's
figures silently change.
"""

from __future__ import annotations

import pymunk
from pymunk.constraints import DampedSpring

from hw.sim import _chipmunk as cp


def _space() -> tuple[pymunk.Space, pymunk.Body, pymunk.Body, DampedSpring]:
    space = pymunk.Space()
    body = pymunk.Body(2.0, 0.5)
    body.position = (0.3, -0.2)
    body.angle = 0.7
    body.velocity = (0.1, 0.05)
    body.angular_velocity = -0.4
    shape = pymunk.Circle(body, 0.05)
    ref = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
    spring = DampedSpring(ref, body, (1000.0, 0.0), (0.0, 0.0), 1000.0, 0.0, 0.8)
    space.add(body, shape, ref, spring)
    return space, body, ref, spring


def test_getters_read_what_the_properties_read() -> None:
    _, body, _, _ = _space()
    c = cp.body(body)
    p = cp.get_position(c)
    v = cp.get_velocity(c)
    assert (p.x, p.y) == tuple(body.position)
    assert (v.x, v.y) == tuple(body.velocity)
    assert cp.get_angle(c) == body.angle
    assert cp.get_angular_velocity(c) == body.angular_velocity
    assert cp.pose(c) == (*body.position, body.angle)


def test_setters_write_what_the_properties_show() -> None:
    _, body, ref, spring = _space()
    c, r = cp.body(body), cp.body(ref)
    cp.set_position(c, (1.25, 0.5))
    cp.set_velocity(r, (-0.3, 0.2))
    cp.set_angle(r, 1.5)
    cp.set_angular_velocity(r, 0.25)
    cp.set_damping(cp.constraint(spring), 3.5)
    assert tuple(body.position) == (1.25, 0.5)
    assert tuple(ref.velocity) == (-0.3, 0.2)
    assert ref.angle == 1.5
    assert ref.angular_velocity == 0.25
    assert spring.damping == 3.5


def test_stepping_in_c_equals_space_step_to_the_last_bit() -> None:
    a, body_a, ref_a, _ = _space()
    b, body_b, ref_b, _ = _space()
    ref_a.velocity = ref_b.velocity = (0.4, -0.1)
    cs = cp.space(b)
    for _ in range(200):
        a.step(0.005)
        cp.step(cs, 0.005)
    assert tuple(body_a.position) == tuple(body_b.position)
    assert tuple(body_a.velocity) == tuple(body_b.velocity)
    assert body_a.angle == body_b.angle
    assert body_a.position != (0.3, -0.2)
