"""Files as users bring them: every format, unwelded corners, tiny meshes, broken scans, bad
configs and bad output paths."""
from pathlib import Path

import corrupt
import numpy as np
import pytest
import torch

from ddmp import Mesh, denoise, shapes
from ddmp.errors import FitError, InputError
from ddmp.io.cleanup import repair, weld
from ddmp.io.meshfile import load


def first_use_order(V, F):
    """The same mesh with its vertices renumbered in order of first use by the faces: the order
    an STL (which has no vertex list) comes back in once welded."""
    _, first = np.unique(F.ravel(), return_index=True)
    order = F.ravel()[np.sort(first)]
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return V[order], rank[F]


def test_obj_ply_off_and_stl_of_one_mesh_give_one_result(tmp_path):
    V, F = first_use_order(*corrupt.base_mesh())
    results = {}
    for fmt in corrupt.FORMATS:
        p = tmp_path / f"m_{fmt}.{ {'bply': 'ply', 'astl': 'stl'}.get(fmt, fmt)}"
        p.write_bytes(corrupt.write(fmt, V, [list(f) for f in F]))
        r = denoise(p, preset="cad", iterations=4, seed=0)
        results[fmt] = r.mesh.V[r.mesh.F]                     # per corner: STL has no vertex list
        if fmt in ("stl", "astl"):
            assert r.mesh.n_vertices == 3 * F.shape[0]         # written back as the soup it came as
            assert r.metrics["cleanup"]["duplicate_vertices_welded"] == 3 * F.shape[0] - V.shape[0]
        else:
            assert np.array_equal(r.mesh.F, F) and "cleanup" not in r.metrics
    for fmt, corners in results.items():
        np.testing.assert_array_equal(corners, results["obj"], err_msg=fmt)


def test_weld_keeps_input_order_and_is_a_no_op_without_duplicates():
    V, F = shapes.flanged_ring(8)
    V_w, F_w, index, first = weld(V, F)
    assert np.array_equal(V_w, V) and np.array_equal(F_w, F) and np.array_equal(index, np.arange(len(V)))
    soup = V[F].reshape(-1, 3)
    V_w, F_w, index, first = weld(soup, np.arange(soup.shape[0]).reshape(-1, 3))
    assert V_w.shape == V.shape and np.array_equal(V_w[F_w], V[F])
    assert (np.diff(first) > 0).all()                            # groups in order of first appearance


def test_an_unwelded_obj_fits_like_the_welded_one(tmp_path):
    V, F = first_use_order(*corrupt.base_mesh())
    soup = V[F].reshape(-1, 3)
    welded = denoise(Mesh(V, F, "welded"), preset="cad", iterations=4)
    unwelded = denoise(Mesh(soup, np.arange(soup.shape[0]).reshape(-1, 3), "soup"), preset="cad", iterations=4)
    np.testing.assert_array_equal(unwelded.mesh.V, welded.mesh.V[F].reshape(-1, 3))


def test_lying_headers_and_short_faces_are_refused_at_once(tmp_path):
    V, F = corrupt.base_mesh()
    ply = corrupt.write("bply", V, [list(f) for f in F]).replace(f"element vertex {len(V)}".encode(),
                                                                  b"element vertex -5")
    (tmp_path / "neg.ply").write_bytes(ply)
    with pytest.raises(InputError, match="negative element count -5"):
        load(tmp_path / "neg.ply")
    huge = corrupt.write("bply", V, [list(f) for f in F]).replace(f"element face {len(F)}".encode(),
                                                                   b"element face 1000000000000")
    (tmp_path / "huge.ply").write_bytes(huge)
    with pytest.raises(InputError, match="bytes are left"):
        load(tmp_path / "huge.ply")
    (tmp_path / "one.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 2\n")
    with pytest.raises(InputError, match="line 5: a face with 1 corner "):
        load(tmp_path / "one.obj")


def test_a_mesh_too_small_to_fit_names_the_minimum():
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    with pytest.raises(InputError, match="at least 2 faces"):
        denoise((V, np.array([[0, 1, 2]])), iterations=2)


def test_a_lone_triangle_beside_a_mesh_still_fits():
    V, F = shapes.flanged_ring(8)
    lone = np.array([[50.0, 0, 0], [51, 0, 0], [50, 1, 0]])
    r = denoise(Mesh(np.vstack([V, lone]), np.vstack([F, [[len(V), len(V) + 1, len(V) + 2]]]), "with-stray"),
                preset="cad", iterations=3)
    assert np.isfinite(r.mesh.V).all() and r.mesh.n_vertices == len(V) + 3


def broken_scan():
    """A part with a fin on one edge (non-manifold), a repeated face, a zero-area face, a face
    with a repeated vertex and an unreferenced vertex."""
    V, F = shapes.flanged_ring(8)
    n = len(V)
    a, b = F[0, 0], F[0, 1]
    V2 = np.vstack([V, V[[a]] + [0, 0, 0.3], [[9.0, 9, 9]], 0.5 * (V[[a]] + V[[b]])])
    F2 = np.vstack([F, [[a, b, n]], F[:1], [[a, b, n + 2]], [[a, a, b]]])
    return V2, F2


def test_repair_cuts_and_removes_what_cannot_be_fitted():
    V, F = broken_scan()
    with pytest.raises(InputError, match="--repair"):
        denoise(Mesh(V, F, "scan"), iterations=2)
    V_r, F_r, origin, report = repair(V, F)
    assert report == {"faces_with_a_repeated_vertex": 1, "zero_area_faces": 1, "repeated_faces": 1,
                      "non_manifold_edges": 1, "vertices_split": 2, "unreferenced_vertices_dropped": 2}
    np.testing.assert_array_equal(V_r, V[origin])
    assert (np.diff(origin) >= 0).all()                          # input order kept, copies beside their source
    from ddmp.checks import check_topology
    check_topology(Mesh(V_r, F_r, "repaired"))                   # fits now
    r = denoise(Mesh(V, F, "scan"), iterations=3, repair=True)
    assert r.metrics["repair"] == report and np.array_equal(r.mesh.F, F_r)
    assert np.array_equal(r.source, origin)                      # the input vertex of each output vertex


def test_cli_repair_writes_the_input_vertex_of_each_output_vertex(tmp_path, cli):
    from ddmp.io.meshfile import save
    V, F = broken_scan()
    p = save(tmp_path / "scan.obj", V, F)
    code, out, err = cli("denoise", p, "--iters", 2, "--quiet", "-o", tmp_path / "a")
    assert code == 2 and "--repair" in err and not (tmp_path / "a").exists()
    code, out, err = cli("denoise", p, "--iters", 2, "--quiet", "--repair", "-o", tmp_path / "b")
    assert code == 0, err
    assert "repair: 1 faces with a repeated vertex" in out
    lines = (tmp_path / "b" / "input_vertices.txt").read_text().splitlines()[1:]
    assert len(lines) == load(tmp_path / "b" / "scan_ddmp.obj", validate_mesh=False).n_vertices


@pytest.mark.parametrize("line,message", [
    ("k_pos: abc", "k_pos must be a finite number, got 'abc'"),
    ("iterations: 2.5", "iterations must be an integer, got 2.5"),
    ("recompute: 1", "recompute must be true or false, got 1"),
    ("widths: [32, x]", "widths must be a list of numbers"),
    ("lr_pos: -1", "lr_pos must be positive, got -1"),
])
def test_every_config_field_is_type_checked(tmp_path, cli, line, message):
    (tmp_path / "c.yaml").write_text(line + "\n")
    V, F = shapes.flanged_ring(6)
    from ddmp.io.meshfile import save
    p = save(tmp_path / "m.obj", V, F)
    code, out, err = cli("denoise", p, "--config", tmp_path / "c.yaml", "-o", tmp_path / "o")
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1


def test_an_output_path_that_cannot_be_written_fails_before_the_fit(tmp_path, cli):
    from ddmp.io.meshfile import save
    V, F = shapes.flanged_ring(6)
    p = save(tmp_path / "m.obj", V, F)
    (tmp_path / "file").write_text("not a folder")
    code, out, err = cli("denoise", p, "--iters", 2, "-o", tmp_path / "file" / "out")
    assert code == 2 and "cannot write the output there" in err and len(err.strip().splitlines()) == 1
    assert "iterations" not in out                               # no fit ran


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux's /proc")
@pytest.mark.parametrize("target", ["x", "x.obj"])
def test_a_folder_the_file_system_refuses_is_bad_usage_too(tmp_path, cli, target):
    """/proc passes os.access for root, but nothing can be made in it: exit 2 before the fit, not 1 after."""
    from ddmp.io.meshfile import save
    V, F = shapes.flanged_ring(6)
    p = save(tmp_path / "m.obj", V, F)
    code, out, err = cli("denoise", p, "--iters", 2, "-o", f"/proc/{target}")
    assert code == 2 and "cannot write the output there" in err and len(err.strip().splitlines()) == 1
    assert "iterations" not in out


def test_coordinates_near_float_overflow_are_named_at_load(tmp_path):
    V, F = shapes.flanged_ring(6)
    from ddmp.io.meshfile import save
    p = save(tmp_path / "big.obj", V * 1e35, F)
    with pytest.raises(InputError, match="coordinates up to 1.*rescale"):
        load(p)


@pytest.mark.parametrize("bits", [0x7F800001, 0x7FC00000, 0x7F800000])   # signalling NaN, quiet NaN, inf
def test_a_binary_stl_with_a_nan_gives_its_line_and_no_numpy_warning(tmp_path, bits):
    import warnings

    from ddmp.io.meshfile import save
    V, F = shapes.flanged_ring(6)
    p = save(tmp_path / "ring.stl", V, F)
    data = bytearray(p.read_bytes())
    data[84 + 12:84 + 16] = int(bits).to_bytes(4, "little")     # the first corner's x of the first facet
    p.write_bytes(bytes(data))
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        with pytest.raises(InputError, match="NaN or infinite coordinates"):
            load(p)
    assert not [w for w in seen if issubclass(w.category, RuntimeWarning)], [str(w.message) for w in seen]


def test_a_nan_loss_from_a_collapsed_component_says_so(monkeypatch):
    import torch

    import ddmp.run.loop
    V, F = shapes.flanged_ring(6)
    sliver = np.array([[30.0, 0, 0], [31, 0, 0], [30.5, 1e-8, 0]])
    mesh = Mesh(np.vstack([V, sliver]), np.vstack([F, [[len(V), len(V) + 1, len(V) + 2]]]), "sliver")
    monkeypatch.setattr(ddmp.method.objective, "position_loss", lambda x, y: torch.tensor(float("nan")))
    with pytest.raises(FitError, match="smallest face has .* of the mean face area"):
        denoise(mesh, iterations=2)


def test_a_tetrahedron_is_refused_not_collapsed_to_a_point():
    # its vertex graph is complete: every GCN layer gives the four vertices one row, the initial
    # smoothing shrinks it to a point, and the fit ended in NaN (or, with a safe root, a point)
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    with pytest.raises(InputError, match="every vertex is joined to every other"):
        denoise((V, F), iterations=2)
    square = denoise((np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]), np.array([[0, 1, 3], [0, 3, 2]])),
                     iterations=2)                                   # two triangles, 4 of 6 pairs joined: fits
    assert np.isfinite(square.mesh.V).all()


# --------------------------------------------------------------------------- mesh objects in


class _Vectors:
    """Open3D's Vector3dVector / Vector3iVector: not an ndarray, but np.asarray reads it."""

    def __init__(self, a):
        self.a = a

    def __array__(self, dtype=None, copy=None):
        return self.a if dtype is None else self.a.astype(dtype)


class _Trimesh:
    def __init__(self, V, F):
        self.vertices, self.faces = V, F


class _Meshes:
    """PyTorch3D's Meshes: lists of tensors, one per mesh."""

    def __init__(self, verts, faces):
        self._v, self._f = verts, faces

    def verts_list(self):
        return self._v

    def faces_list(self):
        return self._f


def _forms(V, F):
    return {
        "tuple": (V, F),
        "list of float32 / int32": [V.astype(np.float32), F.astype(np.int32)],
        "nested lists": (V.tolist(), F.tolist()),
        "torch tensors": (torch.tensor(V, dtype=torch.float32), torch.tensor(F)),
        "float faces": (V, F.astype(np.float64)),
        "trimesh-like": _Trimesh(V, F),
        "open3d-like": _Trimesh(_Vectors(V), _Vectors(F.astype(np.int32))),
        "pytorch3d-like": _Meshes([torch.tensor(V, dtype=torch.float32)], [torch.tensor(F)]),
    }


@pytest.mark.parametrize("form", list(_forms(*shapes.flanged_ring(8))))
def test_denoise_takes_any_mesh_object_and_gives_numpy(form):
    from ddmp.run.result import as_mesh
    V, F = shapes.flanged_ring(8)
    m = as_mesh(_forms(V, F)[form])
    assert m.V.dtype == np.float64 and m.F.dtype == np.int64
    np.testing.assert_allclose(m.V, V, rtol=1e-6, atol=1e-6)    # float32 forms round the positions
    np.testing.assert_array_equal(m.F, F)
    if form in ("list of float32 / int32", "pytorch3d-like"):
        r = denoise(_forms(V, F)[form], iterations=2, memory_check=False)
        assert isinstance(r.mesh.V, np.ndarray) and r.mesh.V.shape == V.shape and r.mesh.V.dtype == np.float64
        assert not np.allclose(r.mesh.V, V)


def test_what_is_not_a_mesh_is_a_type_error_naming_what_is_accepted():
    V, F = shapes.flanged_ring(8)
    with pytest.raises(TypeError, match=r"cannot denoise a int: expected a path, a ddmp.Mesh, a \(V, F\) pair"):
        denoise(42)
    with pytest.raises(TypeError, match="holds 2 meshes; denoise takes one"):
        denoise(_Meshes([torch.tensor(V)] * 2, [torch.tensor(F)] * 2))
    with pytest.raises(InputError, match="face indices must be whole numbers"):
        denoise((V, F + 0.5))
    with pytest.raises(InputError, match="vertices must be numbers"):
        denoise((np.array([["a", "b", "c"]] * 3), F[:1]))
