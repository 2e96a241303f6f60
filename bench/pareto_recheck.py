"""Re-time one frame of a Pareto run, to tell the VM's noise from a configuration's cost: the
named configurations of one frame of a sweep config, interleaved over rounds (each round every
configuration once, `pipeline.score` with `warm` frames, their median), wall and kernels.

    python bench/pareto_recheck.py --config bench/configs/cone-pareto.toml --scene spheres \
        --alpha 0.1 --method ssct-coverage --filter mip --fallback none probe -o OUT.md
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", required=True)
    ap.add_argument("--scene", required=True)
    ap.add_argument("--alpha", type=float, required=True)
    ap.add_argument("--method", default="ssct")
    ap.add_argument("--filter", default="mip")
    ap.add_argument("--fallback", nargs="+", default=["none", "probe"])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--warm", type=int, default=3)
    ap.add_argument("-o", "--output", default=None)
    a = ap.parse_args(argv)
    from ssct_drjit import use_variant
    use_variant()
    from ssct_drjit.base.llvm_target import current
    from ssct_drjit.pipeline import prepare_frame, score
    from ssct_drjit.sweeps import frame_spec, load_config
    from ssct_drjit.trace import TraceParams
    sweep = load_config(a.config)
    c = next((c for c in sweep.configs if Path(c.scene).stem == a.scene and c.roughness == a.alpha), None)
    if c is None:
        sys.exit(f"{a.config}: no frame {a.scene} at alpha {a.alpha}")
    frame = prepare_frame(frame_spec(sweep, c))
    params = {fb: TraceParams(filter=a.filter, method=a.method, fallback=fb) for fb in a.fallback}
    load0 = os.getloadavg()[0]
    rows = []
    for r in range(a.rounds):
        for fb, p in params.items():
            s = score(frame, p, metrics=["relmse"], masks=["glossy"], warm=a.warm, share_prefilter=False)
            rows.append(f"| {r + 1} | {a.method} {a.filter}, fallback {fb} | {1e3 * s.warm['wall_s']:.1f} | "
                        f"{1e3 * s.warm['kernel_exec_s']:.1f} |")
    cpu, _, width = current()
    text = "\n".join([
        f"`python bench/pareto_recheck.py {' '.join(argv if argv is not None else sys.argv[1:])}`; {cpu}, {width} "
        f"lanes per SIMD packet, {os.cpu_count()} cores; load average before {load0:.2f}, after "
        f"{os.getloadavg()[0]:.2f} (1 min); frame {a.scene} alpha {a.alpha}, median of {a.warm} warm frames",
        "", "| round | configuration | wall (ms) | kernels (ms) |", "|---|---|---|---|", *rows, ""])
    print(text)
    if a.output:
        Path(a.output).write_text(text)


if __name__ == "__main__":
    main()
