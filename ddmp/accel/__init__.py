"""The machinery: compiled kernels, the fused norm, the allocator, recomputation, and the
:class:`~ddmp.accel.engine.Engine` through which the loop runs the networks. The same arithmetic as
:mod:`ddmp.method`, faster or in less memory; nothing here imports the networks.
"""
