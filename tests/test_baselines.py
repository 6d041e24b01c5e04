import math

import numpy as np
import pytest
import torch

from ddmp import shapes
from ddmp.apps.cli import main
from ddmp.baselines import bnf, filter_normals_bnf, get, gnf, laplacian, taubin, vertex_ring_pairs, vertex_update
from ddmp.io.meshfile import save
from ddmp.mesh import Mesh, face_areas, face_normals
from ddmp.metrics import aad
from ddmp.noise import gaussian_noise


def normals(V, F):
    return face_normals(torch.tensor(V), torch.tensor(F)).numpy()


def test_vertex_update_keeps_a_mesh_that_agrees_with_its_normals(ring):
    V, F = ring
    np.testing.assert_allclose(vertex_update(V, F, normals(V, F), 10), V, atol=1e-12)


def test_vertex_update_matches_slow(ring):
    V, F = ring
    rng = np.random.default_rng(0)
    X0 = V + 0.02 * rng.normal(size=V.shape)
    target = normals(V, F)
    X = X0.copy()
    for _ in range(2):
        c = X[F].mean(axis=1)
        new = X.copy()
        for vi in range(len(X)):
            faces = np.flatnonzero((F == vi).any(axis=1))
            new[vi] = X[vi] + sum(target[j] * (target[j] @ (c[j] - X[vi])) for j in faces) / len(faces)
        X = new
    np.testing.assert_allclose(vertex_update(X0, F, target, 2), X, atol=1e-12)
    assert aad(X, V, F) < aad(X0, V, F)


def test_bnf_filter_matches_slow(octa):
    V, F = shapes.flanged_ring(12)
    rng = np.random.default_rng(1)
    V = V + 0.01 * rng.normal(size=V.shape)
    c, n, a = V[F].mean(1), normals(V, F), face_areas(torch.tensor(V), torch.tensor(F)).numpy()
    nb = [[j for j in range(len(F)) if j != i and set(F[i]) & set(F[j])] for i in range(len(F))]
    edge_nb = [[j for j in nb[i] if len(set(F[i]) & set(F[j])) == 2] for i in range(len(F))]
    sc = np.mean([np.linalg.norm(c[i] - c[j]) for i in range(len(F)) for j in edge_nb[i]])
    slow = n.copy()
    for _ in range(2):
        new = np.zeros_like(slow)
        for i in range(len(F)):
            for j in nb[i]:
                new[i] += a[j] * math.exp(-np.sum((c[i] - c[j]) ** 2) / (2 * sc ** 2)) \
                    * math.exp(-np.sum((slow[i] - slow[j]) ** 2) / (2 * 0.35 ** 2)) * slow[j]
            new[i] /= np.linalg.norm(new[i])
        slow = new
    np.testing.assert_allclose(filter_normals_bnf(V, F, iterations=2), slow, atol=1e-12)
    i, j = vertex_ring_pairs(F, len(V))
    assert sorted(zip(i.tolist(), j.tolist())) == sorted((a_, b_) for a_ in range(len(F)) for b_ in nb[a_])


@pytest.mark.parametrize("name", ["bnf", "gnf", "laplacian", "taubin"])
def test_every_baseline_denoises(name):
    V, F = shapes.flanged_ring(32)
    noisy = Mesh(gaussian_noise(V, F, 0.3, seed=2), F, "noisy")
    out = get(name)(noisy)
    assert out.V.shape == V.shape and np.array_equal(out.F, F)
    assert aad(out.V, V, F) < 0.6 * aad(noisy.V, V, F)


def test_taubin_shrinks_less_than_laplacian():
    V, F = shapes.flanged_ring(32)
    m = Mesh(V, F)
    vol = lambda X: np.einsum("ij,ij->i", X[F][:, 0], np.cross(X[F][:, 1], X[F][:, 2])).sum() / 6
    assert abs(vol(taubin(m).V) - vol(V)) < 0.25 * abs(vol(laplacian(m).V) - vol(V))


@pytest.mark.parametrize("name,paper", [("fandisk", 3.49), ("block", 7.06)])
def test_bnf_reproduces_table1(name, paper, paper_pair):
    noisy, gt = paper_pair(name)
    out = bnf(noisy)
    assert aad(out.V, gt.V, gt.F) == pytest.approx(paper, abs=0.05)


@pytest.mark.parametrize("name,paper", [("fandisk", 2.93), ("block", 4.11)])
def test_gnf_near_table1(name, paper, paper_pair):
    noisy, gt = paper_pair(name)
    out = gnf(noisy)
    assert aad(out.V, gt.V, gt.F) == pytest.approx(paper, abs=0.5)


def test_cli_baseline(tmp_path, capsys):
    V, F = shapes.flanged_ring(24)
    gt = save(tmp_path / "p_gt.obj", V, F)
    noisy = save(tmp_path / "p_noise.obj", gaussian_noise(V, F, 0.3, seed=0), F)
    assert main(["baseline", "taubin", str(noisy), "--gt", str(gt), "--iterations", "3",
                 "-o", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert out.startswith("taubin: AAD ")
    assert (tmp_path / "o" / "p_noise_taubin.obj").exists() and (tmp_path / "o" / "metrics.json").exists()
    assert main(["baseline", "bnf", str(noisy), "--sigma", "1", "-o", str(tmp_path / "x")]) == 2
    assert "unknown parameter '--sigma'" in capsys.readouterr().err
    assert main(["baseline", "laplacian", str(noisy), "--weights", "magic", "-o", str(tmp_path / "x")]) == 2
    assert "weights must be" in capsys.readouterr().err and not (tmp_path / "x").exists()


def test_bnf_initial_smoothing_option(ring):
    from ddmp.method.smoothing import smooth
    V, F = ring
    noisy = gaussian_noise(V, F, 0.3, seed=0)
    np.testing.assert_allclose(smooth(noisy, F, "bnf"), bnf(Mesh(noisy, F)).V)
