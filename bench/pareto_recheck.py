"""Re-time one frame of a Pareto run, to tell the VM's noise from a configuration's cost: the
named configurations of one frame of a sweep config, interleaved over rounds (each round every
configuration once, `pipeline.score` with `warm` frames, their median), wall and kernels.

    python bench/pareto_recheck.py --config bench/configs/cone-pareto.toml --scene spheres \
        --alpha 0.1 --method ssct-coverage --filter mip --fallback none probe -o OUT.md
"""
from __future__ import annotations

import sys
from pathlib import Path

from _common import header, parser


def main(argv=None):
    ap = parser(__doc__, paragraph=True, output=None)
    ap.add_argument("--config", required=True)
    ap.add_argument("--scene", required=True)
    ap.add_argument("--alpha", type=float, required=True)
    ap.add_argument("--method", default="ssct")
    ap.add_argument("--filter", default="mip")
    ap.add_argument("--fallback", nargs="+", default=["none", "probe"])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--warm", type=int, default=3)
    a = ap.parse_args(argv)
    from ssct_drjit import use_variant
    use_variant()
    from ssct_drjit.base.timing import interleaved, load_1min
    from ssct_drjit.pipeline import prepare_frame, score
    from ssct_drjit.sweeps import frame_spec, load_config
    from ssct_drjit.trace import TraceParams
    sweep = load_config(a.config)
    c = next((c for c in sweep.configs if Path(c.scene).stem == a.scene and c.roughness == a.alpha), None)
    if c is None:
        sys.exit(f"{a.config}: no frame {a.scene} at alpha {a.alpha}")
    frame = prepare_frame(frame_spec(sweep, c))
    params = {fb: TraceParams(filter=a.filter, method=a.method, fallback=fb) for fb in a.fallback}
    load0 = load_1min()
    _, scored = interleaved({fb: (lambda p=p: score(frame, p, metrics=["relmse"], masks=["glossy"], warm=a.warm,
                                                    share_prefilter=False)) for fb, p in params.items()},
                            a.rounds, first=False)
    rows = [f"| {r + 1} | {a.method} {a.filter}, fallback {fb} | {1e3 * s.warm['wall_s']:.1f} | "
            f"{1e3 * s.warm['kernel_exec_s']:.1f} |" for r in range(a.rounds) for fb in params for s in [scored[fb][r]]]
    text = "\n".join([
        header("pareto_recheck", argv, load0, load_1min(), simd=True)
        + f"; frame {a.scene} alpha {a.alpha}, median of {a.warm} warm frames",
        "", "| round | configuration | wall (ms) | kernels (ms) |", "|---|---|---|---|", *rows, ""])
    print(text)
    if a.output:
        Path(a.output).write_text(text)


if __name__ == "__main__":
    main()
