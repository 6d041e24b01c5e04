import torch
from torch_geometric.nn import GCNConv

from ddmp import shapes
from ddmp.checks import edge_face_counts
from ddmp.method.graphs import face_graph, vertex_graph


def test_closed_mesh_sizes(ring):
    V, F = ring
    E = edge_face_counts(F)[0].shape[0]
    vg, fg = vertex_graph(F, V.shape[0]), face_graph(F)
    assert vg.edge_index.shape == (2, 2 * E)
    assert fg.edge_index.shape == (2, 3 * F.shape[0])
    assert vg.num_nodes == V.shape[0] and fg.num_nodes == F.shape[0]


def test_boundary_mesh_has_no_wraparound():
    V, F = shapes.grid(4, 3)
    fg = face_graph(F)
    interior_edges = int((edge_face_counts(F)[1] == 2).sum())
    assert fg.edge_index.shape[1] == 2 * interior_edges < 3 * F.shape[0]
    assert fg.edge_index.min() >= 0
    # every face edge is symmetric: (i, j) present iff (j, i) present
    pairs = set(map(tuple, fg.edge_index.T.tolist()))
    assert all((j, i) in pairs for i, j in pairs)


def test_face_graph_neighbours_share_an_edge(octa):
    _, F = octa
    src, dst = face_graph(F).edge_index
    shared = [len(set(F[a]) & set(F[b])) for a, b in zip(src.tolist(), dst.tolist())]
    assert shared == [2] * len(shared)


def test_precomputed_adjacency_equals_gcnconv(ring):
    V, F = ring
    g = face_graph(F)
    torch.manual_seed(0)
    x = torch.randn(F.shape[0], 7)
    ref = GCNConv(7, 5)                          # normalizes edge_index on every call
    ours = GCNConv(7, 5, normalize=False)
    ours.load_state_dict(ref.state_dict())
    torch.testing.assert_close(ours(x, g.adj_t), ref(x, g.edge_index), rtol=1e-5, atol=1e-6)


def test_mean_adjacency_is_neighbour_mean(octa):
    V, F = octa
    g = vertex_graph(F, 6)
    x = torch.tensor(V, dtype=torch.float32)
    m = g.mean_t @ x
    # vertex 0 (+x) has neighbours +-y, +-z, whose mean is the origin
    torch.testing.assert_close(m[0], torch.zeros(3))


def test_fast_gcn_path_equals_gcnconv(ring):
    """The optimized path gives the same outputs and gradients as PyG's GCNConv on edge_index."""
    from ddmp.accel.engine import Engine
    from ddmp.method.networks import PosNet
    V, F = ring
    g = face_graph(F)
    torch.manual_seed(0)
    fast = PosNet(code_dim=7).double()
    ref = PosNet(code_dim=7).double()       # run by its own plain forward
    for conv in fast.convs:
        conv.bias.data.normal_(0, 0.5)      # the fast path leaves biases out: they must cancel
    ref.load_state_dict(fast.state_dict())
    for conv in ref.convs:
        conv.normalize = conv.add_self_loops = True   # GCNConv normalizes edge_index itself, every call
    x = torch.randn(F.shape[0], 7, dtype=torch.float64)
    adj = g.adj_t.to(torch.float64)
    out_fast = Engine()(fast, x, adj)
    out_ref = ref(x, g.edge_index)          # GCNConv's own normalization and propagation
    torch.testing.assert_close(out_fast, out_ref, rtol=1e-5, atol=1e-8)
    (out_fast ** 2).sum().backward()
    (out_ref ** 2).sum().backward()
    for (name, a), (_, b) in zip(fast.named_parameters(), ref.named_parameters()):
        expected = a.grad if a.grad is not None else torch.zeros_like(b.grad)   # skipped bias: gradient 0
        torch.testing.assert_close(expected, b.grad, rtol=1e-5, atol=1e-8, msg=name)


def test_gcn_stack_equals_the_plain_formula(ring):
    """The network (its own plain forward, and the engine's fast path with in-place activation and
    recomputation on or off) against the paper's
    formula written out densely: H' = LeakyReLU(BN(Â H W + b)), then the head; same outputs and
    parameter gradients to 1e-5. The fast path leaves the GCN biases out (BatchNorm cancels them):
    with biases far from zero the outputs must still agree, and the formula's bias gradients must
    be zero."""
    import torch.nn.functional as fn

    from ddmp.accel.engine import Engine
    from ddmp.method.networks import NormNet
    V, F = ring
    g = face_graph(F)
    A = g.adj_t.to(torch.float64).to_dense()
    torch.manual_seed(0)
    x = torch.randn(F.shape[0], 7, dtype=torch.float64)

    def plain(net):
        h = x
        for conv, norm in zip(net.convs, net.norms):
            h = A @ h @ conv.lin.weight.t() + conv.bias
            h = fn.batch_norm(h, None, None, norm.weight, norm.bias, training=True, eps=norm.eps)
            h = fn.leaky_relu(h, 0.01)
        lin1, _, lin2 = net.head
        return fn.normalize(torch.tanh(lin2(fn.leaky_relu(lin1(h), 0.01))), dim=1)

    for recompute in (None, False, True):
        net = NormNet(7).double()
        torch.manual_seed(1)
        for p in net.parameters():
            p.data.normal_(0, 0.3)
        run = net if recompute is None else lambda *a: Engine(recompute=recompute)(net, *a)
        out = run(x, g.adj_t.to(torch.float64))
        ref = plain(net)
        torch.testing.assert_close(out, ref, rtol=1e-5, atol=1e-8)
        params = list(net.parameters())
        grads = torch.autograd.grad((out[:, 0] ** 3).sum(), params, allow_unused=True)
        grads_ref = torch.autograd.grad((ref[:, 0] ** 3).sum(), params)
        biases = {id(conv.bias) for conv in net.convs}
        for (name, p), a, b in zip(net.named_parameters(), grads, grads_ref):
            if id(p) in biases and recompute is not None:
                assert a is None, name
                torch.testing.assert_close(b, torch.zeros_like(b), rtol=0, atol=1e-8, msg=name)
            else:
                torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-8, msg=f"{name} (recompute={recompute})")
