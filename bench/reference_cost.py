"""What a glossy reference costs to reach its noise target, per estimator, and where its noise
comes from.

    python bench/reference_cost.py [--scenes spheres veach-plates] [--alpha 0.5] [--res 256x192]
                                   [--target 0.03] [--spp-max 16384] [--fixed-spp 256] [-o bench/results]

Per scene, at GGX alpha `--alpha`, for each estimator of the direct light at the glossy ray's
hit (`ReferenceParams.estimator`: 'direct', Mitsuba's with one emitter chosen at random, twice
per lobe sample; 'split', every emitter sampled once):
- **to the target**: `ssct reference`'s adaptive render from scratch (the sweep's settings but
  `--target` and `--spp-max`; no context image): wall seconds, mean spp, the noise reached, and
  'direct''s seconds over each estimator's (the speed-up at equal noise);
- **at fixed spp** (`--fixed-spp`, every glossy pixel, no adaptation) with 1, 2, 4 and 8 calls of
  `direct` per lobe sample (`direct_samples`), and 'split' once: noise and seconds, and the time the same noise
  would need at the target (noise^2 x seconds / target^2). The noise left as `direct_samples`
  grows is the lobe's (which surface the glossy ray hits); what it removes is the light
  estimate's at that surface: noise^2 = lobe + light / direct_samples, fitted by least squares.
Writes <out>/reference_cost.md and .json, with the machine and its load.
"""
from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from _common import RESULTS, ROOT, cpu, header, parser, write


class TimeLimit(Exception):
    """A to-the-target render ran past --time-limit."""


def measure(scene: str, alpha: float, res, target: float, spp_max: int, fixed_spp: int,
            time_limit: float | None = None) -> dict:
    import numpy as np
    from ssct_drjit.base.timing import timed
    from ssct_drjit.gbuffer import render_gbuffer
    from ssct_drjit.pipeline import REFERENCE_GBUFFER, SWEEP_REFERENCE
    from ssct_drjit.reference import ReferenceParams
    from ssct_drjit.reference.params import ESTIMATORS
    from ssct_drjit.reference.render import render_reference
    from ssct_drjit.scenes import load_scene
    from dataclasses import replace
    loaded = load_scene(scene, {}, None if scene.endswith(".xml") else alpha)
    g = render_gbuffer(loaded, *res, direct_spp=REFERENCE_GBUFFER.direct_spp, albedo_spp=REFERENCE_GBUFFER.albedo_spp)
    adaptive = {}
    for est in ESTIMATORS:
        base = replace(SWEEP_REFERENCE, target_rel_error=target, spp_max=spp_max, full_spp=0, estimator=est,
                       direct_samples=2 if est == "direct" else 1)
        render_reference(loaded, g, replace(base, spp_max=base.spp_batch * base.min_batches))   # compile
        t0 = time.perf_counter()
        last = {}

        def progress(spp, rel):
            last.update(spp=spp, rel=rel)
            if time_limit and time.perf_counter() - t0 > time_limit:
                raise TimeLimit
        try:
            ref = render_reference(loaded, g, base, progress=progress)
            adaptive[est] = {"s": time.perf_counter() - t0, "spp_mean": ref.info["spp_mean"], "spp_max": ref.info["spp"],
                             "noise": ref.info["noise_level"], "converged": ref.info["converged"],
                             "glossy_pixels": ref.info["glossy_pixels"], "direct_samples": base.direct_samples}
        except TimeLimit:       # stopped at the time limit: where it stood
            adaptive[est] = {"s": time.perf_counter() - t0, "spp_mean": float(last["spp"]), "spp_max": None,
                             "noise": last["rel"], "converged": False, "stopped": f"time limit {time_limit:.0f} s",
                             "glossy_pixels": int(g.glossy_mask.sum()), "direct_samples": base.direct_samples}
    fixed = []
    for est, k in [("direct", 1), ("direct", 2), ("direct", 4), ("direct", 8), ("split", 1)]:
        p = ReferenceParams(target_rel_error=1e-9, spp_max=fixed_spp, spp_batch=64, min_batches=2,
                            adaptive=False, full_spp=0, direct_samples=k, estimator=est)
        render_reference(loaded, g, replace(p, spp_max=128))       # compile
        t = timed(lambda: render_reference(loaded, g, p), kernels=False)
        r, s = t.result, t.wall_s
        n = r.info["noise_level"]
        fixed.append({"estimator": est, "direct_samples": k, "noise": n, "s": s, "to_target_s": s * (n / target) ** 2})
    direct = [f for f in fixed if f["estimator"] == "direct"]
    A = np.array([[1.0, 1.0 / f["direct_samples"]] for f in direct])
    lobe, light = np.linalg.lstsq(A, np.array([f["noise"] ** 2 for f in direct]), rcond=None)[0]
    return {"scene": Path(scene).stem if scene.endswith(".xml") else scene,
            "alpha": "scene's" if scene.endswith(".xml") else alpha, "res": list(res), "adaptive": adaptive, "fixed": fixed,
            "fit": {"lobe_var": float(lobe), "light_var": float(light)}}


def main(argv=None) -> int:
    ap = parser(__doc__, output=RESULTS, output_type=Path)
    ap.add_argument("--scenes", nargs="+", default=["spheres", "veach-plates"],
                    help="built-in names or Mitsuba .xml files (these at their own roughness)")
    ap.add_argument("--alpha", type=float, default=0.5)
    ap.add_argument("--res", default="256x192")
    ap.add_argument("--target", type=float, default=0.03)
    ap.add_argument("--spp-max", type=int, default=16384)
    ap.add_argument("--fixed-spp", type=int, default=256)
    ap.add_argument("--time-limit", type=float, default=None,
                    help="stop a to-the-target render after this many seconds (reported as not converged)")
    a = ap.parse_args(argv)
    import ssct_drjit
    ssct_drjit.use_variant()
    import drjit as dr
    from ssct_drjit.base.timing import load_1min
    res = tuple(int(x) for x in a.res.split("x"))
    load0 = load_1min()
    rows = [measure(s, a.alpha, res, a.target, a.spp_max, a.fixed_spp, a.time_limit) for s in a.scenes]
    md = [header("reference_cost", argv or sys.argv[1:], load0, load_1min(), cores=f", {dr.thread_count()} Dr.Jit threads")
          + ". Today's estimator: one lobe sample, "
          "then `direct_samples` calls of Mitsuba's `direct` at the surface it hits.", "",
          f"**To the target** ({a.target} noise, adaptive, the sweep's settings, cap {a.spp_max} spp, no context image); "
          "'direct': today's before this bench (2 calls of Mitsuba's `direct` per lobe sample), 'split': every "
          "emitter sampled once per lobe sample:", "",
          "| scene | alpha | res | glossy px | estimator | seconds | mean spp | max spp | noise | converged | speed-up |",
          "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        for est, d in r["adaptive"].items():
            up = r["adaptive"]["direct"]["s"] / d["s"]
            up = f"{up:.1f}x" if r["adaptive"]["direct"]["converged"] else f">= {up:.1f}x"
            md.append(f"| {r['scene']} | {r['alpha']} | {a.res} | {d['glossy_pixels']} | {est} | {d['s']:.1f} | "
                      f"{d['spp_mean']:.0f} | {d['spp_max'] or '-'} | {d['noise']:.4f} | "
                      f"{d['converged'] if 'stopped' not in d else 'no (' + d['stopped'] + ')'} | {up} |")
    md += ["", f"**At {a.fixed_spp} spp** per glossy pixel (no adaptation): noise, seconds, and the seconds that noise "
           f"would need to reach {a.target} (noise^2 x seconds / target^2):", "",
           "| scene | estimator | direct_samples | noise | seconds | to the target (s) |", "|---|---|---|---|---|---|"]
    for r in rows:
        for f in r["fixed"]:
            md.append(f"| {r['scene']} | {f['estimator']} | {f['direct_samples']} | {f['noise']:.4f} | {f['s']:.2f} | "
                      f"{f['to_target_s']:.1f} |")
    md += ["", "The 'direct' noise^2 split (least squares, noise^2 = lobe + light / direct_samples, at the fixed spp): "
           + "; ".join(f"{r['scene']}: lobe {r['fit']['lobe_var']:.2e}, light {r['fit']['light_var']:.2e} (the light's "
                       f"{r['fit']['light_var'] / 2 / max(r['fit']['lobe_var'] + r['fit']['light_var'] / 2, 1e-30):.0%} of "
                       "the noise^2 at direct_samples 2)" for r in rows) + "."]
    md[0] = md[0].replace(str(ROOT.parent) + os.sep, "../")         # no path of this machine on the page
    write(a.output, "reference_cost.md", "\n".join(md) + "\n")
    (a.output / "reference_cost.json").write_text(json.dumps({"rows": rows, "load_before": load0}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
