"""The package's structure: what imports what, and what ``ddmp --help`` costs.

The graph is read from the source with every import in it, module-level and lazy (inside a
function) alike: a lazy import only moves a circle from import time to call time.
"""
import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path, known: set) -> set:
    """The modules of ``known`` that the file at ``path`` imports anywhere in it."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(up + ([base] if base else []))
            # "from pkg import mod" names a module where one exists, else the package itself
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in known:           # ddmp.io.meshfile.load -> ddmp.io.meshfile
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


def import_graph(*folders: str) -> dict:
    files = [p for f in folders for p in (ROOT / f).rglob("*.py")]
    known = {module_name(p) for p in files}
    return {module_name(p): imports_of(p, known) for p in files}


def find_circle(graph: dict):
    """A list of modules ``[a, b, ..., a]`` that import each other in a circle, or ``None``."""
    state, stack = {}, []

    def visit(m):
        state[m] = "open"
        stack.append(m)
        for dep in sorted(graph.get(m, ())):
            if state.get(dep) == "open":
                return stack[stack.index(dep):] + [dep]
            if dep not in state:
                found = visit(dep)
                if found:
                    return found
        stack.pop()
        state[m] = "done"
        return None
    for m in sorted(graph):
        if m not in state:
            found = visit(m)
            if found:
                return found
    return None


def test_no_import_circle_in_ddmp_experiments_or_studies():
    circle = find_circle(import_graph("ddmp", "experiments", "studies"))
    assert circle is None, " -> ".join(circle)


@pytest.mark.parametrize("graph,circle", [
    ({"a": {"b"}, "b": {"c"}, "c": {"a"}}, ["a", "b", "c", "a"]),
    ({"a": {"b"}, "b": set(), "c": {"a", "b"}}, None),
])
def test_the_circle_finder_finds_circles(graph, circle):
    assert find_circle(graph) == circle


def test_lazy_imports_are_in_the_graph(tmp_path, monkeypatch):
    """A circle made only by an import inside a function (as mesh.validate's import of cleanup was) is seen."""
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from .b import f\n")
    (pkg / "b.py").write_text("def f():\n    from .a import g\n    return g\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    assert find_circle(import_graph("pkg")) == ["pkg.a", "pkg.b", "pkg.a"]


def test_nothing_in_the_package_imports_experiments_studies_bench_or_tests():
    graph = import_graph("ddmp", "experiments", "studies", "bench", "tests")
    bad = {m: sorted(d for d in deps if d.split(".")[0] in ("experiments", "studies", "bench", "tests"))
           for m, deps in graph.items() if m.startswith("ddmp")}
    assert not {m: d for m, d in bad.items() if d}


def test_the_core_and_io_do_not_import_the_apps():
    graph = import_graph("ddmp")
    bad = {m: sorted(d for d in deps if d.startswith("ddmp.apps"))
           for m, deps in graph.items() if not m.startswith("ddmp.apps") and m != "ddmp.__main__"}
    assert not {m: d for m, d in bad.items() if d}


def test_io_does_not_import_the_method():
    graph = import_graph("ddmp")
    bad = {m: sorted(d for d in deps if d.startswith(("ddmp.method", "ddmp.accel", "ddmp.run", "ddmp.baselines")))
           for m, deps in graph.items() if m.startswith("ddmp.io")}
    assert not {m: d for m, d in bad.items() if d}


#: the paper (ddmp.method) and the machinery that makes it fast or small (ddmp.accel)
METHOD, MACHINERY = ("ddmp.method",), ("ddmp.accel",)


def crossings(graph: dict, method, machinery) -> dict:
    """``{module: [imports]}`` where a method module imports a machinery module, or a machinery
    module imports a method module (the networks' internals above all), or either imports the run."""
    def of(m, group):
        return any(m == g or m.startswith(g + ".") for g in group)
    bad = {}
    for m, deps in graph.items():
        if of(m, method):
            wrong = [d for d in deps if of(d, machinery) or of(d, ("ddmp.run",))]
        elif of(m, machinery):
            wrong = [d for d in deps if of(d, method) or of(d, ("ddmp.run",))]
        else:
            continue
        if wrong:
            bad[m] = sorted(wrong)
    return bad


def test_the_method_and_the_machinery_do_not_import_each_other():
    graph = import_graph("ddmp")
    assert any(m.startswith("ddmp.method.") for m in graph) and any(m.startswith("ddmp.accel.") for m in graph)
    assert crossings(graph, METHOD, MACHINERY) == {}


def test_the_crossing_rule_sees_the_old_nets_and_memory():
    """The layout before the split, where the networks imported the kernels and the memory module
    imported the networks back, breaks the rule."""
    old = {"ddmp.nets": {"ddmp.fused_norm", "ddmp.propagation", "ddmp.config"},
           "ddmp.memory": {"ddmp.nets"}, "ddmp.propagation": {"ddmp.build"}, "ddmp.losses": {"ddmp.filters"}}
    assert crossings(old, ("ddmp.nets", "ddmp.losses", "ddmp.filters"),
                     ("ddmp.memory", "ddmp.propagation", "ddmp.fused_norm", "ddmp.build")) == {
        "ddmp.nets": ["ddmp.fused_norm", "ddmp.propagation"], "ddmp.memory": ["ddmp.nets"]}


def through_the_door(graph: dict, package: str = "ddmp.accel") -> dict:
    """``{module: [imports]}`` where a module of ddmp outside ``package`` imports one of its
    modules instead of its public face (the package itself: ``from ddmp.accel import Engine``)."""
    bad = {}
    for m, deps in graph.items():
        if m.startswith("ddmp") and not (m == package or m.startswith(package + ".")):
            wrong = sorted(d for d in deps if d.startswith(package + "."))
            if wrong:
                bad[m] = wrong
    return bad


def test_the_machinery_is_reached_through_its_public_face_only():
    """No module of ddmp outside ddmp/accel imports the allocator, the kernels, the memory model or
    the engine's module itself: the run and the apps reach them through ``ddmp.accel``."""
    graph = import_graph("ddmp")
    assert any(m.startswith("ddmp.accel.") for m in graph)
    assert through_the_door(graph) == {}


def test_the_door_rule_sees_the_doors_of_before():
    """The layout before the one door, where the entry imported the allocator and the machinery
    half of runtime, and the provenance the kernels, breaks the rule (here a copy of its imports)."""
    before = {"ddmp.run.entry": {"ddmp.accel.allocator", "ddmp.runtime", "ddmp.config"},
              "ddmp.run.loop": {"ddmp.accel.engine"},
              "ddmp.run.provenance": {"ddmp.accel.fused_norm", "ddmp.accel.propagation", "ddmp.runtime"},
              "ddmp.accel.engine": {"ddmp.accel.propagation"}}
    assert through_the_door(before) == {"ddmp.run.entry": ["ddmp.accel.allocator"],
                                        "ddmp.run.loop": ["ddmp.accel.engine"],
                                        "ddmp.run.provenance": ["ddmp.accel.fused_norm", "ddmp.accel.propagation"]}


def test_runtime_holds_machine_facts_and_no_machinery():
    """The precision switches, glibc's settings and the memory model are ddmp.accel's."""
    import ddmp.runtime
    machinery = {"resolve_precision", "set_precision", "has_fast_bf16", "release_freed_memory_promptly",
                 "huge_pages_env", "huge_pages_on", "check_memory", "estimated_peak_bytes", "available_memory_bytes"}
    assert not machinery & set(dir(ddmp.runtime))


def test_experiment_scripts_import_the_rows_and_the_judging_never_each_other():
    graph = import_graph("experiments")
    shared = {"experiments", "experiments.rows", "experiments.judging", "experiments.common",
              "experiments.make_configs", "experiments.variants", "experiments.figures"}
    bad = {m: sorted(d for d in deps if d.startswith("experiments") and d not in shared)
           for m, deps in graph.items()}
    assert not {m: d for m, d in bad.items() if d}


def test_the_reproduction_does_not_import_the_studies_and_no_study_imports_another():
    graph = import_graph("experiments", "studies")
    reproduction = {m: sorted(d for d in deps if d.startswith("studies"))
                    for m, deps in graph.items() if m.startswith("experiments")}
    assert not {m: d for m, d in reproduction.items() if d}
    common = {"studies", "studies.shared", "studies.testing"}

    def study(m):
        return m.split(".")[1] if m.startswith("studies.") and m not in common else None
    crossing = {m: sorted(d for d in deps if study(d) and study(d) != study(m))
                for m, deps in graph.items() if m.startswith("studies")}
    assert not {m: d for m, d in crossing.items() if d}


def test_experiments_holds_the_reproduction_alone():
    """The table runner, the real scans and what they are built of; a study has its own folder."""
    scripts = {p.stem for p in (ROOT / "experiments").glob("*.py")}
    assert scripts == {"__init__", "run", "real_scans", "rows", "judging", "variants", "make_configs", "common",
                       "figures"}
    for folder in (ROOT / "studies").iterdir():
        if folder.is_dir() and (folder / "study.py").is_file():
            assert {"__init__.py", "__main__.py", "README.md"} <= {p.name for p in folder.iterdir()}, folder.name
            assert list(folder.glob("test_*.py")), f"{folder.name} has no test"


def test_no_function_in_ddmp_is_over_60_lines():
    long = []
    for path in (ROOT / "ddmp").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno - node.lineno >= 60:
                long.append(f"{module_name(path)}.{node.name}: {node.end_lineno - node.lineno + 1} lines")
    assert not long


def test_help_loads_neither_torch_nor_libigl():
    code = ("import sys\nfrom ddmp.apps.cli import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('torch', 'torch_geometric', 'igl', 'scipy') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"
