"""Where a GBuffer's machine dependence comes from: Mitsuba's LLVM variants intersect rays with
Embree, which picks its kernels (SSE4.2, AVX, AVX2, AVX-512) by the CPU at run time, beyond
$SSCT_LLVM_TARGET's reach. This renders a scene's GBuffer at the golden settings with Embree
forced to each ISA this CPU runs (an LD_PRELOAD shim appends `isa=...` to the configuration
Mitsuba passes to `rtcNewDevice`; gcc builds it) and with Dr.Jit's LLVM target forced instead,
and prints how each moves the GBuffer and the golden case's reflection against the default.

    python bench/embree_isa.py [--scene corridor --bucket sharp]   (writes bench/results/embree_isa.md)
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import RESULTS, parser, write

SHIM = r'''
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
void* _ZN7mitsuba12rtcNewDeviceEPKc(const char* cfg) {       /* Mitsuba's Embree: namespace mitsuba */
    static void* (*real)(const char*) = 0;
    static char buf[2048];
    const char* extra = getenv("SSCT_EMBREE_CONFIG");
    if (!real) {              /* libembree3 came with libmitsuba, loaded RTLD_LOCAL: look it up by soname */
        void* h = dlopen("libembree3.so", RTLD_NOLOAD | RTLD_LAZY);
        real = (void* (*)(const char*)) dlsym(h ? h : RTLD_NEXT, "_ZN7mitsuba12rtcNewDeviceEPKc");
    }
    snprintf(buf, sizeof buf, "%s%s%s", cfg ? cfg : "", (cfg && *cfg && extra) ? "," : "", extra ? extra : "");
    return real(buf);
}
'''


def child(out: str, scene: str, bucket: str) -> None:
    """Render the entry's GBuffer in this process and save it with the golden case's outputs."""
    import numpy as np
    import ssct_drjit
    ssct_drjit.use_variant()
    from ssct_drjit.ci import case_inputs as ci
    from ssct_drjit.ci import golden
    from ssct_drjit.ci import thresholds as th
    from ssct_drjit.trace import TraceParams, trace
    case = next(c for c in th.cases() if c.scene == scene and c.bucket == bucket and c.id.endswith("-mip"))
    _, store = ci.load(golden.inputs_file())
    g = ci.rerender_gbuffer(case, store[ci.frame_id(case)].gbuffer)
    r = trace(g, TraceParams(filter="mip"))
    np.savez(out, depth=g.depth, normal=g.normal, direct=g.direct, reflection=r.reflection,
             hit=r.hit, hit_u=r.hit_u, hit_v=r.hit_v)


def main() -> int:
    ap = parser(__doc__, output=str(RESULTS))
    ap.add_argument("--scene", default="corridor")
    ap.add_argument("--bucket", default="sharp")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.child, args.scene, args.bucket)
        return 0
    import numpy as np
    from ssct_drjit.base import llvm_target
    from ssct_drjit.ci.case_inputs import cpu_model
    flags = Path("/proc/cpuinfo").read_text()
    isas = ["sse4.2", "avx"] + (["avx2"] if " avx2" in flags else []) + (["avx512"] if " avx512f" in flags else [])
    with tempfile.TemporaryDirectory() as d:
        so = Path(d) / "embree_isa.so"
        src = Path(d) / "shim.c"
        src.write_text(SHIM)
        subprocess.run(["gcc", "-shared", "-fPIC", "-O2", "-o", str(so), str(src), "-ldl"], check=True)
        runs = {"default (Embree picks, host LLVM target)": {}}
        runs.update({f"Embree isa={i}": {"LD_PRELOAD": str(so), "SSCT_EMBREE_CONFIG": f"isa={i}"} for i in isas})
        runs.update({f"LLVM target {t}": {"SSCT_LLVM_TARGET": t} for t in llvm_target.usable()
                     if t != llvm_target.requested()})
        outs = {}
        for name, env in runs.items():
            f = Path(d) / f"{len(outs)}.npz"
            r = subprocess.run([sys.executable, __file__, "--child", str(f), "--scene", args.scene,
                                "--bucket", args.bucket], env={**os.environ, **env}, capture_output=True, text=True)
            if r.returncode != 0:
                print(name, r.stderr[-1500:], file=sys.stderr)
                return 1
            outs[name] = dict(np.load(f))
    base = outs[next(iter(outs))]
    lines = [f"`python bench/embree_isa.py --scene {args.scene} --bucket {args.bucket}` on {cpu_model()}: "
             f"the {args.scene}-{args.bucket} GBuffer at 64x48 (golden settings) and its `-mip` case's "
             "reflection, against the default render in the same run.", "",
             "| render | depth: max rel change | px depth > 1e-4 rel | normal: max angle (deg) | direct: max rel "
             "| hits flipped | reflection: max rel | mean reflection ratio |", "|---|---|---|---|---|---|---|---|"]
    for name, o in outs.items():
        fin = np.isfinite(base["depth"]) & np.isfinite(o["depth"])
        dz = np.abs(o["depth"][fin].astype(np.float64) - base["depth"][fin]) / base["depth"][fin]
        cos = np.clip(np.sum(o["normal"][fin].astype(np.float64) * base["normal"][fin], -1), -1, 1)
        sc = np.maximum(np.abs(base["direct"]), 1e-4)
        both = base["hit"] & o["hit"]
        rsc = np.maximum(np.abs(base["reflection"]).max(-1), 1e-6)
        rel = (np.abs(o["reflection"] - base["reflection"]).max(-1) / rsc)[both]
        ratio = o["reflection"][both].sum() / max(base["reflection"][both].sum(), 1e-30)
        lines.append(f"| {name} | {dz.max():.2e} | {(dz > 1e-4).sum()} | {np.degrees(np.arccos(cos)).max():.2e} | "
                     f"{(np.abs(o['direct'] - base['direct']) / sc).max():.2e} | {int((base['hit'] != o['hit']).sum())} | "
                     f"{rel.max() if rel.size else 0:.2e} | {ratio:.5f} |")
    write(args.output, "embree_isa.md", "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
