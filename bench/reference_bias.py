"""Do the reference's estimators and samplers agree? The glossy radiance summed over a frame,
with its standard error, for each (estimator, sampler) and seed.

    python bench/reference_bias.py [--scene veach-plates] [--alpha 0.5] [--res 64x48] [--spp 2048]
                                   [-o bench/results]

Every glossy pixel gets `--spp` samples (no adaptation), in batches of 64. z: each sum against
the mean of the 'split' sums (each estimator's standard error and that mean's, added in
quadrature). Writes <out>/reference_bias.md and .json, with the machine and its load.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from _common import RESULTS, header, parser, write

RUNS = [("direct", "ldsampler", 3), ("direct", "ldsampler", 7), ("direct", "ldsampler", 8),
        ("direct", "independent", 5), ("direct", "independent", 6),
        ("split", "ldsampler", 1), ("split", "independent", 5)]


def main(argv=None) -> int:
    ap = parser(__doc__, output=RESULTS, output_type=Path)
    ap.add_argument("--scene", default="veach-plates")
    ap.add_argument("--alpha", type=float, default=0.5)
    ap.add_argument("--res", default="64x48")
    ap.add_argument("--spp", type=int, default=2048)
    a = ap.parse_args(argv)
    import numpy as np
    import ssct_drjit
    ssct_drjit.use_variant()
    from ssct_drjit.base.timing import load_1min
    from ssct_drjit.gbuffer import render_gbuffer
    from ssct_drjit.reference import ReferenceParams
    from ssct_drjit.reference.render import render_reference
    from ssct_drjit.scenes import load_scene
    res = tuple(int(x) for x in a.res.split("x"))
    load0 = load_1min()
    t0 = time.time()
    loaded = load_scene(a.scene, {}, a.alpha)
    g = render_gbuffer(loaded, *res, direct_spp=1, albedo_spp=16)
    rows = []
    for est, sampler, seed in RUNS:
        p = ReferenceParams(target_rel_error=1e-9, spp_max=a.spp, spp_batch=64, min_batches=2, adaptive=False,
                            full_spp=0, estimator=est, sampler=sampler, seed=seed,
                            direct_samples=2 if est == "direct" else 1)
        r = render_reference(loaded, g, p)
        lum = r.radiance[r.glossy].mean(-1)
        rows.append({"estimator": est, "sampler": sampler, "seed": seed, "sum": float(lum.sum()),
                     "se": float(np.sqrt(r.variance[r.glossy].mean(-1).sum()))})
    split = [r for r in rows if r["estimator"] == "split"]
    mean = float(np.mean([r["sum"] for r in split]))
    mean_se = float(np.sqrt(sum(r["se"] ** 2 for r in split)) / len(split))
    for r in rows:
        r["z"] = (r["sum"] - mean) / float(np.hypot(r["se"], mean_se))
    md = [header("reference_bias", argv or sys.argv[1:], load0, load_1min())
          + f"; {time.time() - t0:.0f} s. {a.scene} at alpha {a.alpha}, {a.res}, "
          f"{a.spp} spp per glossy pixel ({int(g.glossy_mask.sum())} px); 'direct' with 2 calls per lobe sample "
          "(the old default), 'split' with 1.", "",
          "| estimator | sampler | seed | glossy radiance sum (mean of R, G, B) | standard error | z against the 'split' mean |",
          "|---|---|---|---|---|---|"]
    md += [f"| {r['estimator']} | {r['sampler']} | {r['seed']} | {r['sum']:.4f} | {r['se']:.4f} | {r['z']:+.1f} |" for r in rows]
    write(a.output, "reference_bias.md", "\n".join(md) + "\n")
    (a.output / "reference_bias.json").write_text(json.dumps({"rows": rows, "load_before": load0,
                                                               "args": {k: str(v) for k, v in vars(a).items() if k != "output"}},
                                                              indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
