"""Partitioned fitting: the parts, the exact forward pass, the loss shares, the gradient."""
import numpy as np
import pytest
import torch

from ddmp import fit as fitting
from ddmp import shapes
from ddmp.config import load_config
from ddmp.mesh import Transform
from ddmp.noise import gaussian_noise
from ddmp.partition import bisect, make_parts, mean_centroid_distance, part_loss

SMALL = dict(widths=(16, 16, 16))          # depth 3: halos of a few rings, so the parts are real parts


def problem(segments=48, **overrides):
    V, F = shapes.flanged_ring(segments)
    Vn = gaussian_noise(V, F, 0.3, seed=0)
    Vn = Transform.fit(Vn, F).apply(Vn)
    cfg = load_config("cad", iterations=5, **overrides)
    return fitting.prepare(Vn, F, cfg, torch.device("cpu")), cfg


def test_bisect_gives_balanced_compact_parts():
    pts = np.random.default_rng(0).uniform(size=(1001, 3)) * [4, 1, 1]
    labels = bisect(pts, 5)
    sizes = np.bincount(labels)
    assert len(sizes) == 5 and sizes.max() - sizes.min() <= 1
    # cut across the longest (x) side first: the parts' x ranges barely overlap
    spans = sorted((pts[labels == k, 0].min(), pts[labels == k, 0].max()) for k in range(5))
    assert sum(max(0.0, a[1] - b[0]) for a, b in zip(spans, spans[1:])) < 0.2


def test_every_vertex_and_face_is_counted_once():
    p, cfg = problem(parts=3, **SMALL)
    parts = make_parts(p.faces, p.x_in.shape[0], p.vertex_graph, p.face_graph, p.x_in, 3, 3, cfg.bnf_iterations)
    own = torch.zeros(p.x_in.shape[0], dtype=torch.long)
    core = torch.zeros(p.faces.shape[0], dtype=torch.long)
    for part in parts:
        own.index_add_(0, part.vertices, part.own.long())
        core.index_add_(0, part.faces, part.core.long())
        assert part.size[1] < p.faces.shape[0]              # a real part, not the whole mesh again
        assert (part.local_faces >= 0).all()
    assert (own == 1).all() and (core == 1).all()


def test_a_part_computes_exactly_the_whole_graphs_outputs_where_it_owns():
    p, cfg = problem(parts=3, **SMALL)
    torch.manual_seed(0)
    state = fitting.init_state(p, cfg, None)
    whole_v, whole_f = state.whole["posnet"], state.whole["normnet"]
    x = state.posnet.batch_stats(state.z, p.vertex_graph.adj_t, whole_v)
    n = state.normnet.batch_stats(p.features, p.face_graph.adj_t, whole_f)
    # the statistics-recording pass is the ordinary training-mode forward pass
    assert torch.allclose(x, state.posnet(state.z, p.vertex_graph.adj_t), atol=1e-5)
    assert torch.allclose(n, state.normnet(p.features, p.face_graph.adj_t), atol=1e-5)
    for part in state.parts:
        xp = state.posnet(state.z[part.vertices], part.adj_v, whole_v, part.own)
        np_ = state.normnet(p.features[part.faces], part.adj_f, whole_f, part.core)
        assert torch.allclose(xp[part.own], x[part.vertices][part.own], atol=1e-6)
        assert torch.allclose(np_[part.core], n[part.faces][part.core], atol=1e-6)


def test_the_parts_loss_shares_have_the_whole_losss_gradient():
    """Each term, E_pos and E_Lap (RMSE) included, against the whole loss in float64."""
    p, cfg = problem()
    p64 = fitting.Problem(p.x_in.double(), p.x_smooth.double(), p.faces, p.n_in.double(), p.features.double(),
                          p.vertex_graph.clone(), p.face_graph)
    p64.vertex_graph.mean_t = p.vertex_graph.mean_t.double()
    gen = torch.Generator().manual_seed(0)
    x = (p.x_smooth.double() + 0.01 * torch.randn(p.x_smooth.shape, generator=gen, dtype=torch.float64))
    n = torch.nn.functional.normalize(p.n_in.double() + 0.1 * torch.randn(p.n_in.shape, generator=gen,
                                                                          dtype=torch.float64), dim=1)
    x.requires_grad_(), n.requires_grad_()
    k = fitting.weights(cfg, 200)
    whole = fitting.loss_terms(x, n, p64, cfg)
    sum(k[t] * v for t, v in whole.items()).backward()
    want = x.grad.clone(), n.grad.clone()
    x.grad = n.grad = None
    parts = make_parts(p.faces, p.x_in.shape[0], p.vertex_graph, p.face_graph, p.x_in, 4, 0, cfg.bnf_iterations)
    sigma_c = mean_centroid_distance(x.detach(), p.faces, p.face_graph.edge_index)
    for part in parts:
        part.mean_v = part.mean_v.double()
        part_loss(x[part.vertices], n[part.faces], part, whole, k, p64.x_in[part.vertices], p64.n_in[part.faces],
                  x.detach()[part.vertices], (x.shape[0], n.shape[0]), sigma_c, cfg).backward()
    for got, expected in zip((x.grad, n.grad), want):
        assert torch.allclose(got, expected, rtol=1e-10, atol=1e-13)


@pytest.mark.filterwarnings("ignore:Seems like `optimizer.step\\(\\)` has been overridden")
def test_with_the_whole_graphs_gradient_means_the_gradient_is_exact():
    """Batch norm's backward needs two means of the whole graph's upstream gradient; a pass takes
    them from the pass before. At fixed weights that converges, one layer per pass: after depth + 1
    passes the parts' summed gradient is the full-graph gradient."""
    grads = {}
    for parts, passes in ((1, 1), (3, 4)):
        p, cfg = problem(parts=parts, **SMALL)
        torch.manual_seed(0)
        state = fitting.init_state(p, cfg, None)
        for opt in state.optimizers:
            opt.step = lambda: None                  # keep the weights: the same gradient each pass
        for _ in range(passes):
            fitting.step(state, 200)
            grads.setdefault(parts, []).append(torch.cat([q.grad.ravel() for net in (state.posnet, state.normnet)
                                                          for q in net.parameters() if q.grad is not None]))
    full, first, last = grads[1][0], grads[3][0], grads[3][-1]
    rel = lambda g: float((g - full).norm() / full.norm())  # noqa: E731
    assert rel(last) < 1e-4 < rel(first)


def test_a_partitioned_fit_denoises():
    from ddmp.fit import denoise
    V, F = shapes.flanged_ring(32)
    Vn = gaussian_noise(V, F, 0.3, seed=0)
    runs = {parts: denoise((Vn, F), gt=(V, F), preset="cad", iterations=40, parts=parts, widths=(32, 64, 64, 32),
                           device="cpu") for parts in (1, 3)}
    full, partitioned = (runs[k].metrics["output_aad_deg"] for k in (1, 3))
    assert partitioned < 0.5 * runs[3].metrics["input_aad_deg"] and abs(partitioned - full) < 0.25 * full
    assert all(np.isfinite(h["loss"]) for h in runs[3].history)
