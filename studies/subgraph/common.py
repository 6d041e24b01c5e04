"""What the study's commands share: the mesh's Table row, a curve read at a wall time."""
from __future__ import annotations

from experiments import rows


def row(mesh: str) -> dict:
    found = [c for c in rows.configs(1, mesh, "ddmp")] or [c for c in rows.configs(3, mesh, "ddmp")]
    if not found:
        raise SystemExit(f"studies.subgraph: no Table 1 or 3 DDMP row for '{mesh}'")
    return found[0]


def at(samples: list, wall: float):
    """The AAD of the last sample at or before ``wall`` seconds (``None`` before the first)."""
    seen = [s for s in samples if s["wall_s"] <= wall]
    return seen[-1]["aad_deg"] if seen else None
