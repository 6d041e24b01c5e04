"""The package's structure: what imports what, and what ``ddmp --help`` costs."""
import ast
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "ddmp"


def module_imports() -> dict:
    """``{module: {ddmp modules it imports at module level}}`` and every absolute import, from the source."""
    graph, absolute = {}, {}
    for path in PACKAGE.glob("*.py"):
        name = path.stem
        tree = ast.parse(path.read_text())
        graph[name], absolute[name] = set(), set()
        for node in tree.body:                            # module level only: lazy imports are the point
            if isinstance(node, ast.ImportFrom) and node.level == 1:
                graph[name].add(node.module.split(".")[0] if node.module else "__init__")
            elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("ddmp"):
                graph[name].add(node.module.split(".")[1] if "." in node.module else "__init__")
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                absolute[name] |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                absolute[name].add(node.module.split(".")[0])
    return graph, absolute


def test_nothing_in_the_package_imports_experiments_or_bench():
    _, absolute = module_imports()
    outside = {"experiments", "bench", "tests"}
    assert not {m: sorted(a & outside) for m, a in absolute.items() if a & outside}


def test_no_import_circle_between_ddmp_modules():
    graph, _ = module_imports()
    state = {}

    def visit(m, path):
        state[m] = "open"
        for dep in graph.get(m, ()):
            if state.get(dep) == "open":
                raise AssertionError(" -> ".join(path + [m, dep]))
            if dep not in state:
                visit(dep, path + [m])
        state[m] = "done"
    for m in graph:
        if m not in state:
            visit(m, [])


def test_low_level_modules_do_not_import_baselines():
    graph, _ = module_imports()
    assert not {m for m, deps in graph.items() if "baselines" in deps} - {"cli"}


def test_help_loads_neither_torch_nor_libigl():
    code = ("import sys\nfrom ddmp.cli import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('torch', 'torch_geometric', 'igl', 'scipy') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"
