"""Can the Gaussian pyramid replace the Gaussian stack? Reads a sweep of both (and MIP).

    ssct sweep bench/configs/gaussian-pyramid.toml -o results/gaussian-pyramid
    python bench/gaussian_pyramid.py results/gaussian-pyramid [-o bench/results/gaussian_pyramid.md]

Per scene, roughness and mask (glossy, onscreen, offscreen): relMSE against the reference of
MIP, the stack and the pyramid, the pyramid - stack difference, and the verdict: "same" where
it is within the reference noise floor of the row, else which one is lower. The budget's
cone-and-pre-filter part (`budget_cone_relmse`, the part the filter controls) likewise. No
numbers are kept here: all come from the sweep's rows. Their costs: `ssct bench` (frame_time.md).
"""
from __future__ import annotations

import sys

import pandas as pd

FILTERS = ("mip", "gaussian", "gaussian-pyramid")


def _verdict(stack: float, pyr: float, floor: float) -> str:
    if not (stack == stack and pyr == pyr):
        return "-"
    if floor == floor and abs(pyr - stack) <= floor:
        return "same"
    return "pyramid" if pyr < stack else "stack"


def tables(df: pd.DataFrame, metric: str = "relmse") -> str:
    d = df[(df.metric == metric) & df["filter"].isin(FILTERS)]
    d = d.assign(roughness=d["roughness"].fillna(-1.0))      # a scene's own roughness: 'scene'
    missing = [f for f in FILTERS if f not in set(d["filter"])]
    if missing:
        raise SystemExit(f"gaussian_pyramid: the sweep has no rows of filter {', '.join(missing)}")
    idx = ["scene", "roughness", "mask"]
    piv = d.pivot_table(index=idx, columns="filter", values="value", aggfunc="mean")
    floor = d.groupby(idx).noise_floor.max()
    cone = d.pivot_table(index=idx, columns="filter", values="budget_cone_relmse", aggfunc="mean")
    out = [f"{metric} against the reference; `same`: |pyramid - stack| <= the row's reference noise floor.", "",
           "| scene | alpha | mask | MIP | stack | pyramid | pyramid - stack | noise floor | lower | "
           "cone part: stack | pyramid | lower |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    verdicts, cone_verdicts = [], []
    for key, r in piv.iterrows():
        fl = float(floor.loc[key])
        v = _verdict(r["gaussian"], r["gaussian-pyramid"], fl)
        c = cone.loc[key] if key in cone.index else None
        cs, cp = (float(c["gaussian"]), float(c["gaussian-pyramid"])) if c is not None else (float("nan"),) * 2
        cv = _verdict(cs, cp, fl)
        verdicts.append((key[2], v))
        cone_verdicts.append((key[2], cv))
        a = key[1] if key[1] >= 0 else "scene"
        out.append(f"| {key[0]} | {a} | {key[2]} | {r['mip']:.4g} | {r['gaussian']:.4g} | {r['gaussian-pyramid']:.4g} | "
                   f"{r['gaussian-pyramid'] - r['gaussian']:+.2g} | {fl:.2g} | {v} | {cs:.4g} | {cp:.4g} | {cv} |")
    def against_mip(x, m, fl):
        return "same" if abs(x - m) <= fl else ("lower" if x < m else "higher")
    differ = [(key, against_mip(r["gaussian"], r["mip"], float(floor.loc[key])),
               against_mip(r["gaussian-pyramid"], r["mip"], float(floor.loc[key]))) for key, r in piv.iterrows()]
    differ = [d for d in differ if d[1] != d[2]]
    out += ["", f"Against MIP (lower / higher / within the row's noise floor) the pyramid's verdict is the "
            f"stack's on {len(piv) - len(differ)} of {len(piv)} rows; the others (scene, alpha, mask: stack, "
            "pyramid): " + ("; ".join(f"{k[0]} {k[1] if k[1] >= 0 else 'scene'} {k[2]}: {a}, {b}" for k, a, b in differ)
                            or "none")]
    ratio = (piv["gaussian-pyramid"] / piv["gaussian"]).rename("ratio").reset_index()
    out += ["", "| mask | rows | same | pyramid lower | stack lower | cone part: same | pyramid lower | stack lower | "
            "pyramid / stack: median, min, max |", "|---|---|---|---|---|---|---|---|---|"]
    for mask in sorted({m for m, _ in verdicts}):
        vs = [v for m, v in verdicts if m == mask]
        cs = [v for m, v in cone_verdicts if m == mask]
        r = ratio[ratio["mask"] == mask]["ratio"].dropna()
        out.append(f"| {mask} | {len(vs)} | {vs.count('same')} | {vs.count('pyramid')} | {vs.count('stack')} | "
                   f"{cs.count('same')} | {cs.count('pyramid')} | {cs.count('stack')} | "
                   f"{r.median():.3f}, {r.min():.3f}, {r.max():.3f} |")
    return "\n".join(out)


if __name__ == "__main__":
    from sweep_tables import main
    sys.exit(main("gaussian_pyramid", __doc__, tables, ("metric", "relmse")))
