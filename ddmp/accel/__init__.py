"""The machinery: compiled kernels, the fused norm, the allocator, recomputation, the memory model,
and the :class:`~ddmp.accel.engine.Engine` through which a fit runs the networks. The same
arithmetic as :mod:`ddmp.method`, faster or in less memory; nothing here imports the method.

The names below are this package's public face, the one door through which the rest of ddmp
(:mod:`ddmp.run`, :mod:`ddmp.apps`) reaches the machinery (``tests/test_layering.py`` holds it to
that). They are imported on first use, so that ``ddmp --help`` loads no torch.
"""
from ..lazy import exports

_FACE = {
    "Engine": "engine",                     # runs the networks, and the fit's door to the rest
    "huge_pages_env": "process",            # the ddmp command's environment for --low-memory
}
__all__ = list(_FACE)


__getattr__ = exports(__name__, _FACE, globals())
