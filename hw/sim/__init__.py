"""The built-in simulator (pymunk), behind the same world protocol as the tank."""

import boxfish_native

boxfish_native.activate(__path__, "hw/sim")
