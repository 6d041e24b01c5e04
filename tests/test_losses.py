"""Each loss against a hand-computed value and against a slow, obvious loop version."""
import math

import numpy as np
import pytest
import torch

from ddmp.mesh import face_areas, face_centroids, face_normals
from ddmp.method.graphs import face_graph, vertex_graph
from ddmp.method.losses import (
    bilateral_filter,
    bilateral_loss,
    consistency_loss,
    laplacian_loss,
    normal_loss,
    position_loss,
)


def t(a):
    return torch.tensor(np.asarray(a), dtype=torch.float64)


# --------------------------------------------------------------- hand-computed values


def test_position_loss_hand(octa):
    V, _ = octa
    out = V.copy()
    out[0] += [0.3, 0.0, 0.0]
    out[1] += [0.0, 0.4, 0.0]
    assert position_loss(t(out), t(V)).item() == pytest.approx(math.sqrt((0.09 + 0.16) / 6))


def test_laplacian_loss_hand(octa):
    V, F = octa
    # each vertex's four neighbours average to the origin, so |x_i - mean| = |x_i| = 1
    mean_t = vertex_graph(F, 6).mean_t.to(torch.float64)
    assert laplacian_loss(t(V), mean_t).item() == pytest.approx(1.0)


def test_normal_loss_hand(octa):
    V, F = octa
    n = face_normals(t(V), torch.tensor(F))
    assert normal_loss(n, n).item() == 0.0
    assert normal_loss(-n, n).item() == pytest.approx(2 * math.sqrt(3))


def test_consistency_loss_hand(octa):
    V, F = octa
    x, f = t(V), torch.tensor(F)
    assert consistency_loss(x, face_normals(x, f), f).item() == pytest.approx(0.0, abs=1e-12)
    # all normals (0, 0, 1): corner offsets along z are -1/3, -1/3, 2/3 on every face -> 4/3 per face
    up = torch.zeros(8, 3, dtype=torch.float64)
    up[:, 2] = 1
    assert consistency_loss(x, up, f).item() == pytest.approx(8 * (4 / 3) / 6)


def test_bilateral_two_faces_hand():
    # two faces sharing one edge: each one's only neighbour is the other, so one pass swaps them
    x = t([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    f = torch.tensor([[0, 1, 2], [1, 3, 2]])
    ei = face_graph(f.numpy()).edge_index
    n = t([[0, 0, 1], [0, 1, 0]])
    for grad in (False, True):
        assert bilateral_loss(n, x, f, ei, iterations=1, target_grad=grad).item() == pytest.approx(2.0)   # |(0,-1,1)|_1
        assert bilateral_loss(n, x, f, ei, iterations=2, target_grad=grad).item() == pytest.approx(0.0)   # swapped back
    # source="posnet" filters the normals of the surface x (flat: both +z), so the target is +z twice
    assert bilateral_loss(n, x, f, ei, source="posnet").item() == pytest.approx(1.0)   # (0 + |(0,1,-1)|_1) / 2


def test_bilateral_keeps_exact_octahedron(octa):
    V, F = octa
    x, f = t(V), torch.tensor(F)
    n = face_normals(x, f)
    out = bilateral_filter(n, face_centroids(x, f), face_areas(x, f), face_graph(F).edge_index, iterations=3)
    torch.testing.assert_close(out, n)


def test_detached_bilateral_target_carries_no_gradient(ring):
    V, F = ring
    x = t(V).requires_grad_(True)
    f = torch.tensor(F)
    n = face_normals(t(V) + 0.01 * torch.randn(V.shape, dtype=torch.float64), f).requires_grad_(True)
    bilateral_loss(n, x, f, face_graph(F).edge_index, target_grad=False).backward()
    assert x.grad is None and n.grad is not None
    # d/dn of mean_i |n_i - const_i|_1 is sign(n - const) / N_f
    assert torch.all(n.grad.abs() <= 1.0 / F.shape[0] + 1e-12)


# --------------------------------------------------------------- slow obvious versions


def slow_bilateral(n, c, a, F, sigma_s, iterations):
    nf = len(F)
    nb = [[j for j in range(nf) if j != i and len(set(F[i]) & set(F[j])) == 2] for i in range(nf)]
    sigma_c = np.mean([np.linalg.norm(c[i] - c[j]) for i in range(nf) for j in nb[i]])
    for _ in range(iterations):
        new = np.zeros_like(n)
        for i in range(nf):
            acc = np.zeros(3)
            for j in nb[i]:
                w = a[j] * math.exp(-np.sum((c[i] - c[j]) ** 2) / (2 * sigma_c ** 2)) \
                    * math.exp(-np.sum((n[i] - n[j]) ** 2) / (2 * sigma_s ** 2))
                acc += w * n[j]
            new[i] = acc / np.linalg.norm(acc)
        n = new
    return n


def test_bilateral_matches_slow(ring):
    V, F = ring
    rng = np.random.default_rng(0)
    Vn = V + 0.02 * rng.normal(size=V.shape)
    x, f = t(Vn), torch.tensor(F)
    n = face_normals(x, f)
    c, a = face_centroids(x, f), face_areas(x, f)
    fast = bilateral_filter(n, c, a, face_graph(F).edge_index, sigma_s=0.3, iterations=2)
    slow = slow_bilateral(n.numpy(), c.numpy(), a.numpy(), F, 0.3, 2)
    np.testing.assert_allclose(fast.numpy(), slow, atol=1e-10)


def test_consistency_matches_slow(ring):
    V, F = ring
    rng = np.random.default_rng(1)
    x = V + 0.05 * rng.normal(size=V.shape)
    n = rng.normal(size=(len(F), 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    total = 0.0
    for fi, face in enumerate(F):
        c = x[face].mean(axis=0)
        for v in face:
            total += abs(n[fi] @ (x[v] - c))
    fast = consistency_loss(t(x), t(n), torch.tensor(F)).item()
    assert fast == pytest.approx(total / len(V), rel=1e-12)


def test_laplacian_matches_slow(ring):
    V, F = ring
    rng = np.random.default_rng(2)
    x = V + 0.05 * rng.normal(size=V.shape)
    nbrs = [set() for _ in range(len(V))]
    for a, b, c in F:
        nbrs[a] |= {b, c}; nbrs[b] |= {a, c}; nbrs[c] |= {a, b}
    sq = [np.sum((x[i] - x[sorted(nbrs[i])].mean(axis=0)) ** 2) for i in range(len(V))]
    mean_t = vertex_graph(F, len(V)).mean_t.to(torch.float64)
    assert laplacian_loss(t(x), mean_t).item() == pytest.approx(math.sqrt(np.mean(sq)), rel=1e-6)


def test_bilateral_target_grad_flows_through_filter():
    x = t([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]).requires_grad_(True)
    f = torch.tensor([[0, 1, 2], [1, 3, 2]])
    ei = face_graph(f.numpy()).edge_index
    n = t([[0.0, 0.6, 0.8], [0.0, 0.8, 0.6]]).requires_grad_(True)
    # one pass swaps them: E = (|n0 - P(n1)|_1 + |n1 - P(n0)|_1) / 2 with P = normalize, so
    # dE/dn0 = (s + (I - n0 n0^T) s) / 2, s = sign(n0 - n1); without target_grad only s / 2
    bilateral_loss(n, x, f, ei, iterations=1, target_grad=True).backward()
    assert x.grad is None
    n0, n1 = n.detach()[0], n.detach()[1]
    s = torch.sign(n0 - n1)
    torch.testing.assert_close(n.grad[0], 0.5 * (s + s - n0 * (n0 @ s)))
    m = n.detach().clone().requires_grad_(True)
    bilateral_loss(m, x, f, ei, iterations=1, target_grad=False).backward()
    torch.testing.assert_close(m.grad[0], 0.5 * s)


def test_rmse_terms_at_zero_have_zero_gradient_not_nan(octa):
    V, F = octa
    x = torch.tensor(V, requires_grad=True)
    position_loss(x, x.detach()).backward()                  # exactly zero: nothing to correct
    assert torch.equal(x.grad, torch.zeros_like(x))
    flat = torch.zeros(6, 3, dtype=torch.float64, requires_grad=True)   # all at one point: no Laplacian
    laplacian_loss(flat, vertex_graph(F, 6).mean_t.double()).backward()
    assert torch.equal(flat.grad, torch.zeros_like(flat))
    # elsewhere the same value and gradient as the plain square root
    y = torch.tensor(V + 0.1, requires_grad=True)
    z = y.detach().clone().requires_grad_(True)
    a, b = position_loss(y, x.detach()), (z - x.detach()).pow(2).sum(dim=1).mean().sqrt()
    a.backward(), b.backward()
    assert a.item() == b.item() and torch.equal(y.grad, z.grad)


def test_bilateral_filter_of_coincident_centroids_has_a_finite_gradient():
    # a closed mesh the initial smoothing shrank to a point: every centroid distance is 0, so the
    # default sigma_c was 0 and 0/0 made a NaN gradient behind torch.where's finite forward value
    n = torch.nn.functional.normalize(torch.randn(4, 3, dtype=torch.float64), dim=1).requires_grad_(True)
    edge_index = torch.tensor([[0, 1, 1, 2, 2, 3, 3, 0], [1, 0, 2, 1, 3, 2, 0, 3]])
    out = bilateral_filter(n, torch.zeros(4, 3, dtype=torch.float64), torch.ones(4, dtype=torch.float64), edge_index)
    out.sum().backward()
    assert torch.isfinite(out).all() and torch.isfinite(n.grad).all()
