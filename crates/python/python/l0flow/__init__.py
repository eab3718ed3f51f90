"""l0flow: register liquid (or smoke) simulations in space-time and make in-between takes
from them, without re-simulating.

The package is the ``l0flow`` library for Python: the same solver, loaders and writers
the ``l0flow`` command runs, with NumPy arrays in and out::

    import l0flow
    ab = l0flow.register("data/droplets/A", "data/droplets/B")
    ba = l0flow.register("data/droplets/B", "data/droplets/A")
    half = l0flow.interpolate("data/droplets/A", "data/droplets/B", ab, ba, alpha=0.5)
    l0flow.save("inbetween", half, format="uni")   # inbetween/data/phi_####.uni

Arrays are float32 ``(T, Z, Y, X)`` level sets in cells, negative inside the liquid.
Errors are ``ValueError`` (bad arguments, grids that do not match), ``TypeError`` (wrong
types or dtypes), ``OSError`` and its subclasses (files that cannot be read or written),
``BackendError`` (no GPU) and ``NumericalError`` (a solve that diverged); Ctrl-C raises
``KeyboardInterrupt``.
"""

from ._l0flow import (
    BackendError,
    Flow,
    NumericalError,
    __version__,
    error,
    interpolate,
    load,
    load_flow,
    register,
    save,
)
from .space import Space

__all__ = [
    "BackendError",
    "Flow",
    "NumericalError",
    "Space",
    "__version__",
    "error",
    "interpolate",
    "load",
    "load_flow",
    "register",
    "save",
]
