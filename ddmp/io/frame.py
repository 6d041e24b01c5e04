"""How the fitted mesh maps back to the input: its vertices (:class:`InputMap`) and its frame
(:class:`InputFrame`), so that a result is written in the input's vertex order, faces and coordinates.

:class:`InputMap` says how the fitted vertices relate to the input's: the result is written in the
input's vertex order (and on the input's faces) wherever the input was fitted as it is, and as the
repaired mesh, with the input vertex each of its vertices came from, where it was repaired.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ..mesh import Mesh, Transform


@dataclass
class InputMap:
    """How the fitted mesh relates to the input mesh.

    ``source [K]``: for each fitted vertex, the input vertex it stands for (the first of its
    welded group). ``index [N]``: for each input vertex, its fitted vertex, ``-1`` if it takes no
    part (unreferenced). ``faces``: the fitted faces. ``repaired``: the fitted mesh is a repair,
    so results are written as it, not onto the input's faces. ``report``: what was changed.
    """

    mesh: Mesh
    source: np.ndarray
    index: np.ndarray
    faces: np.ndarray
    repaired: bool = False
    report: dict = field(default_factory=dict)

    def positions(self, V_fit: np.ndarray) -> np.ndarray:
        """Fitted positions ``[K, 3]`` as the output's vertex positions: every input vertex
        (unreferenced ones unchanged, welded duplicates at their group's position), or the
        repaired mesh's vertices."""
        if self.repaired:
            return V_fit
        V = self.mesh.V.copy()
        used = self.index >= 0
        V[used] = V_fit[self.index[used]]
        return V

    def output_faces(self) -> np.ndarray:
        return self.faces if self.repaired else self.mesh.F

    def carried(self, info: Optional[dict]) -> Optional[dict]:
        """The input file's ``info`` for the output: as it is, or, for a repaired output, with the
        per-vertex rows taken at each repaired vertex's input vertex and the per-corner texture
        indices left out (the faces are new)."""
        if info is None or not self.repaired:
            return info
        out = {k: v for k, v in info.items() if k != "uv_index"}
        for key in ("vertex", "v_extra"):
            if out.get(key) is not None:
                out[key] = out[key][self.source]
        return out

    def restrict(self, other: Mesh) -> Mesh:
        """``other`` (the input, or a ground truth with the input's faces) on the output's
        structure, for scoring the output against it."""
        if not self.repaired:
            return other
        return Mesh(other.V[self.source], self.faces, other.name)


@dataclass
class InputFrame:
    """Maps the fit's normalized positions back to the output mesh in the input's frame."""

    map: InputMap             # fitted vertices <-> input vertices (welding, repair, unreferenced)
    transform: Transform      # input frame -> the fit's normalized frame

    def to_input(self, x) -> np.ndarray:
        """``[K, 3]`` fitted positions -> the output's vertex positions in the input's frame."""
        return self.map.positions(self.transform.invert(x.detach().cpu().double().numpy()))

    @property
    def faces(self) -> np.ndarray:
        """The output's faces: the input's, or the repaired mesh's."""
        return self.map.output_faces()
