"""The cost of the cone variants (issue 26) against plain SSCT, frame by frame, in one run.

    python bench/cone_cost.py [--scenes spheres mirror-wall corridor] [--alpha 0.2]
                              [--res 512x384] [--repeats 5] [-o bench/results/cone_cost.md]

Per scene and pre-filter: the warm frame's median wall time of `trace` (upload, mask,
pre-filter, method kernel, readback: the whole call) of SSCT, ssct-bilateral,
ssct-coverage and ssct-subcones with 2, 4 and 8 sub-cones, their kernel time, the pre-filter's share and the
first call's compile time, and each variant's frame over SSCT's with the same pre-filter (the
issue's target: <= 2x at 512x384). Default parameters otherwise (growing march, first hit;
"as written": the sub-cones march as the seed writes it, `first_hit=False`, against SSCT's
default).
"""
from __future__ import annotations

import statistics

from _common import emit, parser
from ssct_drjit import use_variant

VARIANTS = [("ssct", {}), ("ssct-bilateral", {}), ("ssct-coverage", {}),
            *[(f"ssct-subcones-{k}", {"method": "ssct-subcones", "sub_cones": k}) for k in (2, 4, 8)],
            *[(f"ssct-subcones-{k} as written", {"method": "ssct-subcones", "sub_cones": k, "first_hit": False})
              for k in (3, 4)]]


def measure(scenes, alpha, res, repeats) -> list[dict]:
    from ssct_drjit.pipeline import RUN_GBUFFER, FrameSpec, prepare_frame
    from ssct_drjit.trace import TraceParams, timed_frames
    rows = []
    for scene in scenes:
        g = prepare_frame(FrameSpec(scene, alpha, res, gbuffer=RUN_GBUFFER), with_reference=False,
                          with_probe=False).gbuffer
        for flt in ("mip", "gaussian"):
            for name, kw in VARIANTS:
                p = TraceParams(filter=flt, **({"method": name} if not kw else kw))
                _, first, warm = timed_frames(g, p, warm=repeats)
                rows.append({"scene": scene, "filter": flt, "variant": name, "wall_s": warm["wall_s"],
                             "kernel_s": warm["kernel_exec_s"], "trace_kernel_s": warm["trace_kernel_s"],
                             "prefilter_s": warm["prefilter_s"], "first_compile_s": first["compile_s"],
                             "first_wall_s": first["wall_s"]})
    return rows


def table(rows) -> str:
    out = ["| scene | filter | variant | frame (ms, warm median) | kernels (ms) | method kernel (ms) | "
           "pre-filter (ms) | first call: compile (s) | frame / SSCT's |", "|---|---|---|---|---|---|---|---|---|"]
    base = {(r["scene"], r["filter"]): r["wall_s"] for r in rows if r["variant"] == "ssct"}
    for r in rows:
        out.append(f"| {r['scene']} | {r['filter']} | {r['variant']} | {r['wall_s'] * 1e3:.1f} | "
                   f"{r['kernel_s'] * 1e3:.1f} | {r['trace_kernel_s'] * 1e3:.1f} | {r['prefilter_s'] * 1e3:.1f} | "
                   f"{r['first_compile_s']:.2f} | {r['wall_s'] / base[(r['scene'], r['filter'])]:.2f} |")
    out.append("")
    for name, _ in VARIANTS[1:]:
        ratios = [r["wall_s"] / base[(r["scene"], r["filter"])] for r in rows if r["variant"] == name]
        out.append(f"- {name}: frame {statistics.median(ratios):.2f}x SSCT's (median; "
                   f"{min(ratios):.2f}-{max(ratios):.2f}x).")
    return "\n".join(out)


def main(argv=None):
    ap = parser(__doc__, res=(512, 384), repeats=5, output=None)
    ap.add_argument("--scenes", nargs="+", default=["spheres", "mirror-wall", "corridor"])
    ap.add_argument("--alpha", type=float, default=0.2)
    args = ap.parse_args(argv)
    use_variant()
    text = table(measure(args.scenes, args.alpha, args.res, args.repeats))
    emit("cone_cost", text, args.output, argv)


if __name__ == "__main__":
    main()
