"""Each cone variant's distance to the exact screen-space integral (issue 26): relMSE of R3 (the
method without edge fade) against R2 (converged SSSR, `budget.frame_exact`) over glossy pixels,
on the frames of a sweep config (default bench/configs/cone-variants.toml).

    python bench/cone_distance.py [--config bench/configs/cone-variants.toml] [-o bench/results/cone_distance.md]

The budget's cone part (R2 -> R3 in `bench/cone_variants.py`) is a difference of totals
against the reference, and goes negative where a variant's error cancels the screen and march
parts; this is the distance itself (sweeps since this script carry it as
`budget_cone_vs_exact_relmse`). Per scene and alpha: SSCT's distance with each filter, each
variant's with each filter and its best over SSCT's best; then per variant on how many
scenes it halves the distance at some alpha in 0.05-0.3.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from _common import BENCH, emit, parser
from ssct_drjit import use_variant


def measure(config: str) -> list[dict]:
    from ssct_drjit.measure import budget as B
    from ssct_drjit.measure.metrics import relmse
    from ssct_drjit.pipeline import prepare_frame
    from ssct_drjit.sweeps import config_params, frame_spec, load_config
    sweep = load_config(config)
    groups: dict = {}
    for c in sweep.configs:
        groups.setdefault(frame_spec(sweep, c), []).append(c)
    rows = []
    for spec, configs in groups.items():
        t0 = time.perf_counter()
        frame = prepare_frame(spec, with_probe=False)
        mask = frame.masks["glossy"]
        ex = B.frame_exact(frame.gbuffer, config_params(configs[0]), mask)
        for c in configs:
            p = config_params(c)
            name = f"ssct-subcones-{p.sub_cones}" if p.method == "ssct-subcones" else p.method
            name += "" if p.first_hit else " as written"
            cone = B.cone_rung(frame.gbuffer, p)
            rows.append({"scene": Path(c.scene).stem, "roughness": c.roughness, "filter": c.filter, "method": name,
                         "distance": relmse(cone, ex.radiance, mask)[0],
                         "floor": B.noise_floor(ex.variance, ex.radiance, mask)})
        print(f"{Path(spec.scene).stem} a={spec.roughness}: R2 {ex.runs} runs, {time.perf_counter() - t0:.1f} s",
              file=sys.stderr, flush=True)
    return rows


def _order(name: str):
    base, _, written = name.partition(" ")
    head, _, k = base.rpartition("-")
    return (head, int(k), written) if k.isdigit() else (base, 0, written)


def table(rows) -> str:
    import pandas as pd
    d = pd.DataFrame(rows)
    d["roughness"] = d["roughness"].fillna(-1.0)
    idx = ["scene", "roughness"]
    piv = d.pivot_table(index=idx, columns=["method", "filter"], values="distance", aggfunc="mean")
    floor = d.groupby(idx)["floor"].max()
    filters = sorted(d["filter"].unique())
    variants = sorted((m for m in d["method"].unique() if m != "ssct"), key=_order)
    head = ["scene", "alpha", *[f"SSCT {f}" for f in filters]]
    for v in variants:
        head += [f"{v} {f}" for f in filters] + [f"{v} best / SSCT best"]
    head += ["R2 noise floor"]
    out = ["relMSE of R3 (no fade) against R2 (the exact screen-space integral), glossy pixels.", "",
           "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    wins = {v: set() for v in variants}
    scenes = set()
    for key in piv.index:
        base = min(piv.loc[key][("ssct", f)] for f in filters)
        cells = [key[0], f"{key[1]:g}" if key[1] >= 0 else "scene", *[f"{piv.loc[key][('ssct', f)]:.4g}" for f in filters]]
        for v in variants:
            best = min(piv.loc[key][(v, f)] for f in filters)
            cells += [f"{piv.loc[key][(v, f)]:.4g}" for f in filters] + [f"{best / base:.2f}"]
            if 0.05 <= key[1] <= 0.3:
                scenes.add(key[0])
                if best <= 0.5 * base:
                    wins[v].add(key[0])
        cells.append(f"{float(floor.loc[key]):.2g}")
        out.append("| " + " | ".join(cells) + " |")
    out.append("")
    for v in variants:
        out.append(f"- {v}: halves the distance against the better SSCT at some alpha in 0.05-0.3 on "
                   f"{len(wins[v])} of {len(scenes)} scenes ({', '.join(sorted(wins[v])) or 'none'}).")
    return "\n".join(out)


def main(argv=None):
    ap = parser(__doc__, output=None)
    ap.add_argument("--config", default=str(BENCH / "configs" / "cone-variants.toml"))
    args = ap.parse_args(argv)
    use_variant()
    text = table(measure(args.config))
    emit("cone_distance", text, args.output, argv)


if __name__ == "__main__":
    main()
