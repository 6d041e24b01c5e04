"""ddmp: Dual Deep Mesh Prior (Hattori et al., ECCV 2022) in PyTorch Geometric.

The names below are imported on first use, so that ``import ddmp`` (and ``ddmp --help``) does
not load torch and PyG until something needs them.
"""
__version__ = "0.1.0"

from .lazy import exports  # noqa: E402

_EXPORTS = {
    "Config": "config", "load_config": "config",
    "DDMPError": "errors", "FitError": "errors", "InputError": "errors",
    "DenoiseResult": "run.result", "denoise": "run.entry", "run_baseline": "baselines",
    "Mesh": "mesh", "load": "io.meshfile", "save": "io.meshfile",
    "aad": "metrics", "ahd": "metrics", "evaluate": "metrics",
    "PosNet": "method.networks", "NormNet": "method.networks",
    "register_network": "method.networks", "register_term": "method.objective",
}
__all__ = list(_EXPORTS)


__getattr__ = exports(__name__, _EXPORTS, globals())


def __dir__():
    return sorted(list(globals()) + __all__)
