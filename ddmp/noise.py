"""Synthetic noise, as used to make the paper's inputs: displacements along vertex normals."""
from __future__ import annotations

import numpy as np

from .mesh import mean_edge_length, vertex_normals

KINDS = ("gaussian", "impulsive")


def gaussian_noise(V: np.ndarray, F: np.ndarray, level: float, seed: int = 0) -> np.ndarray:
    """``x_i + n_i * e_i``, ``e_i ~ N(0, (level * l_e)^2)``, ``l_e`` the mean edge length."""
    rng = np.random.default_rng(seed)
    sigma = level * mean_edge_length(V, F)
    return V + vertex_normals(V, F) * rng.normal(0.0, sigma, size=(V.shape[0], 1))


def impulsive_noise(V: np.ndarray, F: np.ndarray, level: float, fraction: float = 0.1, seed: int = 0) -> np.ndarray:
    """Gaussian noise of std ``level * l_e`` along the normal of a random ``fraction`` of the vertices."""
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must be in (0, 1], got {fraction}")
    rng = np.random.default_rng(seed)
    sigma = level * mean_edge_length(V, F)
    n = V.shape[0]
    picked = rng.choice(n, size=max(1, int(round(fraction * n))), replace=False)
    out = V.copy()
    out[picked] += vertex_normals(V, F)[picked] * rng.normal(0.0, sigma, size=(picked.size, 1))
    return out


def add_noise(V: np.ndarray, F: np.ndarray, level: float, kind: str = "gaussian", seed: int = 0,
              fraction: float = 0.1) -> np.ndarray:
    """Dispatch on ``kind`` in :data:`KINDS`."""
    if level < 0:
        raise ValueError(f"noise level must be >= 0, got {level}")
    if kind == "gaussian":
        return gaussian_noise(V, F, level, seed)
    if kind == "impulsive":
        return impulsive_noise(V, F, level, fraction, seed)
    raise ValueError(f"unknown noise kind '{kind}' (choose from {', '.join(KINDS)})")
