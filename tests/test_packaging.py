"""What installs ddmp: environment.yml and setup.cfg name the same packages at the same floors,
and a built wheel carries the presets and runs from a fresh virtual environment."""
import configparser
import re
import subprocess
import sys
import venv
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
#: pip name -> conda-forge name, where they differ
CONDA_NAME = {"torch": "pytorch", "torch-geometric": "pytorch_geometric", "torch-scatter": "pytorch_scatter"}


def requirements(lines) -> dict:
    """``{name: floor or None}`` of requirement strings such as ``torch>=2.1`` or ``pytorch_scatter``."""
    out = {}
    for line in lines:
        m = re.fullmatch(r"([A-Za-z0-9_.\-]+)(?:\[[^]]*\])?\s*(?:>=\s*([0-9.]+))?", line.strip())
        assert m, f"cannot read requirement {line!r}"
        out[m.group(1).lower()] = m.group(2)
    return out


def setup_cfg() -> tuple:
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / "setup.cfg")
    install = requirements(x for x in cfg["options"]["install_requires"].splitlines() if x.strip())
    extras = {k: requirements(x for x in v.splitlines() if x.strip()) for k, v in cfg["options.extras_require"].items()}
    return install, extras


def environment() -> tuple:
    env = yaml.safe_load((ROOT / "environment.yml").read_text())
    conda = [d for d in env["dependencies"] if isinstance(d, str)]
    pip = [x for d in env["dependencies"] if isinstance(d, dict) for x in d["pip"] if not x.startswith("-e")]
    return env, requirements(d.replace("=", ">=", 1) if re.fullmatch(r"python=[0-9.]+", d) else d for d in conda), \
        requirements(pip)


def test_environment_is_conda_forge_alone():
    env, _, _ = environment()
    assert env["channels"] == ["conda-forge", "nodefaults"]


def test_environment_and_setup_cfg_name_the_same_packages_at_the_same_floors():
    install, extras = setup_cfg()
    _, conda, pip = environment()
    for name, floor in install.items():
        if name in pip:
            assert pip[name] == floor, f"{name}: pip floor {pip[name]} in environment.yml, {floor} in setup.cfg"
        else:
            conda_name = CONDA_NAME.get(name, name)
            assert conda_name in conda, f"{name} of setup.cfg is not in environment.yml (as {conda_name})"
            assert conda[conda_name] == floor, \
                f"{conda_name}: {conda[conda_name]} in environment.yml, {floor} in setup.cfg"
    # what environment.yml adds beyond install_requires comes from an extra (at its floor), or is the toolchain
    optional = {CONDA_NAME.get(n, n): f for e in extras.values() for n, f in e.items()}
    known = {CONDA_NAME.get(n, n) for n in install} | {"python", "pip"}
    for name, floor in conda.items():
        if name not in known:
            assert name in optional, f"{name} in environment.yml is in no extra of setup.cfg"
            assert floor in (None, optional[name]), f"{name}: {floor} in environment.yml, {optional[name]} in setup.cfg"


def test_the_checker_sees_a_floor_that_differs(tmp_path, monkeypatch):
    text = (ROOT / "environment.yml").read_text().replace("numpy>=1.23", "numpy>=1.20")
    (tmp_path / "environment.yml").write_text(text)
    (tmp_path / "setup.cfg").write_text((ROOT / "setup.cfg").read_text())
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    with pytest.raises(AssertionError, match="numpy: 1.20 in environment.yml, 1.23 in setup.cfg"):
        test_environment_and_setup_cfg_name_the_same_packages_at_the_same_floors()


def test_a_built_wheel_carries_the_presets_and_runs_from_a_fresh_venv(tmp_path):
    """``pip wheel`` without warnings about package data, then a fresh venv that sees this one's
    packages (torch etc.; a path line, so the checkout's editable install is not active there) runs
    ``ddmp denoise --preset cad-fast`` with the wheel's own copy of ddmp."""
    import site

    from ddmp.accel.build import cache_dir
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "-v", "--no-deps", "--no-build-isolation", "-w",
                            str(tmp_path / "dist"), str(ROOT)], capture_output=True, text=True, cwd=tmp_path)
    assert build.returncode == 0, build.stderr[-2000:]
    assert "would be ignored" not in build.stdout + build.stderr
    (wheel,) = (tmp_path / "dist").glob("ddmp-*.whl")
    import zipfile
    names = zipfile.ZipFile(wheel).namelist()
    from ddmp.config import PRESETS
    assert {n for n in names if n.startswith("ddmp/presets/")} == {f"ddmp/presets/{p}.yaml" for p in PRESETS}
    assert any(n.endswith("/LICENSE") for n in names)
    # the kernels build from the wheel
    kernels = {f"ddmp/accel/{f}" for f in ("propagation.cpp", "fused_norm.cpp", "allocator.cpp", "bf16.h")}
    assert kernels <= set(names)
    env = tmp_path / "env"
    venv.create(env, with_pip=False)
    py = env / "bin" / "python"
    (env_site,) = (env / "lib").glob("python*/site-packages")
    (env_site / "outer.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "--no-index",
                    str(wheel)], check=True, capture_output=True, cwd=tmp_path)
    from ddmp import shapes
    from ddmp.io.meshfile import save
    V, F = shapes.flanged_ring(8)
    save(tmp_path / "part.obj", V, F)
    run = subprocess.run([str(env / "bin" / "ddmp"), "denoise", "part.obj", "--preset", "cad-fast", "--iters", "2",
                          "--quiet", "-o", "out"], capture_output=True, text=True, cwd=tmp_path,
                         env={"PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1", "HOME": str(tmp_path),
                              # the kernels' cache of this machine: a library is found there by its
                              # source's hash, so the wheel's copy of the source is what is read
                              "DDMP_CACHE": str(cache_dir())})
    assert run.returncode == 0, run.stderr[-2000:]
    where = subprocess.run([str(py), "-c", "import ddmp; print(ddmp.__file__)"], capture_output=True, text=True,
                           cwd=tmp_path, check=True).stdout
    assert str(env) in where                                  # the wheel's copy ran, not the checkout's
    assert "base: cad-fast" in (tmp_path / "out" / "config.yaml").read_text()
    from ddmp.accel import propagation
    if propagation.compiled() is not None:                    # the wheel's kernel source found and loaded
        import json
        assert json.loads((tmp_path / "out" / "metrics.json").read_text())["propagation"] == "compiled"
