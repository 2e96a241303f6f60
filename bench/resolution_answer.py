"""Does the filter answer move with resolution? The Gaussian / MIP ratio of the error budget's cone
part (R2 -> R3, relMSE over glossy pixels) and of the total, per scene and alpha, from two
committed reports (issue 25: reports/filters at 256x192 against reports/filters-512 at 512x384;
the seed's march and the ggx-energy mapping, the configurations both have).

    python bench/resolution_answer.py [--low reports/filters] [--high reports/filters-512] [-o bench/results/resolution_answer.md]
"""
from __future__ import annotations

from pathlib import Path

from _common import ROOT, emit, parser
from ssct_drjit.prefilter import question


def ratios(path: Path):
    import pandas as pd
    from ssct_drjit.sweeps import current_names
    d = current_names(pd.read_parquet(path / "results.parquet"))      # march 'seed' is 'growing' now
    d = d[(d.metric == "relmse") & (d["mask"] == "glossy") & (d.cone_mapping == "ggx-energy")]
    if "march" in d:
        d = d[d.march == "growing"]
    d = d.assign(roughness=d.roughness.fillna(-1.0))
    conv = (d.reference_converged.map(lambda v: None if v is None or v != v else bool(v))
            if "reference_converged" in d else pd.Series([None] * len(d), index=d.index))
    out = {"converged": d.assign(_c=conv).groupby(["scene", "roughness"])._c.agg(
        lambda v: None if v.isna().any() else bool(v.all()))}
    for col in ("budget_cone_relmse", "value"):
        p = d.pivot_table(index=["scene", "roughness"], columns="filter", values=col, aggfunc="mean")
        base, cand = question()
        out[col] = p[cand] / p[base]
    res = f"{int(d.width.iloc[0])}x{int(d.height.iloc[0])}"
    return out, res


def main(argv=None):
    ap = parser(__doc__, output=None)
    ap.add_argument("--low", default=str(ROOT / "reports" / "filters"))
    ap.add_argument("--high", default=str(ROOT / "reports" / "filters-512"))
    args = ap.parse_args(argv)
    (lo, rlo), (hi, rhi) = ratios(Path(args.low)), ratios(Path(args.high))
    lines = [f"| scene | alpha | cone part G/M {rlo} | {rhi} | total G/M {rlo} | {rhi} | same side of 1 | "
             f"references converged ({rlo} / {rhi}) |",
             "|---|---|---|---|---|---|---|---|"]
    same = n = unsure = 0
    word = {True: "yes", False: "no", None: "not recorded"}
    for key in hi["budget_cone_relmse"].index:
        if key not in lo["budget_cone_relmse"].index:
            continue
        a, b = lo["budget_cone_relmse"][key], hi["budget_cone_relmse"][key]
        ta, tb = lo["value"][key], hi["value"][key]
        agree = (a < 1) == (b < 1)
        cl, ch = lo["converged"].get(key), hi["converged"].get(key)
        if cl is True and ch is True:
            same += agree
            n += 1
        else:
            unsure += 1
        alpha = "scene" if key[1] < 0 else f"{key[1]:g}"
        lines.append(f"| {key[0]} | {alpha} | {a:.3f} | {b:.3f} | {ta:.3f} | {tb:.3f} | {'yes' if agree else 'no'} | "
                     f"{word[cl]} / {word[ch]} |")
    lines.append(f"\nOn the frames whose references converged at both resolutions, the Gaussian / MIP ratio of the "
                 f"cone part is on the same side of 1 on {same} of {n}; {unsure} shared frames are left out (a reference "
                 "above its target, or no record of it). Side of 1 only: no standard error is compared here.")
    emit("resolution_answer", "\n".join(lines), args.output, argv)


if __name__ == "__main__":
    main()
