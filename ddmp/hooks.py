"""The public name of :mod:`ddmp.run.hooks` (``from ddmp.hooks import SaveEvery``)."""
from .run.hooks import Checkpoint, Hook, JsonlLog, OnMesh, ProgressBar, SaveEvery, Score  # noqa: F401
