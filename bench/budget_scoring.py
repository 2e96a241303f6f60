"""The error budget's scoring on one frame of three pre-filters (what `ssct run` does): every
rung pair scored anew and serially (before), pairs shared by the filters scored once (memo), and
new pairs on a thread per core (memo + threads, today's). Synthetic HDR rungs (log-normal,
radiance with a sd of 1 in ln, about three decades, and a base image).

    python bench/budget_scoring.py [--res 320x180] [--repeats 3] [-o bench/results]

Writes <out>/budget_scoring.md with the machine and its load.
"""
from __future__ import annotations

import sys
from pathlib import Path

from _common import RESULTS, header, parser, write


def main(argv=None) -> int:
    ap = parser(__doc__, repeats=3, output=RESULTS, output_type=Path)
    ap.add_argument("--res", default="320x180")
    a = ap.parse_args(argv)
    import numpy as np
    from ssct_drjit.base.timing import interleaved, load_1min, median, timed
    from ssct_drjit.measure import budget as B
    W, H = (int(x) for x in a.res.split("x"))
    rng = np.random.default_rng(0)
    r0 = np.exp(rng.normal(-1.0, 1.0, (H, W, 3)))
    rungs = {"reference": r0, "screen": r0 * rng.uniform(0.7, 1.0, r0.shape),
             "exact": r0 * rng.uniform(0.6, 1.1, r0.shape)}
    filters = [{"cone": r0 * rng.uniform(0.5, 1.2, r0.shape), "ssct": r0 * rng.uniform(0.5, 1.2, r0.shape)}
               for _ in range(3)]
    base = np.exp(rng.normal(-2.0, 1.5, (H, W, 3)))
    glossy = rng.random((H, W)) < 0.6
    masks = B.screen_masks(glossy, rungs["reference"], rungs["screen"])

    def frame(memo: bool, threads: int | None):
        B.SCORING_THREADS = threads
        B._SCORED.clear()

        def run():
            for f in filters:
                if not memo:
                    B._SCORED.clear()
                B.split({**rungs, **f}, masks, base)
        return timed(run, kernels=False, sync=False)          # host work (numpy, FLIP)
    load0 = load_1min()
    cases = {"before: serial, every pair": (False, 1), "memo: shared pairs once, serial": (True, 1),
             "memo + a thread per core (today's)": (True, None)}
    # interleaved rounds: the load moves them alike
    _, times = interleaved({k: (lambda m=m, t=t: frame(m, t)) for k, (m, t) in cases.items()}, a.repeats, first=False)
    med = {k: median(v) for k, v in times.items()}
    first = next(iter(med.values()))
    lines = [header("budget_scoring", argv, load0, load_1min()) + ". Scoring one frame's budget "
             f"for 3 pre-filters at {a.res} (relMSE and HDR-FLIP, 3 masks), median of {a.repeats} interleaved rounds:",
             "", "| scoring | seconds | speed-up |", "|---|---|---|"]
    lines += [f"| {k} | {v:.2f} | {first / v:.2f}x |" for k, v in med.items()]
    write(a.output, "budget_scoring.md", "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
