"""Synthetic noise, as used to make the paper's inputs: displacements along vertex normals; and a
scanner-like kind whose displacements are correlated between neighbouring vertices."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .mesh import mean_edge_length, vertex_normals

KINDS = ("gaussian", "impulsive", "correlated")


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


def correlated_noise(V: np.ndarray, F: np.ndarray, level: float, rings: int = 2, seed: int = 0) -> np.ndarray:
    """Noise correlated from vertex to vertex, as a scanner's is: i.i.d. ``N(0, 1)`` values smoothed
    by ``rings`` sweeps of the mean over each vertex and its neighbours, scaled to a standard
    deviation of ``level * l_e``, along the normals. ``rings = 0`` is :func:`gaussian_noise`'s kind;
    each sweep widens the correlation by a ring (neighbour correlation about 0.6 at one, 0.8 at two)."""
    if rings < 0:
        raise ValueError(f"rings must be >= 0, got {rings}")
    rng = np.random.default_rng(seed)
    n, F = V.shape[0], np.asarray(F, dtype=np.int64)
    i, j = F[:, [0, 1, 2, 1, 2, 0]].ravel(), F[:, [1, 2, 0, 0, 1, 2]].ravel()
    A = sp.csr_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    A.data[:] = 1.0                                       # an edge of two faces counts once
    A = A + sp.identity(n, format="csr")
    mean = sp.diags(1.0 / np.asarray(A.sum(axis=1)).ravel()) @ A
    e = rng.normal(size=n)
    for _ in range(rings):
        e = mean @ e
    e *= level * mean_edge_length(V, F) / max(float(e.std()), 1e-300)
    return V + vertex_normals(V, F) * e[:, None]


def add_noise(V: np.ndarray, F: np.ndarray, level: float, kind: str = "gaussian", seed: int = 0,
              fraction: float = 0.1, rings: int = 2) -> np.ndarray:
    """Dispatch on ``kind`` in :data:`KINDS`."""
    if level < 0:
        raise ValueError(f"noise level must be >= 0, got {level}")
    if kind == "gaussian":
        return gaussian_noise(V, F, level, seed)
    if kind == "impulsive":
        return impulsive_noise(V, F, level, fraction, seed)
    if kind == "correlated":
        return correlated_noise(V, F, level, rings, seed)
    raise ValueError(f"unknown noise kind '{kind}' (choose from {', '.join(KINDS)})")
