"""ddmp: Dual Deep Mesh Prior (Hattori et al., ECCV 2022) in PyTorch Geometric."""
__version__ = "0.1.0"

from .config import Config, load_config  # noqa: E402
from .errors import DDMPError, FitError, InputError  # noqa: E402
from .fit import DenoiseResult, denoise  # noqa: E402
from .mesh import Mesh, load, save  # noqa: E402
from .metrics import aad, ahd, evaluate  # noqa: E402
from .nets import NormNet, PosNet  # noqa: E402

__all__ = ["Config", "load_config", "DDMPError", "FitError", "InputError", "DenoiseResult", "denoise",
           "Mesh", "load", "save", "aad", "ahd", "evaluate", "PosNet", "NormNet"]
