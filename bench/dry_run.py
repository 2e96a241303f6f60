"""`ssct sweep --dry-run` measured (issue 28): how long the plan takes on every committed config,
and its estimate against a measured in-process run of tiny.toml.

    python bench/dry_run.py [-o bench/results/dry_run.md]

The dry runs go to empty results folders (no earlier rows: each calibrates with two small
frames, their references in a scratch cache); tiny's run renders into a fresh cache. Timings
are wall seconds on this machine, in this one run.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

from _common import ROOT, emit, parser
from ssct_drjit import use_variant
from ssct_drjit.base.timing import timed


def main(argv=None):
    ap = parser(__doc__, output=None)
    args = ap.parse_args(argv)
    use_variant()
    from ssct_drjit.sweeps import run_sweep
    from ssct_drjit.sweeps import dry_run, load_config
    lines = ["| config | dry run (s) | its estimate |", "|---|---|---|"]
    with tempfile.TemporaryDirectory() as tmp:
        for cfg in sorted((ROOT / "bench" / "configs").glob("*.toml")):
            t = timed(lambda: dry_run(load_config(cfg), Path(tmp) / cfg.stem), kernels=False, sync=False)
            est = t.result.splitlines()[-1].split("total ")[-1].split(" in this process")[0]
            lines.append(f"| {cfg.name} | {t.wall_s:.1f} | {est} |")
        sweep = load_config(ROOT / "bench" / "configs" / "tiny.toml")
        text = dry_run(sweep, Path(tmp) / "tiny-run", cache_dir=Path(tmp) / "cal")
        est = text.splitlines()[-1].split("total ")[-1].split(" in this process")[0]
        run_s = timed(lambda: run_sweep(sweep, Path(tmp) / "tiny-run", cache_dir=Path(tmp) / "cache", progress=False),
                      kernels=False, sync=False).wall_s
    value, unit = est.split()
    est_s = float(value) * {"s": 1, "min": 60, "h": 3600}[unit]
    lines += ["", f"tiny.toml: estimated {est_s:.1f} s, measured {run_s:.1f} s in this process "
              f"(estimate / measured {est_s / run_s:.2f}; the issue asks for within 2x)."]
    text = "\n".join(lines)
    emit("dry_run", text, args.output, argv)


if __name__ == "__main__":
    main()
