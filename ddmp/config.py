"""One config object with the paper's defaults; presets are YAML files that override it."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Mapping, Optional, Union

import yaml

from .errors import InputError
from .nets import WIDTHS
from .smoothing import METHODS as SMOOTHING_METHODS


@dataclass
class Config:
    """Everything that defines a DDMP fit. Defaults are the paper's non-CAD setting."""

    # loss weights K = (k1..k5) of Eq. (10)
    k_pos: float = 3.0
    k_lap: float = 4.0
    k_nrm: float = 4.0
    k_bnf: float = 4.0
    k_con: float = 1.0
    bnf_iterations: int = 1        # t of Eq. (7): 5 for CAD, 1 for non-CAD
    bnf_sigma_s: float = 0.3
    bnf_warmup: int = 100          # k_bnf is 0 for the first bnf_warmup iterations (Sec. 3.5)
    bnf_target_grad: bool = True   # the gradient of E_bnf flows through the filtered target too
    bnf_source: str = "normnet"    # filter NormNet's normals (Eq. 7) or the normals of PosNet's surface
    # optimization (Sec. 4)
    iterations: int = 1000
    lr_pos: float = 0.01
    lr_nrm: float = 0.01
    betas: tuple = (0.9, 0.999)
    grad_clip_nrm: float = 0.8     # gradient-norm clipping, NormNet only
    lr_schedule: str = "constant"  # constant (the paper) | cosine: from lr down to lr * lr_final over the run
    lr_final: float = 0.1
    seed: int = 0
    # PosNet's base shape S(x_in)
    smoothing: str = "uniform"     # uniform | cotangent | bnf | none
    smoothing_iterations: int = 30
    # which networks are fitted, and how the output mesh is made (Table 3's variants)
    networks: str = "both"         # both | posnet | normnet
    output: str = "posnet"         # posnet: PosNet's positions | vertex_update: NormNet's normals applied by Eq. (8)
    vertex_update_iterations: int = 10
    # speed and memory (off in the reference presets)
    checkpoint: bool = False       # low-memory mode: activation checkpointing, freed memory returned at once
    precision: str = "fp32"        # fp32 | tf32 (CUDA matmuls) | bf16 (autocast)
    # networks
    code_dim: int = 16
    widths: tuple = WIDTHS
    negative_slope: float = 0.01
    preset: str = "non-cad"        # informational: which preset this came from

    def __post_init__(self):
        self.betas = tuple(self.betas)
        self.widths = tuple(int(w) for w in self.widths)
        if self.smoothing not in SMOOTHING_METHODS:
            raise InputError(f"config: smoothing must be one of {', '.join(SMOOTHING_METHODS)}, got '{self.smoothing}'")
        for name in ("iterations", "bnf_iterations", "bnf_warmup", "smoothing_iterations", "code_dim",
                     "vertex_update_iterations"):
            if int(getattr(self, name)) < 0 or int(getattr(self, name)) != getattr(self, name):
                raise InputError(f"config: {name} must be a non-negative integer, got {getattr(self, name)!r}")
        if self.networks not in ("both", "posnet", "normnet"):
            raise InputError(f"config: networks must be both, posnet or normnet, got '{self.networks}'")
        if self.output not in ("posnet", "vertex_update"):
            raise InputError(f"config: output must be posnet or vertex_update, got '{self.output}'")
        if self.output == "posnet" and self.networks == "normnet":
            raise InputError("config: networks: normnet needs output: vertex_update (there are no PosNet positions)")
        if self.output == "vertex_update" and self.networks == "posnet":
            raise InputError("config: output: vertex_update needs NormNet (networks: both or normnet)")
        if self.lr_schedule not in ("constant", "cosine"):
            raise InputError(f"config: lr_schedule must be constant or cosine, got '{self.lr_schedule}'")
        if self.precision not in ("fp32", "tf32", "bf16"):
            raise InputError(f"config: precision must be fp32, tf32 or bf16, got '{self.precision}'")
        if not self.widths:
            raise InputError("config: widths must not be empty")

    def replace(self, **changes: Any) -> "Config":
        return from_dict({**self.to_dict(), **changes}, source="overrides")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["betas"], d["widths"] = list(self.betas), list(self.widths)
        return d

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)


FIELDS = {f.name for f in dataclasses.fields(Config)}
PRESETS = ("non-cad", "cad", "real-scan", "cad-fast", "non-cad-fast")


def from_dict(d: Mapping[str, Any], source: str = "config") -> Config:
    unknown = sorted(set(d) - FIELDS)
    if unknown:
        raise InputError(f"{source}: unknown config field(s) {', '.join(unknown)} (known: {', '.join(sorted(FIELDS))})")
    try:
        return Config(**d)
    except TypeError as exc:
        raise InputError(f"{source}: {exc}") from None


def _read_yaml(text: str, source: str) -> dict:
    try:
        d = yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        raise InputError(f"{source}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(d, dict):
        raise InputError(f"{source}: a config file must be a mapping of field: value")
    return d


def preset_dict(name: str) -> dict:
    """The raw overrides of a shipped preset (``ddmp/presets/<name>.yaml``)."""
    if name not in PRESETS:
        raise InputError(f"unknown preset '{name}' (choose from {', '.join(PRESETS)})")
    text = resources.files("ddmp").joinpath("presets", f"{name}.yaml").read_text()
    return _read_yaml(text, f"preset {name}")


def load_config(preset: Optional[str] = "non-cad", path: Optional[Union[str, Path]] = None,
                **overrides: Any) -> Config:
    """Defaults <- preset <- YAML file at ``path`` <- keyword overrides (``None`` values ignored).

    A YAML file may name its own base with ``preset: cad``; an explicit ``preset`` argument wins.
    """
    user = {}
    if path is not None:
        path = Path(path)
        if not path.is_file():
            raise InputError(f"{path}: no such config file")
        user = _read_yaml(path.read_text(), str(path))
    name = preset or user.get("preset") or "non-cad"
    merged = {**preset_dict(name), **user, "preset": name}
    merged.update({k: v for k, v in overrides.items() if v is not None})
    return from_dict(merged, source=str(path) if path else "config")
