"""The renderer check's statistics (tests/test_renderer.py, `render_check.gbuffer_change` and
`reference_z`) measured on this machine: every golden entry's GBuffer rendered again under each
LLVM target this CPU runs (fresh processes, $SSCT_LLVM_TARGET), against the committed inputs
(tests/data, written on the CPU their meta names), beside the planted defects the limits must
catch. Writes bench/results/renderer_tolerances.md.

    python bench/renderer_tolerances.py [--entries corridor-sharp spheres-medium ...]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import RESULTS, parser, write


def _measure(entries, planted: bool) -> dict:
    import ssct_drjit
    ssct_drjit.use_variant()
    from ssct_drjit.ci import case_inputs as ci
    from ssct_drjit.ci import render_check as rc
    from ssct_drjit.gbuffer import render as gb
    from ssct_drjit.ci import golden
    from ssct_drjit.gbuffer import integrator as integrators
    from ssct_drjit.ci import thresholds as th
    _, gstore = ci.load(golden.inputs_file())
    _, tstore = ci.load(th.inputs_file())
    cases = {ci.frame_id(c): c for c in reversed(th.cases())}
    out = {}
    for fid in entries:
        old = gstore[fid].gbuffer
        new = rc.rerender_gbuffer(cases[fid], old)
        out[fid] = rc.gbuffer_change(new, old)
        if old.layer1 is not None:
            out[fid].update({f"layer1.{k}": v for k, v in rc.layer1_change(new, old).items()})
        if fid in tstore:
            z = rc.reference_z(rc.rerender_reference(cases[fid], tstore[fid].gbuffer, 7), tstore[fid].references[0])
            out[fid].update({"z.image": z["image"], "z.tiles": z["tiles"],
                             "z.limit": rc.reference_limit(3 * z["n_tiles"] + 3)})
    if planted:
        fid = "corridor-sharp"
        old, c = gstore[fid].gbuffer, cases[fid]
        sc = gb.scene_camera
        gb.scene_camera = lambda *a: rc.turned(sc(*a))
        out["planted: camera turned by a pixel"] = rc.gbuffer_change(rc.rerender_gbuffer(c, old), old)
        gb.scene_camera = sc
        out["planted: roughness 1.5x"] = rc.gbuffer_change(rc.rerender_gbuffer(c, old, 1.5 * c.roughness), old)
        names = list(integrators.GBUFFER_AOVS)
        i, j = names.index("albedo.R"), names.index("glossy_albedo.R")
        swapped = list(names)
        swapped[i:i + 3], swapped[j:j + 3] = names[j:j + 3], names[i:i + 3]
        integrators.GBUFFER_AOVS[:] = swapped
        out["planted: albedo AOVs swapped"] = rc.gbuffer_change(rc.rerender_gbuffer(c, old), old)
        integrators.GBUFFER_AOVS[:] = names
    return out


def main() -> int:
    ap = parser(__doc__, output=str(RESULTS))
    ap.add_argument("--entries", nargs="+", default=None, help="golden entries (default: all)")
    ap.add_argument("--one", default=None, help=argparse.SUPPRESS)     # child: JSON of this target
    args = ap.parse_args()
    if args.one:
        Path(args.one).write_text(json.dumps(_measure(args.entries, planted=False)))
        return 0
    import ssct_drjit
    ssct_drjit.use_variant()
    from ssct_drjit.ci import case_inputs as ci
    from ssct_drjit.ci import render_check as rc
    from ssct_drjit.ci import golden
    from ssct_drjit.base import llvm_target
    from ssct_drjit.base.timing import load_1min
    meta, store = ci.load(golden.inputs_file())
    entries = args.entries or sorted(store)
    load0 = load_1min()
    t0 = time.time()
    results = {"host": _measure(entries, planted=True)}
    for t in llvm_target.usable():
        if t == llvm_target.requested():
            continue
        with tempfile.TemporaryDirectory() as d:
            f = Path(d) / "o.json"
            r = subprocess.run([sys.executable, __file__, "--one", str(f), "--entries", *entries],
                               env={**os.environ, "SSCT_LLVM_TARGET": t}, capture_output=True, text=True)
            if r.returncode != 0:
                print(r.stderr[-2000:], file=sys.stderr)
                return 1
            results[t] = json.loads(f.read_text())
    stats = ["coverage", "depth", "normal", "colour", "energy"]
    lines = [f"`python bench/renderer_tolerances.py`: {len(entries)} golden entries rendered again on "
             f"{ci.cpu_model()} ({platform.machine()}, {os.cpu_count()} cores, load {load0:.1f} at the start, "
             f"{time.time() - t0:.0f} s) against tests/data written on {meta['cpu']} ({meta['date']}).",
             "", "Per source the largest value over the entries (colour, energy: over the channels too); "
             "planted defects on corridor-sharp.", "",
             "| source | " + " | ".join(f"{s} (limit {rc.GBUFFER_LIMITS[s]:g})" for s in stats)
             + " | layer1 coverage / depth | reference z image / tiles (limit) | fails |",
             "|---|" + "---|" * (len(stats) + 3)]
    rows = [(f"target {t}" if t != "host" else llvm_target.describe(),
             {k: v for k, v in r.items() if not k.startswith("planted")}) for t, r in results.items()]
    rows += [(k, {k: v}) for k, v in results["host"].items() if k.startswith("planted")]
    for name, by_entry in rows:
        worst = {s: max((v for e in by_entry.values() for k, v in e.items() if k.split(".")[0] == s), default=0.0)
                 for s in stats}
        l1 = [max((e.get(f"layer1.{k}", 0.0) for e in by_entry.values()), default=0.0) for k in ("coverage", "depth")]
        zs = [e for e in by_entry.values() if "z.image" in e]
        zcell = (f"{max(e['z.image'] for e in zs):.2f} / {max(e['z.tiles'] for e in zs):.2f} "
                 f"({min(e['z.limit'] for e in zs):.2f})") if zs else "-"
        fails = sorted({fid for fid, e in by_entry.items() if rc.gbuffer_verdict(
            {k: v for k, v in e.items() if k.split(".")[0] in rc.GBUFFER_LIMITS})})
        lines.append(f"| {name} | " + " | ".join(f"{worst[s]:.4g}" for s in stats)
                     + f" | {l1[0]:.4g} / {l1[1]:.4g} | {zcell} | {len(fails)} |")
    out = write(args.output, "renderer_tolerances.md", "\n".join(lines) + "\n").parent
    (out / "renderer_tolerances.json").write_text(json.dumps({"meta": {"cpu": ci.cpu_model(), "inputs_cpu": meta["cpu"]},
                                                              "results": results}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
