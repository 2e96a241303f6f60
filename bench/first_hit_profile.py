"""Where the first-hit march's time goes at one frame: loop iterations per lane (steps and cells
walked), steps flagged by `maybe_occluded`, cells whose slab test ran, walks that found a
crossing, per SIMD packet, beside the march kernel time of the default march and of the march as
written (median and minimum of `--repeats` profiled frames, interleaved).

    python bench/first_hit_profile.py [--res 512x384] [--scene spheres] [--alpha 0.1] [--repeats 7]

The counts come from a copy of `trace.march.march_first_hit` with five counters added to its loop
state (the source patched at run time; the timed frames run the package's own code). Prints a
Markdown table; all from one run on this machine, its load average before and after.
"""
from __future__ import annotations

import importlib.util
import inspect
import statistics
import sys
import tempfile
import textwrap
from pathlib import Path

import numpy as np

from _common import header, parser
import ssct_drjit
from ssct_drjit.base.timing import interleaved, load_1min

COUNTERS = ("iterations", "cells", "flagged", "checks", "found")
PATCHES = (   # (anchor in march_first_hit's source, what to add after it)
    ("    # -------------------------------------------------------------------------\n    while",
     None),
    ("        stepping = active & ~walking\n",
     "        n_iterations = dr.select(active, n_iterations + 1, n_iterations)\n"
     "        n_cells = dr.select(walking, n_cells + 1, n_cells)\n"),
    ("        hit_step = dr.select(flagged, hit_s, hit_step)\n",
     "        n_flagged = dr.select(flagged, n_flagged + 1, n_flagged)\n"
     "        n_checks = dr.select(check, n_checks + 1, n_checks)\n"
     "        n_found = dr.select(walk_done & crossing, n_found + 1, n_found)\n"),
)


def instrumented(march_module, rounds: list):
    """`march_first_hit` with per-lane counters; each call appends (valid, counters...) to `rounds`."""
    src = textwrap.dedent(inspect.getsource(march_module.march_first_hit))
    init = "".join(f"    n_{c} = UInt32(dr.select(valid, 0, 0))\n" for c in COUNTERS)
    anchor = PATCHES[0][0]
    if anchor not in src:
        raise SystemExit("first_hit_profile: march_first_hit's loop header moved; update PATCHES")
    src = src.replace(anchor, init + anchor, 1)
    for a, add in PATCHES[1:]:
        if a not in src:
            raise SystemExit(f"first_hit_profile: {a.strip()!r} is not in march_first_hit; update PATCHES")
        src = src.replace(a, a + add, 1)
    ret = "    return t, t_prev, step, steps, hit\n"
    src = src.replace(ret, "    _ROUNDS.append((valid, " + ", ".join(f"n_{c}" for c in COUNTERS) + "))\n" + ret)
    # @dr.syntax reads the function's source: it lives in a file of its own
    path = Path(tempfile.mkdtemp(prefix="ssct-profile-")) / "counted_march.py"
    path.write_text("import drjit as dr\nfrom ssct_drjit import prefilter as pf\nfrom ssct_drjit.trace import hiz\n"
                    "from ssct_drjit.trace.march import maybe_occluded\n_ROUNDS = []\n\n" + src)
    spec = importlib.util.spec_from_file_location("counted_march", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod._ROUNDS = rounds
    return mod.march_first_hit


def main(argv=None) -> int:
    ap = parser(__doc__, res=(512, 384), repeats=7)
    ap.add_argument("--scene", default="spheres")
    ap.add_argument("--alpha", type=float, default=0.1)
    a = ap.parse_args(argv)
    load0 = load_1min()
    ssct_drjit.use_variant()
    from ssct_drjit.base.llvm_target import current
    from ssct_drjit.pipeline import RUN_GBUFFER, FrameSpec, prepare_frame
    from ssct_drjit.trace import TraceParams, trace
    from ssct_drjit.trace import march as M
    g = prepare_frame(FrameSpec(a.scene, a.alpha, a.res, gbuffer=RUN_GBUFFER), with_reference=False,
                      with_probe=False).gbuffer
    runs = {"first hit": TraceParams(), "as written": TraceParams(first_hit=False)}
    _, profiled = interleaved({k: (lambda p=p: trace(g, p, profile=True)) for k, p in runs.items()}, a.repeats)
    times = {k: [r.timings["march_kernel_s"] for r in rs] for k, rs in profiled.items()}
    rounds: list = []
    plain = M.march_first_hit
    M.march_first_hit = instrumented(M, rounds)
    try:
        written_steps = trace(g, runs["as written"]).steps
        trace(g, runs["first hit"])
    finally:
        M.march_first_hit = plain
    load1 = load_1min()
    width = current()[2]
    w, h = a.res
    cmd = f"python bench/first_hit_profile.py --res {w}x{h} --scene {a.scene} --alpha {a.alpha} --repeats {a.repeats}"
    print(header("first_hit_profile", argv, load0, load1, simd=True, cmd=cmd) + "\n")
    print("| march | march kernels, median (ms) | minimum |\n|---|---|---|")
    for k, ts in times.items():
        print(f"| {k} | {1e3 * statistics.median(ts):.1f} | {1e3 * min(ts):.1f} |")
    print(f"\n| round | lanes | per lane: iterations | steps | cells walked | steps flagged | cells slab-tested "
          f"| walks that found a crossing | iterations per {width}-lane packet |\n|---|---|---|---|---|---|---|---|---|")
    traced = np.asarray(written_steps).ravel()
    for i, row in enumerate(rounds):
        valid, *cnt = (np.asarray(x) for x in row)
        v = valid.astype(bool)
        if not v.any():
            continue
        it, cells, flagged, checks, found = (c[v].astype(float) for c in cnt)
        n = len(cnt[0]) // width * width
        packet = cnt[0][:n].reshape(-1, width).max(1)
        busy = packet[valid[:n].reshape(-1, width).any(1)]
        print(f"| {i} | {int(v.sum())} | {it.mean():.2f} | {it.mean() - cells.mean():.2f} | {cells.mean():.2f} "
              f"| {flagged.mean():.2f} | {checks.mean():.2f} | {found.mean():.3f} | {busy.mean():.2f} |")
    print(f"\nThe march as written: {traced[traced > 0].mean():.2f} steps per traced lane, all rounds.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
