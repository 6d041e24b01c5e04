"""One config object with the paper's defaults; presets are YAML files that override it.

Each field's annotation is its whole contract: the type, the choices (``Literal``) and the bounds
(``Annotated[..., Bounds(...)]``). :meth:`Config.__post_init__` checks every value against its
annotation (:func:`check_field`), so a new field needs no validation code of its own.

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
from typing import Annotated, Any, Dict, Literal, Mapping, Optional, Tuple, Union, get_args, get_origin, get_type_hints

import yaml

from .errors import InputError


@dataclass(frozen=True)
class Bounds:
    """The bounds of a numeric field: ``value >= low`` (``value > low`` where ``strict``), and
    ``value < high`` where ``high`` is given."""

    low: float
    strict: bool = False
    high: Optional[float] = None

    def check(self, name: str, value) -> None:
        if self.high is not None and not self.low <= value < self.high:
            raise InputError(f"config: {name} must be in [{self.low:g}, {self.high:g}), got {value}")
        if self.strict and not value > self.low:
            raise InputError(f"config: {name} must be positive, got {value!r}")
        if value < self.low:
            raise InputError(f"config: {name} must not be negative, got {value!r}")


NonNegative = Annotated[float, Bounds(0)]
Positive = Annotated[float, Bounds(0, strict=True)]
Count = Annotated[int, Bounds(0)]
Unit = Annotated[float, Bounds(0, high=1)]
#: the choice lists, defined here once (smoothing.py and the fit read them from here)
Smoothing = Literal["uniform", "cotangent", "bnf", "none"]
Networks = Literal["both", "posnet", "normnet"]
Output = Literal["posnet", "vertex_update"]
Schedule = Literal["constant", "cosine"]
Precision = Literal["fp32", "tf32", "bf16", "auto"]
SavedPrecision = Literal["fp32", "fp16", "bf16"]
BnfSource = Literal["normnet", "posnet"]
PartLoss = Literal["own", "part"]
PartStep = Literal["each", "sum"]
PartOutput = Literal["whole", "parts"]
PartMethod = Literal["bisection", "metis"]
HoldoutNormals = Literal["dropped", "filled"]
StopRule = Literal["off", "loss", "movement", "whiteness", "validation"]

#: the weight fields (``k_<name>``) of error terms registered from outside the paper's five, with
#: their defaults: :func:`ddmp.method.objective.register_term` adds to it, so that the term's weight
#: is a config field (in YAML, the CLI's ``--config`` and ``denoise(k_<name>=...)``) with no edit here
TERM_WEIGHTS: Dict[str, float] = {}

#: GCNConv output widths of the official code's 12 blocks (both networks)
WIDTHS = (32, 64, 128, 256, 256, 512, 512, 256, 256, 128, 64, 32)
#: initial smoothing methods of PosNet's base shape (Table 4)
SMOOTHING_METHODS = get_args(Smoothing)
#: old field name -> new one; the old name is still read, with a one-line deprecation note
RENAMED = {"checkpoint": "recompute", "low_memory": "recompute", "network": "architecture"}
#: ``ddmp denoise --low-memory``, the bundle for large meshes (measured in bench/results/scale.md):
#: activations recomputed, one network's at a time, the saved ones in bf16, bf16 compute where the
#: chip has it, and batch norm + LeakyReLU fused (1.3x per iteration and 15 % less peak memory at
#: 250k and 1M faces; bench/NOTES.md, "Fusing batch norm and LeakyReLU")
LOW_MEMORY = {"recompute": True, "saved_precision": "bf16", "precision": "auto", "fused_norm": True}
# ``ddmp denoise --early-stop`` for a preset without a stop of its own: the loss plateau chosen on
# the finished Table 1 fits (studies/early_stop/)
EARLY_STOP = {"stop_window": 200, "stop_tol": 0.02, "stop_rule": "loss"}
#: the early stop samples the loss every STOP_SAMPLE iterations (a saved curve's spacing; ddmp.run.stopping)
STOP_SAMPLE = 10


@dataclass
class Config:
    """Everything that defines a DDMP fit. Defaults are the paper's non-CAD setting.

    The fields come in the groups of :data:`GROUPS`: the paper's parameters, the method's choices
    that the paper leaves open, the schedule and stopping levers, and the engine (how fast and in
    how much memory it runs: never what it computes, except for rounding).
    """

    # ---- the paper's parameters (Sec. 3-4)
    # loss weights K = (k1..k5) of Eq. (10); each is the weight k_<name> of an error term of ddmp.method.objective
    k_pos: NonNegative = 3.0
    k_lap: NonNegative = 4.0
    k_nrm: NonNegative = 4.0
    k_bnf: NonNegative = 4.0
    k_con: NonNegative = 1.0
    # the weights of registered terms that are not fields above (TERM_WEIGHTS); read as config.k_<name>,
    # written flat into a config file
    term_weights: Dict[str, float] = dataclasses.field(default_factory=dict)
    bnf_iterations: Count = 1        # t of Eq. (7): 5 for CAD, 1 for non-CAD
    bnf_sigma_s: Positive = 0.3
    bnf_warmup: Count = 100          # k_bnf is 0 for the first bnf_warmup iterations (Sec. 3.5)
    iterations: Count = 1000
    lr_pos: Positive = 0.01
    lr_nrm: Positive = 0.01
    betas: Tuple[Unit, Unit] = (0.9, 0.999)
    grad_clip_nrm: Positive = 0.8    # gradient-norm clipping, NormNet only
    seed: int = 0
    smoothing: Smoothing = "uniform"  # PosNet's base shape S(x_in) (Table 4)
    smoothing_iterations: Count = 30
    # which networks are fitted, and how the output mesh is made (Table 3's variants)
    networks: Networks = "both"
    output: Output = "posnet"        # posnet: PosNet's positions | vertex_update: NormNet's normals applied by Eq. (8)
    vertex_update_iterations: Count = 10
    code_dim: Count = 16
    widths: Tuple[Annotated[int, Bounds(1)], ...] = WIDTHS
    negative_slope: NonNegative = 0.01

    # ---- the method's choices that the paper leaves open
    architecture: str = "gcn"        # the networks' architecture: registered in ddmp.method.networks (checked there)
    bnf_target_grad: bool = True     # the gradient of E_bnf flows through the filtered target too
    bnf_source: BnfSource = "normnet"  # filter NormNet's normals (Eq. 7) or the normals of PosNet's surface

    # ---- the schedule and stopping levers (off in the paper's presets)
    lr_schedule: Schedule = "constant"  # constant (the paper) | cosine: from lr down to lr * lr_final over the run
    lr_final: NonNegative = 0.1
    lr_warmup: Count = 0             # a linear rise of the learning rate over the first lr_warmup iterations
    output_ema: Unit = 0.0           # the output is an exponential moving average of PosNet's positions with
    #                                  this decay, started at the first positions (so no bias correction);
    #                                  0: the last positions (the paper)
    # early stop without ground truth (ddmp.run.stopping), decided every STOP_SAMPLE iterations. off: the
    # fixed count of the paper; loss: stop when the mean loss of the last stop_window iterations fell by
    # less than stop_tol (relative) against the window before; movement: when the output moved less than
    # stop_tol mean edge lengths per iteration over the last stop_window; whiteness: when the correlation
    # of the output's residual between neighbouring vertices is at most stop_tol over the last
    # stop_window. The schedule is still that of `iterations`.
    stop_rule: StopRule = "off"
    stop_window: Annotated[int, Bounds(STOP_SAMPLE)] = 200
    stop_tol: Annotated[float, Bounds(-1, high=1)] = 0.02   # a correlation for whiteness; >= 0 for the others
    # a validation set inside the mesh (ddmp.method.holdout): this fraction of the vertices, spread over
    # the surface (discs of holdout_rings rings), left out of every term that reads the noisy input;
    # every stop sample records the error there (holdout_error). 0: none. stop_rule: validation stops
    # once that error's minimum is stop_window iterations old, and returns the output of the minimum
    holdout: Annotated[float, Bounds(0, high=0.5)] = 0.0
    holdout_rings: Count = 0
    # the faces that use a held-out vertex: out of E_nrm (dropped), or in it with the normal of the
    # filled positions as their target (filled; it reads no held-out value)
    holdout_normals: HoldoutNormals = "dropped"
    # stop_rule: validation with a refit: the fit with the hold-out only finds the length (its least
    # sample); the fit without one, same seed, is then run to that length and returned, so the mesh
    # pays nothing for the hold-out (studies/stop_rules, "the hold-out fit as a length finder")
    holdout_refit: bool = False
    # the subgraph mode (ddmp.method.parts): each iteration a round of steps, one per part of about
    # part_faces faces with a halo of part_halo rings. 0, or at least the mesh's faces: the whole mesh
    part_faces: Count = 0
    part_halo: Count = 12
    part_loss: PartLoss = "own"      # own: Eq. (10) on a part's own nodes; part: on all of them, the halo's too
    part_spread: Annotated[int, Bounds(1)] = 1   # clusters per part, spread over the surface (1: one compact part)
    # how the mesh is cut: recursive coordinate bisection of the face centroids, or METIS on the face
    # graph (pymetis, `pip install pymetis`; smaller halos on grayloc and carter, studies/subgraph/results/cost.md)
    part_method: PartMethod = "bisection"
    part_step: PartStep = "each"     # each: one Adam step per part; sum: the parts' gradients summed, one step a round
    # a round's output: a pass over the whole mesh with its batch statistics; parts: each part's own
    # nodes from a pass over the part and its halo with the part's statistics (the memory of one part)
    part_output: PartOutput = "whole"

    # ---- the engine: speed and memory (ddmp.accel)
    recompute: bool = False          # activations recomputed in the backward pass, one network's at a time
    saved_precision: SavedPrecision = "fp32"  # recompute: the dtype block inputs are kept in for the backward pass
    precision: Precision = "fp32"    # tf32: CUDA matmuls; bf16: autocast; auto: bf16 where the chip has it
    fused_norm: bool = False         # batch norm + LeakyReLU as one compiled operator each way (CPU; other rounding)

    preset: str = "non-cad"          # which preset this came from (``base:`` in a config file)

    def __post_init__(self):
        hints = get_type_hints(type(self), include_extras=True)
        for f in dataclasses.fields(self):
            if f.name != "term_weights":
                setattr(self, f.name, check_field(f.name, getattr(self, f.name), hints[f.name]))
        unknown = sorted(set(self.term_weights) - set(TERM_WEIGHTS))
        if unknown:
            raise InputError(f"config: {', '.join(unknown)} is the weight of no registered error term")
        self.term_weights = {k: check_field(k, v, NonNegative) for k, v in self.term_weights.items()}
        if self.stop_window % STOP_SAMPLE:
            raise InputError(f"config: stop_window must be a multiple of {STOP_SAMPLE} (the loss is sampled every "
                             f"{STOP_SAMPLE} iterations), got {self.stop_window}")
        if self.stop_tol < 0 and self.stop_rule in ("loss", "movement"):
            raise InputError(f"config: stop_tol must not be negative for stop_rule: {self.stop_rule} (only "
                             f"whiteness reads a correlation, which may be), got {self.stop_tol}")
        if self.stop_rule == "validation" and not self.holdout:
            raise InputError("config: stop_rule: validation needs a hold-out (holdout: a fraction of the vertices, "
                             "e.g. 0.05)")
        if self.holdout_refit and self.stop_rule != "validation":
            raise InputError("config: holdout_refit needs stop_rule: validation (the refit runs to the length the "
                             "validation stop finds)")
        if self.holdout and self.part_faces:
            raise InputError("config: holdout and part_faces do not go together yet")
        if self.part_method == "metis" and self.part_spread > 1:
            raise InputError("config: part_spread needs part_method: bisection (it spreads bisection's numbered "
                             "clusters)")
        if self.stop_rule in ("movement", "whiteness", "validation") and self.networks == "normnet":
            raise InputError(f"config: stop_rule: {self.stop_rule} needs PosNet (networks: both or posnet): it "
                             "watches PosNet's positions")
        if not self.widths:
            raise InputError("config: widths must not be empty")
        if self.output == "posnet" and self.networks == "normnet":
            raise InputError("config: networks: normnet needs output: vertex_update (there are no PosNet positions)")
        if self.output == "vertex_update" and self.networks == "posnet":
            raise InputError("config: output: vertex_update needs NormNet (networks: both or normnet)")

    def __getattr__(self, name: str):
        # only for names that are not attributes: the weight of a registered term (TERM_WEIGHTS)
        if name in TERM_WEIGHTS:
            return self.__dict__.get("term_weights", {}).get(name, TERM_WEIGHTS[name])
        raise AttributeError(f"'{type(self).__name__}' object has no attribute '{name}'")

    def replace(self, **changes: Any) -> "Config":
        return from_dict({**self.to_dict(), **changes}, source="overrides", cls=type(self))

    def to_dict(self) -> dict:
        """The fields, flat: the registered terms' weights as ``k_<name>`` beside the paper's."""
        d = dataclasses.asdict(self)
        d.pop("term_weights")
        d.update({k: list(v) for k, v in d.items() if isinstance(v, tuple)})
        d.update({k: getattr(self, k) for k in TERM_WEIGHTS})
        return d

    def to_yaml(self) -> str:
        """The config as a file that ``--config`` reads back: its preset written as ``base:``."""
        d = self.to_dict()
        return yaml.safe_dump({("base" if k == "preset" else k): v for k, v in d.items()}, sort_keys=False)


_WANT = {bool: "true or false", int: "an integer", float: "a finite number", str: "a string"}


def check_field(name: str, value, hint):
    """``value`` checked against the annotation ``hint`` and returned in its type (a list becomes a
    tuple, an integer a float where a float is wanted); :class:`InputError` naming ``name`` otherwise."""
    bounds = []
    if get_origin(hint) is Annotated:
        hint, *bounds = get_args(hint)
    if get_origin(hint) is Literal:
        choices = get_args(hint)
        if value not in choices:
            raise InputError(f"config: {name} must be one of {', '.join(map(str, choices))}, got '{value}'")
    elif get_origin(hint) in (tuple, Tuple):
        if not isinstance(value, (list, tuple)):
            raise InputError(f"config: {name} must be a list of numbers, got {value!r}")
        items = get_args(hint)
        if items[-1] is Ellipsis:
            items = (items[0],) * len(value)
        elif len(items) != len(value):
            raise InputError(f"config: {name} must be {len(items)} numbers, got {list(value)!r}")
        try:
            value = tuple(check_field(name, v, h) for v, h in zip(value, items))
        except InputError:
            raise InputError(f"config: {name} must be a list of numbers within its bounds, got {list(value)!r}") \
                from None
    else:
        ok = isinstance(value, hint) and not (hint is not bool and isinstance(value, bool))
        if hint is float:
            ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
            value = float(value) if ok else value
        if not ok:
            raise InputError(f"config: {name} must be {_WANT.get(hint, hint)}, got {value!r}")
    for bound in bounds:
        bound.check(name, value)
    return value


#: the fields of each group, in the order of :class:`Config`
GROUPS = {
    "paper": ("k_pos", "k_lap", "k_nrm", "k_bnf", "k_con", "term_weights", "bnf_iterations", "bnf_sigma_s",
              "bnf_warmup", "iterations", "lr_pos", "lr_nrm", "betas", "grad_clip_nrm", "seed", "smoothing",
              "smoothing_iterations",
              "networks", "output", "vertex_update_iterations", "code_dim", "widths", "negative_slope"),
    "method": ("architecture", "bnf_target_grad", "bnf_source"),
    "schedule": ("lr_schedule", "lr_final", "lr_warmup", "output_ema", "stop_rule", "stop_window", "stop_tol",
                 "holdout", "holdout_rings", "holdout_normals", "holdout_refit", "part_faces", "part_halo", "part_loss",
                 "part_spread", "part_method", "part_step", "part_output"),
    "engine": ("recompute", "saved_precision", "precision", "fused_norm"),
    "meta": ("preset",),
}


def with_early_stop(cfg: Config, on: Optional[bool]) -> Config:
    """``cfg`` with its early stop on (``True``: its own where its preset or file has one on, the rule
    measured for that preset, else :data:`EARLY_STOP`), off (``False``: the fixed iteration count) or
    as it is (``None``)."""
    if on is None:
        return cfg
    if not on:
        return cfg.replace(stop_rule="off", holdout_refit=False)
    return cfg if cfg.stop_rule != "off" else cfg.replace(**EARLY_STOP)


def presets() -> tuple:
    """The shipped presets: the names of the files in ``ddmp/presets/``, sorted."""
    folder = resources.files("ddmp").joinpath("presets")
    return tuple(sorted(f.name[:-5] for f in folder.iterdir() if f.name.endswith(".yaml")))


PRESETS = presets()


def upgraded(d: Mapping[str, Any], source: Optional[str] = None) -> dict:
    """``d`` with the old names of renamed fields (:data:`RENAMED`) replaced by the new ones, and the
    old way of saying "no stop" (``stop_window: 0``) as ``stop_rule: off``; with a ``source``, each
    old spelling found gives a one-line :class:`FutureWarning` naming it. A window without a rule
    keeps the rule it had before there was ``off``: the loss plateau."""
    d = dict(d)
    for old, new in RENAMED.items():
        if old in d:
            _deprecated(source, f"config field '{old}' is now called '{new}'; the old name will go")
            value = d.pop(old)
            if new in d and d[new] != value:
                raise InputError(f"{source or 'config'}: both '{old}' (old name) and '{new}' are set, "
                                 "to different values")
            d.setdefault(new, value)
    if d.get("stop_window") == 0:
        _deprecated(source, "'stop_window: 0' is now 'stop_rule: off'; the old spelling will go")
        d.pop("stop_window")
        d["stop_rule"] = "off"
    elif "stop_window" in d and "stop_rule" not in d:
        d["stop_rule"] = "loss"
    return d


def _deprecated(source: Optional[str], what: str) -> None:
    if source is not None:
        warnings.warn(f"{source}: {what}", FutureWarning, stacklevel=5)


def from_dict(d: Mapping[str, Any], source: str = "config", cls: type = Config) -> Config:
    d = upgraded(d, source)
    weights = {k: d.pop(k) for k in list(d) if k in TERM_WEIGHTS}
    if weights:
        d["term_weights"] = {**d.get("term_weights", {}), **weights}
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - known)
    if unknown:
        named = sorted(known - {"term_weights"} | set(TERM_WEIGHTS))
        raise InputError(f"{source}: unknown config field(s) {', '.join(unknown)} (known: {', '.join(named)})")
    try:
        return cls(**d)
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


def preset_dict(name: str, _seen: tuple = ()) -> dict:
    """The overrides of a shipped preset (``ddmp/presets/<name>.yaml``), with those of the preset
    it names as its ``base:`` underneath (``cad-fast`` is ``cad`` plus its own lines)."""
    known = presets()
    if name not in known:
        raise InputError(f"unknown preset '{name}' (choose from {', '.join(known)})")
    if name in _seen:
        raise InputError(f"preset {name}: its bases form a circle ({' -> '.join((*_seen, name))})")
    text = resources.files("ddmp").joinpath("presets", f"{name}.yaml").read_text()
    d = _read_yaml(text, f"preset {name}")
    base = d.pop("base", None)
    return {**preset_dict(base, (*_seen, name)), **d} if base else d


def load_config(preset: Optional[str] = "non-cad", path: Optional[Union[str, Path]] = None,
                early_stop: Optional[bool] = None, **overrides: Any) -> Config:
    """Defaults <- preset <- YAML file at ``path`` <- keyword overrides (``None`` values ignored),
    then the early stop turned on or off (:func:`with_early_stop`).

    A YAML file names the preset it overrides with ``base: cad``, as a preset file does (``preset:``,
    the old spelling, still works with a one-line note); an explicit ``preset`` argument wins.
    """
    user = {}
    if path is not None:
        path = Path(path)
        if not path.is_file():
            raise InputError(f"{path}: no such config file")
        user = _read_yaml(path.read_text(), str(path))
        if "preset" in user:
            _deprecated(str(path), "'preset:' is now 'base:', as in a preset file; the old spelling will go")
            old = user.pop("preset")
            if user.setdefault("base", old) != old:
                raise InputError(f"{path}: both 'preset' (old name) and 'base' are set, to different values")
    base = user.pop("base", None)
    name = preset or base or "non-cad"
    merged = {**preset_dict(name), **user, "preset": name}
    merged.update({k: v for k, v in overrides.items() if v is not None})
    return with_early_stop(from_dict(merged, source=str(path) if path else "config"), early_stop)
