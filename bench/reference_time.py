"""Seconds to a reference's noise target, the reference code of commit 2deaf6d (uniform batches of
independent samples, one emitter sample per secondary hit) beside today's (adaptive allocation,
scrambled low-discrepancy batches, `direct_samples` calls of `direct` averaged), in one process.

    python bench/reference_time.py [--res 128x96] [--target 0.03] [--scenes ...]
                                   [--variants old new] [-o bench/results]

Each built-in scene at roughness 0.1 (veach-plates and roughness-map keep their own), the same
GBuffer for every variant, variants alternating in order scene by scene so a change in the
machine's load falls on both. Writes <out>/reference_time.md (the table) and reference_time.json.
Columns: seconds = the render's wall clock (the reference's `render_s`); Mitsuba = wall clock in
its launches (trace, compile, kernels, copy to numpy) of which kernels = `dr.kernel_history()`
execution time and compile = the JIT's codegen + backend time; the rest is host numpy.
Every variant renders once at 8x6 first (its kernels compiled before the clock runs).
Variants `new-uniform`, `new-direct1` and `new-independent` turn one of the three estimator changes
off; `new-launch-only` turns all three off (the old estimator and allocation, with today's
launches: outputs evaluated together, an opaque seed, the first batches in one launch).
"""
from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import RESULTS, ROOT, parser

OLD_COMMIT = "2deaf6d"
VARIANTS = {"old": {}, "new": {}, "new-uniform": {"adaptive": False},
            "new-direct1": {"direct_samples": 1}, "new-direct2": {"direct_samples": 2}, "new-independent": {"sampler": "independent"},
            "new-launch-only": {"adaptive": False, "direct_samples": 1, "sampler": "independent"}}


def old_reference_module():
    """ssct_drjit/reference.py and integrators.py of OLD_COMMIT as modules of the package (from
    files in a temporary folder: @dr.syntax reads its function's source)."""
    tmp = Path(tempfile.mkdtemp(prefix="ssct-old-ref-"))

    def load(name, path, subst=()):
        src = subprocess.run(["git", "show", f"{OLD_COMMIT}:{path}"], cwd=ROOT, check=True,
                             capture_output=True, text=True).stdout
        for a, b in subst:
            src = src.replace(a, b)
        (tmp / f"{name}.py").write_text(src)
        spec = importlib.util.spec_from_file_location(f"ssct_drjit.{name}", tmp / f"{name}.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = mod
        spec.loader.exec_module(mod)
        return mod
    load("_integrators_old", "ssct_drjit/integrators.py",
         [("from .gbuffer_settings import", "from .gbuffer.settings import")])
    return load("_reference_old", "ssct_drjit/reference.py",
                [("from .integrators import", "from ._integrators_old import")])


def timed(fn):
    """(result, wall s, kernel execution s, JIT compile s) of fn()."""
    from ssct_drjit.base.timing import timed as harness
    t = harness(fn)
    return t.result, t.wall_s, t.kernel_s, t.compile_s


def main(argv=None):
    ap = parser(__doc__)
    ap.add_argument("--res", default="128x96")
    ap.add_argument("--target", type=float, default=0.03)
    ap.add_argument("--spp-max", type=int, default=4096)
    ap.add_argument("--spp-batch", type=int, default=64)
    ap.add_argument("--scenes", nargs="*", default=None)
    ap.add_argument("--variants", nargs="*", default=["old", "new"], choices=list(VARIANTS))
    ap.add_argument("-o", "--out", default=str(RESULTS))
    ap.add_argument("--name", default="reference_time")
    args = ap.parse_args(argv)
    import ssct_drjit
    mi = ssct_drjit.use_variant()
    from ssct_drjit import reference as new
    from ssct_drjit.gbuffer import render_gbuffer
    from ssct_drjit.pipeline import parse_res
    from ssct_drjit.scenes import BUILTIN, load_scene
    old = old_reference_module()
    W, H = parse_res(args.res)
    common = dict(target_rel_error=args.target, spp_max=args.spp_max, spp_batch=args.spp_batch, full_spp=0)
    warm = load_scene("spheres")        # compile every variant's kernels before the clock runs
    gw = render_gbuffer(warm, 8, 6)
    for v in args.variants:
        mod = old if v == "old" else new
        mod.render_reference(warm, gw, mod.ReferenceParams(**{**common, "target_rel_error": 1.0}, **VARIANTS[v]))
    load0 = os.getloadavg()          # all three averages: the JSON keeps them
    rows = []
    for k, name in enumerate(args.scenes or list(BUILTIN)):
        rough = 0.1 if BUILTIN[name].has_roughness_axis else None
        loaded = load_scene(name, roughness=rough)
        g = render_gbuffer(loaded, W, H)
        order = list(args.variants) if k % 2 == 0 else list(reversed(args.variants))
        for v in order:
            mod = old if v == "old" else new
            params = mod.ReferenceParams(**common, **VARIANTS[v])
            ref, wall, kern, comp = timed(lambda: mod.render_reference(loaded, g, params))
            i = ref.info
            row = {"scene": name, "roughness": rough, "variant": v, "seconds": round(wall, 2),
                   "render_s": i["render_s"], "kernel_s": round(kern, 2), "compile_s": round(comp, 2),
                   "mitsuba_s": i.get("mitsuba_s"), "spp_mean": i.get("spp_mean", i["spp"]),
                   "spp_max": i["spp"], "noise_level": round(i["noise_level"], 4),
                   "converged": i["converged"], "glossy_pixels": i["glossy_pixels"]}
            rows.append(row)
            print(json.dumps(row), flush=True)
    load1 = os.getloadavg()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    meta = {"res": args.res, "params": common, "old_commit": OLD_COMMIT, "cpus": os.cpu_count(),
            "loadavg_start": load0, "loadavg_end": load1, "mitsuba": mi.__version__, "variant": mi.variant()}
    (out / f"{args.name}.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    (out / f"{args.name}.md").write_text(table(rows, meta))
    print(table(rows, meta))


def table(rows, meta) -> str:
    """Markdown: one row per scene and variant, with the time ratio to `old` on the same scene."""
    base = {r["scene"]: r for r in rows if r["variant"] == "old"}
    lines = [f"Reference time to noise level {meta['params']['target_rel_error']} at {meta['res']} "
             f"(spp_max {meta['params']['spp_max']}, spp_batch {meta['params']['spp_batch']}), "
             f"{meta['variant']}, {meta['cpus']} cores, load average {meta['loadavg_start'][0]:.1f} at the "
             f"start and {meta['loadavg_end'][0]:.1f} at the end (a sweep beside it). `old` = {meta['old_commit']}.",
             "", "| scene | variant | seconds | old / this | spp mean (max) | noise level | converged | "
             "Mitsuba s | kernels s | compile s |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        b = base.get(r["scene"])
        ratio = f"{b['seconds'] / r['seconds']:.2f}" if b else "-"
        lines.append(f"| {r['scene']} | {r['variant']} | {r['seconds']:.1f} | {ratio} | "
                     f"{r['spp_mean']:.0f} ({r['spp_max']}) | {r['noise_level']:.4f} | "
                     f"{'yes' if r['converged'] else 'no'} | {r['mitsuba_s'] if r['mitsuba_s'] is not None else '-'} | "
                     f"{r['kernel_s']:.1f} | {r['compile_s']:.1f} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
