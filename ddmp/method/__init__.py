"""The paper: the fixed inputs of a fit, both dual graphs, the networks, the filters, the losses and Eq. (10).

Nothing here imports :mod:`ddmp.accel` (how it runs fast) or :mod:`ddmp.run` (how a fit is driven).
"""
