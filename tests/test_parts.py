"""The subgraph mode (``part_faces``; ddmp.method.parts): parts, halos, the loss on own nodes, rounds."""
import sys

import numpy as np
import pytest
import scipy.sparse as sp
import torch
from test_resume import StopAt

import ddmp
from ddmp import shapes
from ddmp.config import load_config
from ddmp.method import objective
from ddmp.method.graphs import rings
from ddmp.method.networks import NormNet, PosNet
from ddmp.method.parts import bisection, make_parts, n_parts_for, seam_faces
from ddmp.method.problem import build_problem
from ddmp.metrics import face_angle_errors
from ddmp.noise import gaussian_noise


@pytest.fixture(scope="module")
def ring():
    V, F = shapes.flanged_ring(16)
    return gaussian_noise(V, F, 0.3, seed=0), F, V


@pytest.fixture(scope="module")
def strip():
    """A noisy 48 x 12 grid: long enough that a third of it with a 12-ring halo is not all of it."""
    V, F = shapes.grid(48, 12)
    return gaussian_noise(V, F, 0.3, seed=0), F


@pytest.fixture(scope="module")
def problem(ring):
    noisy, F, _ = ring
    return build_problem(noisy, F, load_config("cad"), torch.device("cpu"))


def test_bisection_makes_parts_of_equal_size_that_are_compact():
    rng = np.random.default_rng(0)
    points = rng.random((1000, 3)) * [4, 1, 1]
    for k in (2, 3, 7):
        labels = bisection(points, k)
        sizes = np.bincount(labels, minlength=k)
        assert sizes.min() >= 1000 // k - 1 and sizes.max() <= -(-1000 // k) + 1, sizes
    # two parts of a long box: cut across its long axis, so each is one half of it
    labels = bisection(points, 2)
    assert points[labels == 0, 0].max() <= points[labels == 1, 0].min()


def test_spread_parts_are_spread_over_the_surface(problem):
    """Four parts of four clusters each reach around the ring; four compact parts do not."""
    def extent(parts):
        c = problem.features[:, :3]
        return np.mean([float((c[p.own_faces].max(0).values - c[p.own_faces].min(0).values).norm()) for p in parts])
    assert extent(make_parts(problem, 4, 1, spread=4)) > 1.3 * extent(make_parts(problem, 4, 1))


def test_metis_parts_are_balanced_connected_and_the_same_for_the_same_seed(problem, monkeypatch):
    """METIS on the face graph (``part_method: metis``): parts of equal size to METIS's tolerance,
    each face's part a connected piece of the face graph, drawn alike twice; without pymetis one
    clear error."""
    from scipy.sparse.csgraph import connected_components

    from ddmp.errors import InputError
    from ddmp.method.graphs import pattern
    from ddmp.method.parts import metis
    M = problem.faces.shape[0]
    adj = pattern(problem.face_graph.edge_index, M)
    labels = metis(adj, 4)
    sizes = np.bincount(labels, minlength=4)
    assert sizes.min() > 0 and sizes.max() <= 1.05 * M / 4 + 1, sizes
    for k in range(4):
        inside = np.flatnonzero(labels == k)
        assert connected_components(adj[inside][:, inside], directed=False)[0] <= 2    # METIS may leave a sliver
    assert np.array_equal(labels, metis(adj, 4))
    monkeypatch.setitem(sys.modules, "pymetis", None)
    with pytest.raises(InputError, match="pip install pymetis"):
        metis(adj, 4)
    with pytest.raises(InputError, match="part_spread needs part_method: bisection"):
        load_config("cad", part_faces=100, part_method="metis", part_spread=2)


def test_a_fit_on_metis_parts_learns(ring):
    noisy, F, V = ring
    fit = ddmp.denoise((noisy, F), gt=(V, F), preset="cad", iterations=20, seed=0, memory_check=False, eval_every=5,
                       part_faces=-(-F.shape[0] // 3), part_halo=4, part_method="metis")
    aad = [h["aad_deg"] for h in fit.history if "aad_deg" in h]
    assert fit.metrics["parts"] == 3 and aad[-1] < aad[0] and fit.history[-1]["loss"] < fit.history[0]["loss"]


def test_rings_against_a_slow_breadth_first_search():
    rng = np.random.default_rng(1)
    n = 60
    i, j = rng.integers(0, n, 150), rng.integers(0, n, 150)
    adj = sp.csr_matrix((np.ones(300, np.int8), (np.r_[i, j], np.r_[j, i])), shape=(n, n))
    seed = np.zeros(n, bool)
    seed[[3, 17]] = True
    dist = {3: 0, 17: 0}
    frontier = [3, 17]
    while frontier:
        nxt = []
        for u in frontier:
            for v in adj[u].indices:
                if v not in dist:
                    dist[v] = dist[u] + 1
                    nxt.append(v)
        frontier = nxt
    for depth in (0, 1, 2, 5):
        want = np.array([dist.get(v, 99) <= depth for v in range(n)])
        assert np.array_equal(rings(adj, seed, depth), want), depth


def test_rings_reach_a_node_with_more_marked_neighbours_than_its_dtype_counts():
    """A pole of 256 neighbours in an int8 pattern: the count of its marked neighbours (256, 0 in
    int8) must not wrap."""
    n = 257
    adj = sp.csr_matrix((np.ones(512, np.int8), (np.r_[np.zeros(256, int), np.arange(1, n)],
                                                  np.r_[np.arange(1, n), np.zeros(256, int)])), shape=(n, n))
    seed = np.ones(n, bool)
    seed[0] = False
    assert rings(adj, seed, 1)[0]


@pytest.mark.parametrize("spread, method", [(1, "bisection"), (4, "bisection"), (1, "metis")])
def test_every_vertex_and_face_is_owned_by_exactly_one_part(problem, spread, method):
    parts = make_parts(problem, 4, 2, spread=spread, method=method)
    owned_v = torch.cat([p.own_vertices for p in parts]).sort().values
    owned_f = torch.cat([p.own_faces for p in parts]).sort().values
    assert torch.equal(owned_v, torch.arange(problem.x_in.shape[0]))
    assert torch.equal(owned_f, torch.arange(problem.faces.shape[0]))
    for part in parts:                  # a part's faces use only its vertices, and match the whole mesh's
        sub = part.problem(problem)
        assert torch.equal(part.vertices[sub.faces], problem.faces[part.faces])
        assert torch.equal(sub.n_in, problem.n_in[part.faces]) and torch.equal(sub.x_in, problem.x_in[part.vertices])


def _restricted_slowly(op: torch.Tensor, nodes: torch.Tensor) -> torch.Tensor:
    """The dense ``op`` on the rows and columns of ``nodes``."""
    return op.to_dense()[nodes][:, nodes]


@pytest.mark.parametrize("spread, method", [(1, "bisection"), (3, "bisection"), (1, "metis")])
def test_a_parts_graphs_are_the_whole_graphs_on_its_nodes(strip, spread, method):
    """Each part's operators against the dense whole ones sliced by hand, to the bit (so a part's
    rows are the whole mesh's where its neighbours are in it), and its edges those of the whole
    graph between its nodes, in the whole graph's order (the order its scatters sum in)."""
    problem = build_problem(*strip, load_config("cad"), torch.device("cpu"))
    for part in make_parts(problem, 3, 2, spread=spread, method=method):
        sub = part.problem(problem)
        for name, nodes in (("vertex_graph", part.vertices), ("face_graph", part.faces)):
            whole, got = getattr(problem, name), getattr(sub, name)
            for op in ("adj_t", "mean_t") if name == "vertex_graph" else ("adj_t",):
                assert got[op].layout == torch.sparse_csr
                assert torch.equal(got[op].to_dense(), _restricted_slowly(whole[op], nodes)), (name, op)
            where = torch.full((whole.num_nodes,), -1)
            where[nodes] = torch.arange(len(nodes))
            e = where[whole.edge_index]
            assert torch.equal(got.edge_index, e[:, (e >= 0).all(dim=0)]), name
            assert got.num_nodes == len(nodes)


@pytest.mark.parametrize("net_class,graph", [(PosNet, "vertex"), (NormNet, "face")])
def test_with_fixed_batch_statistics_a_part_over_its_halo_is_the_whole_graph_on_its_own_nodes(strip, net_class,
                                                                                              graph):
    """A halo of as many rings as the network has layers (12) makes each own node's output exact."""
    problem = build_problem(*strip, load_config("cad"), torch.device("cpu"))
    torch.manual_seed(0)
    net = net_class()
    for norm in net.norms:                      # fixed statistics, far from the defaults
        norm.running_mean.normal_(0, 0.1)
        norm.running_var.uniform_(0.5, 2.0)
    net.eval()
    z = torch.randn(problem.x_in.shape[0], 16, generator=torch.Generator().manual_seed(1))
    x, adj = (z, problem.vertex_graph.adj_t) if graph == "vertex" else (problem.features, problem.face_graph.adj_t)
    with torch.no_grad():
        whole = net(x, adj)
        for part in make_parts(problem, 3, len(net.convs)):
            sub = part.problem(problem)
            assert len(part.faces) < len(problem.faces)     # the halo does not reach all of the mesh
            if graph == "vertex":
                out = net(z[part.vertices], sub.vertex_graph.adj_t)[sub.vertex_rows]
                want = whole[part.own_vertices]
            else:
                out = net(sub.features, sub.face_graph.adj_t)[sub.face_rows]
                want = whole[part.own_faces]
            torch.testing.assert_close(out, want, rtol=1e-5, atol=1e-6)
        # and a halo too thin is not exact: the check can fail
        part = make_parts(problem, 3, 2)[0]
        sub = part.problem(problem)
        if graph == "vertex":
            thin, want = net(z[part.vertices], sub.vertex_graph.adj_t)[sub.vertex_rows], whole[part.own_vertices]
        else:
            thin, want = net(sub.features, sub.face_graph.adj_t)[sub.face_rows], whole[part.own_faces]
        assert (thin - want).abs().max() > 1e-4


def test_a_parts_loss_is_each_terms_mean_over_its_own_nodes(problem):
    """Against a slow version: each term on the whole mesh restricted by hand to the part's own nodes."""
    cfg = load_config("cad")
    torch.manual_seed(0)
    x = problem.x_smooth + 0.01 * torch.randn_like(problem.x_in)
    n = torch.nn.functional.normalize(problem.n_in + 0.1 * torch.randn_like(problem.n_in), dim=1)
    part = make_parts(problem, 4, 12)[1]
    sub = part.problem(problem)
    got = objective.loss_terms(x[part.vertices], n[part.faces], sub, cfg)
    ov, of = part.own_vertices, part.own_faces
    mean_t = problem.vertex_graph.mean_t
    lap_rows = (x - mean_t @ x)[ov]
    from ddmp.mesh import face_areas, face_centroids
    from ddmp.method.filters import bilateral_filter
    target = bilateral_filter(n, face_centroids(x, problem.faces), face_areas(x, problem.faces),
                              problem.face_graph.edge_index, sigma_s=cfg.bnf_sigma_s, iterations=cfg.bnf_iterations)
    tri = x[problem.faces[of]]
    want = {"pos": (x[ov] - problem.x_in[ov]).pow(2).sum(1).mean().sqrt(),
            "lap": lap_rows.pow(2).sum(1).mean().sqrt(),
            "nrm": (n[of] - problem.n_in[of]).abs().sum(1).mean(),
            "bnf": (n[of] - target[of]).abs().sum(1).mean(),
            "con": ((tri - tri.mean(1, keepdim=True)) * n[of][:, None]).sum(2).abs().sum() / len(ov)}
    for k in want:
        torch.testing.assert_close(got[k], want[k], rtol=2e-5, atol=1e-7, msg=k)


def test_one_part_is_the_full_fit_bit_for_bit(ring):
    noisy, F, V = ring
    kw = dict(preset="cad", iterations=5, seed=0, memory_check=False)
    full = ddmp.denoise((noisy, F), **kw)
    one = ddmp.denoise((noisy, F), part_faces=F.shape[0], **kw)
    assert n_parts_for(F.shape[0], F.shape[0]) == 1 and n_parts_for(F.shape[0], 0) == 1
    assert [h["loss"] for h in one.history] == [h["loss"] for h in full.history]
    assert np.array_equal(one.mesh.V, full.mesh.V)


@pytest.mark.parametrize("part_loss, part_step, part_output", [("own", "each", "whole"), ("part", "each", "whole"),
                                                              ("own", "sum", "whole"), ("own", "each", "parts")])
def test_a_fit_on_parts_learns_resumes_bit_for_bit_and_its_seams_are_not_worse(ring, tmp_path, part_loss,
                                                                               part_step, part_output):
    """The machinery, not the method's quality (that is the study's, studies/subgraph): a fit of
    rounds over three parts lowers its loss and its error, records its parts, and a fit stopped
    and resumed is the fit never stopped."""
    noisy, F, V = ring
    kw = dict(preset="cad", iterations=40, seed=0, memory_check=False, part_faces=-(-F.shape[0] // 3), part_halo=4,
              part_loss=part_loss, part_step=part_step, part_output=part_output)
    fit = ddmp.denoise((noisy, F), gt=(V, F), eval_every=5, **kw)
    assert all(np.isfinite(h["loss"]) for h in fit.history) and fit.history[-1]["loss"] < fit.history[0]["loss"]
    aad = [h["aad_deg"] for h in fit.history if "aad_deg" in h]
    assert aad[-1] < aad[0] and fit.metrics["parts"] == 3
    # the seams: faces within 3 rings of a part boundary, against the rest
    cfg = load_config("cad", **{k: kw[k] for k in ("part_faces", "part_halo", "part_loss", "part_step", "part_output")})
    state = ddmp.run.entry.build_fit(ddmp.Mesh(noisy, F), cfg, torch.device("cpu"))
    assert len(state.parts) == 3
    seam = seam_faces(state.parts, state.problem, 3)
    assert 0 < seam.sum() < len(F)
    err = face_angle_errors(fit.mesh.V, V, F).numpy()
    assert err[seam].mean() < 1.5 * err[~seam].mean(), (err[seam].mean(), err[~seam].mean())
    if part_loss == "part":             # the loss on all of a part's nodes: its rows are all of them
        assert all(part.problem(state.problem).vertex_rows is None for part in state.parts)
    ckpt = tmp_path / "c.pt"
    with pytest.raises(KeyboardInterrupt):
        ddmp.denoise((noisy, F), checkpoint=ckpt, checkpoint_every=5, hooks=[StopAt(12)], **kw)
    resumed = ddmp.denoise((noisy, F), gt=(V, F), checkpoint=ckpt, **kw)
    assert resumed.metrics["resumed_at"] == [10] and np.array_equal(resumed.mesh.V, fit.mesh.V)


@pytest.mark.parametrize("halo, exact", [(12, True), (2, False)])
def test_with_fixed_batch_statistics_the_output_by_parts_is_the_whole_meshs(strip, halo, exact):
    """``part_output: parts`` reads each node from its own part's pass: with fixed batch statistics
    and a halo of the networks' depth that is the whole mesh's pass, on every vertex and face; with
    a halo too thin it is not (the check can fail)."""
    from ddmp.run.loop import output_by_parts, output_pass
    noisy, F = strip
    cfg = load_config("cad", seed=0, part_faces=-(-F.shape[0] // 3), part_halo=halo)
    state = ddmp.run.entry.build_fit(ddmp.Mesh(noisy, F), cfg, torch.device("cpu"))
    torch.manual_seed(1)
    for net in state.model.nets().values():
        for norm in net.norms:
            norm.running_mean.normal_(0, 0.1)
            norm.running_var.uniform_(0.5, 2.0)
        net.eval()
    (x_whole, n_whole), (x_parts, n_parts) = output_pass(state), output_by_parts(state)
    assert len(state.parts) == 3 and all(len(part.faces) < len(F) for part in state.parts)
    assert x_parts.shape == x_whole.shape and n_parts.shape == n_whole.shape
    same = [torch.allclose(a, b, rtol=1e-5, atol=1e-6) for a, b in ((x_parts, x_whole), (n_parts, n_whole))]
    assert same == [exact, exact]


def test_a_summed_round_is_the_mean_of_its_parts_gradients(ring):
    """``part_step: sum`` takes one Adam step on the mean of its parts' gradients: with the whole
    mesh given as both "parts" (each loss halved, which is exact in binary), the update is the
    full step's to the bit."""
    from ddmp.run.loop import descend
    noisy, F, _ = ring
    cfg = load_config("cad", iterations=3, seed=0)
    states = [ddmp.run.entry.build_fit(ddmp.Mesh(noisy, F), cfg, torch.device("cpu")) for _ in range(2)]
    for it in range(2):
        a = descend(states[0], [(states[0].problem, states[0].model.z)], it)[0]
        p, z = states[1].problem, states[1].model.z
        b = descend(states[1], [(p, z), (p, z)], it)[0]
        assert torch.equal(a, b)
    for net in ("posnet", "normnet"):
        for x, y in zip(getattr(states[0].model, net).parameters(), getattr(states[1].model, net).parameters()):
            assert torch.equal(x, y), net


def test_the_viewers_hook_gets_each_rounds_output_in_the_input_frame(ring):
    """What the viewer and ``on_mesh`` read in the subgraph mode: the output of the round they are
    called after (its deferred pass run for them), the last one the returned mesh."""
    from ddmp.run.hooks import OnMesh
    noisy, F, _ = ring
    seen = []
    fit = ddmp.denoise((noisy * 3.0 + 1.0, F), preset="cad", iterations=12, seed=0, memory_check=False,
                       part_faces=-(-F.shape[0] // 2), part_halo=4,
                       hooks=[OnMesh(lambda it, V, rec: seen.append((it, V.copy())))])
    assert [it for it, _ in seen] == [10, 12] and np.array_equal(seen[-1][1], fit.mesh.V)
    assert not np.array_equal(seen[0][1], seen[1][1])


def test_a_rounds_output_pass_runs_only_where_it_is_read_and_changes_nothing(ring, monkeypatch):
    """Without an output average the whole-mesh output pass of a round waits for its first read: a
    fit read every round and one read only at its end take the same steps and return the same
    mesh, to the bit, and the second runs the pass on the stop samples and at the end only."""
    from ddmp.config import STOP_SAMPLE
    from ddmp.run import loop
    noisy, F, _ = ring
    calls = []
    eager = loop.output_pass
    monkeypatch.setattr(loop, "output_pass", lambda state: calls.append(1) or eager(state))
    kw = dict(preset="cad", iterations=2 * STOP_SAMPLE, seed=0, memory_check=False, part_faces=-(-F.shape[0] // 3),
              part_halo=4)
    assert load_config("cad").output_ema == 0
    read = ddmp.denoise((noisy, F), hooks=[lambda it, record, state: state.progress.x_out], **kw)
    assert len(calls) == kw["iterations"]
    calls.clear()
    unread = ddmp.denoise((noisy, F), **kw)
    assert len(calls) == 2                      # the two stop samples; the end reads the last one's
    assert [h["loss"] for h in unread.history] == [h["loss"] for h in read.history]
    assert np.array_equal(unread.mesh.V, read.mesh.V) and np.array_equal(unread.normals, read.normals)


@pytest.mark.parametrize("part_step", ["each", "sum"])
def test_a_fit_on_parts_recomputes_its_activations_to_the_bit(ring, part_step):
    """The large-mesh mode's recomputation (``recompute``, ``--low-memory``) works on parts: with the
    saved block inputs in fp32 it is the fit that keeps them, to the bit, and with bf16 ones it
    still learns."""
    noisy, F, _ = ring
    kw = dict(preset="cad", iterations=6, seed=0, memory_check=False, part_faces=-(-F.shape[0] // 3), part_halo=4,
              part_step=part_step)
    kept = ddmp.denoise((noisy, F), **kw)
    again = ddmp.denoise((noisy, F), recompute=True, **kw)
    assert [h["loss"] for h in again.history] == [h["loss"] for h in kept.history]
    assert np.array_equal(again.mesh.V, kept.mesh.V)
    rounded = ddmp.denoise((noisy, F), recompute=True, saved_precision="bf16", **kw)
    assert rounded.history[-1]["loss"] < rounded.history[0]["loss"] and not np.array_equal(rounded.mesh.V, kept.mesh.V)


@pytest.mark.parametrize("part_output", ["whole", "parts"])
def test_the_memory_check_of_a_fit_on_parts_counts_its_largest_part_and_the_whole_mesh(ring, monkeypatch,
                                                                                       part_output):
    import ddmp.accel.footprint as footprint
    from ddmp.errors import InputError
    noisy, F, _ = ring
    kw = dict(preset="cad", iterations=1, seed=0, part_faces=F.shape[0] // 2, part_halo=1, part_output=part_output)
    sizes = []
    real = footprint.check_memory
    monkeypatch.setattr(footprint, "check_memory", lambda *a: sizes.append(a) or real(*a))
    monkeypatch.setattr(footprint, "available_memory_bytes", lambda: 1e15)
    ddmp.denoise((noisy, F), **kw)
    (_, largest, _, _, whole, output), = sizes            # one check, after the parts are cut
    assert F.shape[0] // 2 < largest < F.shape[0] and whole == F.shape[0] and output == part_output
    part_only, per_face = footprint.estimated_peak_bytes(largest), footprint.WHOLE_MESH_PER_FACE[part_output]
    assert per_face > 0 and footprint.estimated_peak_bytes(largest, whole_faces=whole, part_output=part_output) \
        == part_only + per_face * whole
    # the pass by parts holds less of the whole mesh than the pass over it
    assert footprint.WHOLE_MESH_PER_FACE["parts"] < footprint.WHOLE_MESH_PER_FACE["whole"]
    # memory for the largest part's step but not for the whole mesh's share: refused, in one line
    monkeypatch.setattr(footprint, "available_memory_bytes", lambda: part_only + per_face * whole / 2)
    with pytest.raises(InputError, match=rf"{F.shape[0]:,} faces in parts of up to {largest:,} need about"):
        ddmp.denoise((noisy, F), **kw)
    # parts of the whole mesh's size are the full fit, and are checked as it is
    monkeypatch.setattr(footprint, "available_memory_bytes", lambda: footprint.estimated_peak_bytes(F.shape[0]) - 1)
    with pytest.raises(InputError, match=rf"{F.shape[0]:,} faces need about"):
        ddmp.denoise((noisy, F), **{**kw, "part_faces": F.shape[0]})
