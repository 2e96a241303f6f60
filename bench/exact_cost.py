"""What the error budget's exact integral (R2) costs: today's stratified runs of
`budget.EXACT_RAYS` rays against the independent 64-ray runs it replaced, side by side on the
same frames, at the stop rule (noise floor <= EXACT_NOISE_SHARE x the cone part) and at equal
noise (the new runs continued until their noise floor is the old one's).

    python bench/exact_cost.py [--res 256x192] [-o bench/results/exact_cost.md]

Per frame: runs, rays per pixel, seconds and the relMSE noise floor over glossy pixels of each
scheme; the ratios are old / new in seconds. The frames are built-in scenes at two roughnesses
with the sweeps' GBuffer samples (bench/configs/filters.toml).
"""
from __future__ import annotations

import os
import sys
import time
from dataclasses import replace

from _common import emit, parser
from ssct_drjit import use_variant

SCENES = ("spheres", "cbox-glossy", "corridor", "mirror-wall", "occluders", "gallery")
ALPHAS = (0.05, 0.2)
OLD = dict(rays=64, sampling="random", max_runs=32, min_runs=4, adaptive=False)     # R2 before issue 38


def measure(res, scenes=SCENES, alphas=ALPHAS) -> list[dict]:
    import numpy as np

    from ssct_drjit.measure import budget as B
    from ssct_drjit.gbuffer.settings import GBufferSettings
    from ssct_drjit.measure.metrics import relmse
    from ssct_drjit.pipeline import FrameSpec, prepare_frame
    from ssct_drjit.trace import TraceParams
    from ssct_drjit.trace.params import FILTERS
    rows = []
    for scene in scenes:
        for alpha in alphas:
            spec = FrameSpec(scene, alpha, res, gbuffer=GBufferSettings(direct_spp=64, albedo_spp=64))
            g = prepare_frame(spec, with_reference=False, with_probe=False).gbuffer
            mask = g.glossy_mask
            base = replace(B.exact_params(TraceParams()), method="ssct", rays=1, ray_sampling="random")
            cones = [B.cone_rung(g, replace(base, filter=f)) for f in FILTERS]
            row = {"scene": scene, "alpha": alpha}
            for name, kw in (("old", OLD), ("new", {})):
                ex = B.exact_integral(g, TraceParams(), cones=cones, mask=mask, **kw)
                row.update({f"{name}_runs": ex.runs, f"{name}_rays": ex.rays_traced / max(int(mask.sum()), 1),
                            f"{name}_s": ex.seconds,
                            f"{name}_floor": B.noise_floor(ex.variance, ex.radiance, mask)})
                if name == "old":
                    cone = min(relmse(c, ex.radiance, mask)[0] for c in cones)
                    old = ex
            row["cone"] = cone
            # the new scheme at the old one's noise: continue until its floor is <= the old floor
            eq = B.exact_integral(g, TraceParams(), cones=cones, mask=mask,
                                  noise_share=row["old_floor"] / max(cone, 1e-30))
            row.update({"eq_runs": eq.runs, "eq_rays": eq.rays_traced / max(int(mask.sum()), 1), "eq_s": eq.seconds,
                        "eq_floor": B.noise_floor(eq.variance, eq.radiance, mask)})
            # the two R2 agree within their noise (the same integral)
            z2 = ((old.radiance - eq.radiance) ** 2 / (old.variance + eq.variance + 1e-12)).mean(-1)[mask]
            row["z2"] = float(np.mean(z2))
            rows.append(row)
            print(f"{scene} a={alpha}: old {row['old_runs']}x64 {row['old_s']:.1f} s, new "
                  f"{row['new_runs']}x{B.EXACT_RAYS} {row['new_s']:.1f} s, equal noise {row['eq_runs']} runs "
                  f"{row['eq_s']:.1f} s", file=sys.stderr, flush=True)
    return rows


def table(rows, res, load) -> str:
    from ssct_drjit.measure import budget as B
    head = ["scene", "alpha", "cone part", "old rays", "old s", "old floor", "new rays", "new s", "new floor",
            "old / new rays", "equal noise: new rays", "s", "old / new rays", "mean z^2 old vs new"]
    out = [f"R2 at {res[0]}x{res[1]}: old = independent runs of 64 rays, 4 runs for every pixel; new = "
           f"`budget.exact_integral` ({B.EXACT_SAMPLING} runs of {B.EXACT_RAYS} rays, {B.EXACT_MIN_RUNS} for "
           "every pixel, then runs where they lower the noise floor most). Stop rule: noise floor <= "
           f"{B.EXACT_NOISE_SHARE} x the cone part (the smaller pre-filter's R3 against R2). Rays: traced per "
           "glossy pixel (the cost that does not depend on the machine's load); seconds: wall clock of R2. "
           f"Load before the run: {load}.", "",
           "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    tot = {k: 0.0 for k in ("old_rays", "new_rays", "eq_rays", "old_s", "new_s", "eq_s")}
    for r in rows:
        for k in tot:
            tot[k] += r[k]
        out.append("| " + " | ".join([
            r["scene"], f"{r['alpha']:g}", f"{r['cone']:.3g}", f"{r['old_rays']:.0f}", f"{r['old_s']:.1f}",
            f"{r['old_floor']:.2g}", f"{r['new_rays']:.0f}", f"{r['new_s']:.1f}", f"{r['new_floor']:.2g}",
            f"{r['old_rays'] / r['new_rays']:.1f}", f"{r['eq_rays']:.0f}", f"{r['eq_s']:.1f}",
            f"{r['old_rays'] / r['eq_rays']:.1f}", f"{r['z2']:.2f}"]) + " |")
    ratios = [r["old_rays"] / r["eq_rays"] for r in rows]
    out += ["", f"Over these frames: {tot['old_rays'] / tot['new_rays']:.1f}x fewer rays at the stop rule "
            f"({tot['old_s'] / tot['new_s']:.1f}x in seconds), {tot['old_rays'] / tot['eq_rays']:.1f}x fewer at the "
            f"old noise ({tot['old_s'] / tot['eq_s']:.1f}x in seconds; per frame {min(ratios):.1f}-{max(ratios):.1f}x). "
            "Mean z^2 is above 1 because the new R2's per-pixel variances come from two runs (one degree "
            "of freedom: z is heavy-tailed); with enough runs the two agree (below)."]
    return "\n".join(out)


def main(argv=None):
    ap = parser(__doc__, output=None)
    ap.add_argument("--res", default="256x192")
    ap.add_argument("--scenes", default=",".join(SCENES))
    args = ap.parse_args(argv)
    res = tuple(int(v) for v in args.res.lower().split("x"))
    use_variant()
    load = "load average " + ", ".join(f"{v:.2f}" for v in os.getloadavg()) + f" on {os.cpu_count()} cores"
    t0 = time.perf_counter()
    text = table(measure(res, tuple(args.scenes.split(","))), res, load)
    text += f"\n\nWall time {time.perf_counter() - t0:.0f} s (GBuffers included)."
    emit("exact_cost", text, args.output, argv)


if __name__ == "__main__":
    main()
