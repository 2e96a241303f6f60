"""Cone variants against plain SSCT on the error budget (issue 26). Reads a sweep of methods.

    ssct sweep bench/configs/cone-variants.toml -o results/cone-variants
    python bench/cone_variants.py results/cone-variants [-o bench/results/cone_variants.md]

Per scene and roughness (glossy pixels): the cone-and-pre-filter part of the budget
(`budget_cone_relmse`, R2 -> R3) and the total relMSE of SSCT with MIP and with the Gaussian,
and of each variant with each filter; the variant's part over the better SSCT's. The issue's
target: a variant that halves the part against the better of MIP and Gaussian SSCT at alpha
0.05-0.3 on at least 5 of the 7 built-in scenes with a roughness axis. All numbers come from
the sweep's rows; costs: `ssct bench` / bench/run_time_vs_error.py.
"""
from __future__ import annotations

import sys

import pandas as pd


def variant_name(r) -> str:
    """A row's method, with its sub-cone count for 'ssct-subcones' ('ssct-subcones-4')."""
    if r.method == "ssct-subcones":
        return f"ssct-subcones-{int(r.sub_cones)}"
    return r.method


def _variant_order(name: str):
    head, _, k = name.rpartition("-")
    return (head, int(k)) if k.isdigit() else (name, 0)


def tables(df: pd.DataFrame, mask: str = "glossy") -> str:
    d = df[(df.metric == "relmse") & (df["mask"] == mask) & df["budget_cone_relmse"].notna()]
    d = d.assign(roughness=d["roughness"].fillna(-1.0))      # a scene's own roughness: 'scene'
    if d.empty:
        raise SystemExit("cone_variants: the sweep has no budget rows")
    d = d.assign(method=[variant_name(r) for r in d.itertuples()])
    variants = sorted((m for m in d["method"].unique() if m != "ssct"), key=_variant_order)
    idx = ["scene", "roughness"]
    cone = d.pivot_table(index=idx, columns=["method", "filter"], values="budget_cone_relmse", aggfunc="mean")
    total = d.pivot_table(index=idx, columns=["method", "filter"], values="value", aggfunc="mean")
    floor = d.groupby(idx).noise_floor.max()
    filters = sorted(d["filter"].unique())
    head = ["scene", "alpha", *[f"cone: SSCT {f}" for f in filters]]
    for v in variants:
        head += [f"{v} {f}" for f in filters] + [f"{v} best / SSCT best"]
    head += ["total: SSCT best", *[f"{v} best" for v in variants], "noise floor"]
    out = [f"relMSE over {mask} pixels: the cone-and-pre-filter part (R2 -> R3) and the total.", "",
           "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    wins = {v: set() for v in variants}
    scenes = {v: set() for v in variants}
    for key in cone.index:
        base = min(cone.loc[key][("ssct", f)] for f in filters)
        cells = [key[0], f"{key[1]:g}" if key[1] >= 0 else "scene",
                 *[f"{cone.loc[key][('ssct', f)]:.4g}" for f in filters]]
        for v in variants:
            best = min(cone.loc[key][(v, f)] for f in filters)
            cells += [f"{cone.loc[key][(v, f)]:.4g}" for f in filters] + [f"{best / base:.2f}"]
            if 0.05 <= key[1] <= 0.3:
                scenes[v].add(key[0])
                if best <= 0.5 * base:
                    wins[v].add(key[0])
        cells += [f"{min(total.loc[key][('ssct', f)] for f in filters):.4g}",
                  *[f"{min(total.loc[key][(v, f)] for f in filters):.4g}" for v in variants],
                  f"{float(floor.loc[key]):.2g}"]
        out.append("| " + " | ".join(cells) + " |")
    out.append("")
    for v in variants:
        out.append(f"- {v}: halves the cone part against the better SSCT at some alpha in 0.05-0.3 on "
                   f"{len(wins[v])} of {len(scenes[v])} scenes ({', '.join(sorted(wins[v])) or 'none'}).")
    out.append("- A part is a difference of totals against the reference: a negative one (the variant's total "
               "below R2's, its error cancelling the screen and march parts) counts as halved here. "
               "bench/cone_distance.py measures the distance to R2 itself (bench/results/cone_distance.md).")
    return "\n".join(out)


if __name__ == "__main__":
    from sweep_tables import main
    sys.exit(main("cone_variants", __doc__, tables, ("mask", "glossy")))
