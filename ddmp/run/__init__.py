"""A fit as a program: the loop, the ``denoise`` entry, checkpoints, hooks, results, run folders, stopping."""
