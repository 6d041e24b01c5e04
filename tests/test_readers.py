"""Files beyond the plain case: PLY layouts (against a writer that writes row by row), and text
files with CRLF or CR line endings or a byte-order mark.

The writer below is the slow obvious version: every row written with ``struct`` in a Python loop,
property by property in header order. The reader must give back the polygons it wrote, fan-
triangulated, whatever the order of the face properties, their types, the byte order, extra
scalar or list properties, other list elements, or mixed polygon sizes.
"""
import struct

import numpy as np
import pytest

from ddmp.io.obj import read_obj
from ddmp.io.off import read_off
from ddmp.io.parsing import ReadError, fan
from ddmp.io.ply import read_ply
from ddmp.io.stl import read_stl

FMT = {"uchar": "B", "char": "b", "ushort": "H", "short": "h", "int": "i", "uint": "I", "float": "f", "double": "d"}


def write_ply(fmt, V, polys, face_props, extra_element=None):
    """``face_props``: ``[(name, type)]``, a type ``"list CT IT"`` for a list; ``vertex_indices``
    gets the polygon, any other list ``[1.5] * (row % 3)``, any scalar ``row % 7``."""
    lines = ["ply", f"format {fmt} 1.0", f"element vertex {len(V)}", "property float x", "property float y",
             "property float z", "property uchar red"]
    if extra_element:
        lines += [f"element {extra_element} 3", "property list uchar int items"]
    lines += [f"element face {len(polys)}"] + [f"property {t} {n}" for n, t in face_props] + ["end_header"]
    head = ("\n".join(lines) + "\n").encode()
    order = {"binary_little_endian": "<", "binary_big_endian": ">"}.get(fmt)
    rows = []

    def row_of(values):
        if order is None:
            return (" ".join(str(v) for _, v in values) + "\n").encode()
        return b"".join(struct.pack(order + FMT[t], v) for t, v in values)

    for x, y, z in V:
        rows.append(row_of([("float", x), ("float", y), ("float", z), ("uchar", 7)]))
    if extra_element:
        for r in range(3):
            rows.append(row_of([("uchar", r)] + [("int", 9)] * r))
    for r, poly in enumerate(polys):
        values = []
        for name, t in face_props:
            if t.startswith("list"):
                _, ct, it = t.split()
                items = list(poly) if name == "vertex_indices" else [1.5] * (r % 3)
                values += [(ct, len(items))] + [(it, v) for v in items]
            else:
                values.append((t, r % 7))
        rows.append(row_of(values))
    return head + b"".join(rows)


def expected(polys):
    counts = np.array([len(p) for p in polys])
    return fan(counts, np.concatenate([np.asarray(p) for p in polys]))


@pytest.fixture
def mesh():
    rng = np.random.default_rng(3)
    V = rng.random((40, 3)).astype(np.float32).astype(float)
    polys = [list(rng.choice(40, size=k, replace=False)) for k in rng.choice([3, 4, 5, 6], size=60)]
    return V, polys


LAYOUTS = [
    [("vertex_indices", "list uchar int")],
    [("vertex_indices", "list ushort uint"), ("red", "uchar"), ("flags", "int")],
    [("quality", "float"), ("vertex_indices", "list int int")],
    [("texcoord", "list uchar float"), ("vertex_indices", "list uchar int"), ("texnumber", "int")],
    [("vertex_indices", "list char short"), ("texcoord", "list uint double")],
]


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian", "binary_big_endian"])
@pytest.mark.parametrize("layout", range(len(LAYOUTS)))
def test_face_layouts_read_back(mesh, fmt, layout):
    V, polys = mesh
    Vr, Fr = read_ply(write_ply(fmt, V, polys, LAYOUTS[layout], extra_element="material" if layout % 2 else None))
    np.testing.assert_allclose(Vr, V)
    np.testing.assert_array_equal(Fr, expected(polys))


def test_triangles_only_and_mixed_agree_with_each_other(mesh):
    V, _ = mesh
    tris = [[i, (i + 1) % 40, (i + 2) % 40] for i in range(40)]
    for props in (LAYOUTS[0], LAYOUTS[1]):                  # the fast path and the general one
        _, F = read_ply(write_ply("binary_little_endian", V, tris, props))
        np.testing.assert_array_equal(F, np.array(tris))


@pytest.mark.parametrize("layout", [0, 3])
def test_cut_short_binary_names_the_row(mesh, layout):
    V, polys = mesh
    data = write_ply("binary_little_endian", V, polys, LAYOUTS[layout])
    full = len(data)
    for cut in (1, 2, 5, 17, 40):
        with pytest.raises(ReadError, match="element face") as err:
            read_ply(data[:full - cut])
        assert "file cut short" in str(err.value)
    # a cut inside row 30 of 60 is reported at that row, not at the end of the file
    head = write_ply("binary_little_endian", V, polys[:30], LAYOUTS[layout])
    cut = data[:len(head) + 2]
    with pytest.raises(ReadError, match=r"element face (30|\d+ rows)"):
        read_ply(cut)


def test_bad_list_count_is_an_error_not_a_crash(mesh):
    V, polys = mesh
    props = [("vertex_indices", "list char int"), ("red", "uchar")]
    data = bytearray(write_ply("binary_little_endian", V, polys, props))
    row5 = len(data) - sum(1 + 4 * len(p) + 1 for p in polys[5:])
    data[row5] = 0xFF                                        # char -1: a negative corner count
    with pytest.raises(ReadError, match="element face 5:"):
        read_ply(bytes(data))
    two = polys[:5] + [polys[5][:2]] + polys[6:]             # a well-formed row with two corners
    with pytest.raises(ReadError, match="element face 5: a face with 2 corners"):
        read_ply(write_ply("binary_little_endian", V, two, props))


def test_float_list_count_is_refused(mesh):
    V, polys = mesh
    data = write_ply("ascii", V, polys, [("vertex_indices", "list uchar int")]).replace(
        b"list uchar int", b"list float int")
    with pytest.raises(ReadError, match="unsupported property"):
        read_ply(data)


def test_ascii_face_line_too_short_for_its_properties(mesh):
    V, polys = mesh
    data = write_ply("ascii", V, polys, [("quality", "float"), ("vertex_indices", "list uchar int")])
    lines = data.split(b"\n")
    lines[-4] = b"3"                                         # only the quality: no list count
    with pytest.raises(ReadError, match="too few"):
        read_ply(b"\n".join(lines))


def test_random_corruptions_of_every_layout_give_read_errors_only(mesh):
    """Seeded byte flips, cuts and deletions of each layout: a mesh or ReadError, nothing else."""
    V, polys = mesh
    rng = np.random.default_rng(0)
    fmts = ["ascii", "binary_little_endian", "binary_big_endian"]
    errors = 0
    for trial in range(300):
        data = bytearray(write_ply(fmts[trial % 3], V, polys, LAYOUTS[trial % 5], "m" if trial % 2 else None))
        for _ in range(int(rng.integers(1, 4))):
            op, i = int(rng.integers(3)), int(rng.integers(len(data)))
            if op == 0:
                data[i] = int(rng.integers(256))
            elif op == 1:
                data = data[:i]
            else:
                data = data[:i] + data[i + int(rng.integers(1, 9)):]
        try:
            read_ply(bytes(data))
        except ReadError:
            errors += 1
    assert errors > 150                                      # most corruptions are caught here, not later


TEXT = {
    "obj": (read_obj, b"# a triangle\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"),
    "off": (read_off, b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"),
    "ply": (read_ply, b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                      b"property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
                      b"0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"),
    "stl": (read_stl, b"solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\n"
                      b"endloop\nendfacet\nendsolid t\n"),
}


@pytest.mark.parametrize("fmt", sorted(TEXT))
@pytest.mark.parametrize("newline", [b"\n", b"\r\n", b"\r"])
@pytest.mark.parametrize("bom", [b"", b"\xef\xbb\xbf"])
def test_text_files_with_any_line_ending_and_a_byte_order_mark(fmt, newline, bom):
    reader, data = TEXT[fmt]
    V, F = reader(bom + data.replace(b"\n", newline))
    np.testing.assert_array_equal(V, [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    np.testing.assert_array_equal(F, [[0, 1, 2]])


@pytest.mark.parametrize("newline", [b"\n", b"\r\n", b"\r"])
def test_error_lines_count_every_line_ending(newline):
    data = b"v 0 0 0\nv 1 0 0\nv 0 1 x\nf 1 2 3\n".replace(b"\n", newline)
    with pytest.raises(ReadError, match="line 3: coordinate 'x'"):
        read_obj(data)


@pytest.mark.parametrize("newline", [b"\r\n", b"\r"])
def test_binary_ply_with_a_crlf_or_cr_header(mesh, newline):
    V, polys = mesh
    data = write_ply("binary_little_endian", V, polys, LAYOUTS[1])
    end = data.index(b"end_header\n") + len(b"end_header\n")
    _, F = read_ply(data[:end].replace(b"\n", newline) + data[end:])
    np.testing.assert_array_equal(F, expected(polys))


@pytest.mark.parametrize("newline", [b"\n", b"\r\n", b"\r"])
def test_obj_backslash_continues_a_line_and_errors_name_the_line_in_the_file(newline):
    data = b"v 0 0 0\nv 1 0 \\\n 0\n# a comment ends its line \\\nv 0 1 0\nf 1 \\\n2 3\n"
    V, F = read_obj(data.replace(b"\n", newline))
    np.testing.assert_array_equal(V, [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    np.testing.assert_array_equal(F, [[0, 1, 2]])
    with pytest.raises(ReadError, match="line 9: vertex index 'x'"):
        read_obj((data + b"f 1 \\\n 2 x\n").replace(b"\n", newline))
