"""What the second depth layer and the edge-aware depth filter cost per frame, at 512x384.

    python bench/layers_time.py [--scenes spheres cbox-glossy ...] [--res 512x384] [--repeats 7]
                                [-o bench/results/layers]

Per scene: one GBuffer with both layers (Mitsuba; layer 1's ray casts and `direct` timed
apart), then for each pre-filter the four configurations (1 / 2 layers x plain / edge depth)
traced once (first call: recording + compile) and `repeats` more times, the configurations
interleaved round by round so that drift of the machine hits all of them alike. Reported per
configuration: the warm frames' median wall time and its split (upload, mask, pre-filter,
march+refine+shade, readback, other host; kernels), the first call's compile time, and the
ratio of the warm wall and kernel times to the same filter's 1-layer plain frame measured in
this run. Writes <out>/time.md and time.json. No timed asserts: the figures are this
machine's, from this one run.
"""
from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

from _common import parser, write
from ssct_drjit.base.timing import interleaved, median_timings

CONFIGS = ((1, "plain"), (1, "edge"), (2, "plain"), (2, "edge"))
STAGES = ("upload_s", "mask_s", "prefilter_s", "trace_s", "readback_s", "host_other_s")


def measure(scenes, res, repeats: int, progress=print) -> dict:
    from ssct_drjit.pipeline import CI_GBUFFER, FrameSpec, prepare_frame
    from ssct_drjit.prefilter import PREFILTERS
    from ssct_drjit.trace import TraceParams, trace
    settings = replace(CI_GBUFFER, layers=2)
    rows, gbuffers = [], []
    for scene in scenes:
        frame = prepare_frame(FrameSpec(scene, None, tuple(res), gbuffer=settings), with_reference=False)
        g = frame.gbuffer
        gbuffers.append({"scene": scene, "width": res[0], "height": res[1],
                         "gbuffer_wall_s": frame.gbuffer_s - frame.scene_s,      # the render, not the scene load
                         "layer0_render_s": g.meta["render_s"], "layer1_s": g.meta["layer1_s"],
                         "direct_spp": settings.direct_spp})
        for flt in PREFILTERS:
            params = {c: TraceParams(filter=flt, layers=c[0], depth_filter=c[1]) for c in CONFIGS}
            first, warm = interleaved({c: (lambda p=p: trace(g, p).timings) for c, p in params.items()}, repeats)
            for c in CONFIGS:
                m = median_timings(warm[c])
                med = {k: m[k] for k in ("wall_s", "kernel_exec_s", *STAGES)}
                rows.append({"scene": scene, "filter": flt, "layers": c[0], "depth_filter": c[1],
                             "traced_pixels": first[c]["traced_pixels"],
                             "first_wall_s": first[c]["wall_s"], "first_compile_s": first[c]["compile_s"],
                             **{f"warm_{k}": v for k, v in med.items()}})
            progress(f"{scene} {flt}: " + ", ".join(
                f"{c[0]}L {c[1]} {1e3 * r['warm_wall_s']:.1f} ms" for c, r in zip(CONFIGS, rows[-4:])))
    return {"res": list(res), "repeats": repeats, "frames": rows, "gbuffers": gbuffers}


def table(res: dict) -> str:
    ms = lambda s: f"{1e3 * s:.1f}"     # noqa: E731
    out = [f"Frames at {res['res'][0]}x{res['res'][1]}, warm medians of {res['repeats']} interleaved "
           "rounds (ms); ratios against the same scene and filter's 1-layer plain frame of this run.", "",
           "| scene | filter | layers | depth | first call (compile) | warm wall | upload | mask | pre-filter | "
           "march+refine+shade | readback | other host | kernels | wall / 1L plain | kernels / 1L plain |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    base = {(r["scene"], r["filter"]): r for r in res["frames"] if r["layers"] == 1 and r["depth_filter"] == "plain"}
    for r in res["frames"]:
        b = base[(r["scene"], r["filter"])]
        out.append(f"| {r['scene']} | {r['filter']} | {r['layers']} | {r['depth_filter']} | "
                   f"{ms(r['first_wall_s'])} ({ms(r['first_compile_s'])}) | {ms(r['warm_wall_s'])} | "
                   + " | ".join(ms(r[f"warm_{k}"]) for k in STAGES) + f" | {ms(r['warm_kernel_exec_s'])} | "
                   f"{r['warm_wall_s'] / b['warm_wall_s']:.2f} | "
                   f"{r['warm_kernel_exec_s'] / max(b['warm_kernel_exec_s'], 1e-12):.2f} |")
    out += ["", "| scene | GBuffer with 2 layers (wall) | of which layer 0 (Mitsuba aov + ssct_gbuffer) | "
            f"layer 1 (ray casts + direct, {res['gbuffers'][0]['direct_spp']} spp) |", "|---|---|---|---|"]
    for g in res["gbuffers"]:
        out.append(f"| {g['scene']} | {g['gbuffer_wall_s']:.2f} s | {g['layer0_render_s']:.2f} s | "
                   f"{g['layer1_s']:.2f} s |")
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    ap = parser(__doc__, res=(512, 384), repeats=7, output="bench/results/layers")
    ap.add_argument("--scenes", nargs="+", default=["spheres", "cbox-glossy", "veach-plates", "mirror-wall"])
    a = ap.parse_args(argv)
    res = measure(a.scenes, a.res, a.repeats)
    write(a.output, "time.md", table(res))
    (Path(a.output) / "time.json").write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
