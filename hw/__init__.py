"""The world the controller talks to: camera + vision, fish radio, and the simulator."""

from core import _native

_native.activate(__path__, "hw")
