"""What another CPU changes: the CI quantities under every LLVM target this machine runs
(`ssct_drjit.base.llvm_target`: instruction set and vector width), against the host's.

    python bench/isa_tolerances.py [-o bench/results]

Per target, in a fresh process ($SSCT_LLVM_TARGET): the error metrics of every CI threshold
case (`thresholds.measure_case`, on the committed inputs in tests/data) and the Dr.Jit-vs-numpy comparison of
tests/test_trace_scenes.py (its ill-conditioned pixel counts). The golden outputs' cross-target
counts are in tests/golden.npz's metadata (`ssct thresholds update --golden-only` measures
them) and are summarised here too. Writes <out>/isa_tolerances.md and .json.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

from _common import RESULTS, ROOT, parser, write

sys.path.insert(0, str(ROOT / "tests"))         # test_trace_scenes


def child(out: Path) -> None:
    import numpy as np
    import ssct_drjit
    ssct_drjit.use_variant()
    from ssct_drjit.base import llvm_target
    from ssct_drjit.ci import thresholds as th
    from ssct_drjit.prefilter import PREFILTERS
    from ssct_drjit.scenes import MARCH_SCENES
    from ssct_drjit.testing.numpy_tracer import np_trace
    from ssct_drjit.trace import CONE_MAPPINGS, TraceParams, trace
    from ssct_drjit.trace.params import MARCHES
    import test_trace_scenes as tts
    from ssct_drjit.ci.case_inputs import scene_gbuffer
    metrics = {c.id: th.measure_case(c)["values"] for c in th.cases()}
    numpy_cmp = {}
    for scene in MARCH_SCENES:
        g = scene_gbuffer(scene)            # the test's committed GBuffer
        for method in PREFILTERS:
            for mapping in CONE_MAPPINGS:
                for march in MARCHES:
                    p = TraceParams(filter=method, cone_mapping=mapping, march=march)
                    got, want = trace(g, p), np_trace(g, p)
                    mismatch, both, rel, duv = tts.compare_tracers(got, want)
                    ill = both & (rel >= tts.REL_TOL)
                    numpy_cmp[f"{scene}-{method}-{mapping}-{march}"] = {
                        "mismatch": mismatch, "steps": int(((got.steps != want.steps) & got.traced).sum()),
                        "ill": int(ill.sum()), "both": int(both.sum()),
                        "ill_max_rel": float(rel[ill].max()) if ill.any() else 0.0,
                        "ill_max_duv": float(duv[ill].max()) if ill.any() else 0.0,
                        "max_duv": float(duv[both].max()) if both.any() else 0.0}
    out.write_text(json.dumps({"target": llvm_target.describe(), "metrics": metrics,
                               "numpy": numpy_cmp}, default=float))


def main(argv=None) -> int:
    from ssct_drjit.base.timing import timed
    ap = parser(__doc__, output=str(RESULTS))
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        child(Path(args.child))
        return 0
    from ssct_drjit.ci import golden
    from ssct_drjit.base import llvm_target
    from ssct_drjit.ci import thresholds as th
    import test_trace_scenes as tts
    os.environ.setdefault("SSCT_CACHE_DIR", os.environ.get("SSCT_TEST_CACHE_DIR")
                          or str(ROOT / ".cache" / "test-references"))
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    runs, times, skipped = {}, {}, {}
    for t in llvm_target.usable(skipped=skipped):
        f = out / f".isa_{t}.tmp.json"
        run = timed(lambda: subprocess.run([sys.executable, __file__, "--child", str(f)], text=True,
                                           env={**os.environ, "SSCT_LLVM_TARGET": t}, capture_output=True),
                    kernels=False, sync=False)
        if run.result.returncode != 0:
            print(run.result.stderr[-3000:], file=sys.stderr)
            return 1
        runs[t], times[t] = json.loads(f.read_text()), run.wall_s
        f.unlink()
        print(f"  {t}: {runs[t]['target']} ({times[t]:.0f} s)", file=sys.stderr)
    host = runs[llvm_target.HOST]
    _, entries = th.load(ROOT / th.REPO_FILE)
    margin = {}                                   # smallest (threshold / CI value - 1) per metric
    for e in entries:
        cid = th.entry_case(e).id
        for m in th.METRICS:
            v = host["metrics"][cid][m]
            margin[m] = min(margin.get(m, 1e9), e[th._key(m)] / v - 1 if v > 0 else 1e9)
    lines = ["`python bench/isa_tolerances.py` on this machine: every LLVM target it runs, each in a fresh "
             "process; host = " + host["target"] + ".", "",
             "| target | threshold metrics: max rel change vs host (relMSE / HDR-FLIP) | numpy comparison: "
             f"max ill-conditioned px per combination (allowed max({tts.MIN_ILL_ALLOWED}, {tts.MAX_ILL_FRACTION:.1%})) | max ill rel | hit flags differing | "
             "golden: cases differing / max flips / max px > 1e-3 | process s |", "|---|---|---|---|---|---|---|"]
    meta, _ = golden.load(ROOT / golden.REPO_FILE)
    gsum = meta["tolerance"]["measured"]
    rows = {}
    for t, run in runs.items():
        dm = {m: max(abs(run["metrics"][c][m] - host["metrics"][c][m]) / max(abs(host["metrics"][c][m]), 1e-12)
                     for c in host["metrics"]) for m in th.METRICS}
        ill = max(v["ill"] for v in run["numpy"].values())
        ill_rel = max(v["ill_max_rel"] for v in run["numpy"].values())
        mism = max(v["mismatch"] for v in run["numpy"].values())
        worst = max(run["numpy"], key=lambda k: run["numpy"][k]["ill"] / max(tts.MIN_ILL_ALLOWED, tts.MAX_ILL_FRACTION * run["numpy"][k]["both"]))
        g = gsum.get(f"target {t}")
        gtxt = (f"{g['cases_differing']} / {g['max_flips']} / {g['max_over'][golden.LEVELS.index(1e-3)]}"
                if g else "(the stored outputs' own target)")
        rows[t] = {"metrics_max_rel": dm, "numpy_max_ill": ill, "numpy_max_ill_rel": ill_rel,
                   "numpy_max_mismatch": mism, "numpy_worst": {worst: run["numpy"][worst]},
                   "numpy": run["numpy"] if t == "host" else None, "golden": g, "seconds": times[t], "target": run["target"]}
        lines.append(f"| {run['target']} | {dm['relmse']:.2g} / {dm['flip-hdr']:.2g} | {ill} | {ill_rel:.2g} | "
                     f"{mism} | {gtxt} | {times[t]:.0f} |")
    absent = [t for t in llvm_target.TARGETS if t not in llvm_target.available()]
    lines += [f"| {t} | skipped: {why} | | | | | |" for t, why in skipped.items()]
    if absent:
        lines += ["", f"Not on this CPU (its instruction set is missing): {', '.join(absent)}."]
    lines += ["", f"Smallest threshold headroom over the host's CI value: relMSE {margin['relmse']:.2%}, "
              f"HDR-FLIP {margin['flip-hdr']:.2%} (tests/thresholds.toml)."]
    write(out, "isa_tolerances.md", "\n".join(lines) + "\n")
    (out / "isa_tolerances.json").write_text(json.dumps({"rows": rows, "headroom": margin}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
