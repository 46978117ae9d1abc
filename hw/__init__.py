"""The world the controller talks to: camera + vision, fish radio, and the simulator."""

import boxfish_native

boxfish_native.activate(__path__, "hw")
