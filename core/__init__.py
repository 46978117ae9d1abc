"""The control core: the paper's method, pure (no I/O, clocks, threads or hardware).

Importing it only lets ``boxfish_native`` (beside the packages) put the compiled copy of
the hot modules in front of their sources, when it was built from exactly these sources.
"""

import boxfish_native

boxfish_native.activate(__path__, "core")
