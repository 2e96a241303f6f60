"""What scoring one configuration on a prepared frame costs: each metric's map once for all
masks, and the noise floors' maps once per frame (`metrics.evaluate` with the frame's
`floor_maps`), against a map and a floor per (metric, mask), as `metrics.metric` computes one.

    python bench/score_time.py [--config bench/configs/temporal.toml] [--scene spheres]
                               [--alpha 0.2] [--runs 3] [-o bench/results/score_time.md]

The frame is the config's first frame of that scene and alpha (its reference from the cache
when there), traced once with SSCT/MIP; every figure is host work (numpy and FLIP's C++ on
this process's thread), the median of `--runs`. Per camera-path frame and configuration a path
also computes one HDR-FLIP map of the frame pair (`paths.score_path`), shown for scale.
"""
from __future__ import annotations

from _common import BENCH, emit, parser
from ssct_drjit.base.timing import median, repeat


def _median_s(fn, runs: int) -> float:
    """Median wall seconds of `runs` calls of host work (numpy, FLIP's C++)."""
    return median(repeat(fn, runs, kernels=False, sync=False))


def main(argv=None):
    ap = parser(__doc__, output=None)
    ap.add_argument("--config", default=str(BENCH / "configs" / "temporal.toml"))
    ap.add_argument("--scene", default="spheres")
    ap.add_argument("--alpha", type=float, default=0.2)
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args(argv)
    from ssct_drjit import use_variant
    use_variant()
    from ssct_drjit.measure.metrics import evaluate, flip_map, metric
    from ssct_drjit.pipeline import frame_discontinuity, prepare_frame
    from ssct_drjit.sweeps import config_params, frame_spec, load_config, still_spec
    from ssct_drjit.trace import trace
    sweep = load_config(args.config)
    c = next(c for c in sweep.configs if c.scene == args.scene and c.roughness == args.alpha and c.filter == "mip")
    frame = prepare_frame(still_spec(frame_spec(sweep, c)))
    refl = trace(frame.gbuffer, config_params(c)).reflection
    if "discontinuity" in sweep.masks and "discontinuity" not in frame.masks:
        frame.masks["discontinuity"] = frame_discontinuity(frame)
    masks = {m: frame.masks[m] for m in sweep.masks}
    R, var, base = frame.reference.radiance, frame.reference.variance, frame.base

    def per_pair():
        return [metric(n, refl, R, mk, k, variance=var, base=base) for k, mk in masks.items() for n in sweep.metrics]
    cache = {}
    first = _median_s(lambda: (cache.clear(), evaluate(refl, R, masks, sweep.metrics, var, base, floor_maps=cache)),
                      args.runs)
    evaluate(refl, R, masks, sweep.metrics, var, base, floor_maps=cache)
    later = _median_s(lambda: evaluate(refl, R, masks, sweep.metrics, var, base, floor_maps=cache), args.runs)
    old = _median_s(per_pair, args.runs)
    same = [r.to_dict() for r in per_pair()] == [r.to_dict() for r in evaluate(refl, R, masks, sweep.metrics, var, base)]
    pair = _median_s(lambda: flip_map(base + refl, base + R), args.runs)
    w, h = c.res
    lines = [f"Frame: {args.scene}, alpha {args.alpha:g}, {w}x{h}, metrics {', '.join(sweep.metrics)}, "
             f"masks {', '.join(sweep.masks)} ({sweep.name}.toml); median of {args.runs} runs, host seconds.", "",
             "| scoring one configuration on the frame | s | vs a map and a floor per (metric, mask) |",
             "|---|---|---|",
             f"| a map and a floor per (metric, mask) (`metric`) | {old:.3f} | 1 |",
             f"| `evaluate`, the frame's first configuration (floor maps made) | {first:.3f} | {first / old:.2f}x |",
             f"| `evaluate`, every later configuration (floor maps kept) | {later:.3f} | {later / old:.2f}x |",
             f"| a path's frame-pair HDR-FLIP map (once per frame and configuration) | {pair:.3f} | |", "",
             f"Rows identical (every value and floor bitwise): {same}."]
    emit("score_time", "\n".join(lines), args.output, argv)


if __name__ == "__main__":
    main()
