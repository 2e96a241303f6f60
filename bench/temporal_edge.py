"""A moving edge in a glossy floor (issue 27, a first measurement): does MIP pop where the
Gaussian does not, and is SSSR smooth enough to be the reference?

    python bench/temporal_edge.py [--rough 0.3] [--frames 17] [-o bench/results/temporal_edge.md]

tests/synthetic.py's floor_wall (a floor of roughness `--rough` before a diffuse wall), the
wall split by a vertical colour edge at view x = e that moves from -0.3 to 0.3 over the frames
(0.42 px of wall a frame at 64x48), the camera still (reprojection is the identity). Per
method over the floor's pixels: the temporal error against SSSR with 64 rays x `--runs` seeds
(`temporal.temporal_score`, no variance: the floor column is 0), and the second difference of
each pixel's series over the frames relative to its energy (popping shows as a large one; a
smooth reference has a small one).
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from ssct_drjit import use_variant  # noqa: E402
sys.path.insert(0, str(Path(__file__).resolve().parent))
from sweep_tables import emit  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rough", type=float, default=0.3)
    ap.add_argument("--frames", type=int, default=17)
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("-o", "--output", default=None)
    args = ap.parse_args(argv)
    use_variant()
    import synthetic
    from ssct_drjit.temporal import reproject, temporal_score
    from ssct_drjit.trace import TraceParams, trace

    def frame(e):
        g = synthetic.floor_wall(64, 48, rough=args.rough, wall_glossy=0.0, wall_rough=0.0, f0=0.0)
        dx, _ = synthetic.pixel_dirs(g.camera)
        wall = g.normal[..., 2] < 0
        col = np.where((dx * g.depth < e)[..., None], [1.0, 0.2, 0.1], [0.1, 0.2, 1.0])
        g.direct[wall] = col[wall]
        return g
    frames = [frame(e) for e in np.linspace(-0.3, 0.3, args.frames)]
    sssr = TraceParams(method="sssr", rays=64, edge_fade=0.0)
    images = {"reference (SSSR 64 x runs)": [np.mean([trace(g, replace(sssr, ray_seed=s)).reflection
                                                      for s in range(args.runs)], axis=0) for g in frames],
              "SSSR 64 rays, 1 run": [trace(g, sssr).reflection.astype(np.float64) for g in frames]}
    for name, p in (("SSCT mip", TraceParams(edge_fade=0.0)), ("SSCT gaussian", TraceParams(filter="gaussian", edge_fade=0.0)),
                    ("4 sub-cones mip", TraceParams(method="ssct-subcones", edge_fade=0.0)),
                    ("coverage mip", TraceParams(method="ssct-coverage", edge_fade=0.0))):
        images[name] = [trace(g, p).reflection.astype(np.float64) for g in frames]
    g = frames[0]
    floor = g.normal[..., 2] >= 0
    rp = reproject(g.depth, g.camera, g.depth, g.camera)
    zero = np.zeros_like(images["SSCT mip"][0])
    ref = images["reference (SSSR 64 x runs)"]
    lines = ["| method | temporal error against the reference (mean over frame pairs) | second difference / energy |",
             "|---|---|---|"]
    for name, seq in images.items():
        err = np.mean([temporal_score(seq[k], seq[k - 1], ref[k], ref[k - 1], zero, zero, rp, floor).error
                       for k in range(1, len(seq))])
        s = np.array(seq)[:, floor]
        second = np.mean((s[2:] - 2 * s[1:-1] + s[:-2]) ** 2) / np.mean(s ** 2)
        lines.append(f"| {name} | {err:.3g} | {second:.3g} |")
    text = "\n".join(lines)
    emit("temporal_edge", text, args.output, argv)


if __name__ == "__main__":
    main()
