"""The control core: the paper's method, pure (no I/O, clocks, threads or hardware).

Importing it only lets ``_native`` put the compiled copy of the hot modules in front of
their sources, when that copy was built from exactly these sources.
"""

from core import _native

_native.activate(__path__, "core")
