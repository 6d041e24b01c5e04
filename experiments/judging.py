"""How a row is judged against the paper: the tolerance, the quality preset's rule, seed medians.

* A full-length DDMP row is ``ok`` where its AAD (the median of its seeds, where other seeds were
  fitted) is at most the paper's plus :data:`TOLERANCE` (0.3 deg on the paper's own inputs, 0.6
  on inputs synthesized here), else ``miss``; an AHD above :data:`AHD_FLAG` times the paper's is
  flagged, not failed.
* The quality preset ``beats`` the paper where its median is at most the paper's value.
"""
from __future__ import annotations

import numpy as np

from . import rows

TOLERANCE = {"exact": 0.3, "synthesized": 0.6}
AHD_FLAG = 1.2


def beats(median: float, paper: float) -> bool:
    """The judgement of the quality preset: the median at most the paper's value, at the paper's
    two decimals (so that a median of 1.2000000000000002 ties 1.20)."""
    return round(median, 2) <= paper


def within_tolerance(aad: float, paper: float, input_kind: str) -> bool:
    """A DDMP row's judgement: ``aad`` (its seed median where there is one) at most paper + tolerance."""
    return aad - paper <= TOLERANCE[input_kind]


def ahd_high(ahd: float, paper: float) -> bool:
    return ahd > AHD_FLAG * paper


def spread(values) -> dict:
    """``{"median", "min", "max"}`` of a row's seeds."""
    v = sorted(values)
    return {"median": float(np.median(v)), "min": v[0], "max": v[-1]}


def quality_column(cfg: dict, paper_aad: float) -> dict:
    """The quality preset on a table row, where it was fitted: the median of its seeds, their
    range, and whether it beats the paper."""
    found = rows.preset_aads(cfg)
    if found is None:
        return {}
    if not found:
        return {"hq_status": "not run"}
    s = spread(found.values())
    return {"hq_seeds": " ".join(map(str, sorted(found))), "hq_median_aad_deg": s["median"],
            "hq_min_aad_deg": s["min"], "hq_max_aad_deg": s["max"],
            "hq_status": ("met" if beats(s["median"], paper_aad) else "missed")
            + ("" if len(found) > 1 else ", 1 seed of 2")}
