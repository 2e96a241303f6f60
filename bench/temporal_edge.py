"""A moving edge in a glossy floor (issue 27): does MIP's change follow the true change less
closely than the Gaussian's, against a known-smooth reference?

    python bench/temporal_edge.py [--rough 0.1 0.3] [--frames 24] [-o bench/results/temporal_edge.md]

tests/synthetic.py's moving_edge (a floor of roughness alpha before a diffuse wall whose colour
edge, box-filtered per pixel, slides from view x = -0.15 to 0.15: 0.42 px of wall a frame at
64x48 over 12 frames, proportionally finer over more), the camera still (reprojection is the
identity). The known-smooth reference is SSSR's mean over 64 rays x 8 seeds, the same rays each
frame (its noise stands still); a second one over seeds 8-15 gives the floor: half its temporal
error against the first (both carry noise), as `paths.score_path` measures it. Per method over the floor's pixels: the temporal error against the
reference (`temporal.temporal_score`), mean and max over the frame pairs, and its ratio to the
floor.
"""
from __future__ import annotations

import sys
from dataclasses import replace

import numpy as np

from _common import ROOT, emit, parser
from ssct_drjit import use_variant

sys.path.insert(0, str(ROOT / "tests"))         # tests/synthetic.py


def main(argv=None):
    ap = parser(__doc__, output=None)
    ap.add_argument("--rough", type=float, nargs="+", default=[0.1, 0.3])
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--runs", type=int, default=8)
    args = ap.parse_args(argv)
    use_variant()
    import synthetic
    from ssct_drjit.measure.temporal import reproject, temporal_score
    from ssct_drjit.trace import TraceParams, trace
    lines = ["| alpha | method | temporal error (mean over frame pairs) | max | / floor |", "|---|---|---|---|---|"]
    for rough in args.rough:
        frames = [synthetic.moving_edge(64, 48, e, rough) for e in np.linspace(-0.15, 0.15, args.frames)]
        sssr = TraceParams(method="sssr", rays=64, edge_fade=0.0)

        def smooth(seeds):
            return [np.mean([trace(g, replace(sssr, ray_seed=s)).reflection for s in seeds], axis=0) for g in frames]
        ref = smooth(range(args.runs))
        images = {"second reference (2x the floor)": smooth(range(args.runs, 2 * args.runs)),
                  "SSSR 64 rays, 1 seed": [trace(g, sssr).reflection.astype(np.float64) for g in frames]}
        for name, p in (("SSCT mip", TraceParams(edge_fade=0.0)),
                        ("SSCT gaussian", TraceParams(filter="gaussian", edge_fade=0.0)),
                        ("4 sub-cones mip", TraceParams(method="ssct-subcones", edge_fade=0.0)),
                        ("coverage mip", TraceParams(method="ssct-coverage", edge_fade=0.0))):
            images[name] = [trace(g, p).reflection.astype(np.float64) for g in frames]
        g = frames[0]
        floor_px = g.normal[..., 2] >= 0
        rp = reproject(g.depth, g.camera, g.depth, g.camera)
        zero = np.zeros_like(ref[0])
        errs = {name: np.array([temporal_score(seq[k], seq[k - 1], ref[k], ref[k - 1], zero, zero, rp, floor_px).error
                                for k in range(1, len(seq))]) for name, seq in images.items()}
        floor = 0.5 * errs["second reference (2x the floor)"].mean()
        for name, e in errs.items():
            lines.append(f"| {rough:g} | {name} | {e.mean():.3g} | {e.max():.3g} | {e.mean() / floor:.1f} |")
        lines.append(f"| {rough:g} | Gaussian / MIP | {errs['SSCT gaussian'].mean() / errs['SSCT mip'].mean():.2f}x | | |")
    emit("temporal_edge", "\n".join(lines), args.output, argv)


if __name__ == "__main__":
    main()
