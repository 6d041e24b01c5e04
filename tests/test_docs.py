"""The examples of docs/extending.md run as written: a network and a loss term registered from
outside ddmp are fitted by ``ddmp.denoise``."""
import re
from pathlib import Path

import numpy as np
import pytest

import ddmp
from ddmp import shapes
from ddmp.method import networks, objective
from ddmp.noise import gaussian_noise

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "extending.md"


def examples() -> list:
    """The doc's Python blocks that register something (the others are fragments)."""
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    return [b for b in blocks if "register_" in b]


@pytest.fixture
def registered():
    found = examples()
    assert len(found) == 2, "docs/extending.md: a network and a loss-term example"
    for code in found:
        exec(compile(code, str(DOC), "exec"), {"__name__": "extending_example"})
    yield
    networks.unregister_network("residual")
    objective.unregister_term("centre")


def test_the_extending_examples_fit(registered):
    V, F = shapes.flanged_ring(8)
    noisy = (gaussian_noise(V, F, 0.2, seed=0), F)
    kw = dict(preset="cad", iterations=3, memory_check=False)
    paper = ddmp.denoise(noisy, **kw)
    mine = ddmp.denoise(noisy, architecture="residual", k_centre=0.5, **kw)
    assert "E_centre" in mine.history[0] and mine.history[0]["E_centre"] > 0
    assert mine.history[0]["loss"] != paper.history[0]["loss"]
    assert np.isfinite(mine.mesh.V).all() and not np.array_equal(mine.mesh.V, paper.mesh.V)
    assert mine.config.architecture == "residual" and mine.config.k_centre == 0.5


def test_the_readme_synopsis_names_every_command_and_option():
    """The README's "Use" block is the one synopsis: every subcommand and every long option of it
    appears there (batch may name denoise's shared options as a group)."""
    import argparse

    from ddmp.apps.cli import parser
    text = (ROOT / "README.md").read_text()
    use = text[text.index("## Use"):]
    block = use[use.index("```"):use.index("```", use.index("```") + 3)]
    sub = next(a for a in parser()._actions if isinstance(a, argparse._SubParsersAction))
    missing = []
    for name, p in sub.choices.items():
        line = re.search(rf"^ddmp {name}\b.*?(?=^ddmp |\Z)", block, re.S | re.M)
        if line is None:
            missing.append(name)
            continue
        shared = "every option of denoise" in line.group(0)
        for action in p._actions:
            if not action.option_strings or "--help" in action.option_strings:
                continue
            named = [o for o in action.option_strings
                     if re.search(rf"(?<![\w-]){re.escape(o)}(?![\w-])", line.group(0) if not shared else
                                  line.group(0) + block[block.index("ddmp denoise"):block.index("ddmp batch")])]
            if not named:
                missing.append(f"{name} {action.option_strings[-1]}")
    assert not missing, missing
