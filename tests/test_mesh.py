import numpy as np
import pytest
import torch

from ddmp import shapes
from ddmp.errors import InputError
from ddmp.io.cleanup import validate
from ddmp.io.meshfile import load, save
from ddmp.mesh import Mesh, Transform, face_areas, face_normals, mean_edge_length


def test_roundtrip_all_formats(tmp_path, ring):
    V, F = ring
    for ext in (".obj", ".ply", ".off", ".stl"):
        m = load(save(tmp_path / f"r{ext}", V, F))
        if ext != ".stl":  # STL stores unshared triangles; libigl merges them back but may reorder
            np.testing.assert_allclose(m.V, V, atol=1e-5)
            np.testing.assert_array_equal(m.F, F)
        assert m.n_faces == F.shape[0]


def test_save_is_atomic_and_leaves_no_temp(tmp_path, octa, monkeypatch):
    save(tmp_path / "a.obj", *octa)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.obj"]
    before = (tmp_path / "a.obj").read_bytes()
    import ddmp.io.meshfile

    def fail_half_way(path, data):                  # a write that dies after some bytes
        with open(path, "wb") as fh:
            fh.write(data[:8])
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(ddmp.io.meshfile, "_write", fail_half_way)
    with pytest.raises(OSError):
        save(tmp_path / "a.obj", *octa)
    with pytest.raises(OSError):
        save(tmp_path / "b.obj", *octa)
    # the old file is whole, the new one was never published, no temporary file is left
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.obj"] and (tmp_path / "a.obj").read_bytes() == before


def test_quads_are_triangulated(tmp_path):
    p = tmp_path / "quad.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0.5 0.5 1\nf 1 2 3 4\nf 1 2 5\nf 2 3 5\nf 3 4 5\nf 4 1 5\n")
    m = load(p)
    # the quad as a fan from its first corner, then the four triangles as they are (0-based)
    assert m.F.tolist() == [[0, 1, 2], [0, 2, 3], [0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]]
    area = face_areas(torch.tensor(m.V), torch.tensor(m.F)).numpy()
    assert area[:2].sum() == pytest.approx(1.0)               # the unit square, covered once


def test_geometry_of_octahedron(octa):
    V, F = octa
    x, f = torch.tensor(V), torch.tensor(F)
    n = face_normals(x, f)
    np.testing.assert_allclose(n[0].numpy(), np.ones(3) / np.sqrt(3), atol=1e-12)   # face (+x, +y, +z)
    np.testing.assert_allclose(face_areas(x, f).numpy(), np.full(8, np.sqrt(3) / 2), atol=1e-12)
    assert mean_edge_length(V, F) == pytest.approx(np.sqrt(2))


def test_lumpy_sphere_is_a_closed_outward_radial_graph_fixed_by_its_seed():
    """The made organic shape: every vertex on its own ray of the subdivided icosahedron, pushed to a
    positive radius (so the surface cannot meet itself), outward faces, and one shape per seed."""
    import igl
    V, F = shapes.lumpy_sphere(subdivisions=3)
    assert F.shape == (20 * 4 ** 3, 3) and len(V) == 10 * 4 ** 3 + 2
    E = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    edges, uses = np.unique(E, axis=0, return_counts=True)
    assert (uses == 2).all() and len(V) - len(edges) + len(F) == 2       # closed, a sphere (Euler)
    S, G = shapes.icosahedron()
    for _ in range(3):
        S, G = igl.upsample(S, G)
        S /= np.linalg.norm(S, axis=1, keepdims=True)
    r = np.linalg.norm(V, axis=1)
    np.testing.assert_array_equal(F, G)
    np.testing.assert_allclose(V / r[:, None], S, atol=1e-12)            # the same rays, the radius alone moved
    assert r.min() > 0 and r.max() - r.min() > 0.2                       # lumpy, not a sphere
    n = face_normals(torch.tensor(V), torch.tensor(F)).numpy()
    assert (np.einsum("ij,ij->i", n, V[F].mean(1)) > 0).mean() > 0.95    # faces point outwards
    np.testing.assert_array_equal(shapes.lumpy_sphere(3)[0], V)
    assert not np.allclose(shapes.lumpy_sphere(3, seed=1)[0], V)


def test_transform_is_official_normalization(ring):
    V, F = ring
    V = V * 7.0 + np.array([3.0, -2.0, 5.0])
    t = Transform.fit(V, F)
    U = t.apply(V)
    np.testing.assert_allclose(0.5 * (U.max(0) + U.min(0)), 0, atol=1e-9)   # centred on the box
    assert mean_edge_length(U, F) == pytest.approx(1.0)                     # unit mean edge length
    np.testing.assert_allclose(t.invert(U), V, atol=1e-9)


def test_drop_unreferenced_keeps_the_order(octa):
    from ddmp.io.cleanup import drop_unreferenced
    V, F = octa
    V2 = np.vstack([[[9.0, 9.0, 9.0]], V, [[8.0, 8.0, 8.0]]])
    V_c, F_c, kept, remap = drop_unreferenced(V2, F + 1)
    assert list(kept) == list(range(1, 7)) and np.array_equal(V_c, V) and np.array_equal(F_c, F)
    assert remap[0] == remap[7] == -1


@pytest.mark.parametrize("case,message", [
    ("empty", "empty mesh"),
    ("nan", "NaN or infinite"),
    ("zero_area", "zero-area faces"),
    ("non_manifold", "non-manifold edges"),
    ("repeated", "faces with a repeated vertex"),
])
def test_validate_refuses(case, message, octa):
    V, F = octa
    if case == "empty":
        V, F = np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    elif case == "nan":
        V = V.copy(); V[2, 1] = np.nan
    elif case == "zero_area":
        V = np.vstack([V, [[2, 0, 0], [3, 0, 0]]]); F = np.vstack([F, [[0, 6, 7]]])
    elif case == "non_manifold":
        V = np.vstack([V, [[0, 0, 3]]]); F = np.vstack([F, [[0, 2, 6]]])   # a third face on edge (0, 2)
    elif case == "repeated":
        F = np.vstack([F, [[0, 0, 1]]])
    with pytest.raises(InputError, match=message) as exc:
        validate(Mesh(V, F, "bad.obj"))
    assert str(exc.value).startswith("bad.obj: ")
    # where --repair would fix it, the message says so
    assert ("--repair" in str(exc.value)) == (case in ("zero_area", "non_manifold", "repeated"))


def test_load_missing_and_garbage(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        load(tmp_path / "nope.obj")
    (tmp_path / "g.obj").write_text("this is not a mesh\n")
    with pytest.raises(InputError, match="empty mesh"):
        load(tmp_path / "g.obj")
    (tmp_path / "m.xyz").write_text("")
    with pytest.raises(InputError, match="unsupported format"):
        load(tmp_path / "m.xyz")


def test_boundaries_and_components_are_accepted():
    """Two open grids side by side pass validation; the same two with one face sharing an edge
    that two others already share (non-manifold) do not, so the check is not a no-op."""
    V, F = shapes.grid(3, 3)
    V2 = np.vstack([V, V + [10, 0, 0], [[0.5, 0.5, 1.0]]])
    F2 = np.vstack([F, F + V.shape[0]])
    assert validate(Mesh(V2, F2, "two grids")) is None
    a, b = F[0, 0], F[0, 2]                                   # an inner edge of the first grid (the diagonal)
    assert sum(a in f and b in f for f in F.tolist()) == 2
    fin = np.array([[a, b, V2.shape[0] - 1]])
    with pytest.raises(InputError, match="1 non-manifold edges"):
        validate(Mesh(V2, np.vstack([F2, fin]), "with a fin"))


def test_atomic_writes_get_ordinary_permissions(tmp_path, octa):
    import os

    from ddmp.io.files import write_text_atomic
    umask = os.umask(0o022)
    try:
        a = save(tmp_path / "m.obj", *octa)
        b = write_text_atomic(tmp_path / "t.json", "{}")
    finally:
        os.umask(umask)
    assert oct(a.stat().st_mode & 0o777) == oct(b.stat().st_mode & 0o777) == oct(0o644)
