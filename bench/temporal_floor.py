"""The temporal seeds floor on near-static paths (issue 38 item 4): the reference's own change
over its floor, per frame pair, with one seed for every frame (before) and with each frame's
own seeds (`paths.reference_seeds`, after).

    python bench/temporal_floor.py [--scenes spheres cbox-glossy] [--steps 0.01 0.0001] [-o bench/results/temporal_floor.md]

Each path: `--motion` (drift), `--frames` frames at `--res`, `pipeline.RUN_REFERENCE` (what `ssct
path` renders), floor 'seeds', over glossy pixels. Per pair: ratio = the reference's change
(`temporal_score(...).ref_change`) / the seeds floor (`PreparedPath.seeds_floor`), what a correct
floor makes 1 in expectation where nothing moves; floor / var = the seeds floor over what the
references' variance puts into an uncorrelated change (1: independent noise); corr = the
correlation of the two references' difference between the frames (their noise's); true = E[dR1
dR2] / floor, the true change the two independent seeds agree on. References go to a fresh
folder (`--cache-dir` to keep them).
"""
from __future__ import annotations

import shutil
import subprocess
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from _common import emit, parser
from ssct_drjit import use_variant


def pair_rows(prepared) -> list[dict]:
    """Per frame pair of a prepared path (floor 'seeds'), over glossy pixels: the numbers of the doc."""
    from ssct_drjit.measure.metrics import RELMSE_EPS
    from ssct_drjit.measure.temporal import temporal_score, warp
    out = []
    for k in range(1, len(prepared.frames)):
        fr, pr, rp = prepared.frames[k], prepared.frames[k - 1], prepared.reprojections[k]
        R1, R1p = fr.reference.radiance, pr.reference.radiance
        R2, R2p = prepared.second[k].radiance, prepared.second[k - 1].radiance
        t = temporal_score(R1, R1p, R1, R1p, fr.reference.variance, pr.reference.variance, rp, fr.masks["glossy"])
        d1 = np.asarray(R1, np.float64) - warp(R1p, rp)
        floor = prepared.seeds_floor(k, "glossy", d1)[0]
        m = np.asarray(fr.masks["glossy"], bool) & rp.valid
        s = np.asarray(R1, np.float64)[m] ** 2 + RELMSE_EPS
        d2 = (np.asarray(R2, np.float64) - warp(R2p, rp))[m]
        e_t, e_p = (np.asarray(R1, np.float64) - R2)[m], warp(np.asarray(R1p, np.float64) - R2p, rp)[m]
        out.append({"k": k, "ratio": t.ref_change / floor, "floor": floor, "var": floor / t.floor,
                    "corr": float(np.sum(e_t * e_p) / np.sqrt(np.sum(e_t ** 2) * np.sum(e_p ** 2))),
                    "true": float(np.mean(d1[m] * d2 / s)) / floor})
    return out


def main(argv=None):
    ap = parser(__doc__, output=None)
    ap.add_argument("--scenes", nargs="+", default=["spheres", "cbox-glossy"])
    ap.add_argument("--steps", type=float, nargs="+", default=[0.01, 0.0001])
    ap.add_argument("--motion", default="drift")
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--res", default="64x48")
    ap.add_argument("--seed", type=int, default=0, help="the path's reference seed")
    ap.add_argument("--cache-dir", default=None)
    args = ap.parse_args(argv)
    use_variant()
    from ssct_drjit import paths
    from ssct_drjit.pipeline import RUN_REFERENCE, FrameSpec
    res = tuple(int(v) for v in args.res.split("x"))
    after = paths.reference_seeds
    modes = {"before (one seed)": lambda s, k: (s, s + 1), "after (own seeds)": after}
    load0 = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    t0 = time.perf_counter()
    lines = [f"{args.motion}, {args.frames} frames at {args.res}, glossy pixels:", "",
             "| scene | step px | seeds | ratio per pair | mean | floor / var per pair | corr per pair | true / floor per pair |",
             "|---|---|---|---|---|---|---|---|"]
    cache = Path(args.cache_dir) if args.cache_dir else Path(tempfile.mkdtemp(prefix="temporal_floor_"))
    try:
        for scene in args.scenes:
            for step in args.steps:
                for name, fn in modes.items():
                    paths.reference_seeds = fn
                    spec = paths.PathSpec(FrameSpec(scene, res=res, reference=replace(RUN_REFERENCE, seed=args.seed)),
                                          paths.PathParams(args.motion, args.frames, step))
                    rows = pair_rows(paths.prepare_path(spec, cache_dir=cache))

                    def col(key, fmt):
                        return " ".join(format(r[key], fmt) for r in rows)
                    lines.append(f"| {scene} | {step:g} | {name} | {col('ratio', '.2f')} | "
                                 f"{np.mean([r['ratio'] for r in rows]):.3f} | {col('var', '.3f')} | "
                                 f"{col('corr', '.2f')} | {col('true', '.3f')} |")
                    print(lines[-1], flush=True)
    finally:
        paths.reference_seeds = after
        if not args.cache_dir:
            shutil.rmtree(cache, ignore_errors=True)
    load1 = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    text = "\n".join(lines + ["", f"{time.perf_counter() - t0:.0f} s; `uptime` at the start: {load0}; at the end: {load1}."])
    emit("temporal_floor", text, args.output, argv)


if __name__ == "__main__":
    main()
