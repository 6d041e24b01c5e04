"""One config object with the paper's defaults; presets are YAML files that override it.

Light on purpose (yaml only): the command line reads the presets and choices from here
without loading torch.
"""
from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Mapping, Optional, Union

import yaml

from .errors import InputError

#: GCNConv output widths of the official code's 12 blocks (both networks)
WIDTHS = (32, 64, 128, 256, 256, 512, 512, 256, 256, 128, 64, 32)
#: initial smoothing methods of PosNet's base shape (Table 4)
SMOOTHING_METHODS = ("uniform", "cotangent", "bnf", "none")
#: old field name -> new one; the old name is still read, with a warning
RENAMED = {"checkpoint": "low_memory"}
# The large-mesh mode (``ddmp denoise --low-memory``; measured in bench/scale.md): activation
# checkpointing, one network's activations at a time, the saved ones in bf16, and bf16 compute
# where the chip has it.
LARGE_MESH = {"low_memory": True, "saved_precision": "bf16", "precision": "auto"}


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
    lr_warmup: int = 0             # a linear rise of the learning rate over the first lr_warmup iterations
    output_ema: float = 0.0        # the output is an average of PosNet's positions: decay d of an exponential
    #                                moving average (bias-corrected), 0: the last positions (the paper)
    seed: int = 0
    # PosNet's base shape S(x_in)
    smoothing: str = "uniform"     # uniform | cotangent | bnf | none
    smoothing_iterations: int = 30
    # which networks are fitted, and how the output mesh is made (Table 3's variants)
    networks: str = "both"         # both | posnet | normnet
    output: str = "posnet"         # posnet: PosNet's positions | vertex_update: NormNet's normals applied by Eq. (8)
    vertex_update_iterations: int = 10
    # speed and memory (off in the reference presets)
    low_memory: bool = False       # activation checkpointing, freed memory returned at once
    saved_precision: str = "fp32"  # low_memory: block inputs kept for the backward pass in fp32 | fp16 | bf16
    precision: str = "fp32"        # fp32 | tf32 (CUDA matmuls) | bf16 (autocast) | auto: bf16 where the chip has it
    # networks
    code_dim: int = 16
    widths: tuple = WIDTHS
    negative_slope: float = 0.01
    preset: str = "non-cad"        # informational: which preset this came from

    def __post_init__(self):
        self._check_types()
        self.betas = tuple(float(b) for b in self.betas)
        self.widths = tuple(int(w) for w in self.widths)
        for name in ("k_pos", "k_lap", "k_nrm", "k_bnf", "k_con", "bnf_sigma_s", "lr_final", "negative_slope"):
            if getattr(self, name) < 0:
                raise InputError(f"config: {name} must not be negative, got {getattr(self, name)!r}")
        for name in ("lr_pos", "lr_nrm", "grad_clip_nrm", "bnf_sigma_s"):
            if not getattr(self, name) > 0:
                raise InputError(f"config: {name} must be positive, got {getattr(self, name)!r}")
        if len(self.betas) != 2 or not all(0 <= b < 1 for b in self.betas):
            raise InputError(f"config: betas must be two numbers in [0, 1), got {list(self.betas)!r}")
        if any(w < 1 for w in self.widths):
            raise InputError(f"config: widths must be positive integers, got {list(self.widths)!r}")
        if self.saved_precision not in ("fp32", "fp16", "bf16"):
            raise InputError(f"config: saved_precision must be fp32, fp16 or bf16, got '{self.saved_precision}'")
        if self.bnf_source not in ("normnet", "posnet"):
            raise InputError(f"config: bnf_source must be normnet or posnet, got '{self.bnf_source}'")
        if self.smoothing not in SMOOTHING_METHODS:
            raise InputError(f"config: smoothing must be one of {', '.join(SMOOTHING_METHODS)}, got '{self.smoothing}'")
        for name in ("iterations", "bnf_iterations", "bnf_warmup", "smoothing_iterations", "code_dim",
                     "vertex_update_iterations", "lr_warmup"):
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
        if not 0.0 <= self.output_ema < 1.0:
            raise InputError(f"config: output_ema must be in [0, 1), got {self.output_ema}")
        if self.precision not in ("fp32", "tf32", "bf16", "auto"):
            raise InputError(f"config: precision must be fp32, tf32, bf16 or auto, got '{self.precision}'")
        if not self.widths:
            raise InputError("config: widths must not be empty")

    def _check_types(self) -> None:
        """Each field's value against its annotation, so a bad value is named before the fit starts."""
        for f in dataclasses.fields(self):
            value, kind = getattr(self, f.name), f.type
            if kind == "bool":
                ok = isinstance(value, bool)
                want = "true or false"
            elif kind == "int":
                ok = isinstance(value, int) and not isinstance(value, bool)
                want = "an integer"
            elif kind == "float":
                ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
                want = "a finite number"
            elif kind == "str":
                ok = isinstance(value, str)
                want = "a string"
            else:                                   # tuple: a list of numbers
                ok = isinstance(value, (list, tuple)) and all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
                want = "a list of numbers"
            if not ok:
                raise InputError(f"config: {f.name} must be {want}, got {value!r}")

    def replace(self, **changes: Any) -> "Config":
        return from_dict({**self.to_dict(), **changes}, source="overrides")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["betas"], d["widths"] = list(self.betas), list(self.widths)
        return d

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)


FIELDS = {f.name for f in dataclasses.fields(Config)}
PRESETS = ("non-cad", "cad", "real-scan", "cad-fast", "non-cad-fast", "cad-hq", "non-cad-hq")


def from_dict(d: Mapping[str, Any], source: str = "config") -> Config:
    d = dict(d)
    for old, new in RENAMED.items():
        if old in d:
            warnings.warn(f"{source}: config field '{old}' is now called '{new}'; the old name will go",
                          FutureWarning, stacklevel=3)
            value = d.pop(old)
            if new in d and d[new] != value:
                raise InputError(f"{source}: both '{old}' (old name) and '{new}' are set, to different values")
            d.setdefault(new, value)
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
