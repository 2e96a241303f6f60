"""The first-hit walk's cost at one frame: the warm 512x384 `spheres` MIP frame (alpha 0.1) with
the default march (first hit) and with the march as written, median of 5 warm frames, wall and
kernels; the outputs go to OUT.npz so two versions of the code can be compared bitwise.

    python bench/first_hit_cost.py OUT.npz
"""
import sys
if len(sys.argv) != 2 or sys.argv[1].startswith("-") or not sys.argv[1].endswith(".npz"):
    sys.exit(__doc__.strip() if len(sys.argv) > 1 and sys.argv[1] in ("-h", "--help") else "usage: first_hit_cost.py OUT.npz")

import numpy as np

import _common  # noqa: F401  (the repository on sys.path)
import ssct_drjit

ssct_drjit.use_variant()
from ssct_drjit.base.timing import median_timings  # noqa: E402
from ssct_drjit.pipeline import RUN_GBUFFER, FrameSpec, prepare_frame  # noqa: E402
from ssct_drjit.trace import TraceParams, trace  # noqa: E402

g = prepare_frame(FrameSpec("spheres", 0.1, (512, 384), gbuffer=RUN_GBUFFER), with_reference=False,
                  with_probe=False).gbuffer
out = {}
for name, p in (("first-hit", TraceParams()), ("written", TraceParams(first_hit=False))):
    trace(g, p)
    trace(g, p)
    runs = [trace(g, p) for _ in range(5)]
    out[name] = runs[-1]
    m = median_timings([r.timings for r in runs])
    print(f"{name}: wall {1e3 * m['wall_s']:.1f} ms, kernels {1e3 * m['kernel_exec_s']:.1f} ms", flush=True)
np.savez(sys.argv[1], **{f"{k}_{c}": getattr(v, c) for k, v in out.items() for c in ("reflection", "hit", "steps")})
