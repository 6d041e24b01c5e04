"""The caching CPU allocator (ddmp.accel.allocator): a freed large block is reused
for the next allocation of its size, the cap holds, the peak stays that of the mode without it, and
a fit computes the same bits with it. Each case runs in a subprocess: the allocator is process-wide."""
import json
import os
import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt, /proc")


def run(script: str, cache: bool = True) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("DDMP_ALLOC_CACHE", "DDMP_MALLOC")}
    if not cache:
        env["DDMP_ALLOC_CACHE"] = "0"
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(script)], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_freed_block_is_reused_and_the_cap_holds():
    r = run("""
        import json, torch
        from ddmp.accel import allocator
        from ddmp.accel.process import release_freed_memory_promptly
        release_freed_memory_promptly()
        why = allocator.enable(cap=40 << 20)
        if why is not None:
            print(json.dumps({"why": why})); raise SystemExit
        a = torch.ones(4 << 20); p = a.data_ptr(); del a          # 16 MiB: kept
        b = torch.ones(4 << 20); same = b.data_ptr() == p         # the same block again
        s1 = allocator.stats()
        c = torch.ones(6 << 20); del c                            # 24 MiB: a miss (nothing kept), then kept
        s2 = allocator.stats()
        del b                                                     # 16 + 24 = 40 MiB kept
        s3 = allocator.stats()
        d = torch.ones(8 << 20)                                   # 32 MiB: a miss; frees kept blocks, largest first
        s4 = allocator.stats()
        small = torch.ones(1000)                                  # under 1 MiB: torch's allocator
        s5 = allocator.stats()
        freed = allocator.trim()
        after = allocator.stats()
        allocator.enable(cap=8 << 20)
        del d                                                     # 32 MiB > the 8 MiB cap: freed
        s6 = allocator.stats()
        allocator.enable(cap=40 << 20)                            # the high mark starts again (0 live)
        x = torch.ones(8 << 20); y = torch.ones(8 << 20)          # 2 x 32 MiB live: the mark is 64 MiB
        del x, y                                                  # one kept, the other over the cap: freed
        z = torch.ones(4 << 20)                                   # 16 MiB: a miss, but 32 + 16 <= 64 MiB,
        s7 = allocator.stats()                                    # so the kept block stays
        print(json.dumps({"same": same, "s1": s1, "s2": s2, "s3": s3, "s4": s4, "s5": s5, "freed": freed,
                          "after": after, "s6": s6, "s7": s7}))
    """)
    if "why" in r:
        pytest.skip(f"the allocator is not in place here: {r['why']}")
    assert r["same"] and r["s1"]["hits"] == 1 and r["s1"]["misses"] == 1
    assert r["s2"]["kept_bytes"] == 24 << 20
    assert r["s3"]["kept_bytes"] == 40 << 20
    # 32 MiB wanted, 40 kept, none live, the mark at 40 (16 + 24 once live): the 24 MiB block goes
    # (0 + 16 + 32 > 40), then the 16 MiB one (0 + 0 + 32 <= 40)
    assert r["s4"]["evicted"] == 2 and r["s4"]["kept_bytes"] == 0 and r["s4"]["misses"] == 3
    assert r["s5"] == r["s4"]
    assert r["freed"] == 0 and r["after"]["bytes"] == 32 << 20          # only d is ours now
    assert r["s6"]["kept_bytes"] == 0 and r["s6"]["bytes"] == 0
    assert r["s7"]["evicted"] == 2 and r["s7"]["kept_bytes"] == 32 << 20 and r["s7"]["bytes"] == 48 << 20


# First a pattern of sizes that come back, and one larger than all of them (the peak of the mode
# without the cache is that block), then a small low-memory fit.
PEAK_AND_FIT = """
    import hashlib, json, torch
    from ddmp import denoise, shapes
    from ddmp.accel import allocator
    from ddmp.noise import gaussian_noise
    from ddmp.accel.process import release_freed_memory_promptly
    release_freed_memory_promptly()
    allocator.enable()
    def hwm():
        return next(int(line.split()[1]) for line in open("/proc/self/status") if line.startswith("VmHWM")) / 1024
    base = hwm()
    for _ in range(3):
        for mib in (64, 96, 64, 32, 160, 32):
            t = torch.ones(mib << 18)
            del t
    rise = hwm() - base
    V, F = shapes.flanged_ring(40)
    r = denoise((gaussian_noise(V, F, 0.3, seed=0), F), preset="cad", iterations=3, recompute=True,
                saved_precision="bf16", fused_norm=True, memory_check=False)
    before = allocator.stats()
    t = torch.ones(4 << 20); del t                                # after the fit: nothing kept,
    t = torch.ones(4 << 20)                                       # so no block is reused
    print(json.dumps({"rise_mib": rise, "V": hashlib.sha256(r.mesh.V.tobytes()).hexdigest(),
                      "cache": r.metrics["alloc_cache"], "before": before, "after": allocator.stats()}))
"""


def test_the_same_peak_and_the_same_bits_as_without_it():
    on, off = run(PEAK_AND_FIT), run(PEAK_AND_FIT, cache=False)
    assert off["rise_mib"] >= 150                      # the 160 MiB block, touched
    assert abs(on["rise_mib"] - off["rise_mib"]) < 8, (on["rise_mib"], off["rise_mib"])
    assert on["V"] == off["V"]
    assert off["cache"] == "off"
    if on["cache"] == "off":
        pytest.skip("the allocator is not in place here")
    assert on["cache"]["hits"] > on["cache"]["misses"] > 0     # the fit's own: most large blocks were reused
    assert on["before"]["kept_bytes"] == 0                      # freed at the end of the fit
    assert on["after"]["kept_bytes"] == 0 and on["after"]["hits"] == on["before"]["hits"]


# A default-mode fit (no low-memory mode, glibc's own settings) large enough for blocks of 1 MiB:
# the 512-wide activations of 1,200 faces are 2.4 MiB
DEFAULT_FIT = """
    import hashlib, json
    from ddmp import denoise, shapes
    from ddmp.noise import gaussian_noise
    V, F = shapes.flanged_ring(40)
    r = denoise((gaussian_noise(V, F, 0.3, seed=0), F), preset="cad", iterations=3, memory_check=False)
    print(json.dumps({"V": hashlib.sha256(r.mesh.V.tobytes()).hexdigest(), "cache": r.metrics["alloc_cache"]}))
"""


def test_a_default_mode_fit_keeps_large_blocks_too_with_the_same_bits():
    on, off = run(DEFAULT_FIT), run(DEFAULT_FIT, cache=False)
    assert on["V"] == off["V"] and off["cache"] == "off"
    if on["cache"] == "off":
        pytest.skip("the allocator is not in place here")
    assert on["cache"]["hits"] > on["cache"]["misses"] > 0
