"""The error budget's scoring on one frame of three pre-filters (what `ssct run` does): every
rung pair scored anew and serially (before), pairs shared by the filters scored once (memo), and
new pairs on a thread per core (memo + threads, today's). Synthetic HDR rungs (log-normal,
radiance with a sd of 1 in ln, about three decades, and a base image).

    python bench/budget_scoring.py [--res 320x180] [--repeats 3] [-o bench/results]

Writes <out>/budget_scoring.md with the machine and its load.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--res", default="320x180")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("-o", "--output", type=Path, default=ROOT / "bench" / "results")
    a = ap.parse_args(argv)
    import numpy as np
    from reference_cost import cpu_name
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

    def frame(memo: bool, threads: int | None) -> float:
        B.SCORING_THREADS = threads
        B._SCORED.clear()
        t0 = time.perf_counter()
        for f in filters:
            if not memo:
                B._SCORED.clear()
            B.split({**rungs, **f}, masks, base)
        return time.perf_counter() - t0
    load0 = os.getloadavg()[0]
    cases = {"before: serial, every pair": (False, 1), "memo: shared pairs once, serial": (True, 1),
             "memo + a thread per core (today's)": (True, None)}
    times = {k: [] for k in cases}
    for _ in range(a.repeats):                      # interleaved rounds: the load moves them alike
        for k, (memo, threads) in cases.items():
            times[k].append(frame(memo, threads))
    med = {k: statistics.median(v) for k, v in times.items()}
    first = next(iter(med.values()))
    shown = " ".join(sys.argv[1:] if argv is None else argv)
    lines = [f"`python bench/budget_scoring.py{' ' + shown if shown else ''}`: {cpu_name()}, {os.cpu_count()} cores; "
             f"load average before {load0:.2f}, after {os.getloadavg()[0]:.2f} (1 min). Scoring one frame's budget "
             f"for 3 pre-filters at {a.res} (relMSE and HDR-FLIP, 3 masks), median of {a.repeats} interleaved rounds:",
             "", "| scoring | seconds | speed-up |", "|---|---|---|"]
    lines += [f"| {k} | {v:.2f} | {first / v:.2f}x |" for k, v in med.items()]
    a.output.mkdir(parents=True, exist_ok=True)
    (a.output / "budget_scoring.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
