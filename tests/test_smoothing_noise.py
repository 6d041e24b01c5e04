import numpy as np
import pytest

from ddmp import shapes
from ddmp.checks import edge_face_counts
from ddmp.mesh import mean_edge_length, vertex_normals
from ddmp.method.smoothing import cotangent_smooth, laplacian_smooth, smooth
from ddmp.metrics import aad
from ddmp.noise import add_noise, correlated_noise, gaussian_noise, impulsive_noise


@pytest.mark.parametrize("method,iters", [("uniform", 30), ("cotangent", 3)])
def test_smoothing_reduces_noise(ring, method, iters):
    V, F = ring
    noisy = gaussian_noise(V, F, 0.3, seed=0)
    out = smooth(noisy, F, method, iters)
    assert aad(out, V, F) < 0.7 * aad(noisy, V, F)


def test_uniform_step_is_meshlabs(octa):
    V, F = octa
    # MeshLab: (x_i + sum over faces of the edge ends) / (1 + count); the 4 neighbours count twice
    # each and sum to the origin, so x_i <- x_i / 9
    np.testing.assert_allclose(laplacian_smooth(V, F, 1), V / 9, atol=1e-12)
    V2 = V.copy()
    V2[0] = [2.0, 0.0, 0.0]
    np.testing.assert_allclose(laplacian_smooth(V2, F, 1)[0], [2.0 / 9, 0, 0], atol=1e-12)
    np.testing.assert_allclose(laplacian_smooth(V2, F, 1)[2], [2 * (2.0 - 1.0) / 9, 1.0 / 9, 0], atol=1e-12)


def test_border_vertices_average_border_neighbours_only():
    V, F = shapes.grid(6, 6)
    out = laplacian_smooth(V, F, 1)
    edges, counts = edge_face_counts(F)
    border = np.unique(edges[counts == 1])
    side = border[np.isclose(V[border, 1], 0.0) & (V[border, 0] > 0) & (V[border, 0] < 6)]
    # MeshLab's rule: a straight border does not move (interior neighbours would pull it to y > 0)
    np.testing.assert_allclose(out[side], V[side], atol=1e-12)
    interior = np.setdiff1d(np.arange(len(V)), border)
    np.testing.assert_allclose(out[interior], V[interior], atol=1e-12)   # flat regular grid is a fixed point


def _meshlab_cotangent_step_slow(V, F):
    """VCG's VertexCoordLaplacian(cotangentWeight=True) face by face, with uniform_operator's border rule."""
    edges, counts = edge_face_counts(F)
    border_edges = {tuple(sorted(e)) for e in edges[counts == 1].tolist()}
    on_border = {v for e in border_edges for v in e}
    total, weight = np.zeros_like(V), np.zeros(len(V))
    for f in F.tolist():
        for k in range(3):
            a, b, c = f[k], f[(k + 1) % 3], f[(k + 2) % 3]
            u, v = V[a] - V[c], V[b] - V[c]
            angle = np.arccos(np.dot(u, v) / (np.linalg.norm(u) * np.linalg.norm(v)))
            w = np.tan(np.pi / 2 - angle)
            for x, y in ((a, b), (b, a)):
                if x not in on_border:
                    total[x] += w * V[y]
                    weight[x] += w
    for a, b in border_edges:
        total[a] += V[b]
        total[b] += V[a]
        weight[a] += 1
        weight[b] += 1
    out = V.copy()
    for i in range(len(V)):
        if weight[i] > 0:
            out[i] = (V[i] + total[i]) / (1 + weight[i])
    return out


def test_cotangent_step_is_meshlabs(octa):
    V, F = octa
    # every angle is 60 deg and every edge is in two faces: w_ij = 2 cot 60 = 2 / sqrt(3) for the
    # 4 neighbours, which sum to the origin, so x_i <- x_i / (1 + 8 / sqrt(3))
    np.testing.assert_allclose(cotangent_smooth(V, F, 1), V / (1 + 8 / np.sqrt(3)), atol=1e-12)


@pytest.mark.parametrize("shape", ["ring", "grid"])
def test_cotangent_smooth_matches_slow_meshlab_rule(shape):
    V, F = shapes.flanged_ring(16) if shape == "ring" else shapes.grid(5, 4)
    # large noise gives obtuse angles, so negative weights occur and must be kept, as in MeshLab
    noisy = V + np.random.default_rng(0).normal(scale=0.3 * mean_edge_length(V, F), size=V.shape)
    expected = _meshlab_cotangent_step_slow(_meshlab_cotangent_step_slow(noisy, F), F)
    np.testing.assert_allclose(cotangent_smooth(noisy, F, 2), expected, atol=1e-10)


def test_cotangent_border_averages_border_neighbours_only():
    V, F = shapes.grid(6, 6)
    edges, counts = edge_face_counts(F)
    border = np.unique(edges[counts == 1])
    bumped = V.copy()
    bumped[:, 2] = np.where(np.isin(np.arange(len(V)), border), 0.0, 1.0)   # interior raised
    out = cotangent_smooth(bumped, F, 1)
    np.testing.assert_allclose(out[border, 2], 0.0, atol=1e-12)   # interior neighbours do not pull the border


def test_flat_stays_flat():
    V, F = shapes.grid(5, 5)
    for method in ("uniform", "cotangent"):
        np.testing.assert_allclose(smooth(V, F, method, 5)[:, 2], 0.0, atol=1e-12)
    none = smooth(V, F, "none")
    assert none is not V and np.array_equal(none, V)
    with pytest.raises(ValueError, match="unknown smoothing"):
        smooth(V, F, "magic")


def test_gaussian_noise_level(ring):
    V, F = shapes.flanged_ring(64)
    noisy = gaussian_noise(V, F, 0.3, seed=3)
    d = noisy - V
    along = np.einsum("ij,ij->i", d, vertex_normals(V, F))
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), np.abs(along), atol=1e-12)   # along normals only
    assert along.std() / mean_edge_length(V, F) == pytest.approx(0.3, abs=0.02)


def test_correlated_noise_has_its_level_and_a_neighbour_correlation_that_grows_with_its_rings():
    """The scanner-like kind: along the normals, at its level, seeded; uncorrelated from vertex to
    vertex at 0 rings and more correlated with each ring (measured against a slow per-edge sum)."""
    V, F = shapes.flanged_ring(64)
    edges = {tuple(sorted(e)) for f in F.tolist() for e in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0]))}
    i, j = np.array(sorted(edges)).T
    rho = []
    for rings in range(4):
        noisy = correlated_noise(V, F, 0.3, rings, seed=1)
        along = np.einsum("ij,ij->i", noisy - V, vertex_normals(V, F))
        np.testing.assert_allclose(np.linalg.norm(noisy - V, axis=1), np.abs(along), atol=1e-12)
        assert along.std() / mean_edge_length(V, F) == pytest.approx(0.3, rel=1e-9)
        rho.append((along[i] * along[j]).mean() / (along ** 2).mean())
    assert abs(rho[0]) < 0.05 and 0.4 < rho[1] < rho[2] < rho[3] < 1, rho
    assert np.array_equal(add_noise(V, F, 0.3, "correlated", 4, rings=2), correlated_noise(V, F, 0.3, 2, seed=4))
    with pytest.raises(ValueError, match="rings"):
        correlated_noise(V, F, 0.3, -1)


def test_noise_is_seeded(ring):
    V, F = ring
    assert np.array_equal(add_noise(V, F, 0.2, seed=5), add_noise(V, F, 0.2, seed=5))
    assert not np.array_equal(add_noise(V, F, 0.2, seed=5), add_noise(V, F, 0.2, seed=6))


def test_impulsive_noise_moves_a_fraction(ring):
    V, F = ring
    noisy = impulsive_noise(V, F, 0.5, fraction=0.1, seed=0)
    moved = np.linalg.norm(noisy - V, axis=1) > 0
    assert moved.sum() == round(0.1 * len(V))
    with pytest.raises(ValueError, match="fraction"):
        impulsive_noise(V, F, 0.5, fraction=0.0)
