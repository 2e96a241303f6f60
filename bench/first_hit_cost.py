"""The first-hit walk's cost at one frame: the warm 512x384 `spheres` MIP frame (alpha 0.1) with
the default march (first hit) and with the march as written, median of 5 warm frames, wall and
kernels; the outputs go to OUT.npz so two versions of the code can be compared bitwise.

    python bench/first_hit_cost.py OUT.npz
"""
import statistics
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import ssct_drjit  # noqa: E402

ssct_drjit.use_variant()
from ssct_drjit.pipeline import RUN_GBUFFER, FrameSpec, prepare_frame  # noqa: E402
from ssct_drjit.trace import TraceParams, trace  # noqa: E402

g = prepare_frame(FrameSpec("spheres", 0.1, (512, 384), gbuffer=RUN_GBUFFER), with_reference=False,
                  with_probe=False).gbuffer
out = {}
for name, p in (("first-hit", TraceParams()), ("written", TraceParams(first_hit=False))):
    trace(g, p)
    trace(g, p)
    ts = []
    for _ in range(5):
        r = trace(g, p)
        ts.append((r.timings["wall_s"], r.timings["kernel_exec_s"]))
    out[name] = r
    print(f"{name}: wall {1e3 * statistics.median(t[0] for t in ts):.1f} ms, "
          f"kernels {1e3 * statistics.median(t[1] for t in ts):.1f} ms", flush=True)
np.savez(sys.argv[1], **{f"{k}_{c}": getattr(v, c) for k, v in out.items() for c in ("reflection", "hit", "steps")})
