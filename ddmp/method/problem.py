"""What is fixed for one mesh during a fit (Sec. 3): the base shape, both dual graphs, NormNet's input."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
import torch
from torch_geometric.data import Data

from ..mesh import face_areas, face_centroids, face_normals
from .graphs import face_graph, vertex_graph
from .smoothing import smooth


@dataclass
class Problem:
    """Per-mesh constants, in the normalized frame, on one device."""

    x_in: torch.Tensor        # [N_v, 3] noisy positions
    x_smooth: torch.Tensor    # [N_v, 3] S(x_in), PosNet's base
    faces: torch.Tensor       # [N_f, 3]
    n_in: torch.Tensor        # [N_f, 3] noisy face normals
    features: torch.Tensor    # [N_f, 7] NormNet's input: centroid, normal, area
    vertex_graph: Data        # edge_index, adj_t, mean_t
    face_graph: Data          # edge_index, adj_t
    # the nodes whose error counts in the loss: a part's own (ddmp.method.parts); None: all of them
    vertex_rows: Optional[torch.Tensor] = None
    face_rows: Optional[torch.Tensor] = None
    # a validation set (ddmp.method.holdout): the scored held-out vertices, and the vertices and
    # faces whose noisy data E_pos and E_nrm read; None: no hold-out, all of them
    holdout: Optional[torch.Tensor] = None
    holdout_faces: Optional[torch.Tensor] = None     # the faces of scored vertices alone (discs)
    vertex_data_rows: Optional[torch.Tensor] = None
    face_data_rows: Optional[torch.Tensor] = None

    def at_own_vertices(self, t: torch.Tensor) -> torch.Tensor:
        """``t [N_v, ...]`` on the vertices whose error counts (all of them outside the subgraph mode)."""
        return t if self.vertex_rows is None else t[self.vertex_rows]

    def at_own_faces(self, t: torch.Tensor) -> torch.Tensor:
        """``t [N_f, ...]`` on the faces whose error counts."""
        return t if self.face_rows is None else t[self.face_rows]

    def at_data_vertices(self, t: torch.Tensor) -> torch.Tensor:
        """``t [N_v, ...]`` on the vertices whose noisy positions the loss reads: the own ones, less
        a hold-out's."""
        return self.at_own_vertices(t) if self.vertex_data_rows is None else t[self.vertex_data_rows]

    def at_data_faces(self, t: torch.Tensor) -> torch.Tensor:
        """``t [N_f, ...]`` on the faces whose noisy normals the loss reads."""
        return self.at_own_faces(t) if self.face_data_rows is None else t[self.face_data_rows]


def build_problem(V: np.ndarray, F: np.ndarray, config, device: torch.device) -> Problem:
    """Build the fixed inputs of the fit from a normalized mesh ``(V, F)``."""
    V_smooth = smooth(V, F, config.smoothing, config.smoothing_iterations)
    to = dict(device=device, dtype=torch.float32)
    x_in, x_smooth = torch.as_tensor(V, **to), torch.as_tensor(V_smooth, **to)
    faces = torch.as_tensor(F, device=device, dtype=torch.long)
    n_in = face_normals(x_in, faces)
    features = torch.cat([face_centroids(x_in, faces), n_in, face_areas(x_in, faces)[:, None]], dim=1)
    return Problem(x_in, x_smooth, faces, n_in, features,
                   vertex_graph(F, V.shape[0]).to(device), face_graph(F).to(device))
