"""False hits per march: how often the march lands more than 1 px from the exact mirror hit.

    python bench/first_hit.py [--res 160x120] [--time-res 512x384] [--repeats 5] [-o bench/results]

For every built-in scene with a roughness key, at alpha 0 (a mirror: the exact reflection of a
pixel is one ray cast, `ssct_drjit.testing.mirror`), per march (`seed` as written, i.e.
first_hit=False; `seed` with the first-hit walk, the default; `hiz`) and filter:
- checkable pixels: traced, exact hit on screen, visible and away from depth edges;
- share within 1 px / more than 1 px away (false hits) / missed;
- relMSE of the reflection against the exact mirror image, glossy_albedo(pixel) x direct
  (bilinear) at the exact hit, over the checkable pixels, edge fade off;
- the warm frame time (median of `--repeats`) and its kernel time at `--time-res`.
Writes <out>/first_hit.csv and first_hit.md; all from one run on this machine.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from _common import RESULTS, parser
from ssct_drjit import use_variant
from ssct_drjit.base.timing import median_timings
from ssct_drjit.cli.args import res_type
from ssct_drjit.gbuffer.settings import GBufferSettings

TIMING_GBUFFER = GBufferSettings(direct_spp=1, albedo_spp=1)   # the timed frames: geometry and masks matter, not noise
MARCHES = {"growing as written": {"first_hit": False}, "growing (first hit)": {}, "hiz": {"march": "hiz"}}


def bilinear(img, u, v):
    """img (HxWxC) at continuous pixel coordinates (texel centres at i + 0.5), clamp-to-edge."""
    H, W = img.shape[:2]
    x, y = u - 0.5, v - 0.5
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = (x - x0)[..., None], (y - y0)[..., None]
    c = lambda yy, xx: img[np.clip(yy, 0, H - 1), np.clip(xx, 0, W - 1)]   # noqa: E731
    top = c(y0, x0) * (1 - fx) + c(y0, x0 + 1) * fx
    bot = c(y0 + 1, x0) * (1 - fx) + c(y0 + 1, x0 + 1) * fx
    return top * (1 - fy) + bot * fy


def main(argv=None):
    import pandas as pd
    ap = parser(__doc__, paragraph=True, res=(160, 120), repeats=5, output=str(RESULTS))
    ap.add_argument("--time-res", type=res_type, default=(512, 384), metavar="WxH",
                    help="resolution of the timed frames (512x384)")
    args = ap.parse_args(argv)
    mi = use_variant()
    from ssct_drjit.pipeline import CI_GBUFFER, FrameSpec, prepare_frame
    from ssct_drjit.prefilter import PREFILTERS
    from ssct_drjit.scenes import BUILTIN
    from ssct_drjit.testing.mirror import exact_mirror_hits, first_hit_stats
    from ssct_drjit.trace import TraceParams, trace
    res, time_res = f"{args.res[0]}x{args.res[1]}", f"{args.time_res[0]}x{args.time_res[1]}"
    rows = []
    for scene in [s for s in BUILTIN if BUILTIN[s].has_roughness_axis]:
        frame = prepare_frame(FrameSpec(scene, 0.0, args.res, gbuffer=CI_GBUFFER), with_reference=False)
        loaded, g = frame.loaded, frame.gbuffer
        gt = prepare_frame(FrameSpec(scene, 0.0, args.time_res, gbuffer=TIMING_GBUFFER),
                           with_reference=False).gbuffer
        exact = exact_mirror_hits(loaded, g, trace(g, TraceParams()).traced)
        m = exact.checkable
        want = (np.asarray(g.glossy_albedo, np.float64)[m]
                * bilinear(np.asarray(g.direct, np.float64), exact.u[m], exact.v[m]))
        for name, kw in MARCHES.items():
            for flt in PREFILTERS:
                p = TraceParams(filter=flt, edge_fade=0.0, **kw)
                r = trace(g, p)
                st = first_hit_stats(r, exact)
                got = np.asarray(r.reflection, np.float64)[m]
                relmse = float(np.mean((got - want) ** 2 / (want ** 2 + 0.01))) if m.any() else float("nan")
                pt = TraceParams(filter=flt, **kw)
                trace(gt, pt)
                warm = median_timings([trace(gt, pt).timings for _ in range(args.repeats)])
                rows.append({"scene": scene, "march": name, "filter": flt, "checkable": st["checkable"],
                             "within_1px": st["share_within"], "far": st["share_far"],
                             "missed": 1 - (st["hit"] / st["checkable"] if st["checkable"] else float("nan")),
                             "relmse_exact": relmse,
                             "frame_ms": 1e3 * warm["wall_s"], "kernel_ms": 1e3 * warm["kernel_exec_s"]})
                print(rows[-1], flush=True)
    df = pd.DataFrame(rows)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    df.to_csv(out / "first_hit.csv", index=False)
    lines = [f"`python bench/first_hit.py --res {res} --time-res {time_res} --repeats {args.repeats}`"
             f" ({mi.variant()}); accuracy at {res}, alpha 0; time at {time_res}", "",
             "| scene | march | filter | checkable px | within 1 px | > 1 px (false) | missed | relMSE vs exact mirror | frame ms (kernels) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['scene']} | {r['march']} | {r['filter']} | {r['checkable']} | {r['within_1px']:.4f} | "
                     f"{r['far']:.4f} | {r['missed']:.4f} | {r['relmse_exact']:.2e} | "
                     f"{r['frame_ms']:.1f} ({r['kernel_ms']:.1f}) |")
    (out / "first_hit.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
