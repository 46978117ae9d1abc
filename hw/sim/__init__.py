"""The built-in simulator (pymunk), behind the same world protocol as the tank."""

from core import _native

_native.activate(__path__, "hw/sim")
