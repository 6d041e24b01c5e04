"""The memory model of a CPU fit: its expected peak, what the machine has left, and the refusal of
a fit that would not fit (before the kernel's out-of-memory kill ends it with no message)."""
from __future__ import annotations

from typing import Optional

from ..errors import InputError

#: Peak resident memory of a CPU fit, about ``BASE + per face x faces``, measured on this project's
#: machine: the default mode 0.81 / 1.72 / 3.06 GB at 5k / 20k / 50k faces (bench/results/results.md; 44 KB
#: per face between the two largest, rounded up to 45), the low-memory mode with the block inputs
#: in fp32 5.0 GB at 250k (bench/NOTES.md), and in 16 bits 1.05-11.4 GB over 50k-1M (bench/results/scale.md;
#: 10.7-10.9 KB per face between neighbouring sizes, rounded up). Above 50k faces the default mode is
#: extrapolated.
MEMORY_BASE = 0.6e9
MEMORY_PER_FACE = {"default": 45e3, "low_memory": 18e3, "low_memory_16bit": 11.5e3}
#: In the subgraph mode (``part_faces``) a step holds the largest part with its halo (the model
#: above); the whole mesh's inputs, its set-up and each round's output pass add about this much per
#: face of the whole mesh, by ``part_output`` (studies/subgraph/results/memory.md, the largest
#: rounded up). whole: the pass over the whole mesh, 2.0-6.0 KB over the default mode's estimate and
#: 8.1 KB over the low-memory mode's at 68k-274k faces; parts: one pass per part, the whole mesh's
#: inputs and graphs alone (a part's problem is built when its turn comes), -0.6 KB over the default
#: mode's estimate at 274k faces and 1.2-2.9 KB over the low-memory mode's at 274k-1.1M.
WHOLE_MESH_PER_FACE = {"whole": 9e3, "parts": 3e3}


def memory_mode(recompute: bool, saved_precision: str) -> str:
    if not recompute:
        return "default"
    return "low_memory_16bit" if saved_precision in ("fp16", "bf16") else "low_memory"


def estimated_peak_bytes(n_faces: int, recompute: bool = False, saved_precision: str = "fp32",
                         whole_faces: int = 0, part_output: str = "whole") -> float:
    """What a CPU fit of ``n_faces`` faces is expected to hold at its peak (see ``MEMORY_PER_FACE``);
    in the subgraph mode ``n_faces`` is the largest part's with its halo, ``whole_faces`` the
    mesh's and ``part_output`` the config's (see ``WHOLE_MESH_PER_FACE``)."""
    return (MEMORY_BASE + MEMORY_PER_FACE[memory_mode(recompute, saved_precision)] * n_faces
            + WHOLE_MESH_PER_FACE[part_output] * whole_faces)


def available_memory_bytes(meminfo: str = "/proc/meminfo", cgroup: str = "/sys/fs/cgroup") -> Optional[float]:
    """Memory a new allocation can still get: ``MemAvailable``, or less where a cgroup (v2) limit
    leaves less (a container); ``None`` where neither can be read (not Linux)."""
    found = []
    try:
        with open(meminfo) as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    found.append(float(line.split()[1]) * 1024)
    except (OSError, ValueError, IndexError):
        pass
    try:
        with open(f"{cgroup}/memory.max") as f:
            limit = f.read().strip()
        with open(f"{cgroup}/memory.current") as f:
            current = float(f.read().strip())
        if limit != "max":
            found.append(float(limit) - current)
    except (OSError, ValueError):
        pass
    return min(found) if found else None


def check_memory(name: str, n_faces: int, recompute: bool, saved_precision: str, whole_faces: int = 0,
                 part_output: str = "whole") -> None:
    """Refuse a CPU fit that cannot fit in the memory left, before it is killed for it part-way
    (the kernel's out-of-memory kill ends a process with no message). In the subgraph mode
    ``n_faces`` is the largest part's with its halo and ``whole_faces`` the mesh's."""
    available = available_memory_bytes()
    need = estimated_peak_bytes(n_faces, recompute, saved_precision, whole_faces, part_output)
    if available is None or need <= available:
        return
    gb = 1e9
    if not recompute:
        low = estimated_peak_bytes(n_faces, True, "bf16", whole_faces, part_output)
        hint = f"--low-memory needs about {low / gb:.1f} GB"
    else:
        hint = "this is the low-memory mode already: the mesh needs a machine with more memory"
    what = f"{whole_faces:,} faces in parts of up to {n_faces:,}" if whole_faces else f"{n_faces:,} faces"
    raise InputError(f"{name}: {what} need about {need / gb:.1f} GB in this mode and "
                     f"{available / gb:.1f} GB are available; {hint} (--no-memory-check tries anyway)")


def out_of_memory_hint(recompute: bool) -> str:
    """What to try when a fit ran out of memory, with or without recomputation."""
    if not recompute:
        return "--low-memory (recompute: true with 16-bit saved activations) needs about a quarter of the memory"
    return "activations are recomputed already (recompute: true): the mesh needs a machine with more memory"
