"""float32 against float64 (issue 6): trace every built-in scene in both precisions and report
how far the outputs move.

    python bench/precision.py [--res 128x96] [--spp 8]

For every built-in scene (GGX alpha 0.1 where the scene has roughness keys; `roughness-map`
keeps its stripes) and both pre-filters, `trace` runs with TraceParams(precision='float32')
and 'float64' (Dr.Jit Float64 / Array3f64 kernels and a float64 pre-filter, see
ssct_drjit/base/jit_types.py) on the same GBuffer, and `ssct_drjit.base.precision.compare` gives:
hit-mask differences (count, share of traced pixels), the largest and 99th-percentile
relative reflection difference on pixels that hit in both (|a - b| / max(|b|, 1e-3 x the
frame's largest float64 reflection), per channel, max over channels; b = the float64
reflection before its float32 cast), the largest hit-position difference (level-0 pixels)
and the number of pixels whose step count differs. Plus the stress case "depth ranges from
1e-4 to 1e6 in one frame" (tests/stress/test_stress.py's case, tests/synthetic.py
`depth_range`, at its own 16x12 and at --res).
GBuffers: direct and albedo `--spp` samples (the differences measured do not depend on noise).
"""
from __future__ import annotations

import sys

from _common import ROOT, parser
import ssct_drjit

mi = ssct_drjit.use_variant()

from ssct_drjit.gbuffer.settings import GBufferSettings  # noqa: E402
from ssct_drjit.pipeline import FrameSpec, prepare_frame  # noqa: E402
from ssct_drjit.base.precision import REL_FLOOR, compare  # noqa: E402
from ssct_drjit.prefilter import PREFILTERS  # noqa: E402
from ssct_drjit.scenes import BUILTIN  # noqa: E402
from ssct_drjit.trace import TraceParams, trace  # noqa: E402

sys.path.insert(0, str(ROOT / "tests"))         # tests/synthetic.py
from synthetic import depth_range  # noqa: E402

ROUGHNESS = 0.1


def row(label, flt, c):
    return (f"| {label} | {flt} | {c['traced']} | {c['hit_diff']} ({100 * c['hit_diff_share']:.2f}%) | "
            f"{c['both']} | {c['max_rel']:.2e} | {c['p99_rel']:.2e} | {c['max_duv_px']:.2e} | {c['steps_diff']} |")


def main(argv=None):
    ap = parser(__doc__, res=(128, 96))
    ap.add_argument("--spp", type=int, default=8, help="direct and albedo samples of the GBuffers")
    a = ap.parse_args(argv)
    W, H = a.res
    gbuffer = GBufferSettings(direct_spp=a.spp, albedo_spp=a.spp)
    frames = []
    for name, spec in BUILTIN.items():
        rough = ROUGHNESS if spec.has_roughness_axis else None
        frames.append((f"{name}" + (f" a={ROUGHNESS}" if rough else ""),
                       prepare_frame(FrameSpec(name, rough, (W, H), gbuffer=gbuffer), with_reference=False).gbuffer))
    frames.append(("depth 1e-4..1e6 (stress, 16x12)", depth_range()))
    frames.append((f"depth 1e-4..1e6 (stress recipe, {W}x{H})", depth_range(W, H)))

    print(f"res {W}x{H}, spp {a.spp}, variant {mi.variant()}, floor {REL_FLOOR:g} x max radiance")
    print("| frame | filter | traced px | hit-mask diff | both hit | max rel | p99 rel | max hit-pos diff (px) | steps diff |")
    print("|---|---|---|---|---|---|---|---|---|")
    worst = {"max_rel": 0.0, "hit_diff_share": 0.0, "max_duv_px": 0.0}
    for label, g in frames:
        for flt in PREFILTERS:
            r32 = trace(g, TraceParams(filter=flt))
            r64 = trace(g, TraceParams(filter=flt, precision="float64"))
            c = compare(r32, r64)
            for k in worst:
                worst[k] = max(worst[k], c[k])
            print(row(label, flt, c), flush=True)
    print(f"worst: max rel {worst['max_rel']:.2e}, hit-mask diff {100 * worst['hit_diff_share']:.2f}% "
          f"of traced, hit position {worst['max_duv_px']:.2e} px")


if __name__ == "__main__":
    main()
