"""Sweep answers as Markdown tables, from a sweep's tidy table (one row per frame, configuration,
mask and metric): the filter answer, the error budget's parts, the methods and the depth layers,
and the per-mask winners of a run. Differences within the noise floors (the reference's, and in
the budget also R2's) are called "within the noise".
"""
from __future__ import annotations

from ..measure.metrics import HIGHER_IS_BETTER
from ..reference.status import mark, unconverged


def swept_keys(df) -> list[str]:
    """Configuration columns beyond filter and cone mapping that take more than one value in
    the table (e.g. march, max_roughness, growth, resolution): every report line keeps them
    apart instead of averaging over them."""
    from ..sweeps import QUALITY_KEYS
    keys = [k for k in (*QUALITY_KEYS, "width", "height") if k in df.columns]
    return [k for k in keys if df[k].astype(str).nunique() > 1]


def winners(metric_rows: list[dict]) -> dict[tuple, str]:
    """(mask, metric) -> the filter with the better value, or 'within the noise' when the two
    filters differ by less than the larger reference noise floor of the two."""
    by: dict[tuple, dict] = {}
    for r in metric_rows:
        by.setdefault((r["mask"], r["metric"]), {})[r["filter"]] = r
    out = {}
    for key, fr in by.items():
        vals = {f: r["value"] for f, r in fr.items() if r.get("value") == r.get("value")}
        if len(vals) < 2:
            continue
        higher = next(iter(fr.values())).get("higher_is_better", key[1] in HIGHER_IS_BETTER)
        best = max(vals, key=vals.get) if higher else min(vals, key=vals.get)
        floors = [r.get("noise_floor") for r in fr.values() if r.get("noise_floor") is not None]
        spread = max(vals.values()) - min(vals.values())
        out[key] = "within the noise" if floors and spread <= max(floors) else best
    return out


def _verdict(base, cand, floor) -> str:
    """The candidate filter's (the Gaussian's) verdict against the baseline's (MIP's) on the
    noise floor: its label, the baseline's, 'within the noise' or '-'."""
    if not (base == base and cand == cand):
        return "-"
    if floor == floor and abs(base - cand) <= floor:
        return "within the noise"
    lb, lc = labels()
    return lc if cand < base else lb


def labels() -> tuple[str, str]:
    """The report labels of the poster's two filters (`prefilter.question`): ('MIP', 'Gaussian')."""
    from ..prefilter import PREFILTERS, question
    return tuple(PREFILTERS[n].label for n in question())


def filter_answer_md(df, metric: str = "relmse", cone: str = "ggx-energy") -> str:
    """The filter question in words and tables (Markdown): per swept key value (e.g. march), per
    roughness (median over scenes, share of scenes the Gaussian wins) and per scene, on- and
    off-screen, with the reference noise floor; differences within the larger noise floor of the
    two are marked "within the noise"."""
    from ..prefilter import question
    B, C = question()
    LB, LC = labels()
    keys = swept_keys(df)
    d = df[(df.metric == metric) & (df.cone_mapping == cone) & df["mask"].isin(["onscreen", "offscreen"])]
    lines = []
    groups = d.groupby(keys) if keys else [((), d)]
    for gkey, g in groups:
        gkey = gkey if isinstance(gkey, tuple) else (gkey,)
        title = ", ".join(f"{k} = {v}" for k, v in zip(keys, gkey)) or "all configurations"
        piv = g.pivot_table(index=["scene", "roughness", "mask"], columns="filter", values="value", aggfunc="mean")
        fl = g.groupby(["scene", "roughness", "mask"]).noise_floor.max()
        if not {B, C} <= set(piv.columns):
            continue
        piv = piv.rename(columns={B: "base", C: "cand"})
        unc = g.assign(_u=unconverged(g)).groupby(["scene", "roughness", "mask"])._u.any()
        piv = piv.assign(floor=fl, unconverged=unc)
        se = (g.pivot_table(index=["scene", "roughness", "mask"], columns="filter", values="se", aggfunc="mean")
              if "se" in g and g["se"].notna().any() else None)
        if se is not None and {B, C} <= set(se.columns):
            from .stats import paired_verdict
            piv = piv.assign(se_b=se[B], se_c=se[C])
            piv["verdict"] = [mark(paired_verdict(r.cand, r.se_c, r.base, r.se_b, (LC, LB))
                                   .replace("undecided", "within the noise"), r.unconverged) for r in piv.itertuples()]
        else:
            piv["verdict"] = [mark(_verdict(r.base, r.cand, r.floor), r.unconverged) for r in piv.itertuples()]
        extra = bool(piv.unconverged.any())      # verdicts on unconverged references: counted apart
        lines += [f"### {title}", "", f"{metric}, cone mapping {cone}; per roughness, median over scenes:", "",
                  f"| alpha | mask | {LB} | {LC} | {LC} better | within the noise | "
                  + ("on an unconverged reference | " if extra else "") + "scenes |",
                  "|---|---|---|---|---|---|---|" + ("---|" if extra else "")]
        for (a, mask), h in piv.groupby(level=["roughness", "mask"]):
            n = len(h)
            lines.append(f"| {a if a == a else 'scene'} | {mask} | {h.base.median():.4g} | {h.cand.median():.4g} | "
                         f"{(h.verdict == LC).sum()} | {(h.verdict == 'within the noise').sum()} | "
                         + (f"{int(h.unconverged.sum())} | " if extra else "") + f"{n} |")
        lines += ["", "Per scene:", "", f"| scene | alpha | mask | {LB} | {LC} | noise floor | better |",
                  "|---|---|---|---|---|---|---|"]
        for (scene, a, mask), r in piv.iterrows():
            lines.append(f"| {scene} | {a if a == a else 'scene'} | {mask} | {r.base:.4g} | {r.cand:.4g} | "
                         f"{r.floor:.2g} | {r.verdict} |")
        lines.append("")
    return "\n".join(lines)


BUDGET_PARTS = ("screen", "march", "cone", "fade")


def budget_rows(df, cone: str = "ggx-energy", mask: str = "glossy"):
    """The relMSE rows with a budget over `mask`: SSCT, growing march, no fallback, one layer, plain
    depth filter (the configuration the budget answers are about)."""
    d = df[(df.metric == "relmse") & (df["mask"] == mask) & (df.cone_mapping == cone)
           & df["budget_cone_relmse"].notna()]
    from ..trace.methods import DEFAULT as DEFAULT_METHOD
    for k, v in (("method", DEFAULT_METHOD), ("march", "growing"), ("fallback", "none"), ("layers", 1),
                 ("depth_filter", "plain")):
        if k in d:
            d = d[d[k] == v]
    return d


def budget_table(df, cone: str = "ggx-energy", mask: str = "glossy"):
    """(scene, roughness, filter) -> the budget columns of the relMSE rows (growing march, SSCT,
    default quality), or None when the table has no budget."""
    if "budget_cone_relmse" not in df:
        return None
    d = budget_rows(df, cone, mask)
    if d.empty:
        return None
    cols = [f"budget_{p}_relmse" for p in (*BUDGET_PARTS, "total")] + ["budget_exact_noise_floor", "noise_floor"]
    cols += [c for c in ("budget_cone_vs_exact_relmse", "budget_cone_relmse_se", "budget_total_relmse_se",
                         "budget_cone_vs_exact_relmse_se") if c in d]
    known = d["reference_converged"].fillna(False).astype(bool) if "reference_converged" in d else False
    d = d.assign(reference_unconverged=unconverged(d).astype(float),      # > 0: some row's reference
                 reference_converged_all=known)                           # every row's known to converge
    return d.groupby(["scene", "roughness", "filter"], dropna=False).agg(
        {**{c: "mean" for c in cols + ["reference_unconverged"]}, "reference_converged_all": "all"})


def part_verdict(m, g, part: str, floor: float) -> str:
    """MIP's and the Gaussian's budget rows on a part ('cone' or 'total'): the paired verdict on
    the standard errors of their relMSEs (`stats.paired_verdict`, 'undecided' within 1.96 x
    their sum), or on a table without them the noise floor's ('within the noise')."""
    from .stats import paired_verdict
    col = f"budget_{part}_relmse"
    se_g, se_m = g.get(col + "_se", float("nan")), m.get(col + "_se", float("nan"))
    if se_g == se_g and se_m == se_m:
        return paired_verdict(g[col], se_g, m[col], se_m, labels()[::-1])
    return _verdict(m[col], g[col], floor)


def _ratio(a, b, col) -> str:
    """a[col] / b[col] to 3 decimals, '-' where the column is absent or b's is 0."""
    if col not in a or col not in b or not b[col] or b[col] != b[col]:
        return "-"
    return f"{a[col] / b[col]:.3f}"


def filter_pairs(t):
    """(scene, roughness, MIP's row, the Gaussian's row, noise floor) per frame of a
    `budget_table` with both filters. R2 is the frame's, shared by both filters: it cancels in the
    difference of their cone parts (R3_G - R2) - (R3_M - R2), which only the reference's noise
    can blur, so the floor is the larger of the two rows' reference noise floors."""
    from ..prefilter import question
    for (scene, a), h in t.groupby(level=["scene", "roughness"], dropna=False):
        h = h.droplevel([0, 1])
        if set(question()) <= set(h.index):
            m, g = (h.loc[n] for n in question())
            yield scene, a, m, g, max(m.noise_floor, g.noise_floor)


def budget_answer_md(df, cone: str = "ggx-energy", mask: str = "glossy") -> str:
    """The error budget in words and tables: per roughness (median over scenes) the relMSE of
    each part (budget.py) and which dominates; the filter answer on the cone-and-pre-filter part
    (Gaussian / MIP; the difference of the two parts is that of their R3s, R2 being the frame's,
    so only the reference's noise floor bounds it) beside the answer on the total."""
    t = budget_table(df, cone, mask)
    if t is None:
        return ""
    lines = [f"## Where the error comes from ({mask} pixels, relMSE parts that add up to the total)", "",
             "Rungs: R0 reference, R1 screen-visible reference, R2 exact screen-space integral (converged "
             "SSSR), R3 SSCT without edge fade, R4 SSCT. Parts: screen R0-R1, march R1-R2, cone and "
             "pre-filter R2-R3, fade R3-R4.", "",
             "| alpha | filter | screen | march | cone | fade | total | largest part |", "|---|---|---|---|---|---|---|---|"]
    for (a, f), h in t.groupby(level=["roughness", "filter"], dropna=False):
        med = {p: h[f"budget_{p}_relmse"].median() for p in (*BUDGET_PARTS, "total")}
        top = max(BUDGET_PARTS, key=lambda p: med[p])
        lines.append(f"| {a if a == a else 'scene'} | {f} | " + " | ".join(f"{med[p]:.4g}" for p in BUDGET_PARTS)
                     + f" | {med['total']:.4g} | {top} |")
    lines += ["", "The filter question on the part the filter controls (cone and pre-filter) beside the total, "
              "and the cone's distance to R2 itself (relMSE of R3 against R2: the part is a difference of two "
              "totals, which can move with resolution where the distance does not); "
              "'undecided' where the filters' relMSEs differ by less than 1.96 x the sum of their standard errors "
              "from the reference's noise ('within the noise' on tables older than those: less than its noise "
              "floor); R2 is the frame's, the same for both filters: it cancels in their difference, not in their "
              "ratio:", "",
              "| scene | alpha | cone part {b} | {c} | {c} / {b} | distance to R2: {c} / {b} | on the cone part | on the total |"
              .format(b=labels()[0], c=labels()[1]),
              "|---|---|---|---|---|---|---|---|"]
    for scene, a, m, g, floor in filter_pairs(t):
        unc = bool(m.reference_unconverged > 0 or g.reference_unconverged > 0)
        lines.append(f"| {scene} | {a if a == a else 'scene'} | {m.budget_cone_relmse:.4g} | {g.budget_cone_relmse:.4g} | "
                     f"{g.budget_cone_relmse / m.budget_cone_relmse if m.budget_cone_relmse else float('nan'):.3f} | "
                     f"{_ratio(g, m, 'budget_cone_vs_exact_relmse')} | "
                     f"{mark(part_verdict(m, g, 'cone', floor), unc)} | "
                     f"{mark(part_verdict(m, g, 'total', floor), unc)} |")
    return "\n".join(lines) + "\n"


def content_answer_md(df, cone: str = "ggx-energy", mask: str = "glossy") -> str:
    """The filter answer per content class (scenes.content_class): for each pre-filter against
    MIP, the median over a class's scenes of the ratio of the cone part (R2->R3), of the cone's
    distance to R2 (R3 against R2, the part's own measure: the part is a difference of two
    totals) and of the total, per roughness; then whether the Gaussian's answer changes with
    content. Empty without a budget or a content column."""
    t = budget_table(df, cone, mask)
    if t is None or "content" not in df:
        return ""
    import numpy as np
    d = budget_rows(df, cone, mask)
    cols = ["budget_cone_relmse", "budget_cone_vs_exact_relmse", "budget_total_relmse"]
    d = d.assign(_conv=d["reference_converged"].fillna(False).astype(bool) if "reference_converged" in d else False)
    g = d.groupby(["content", "scene", "roughness", "filter"], dropna=False).agg(
        {**{c: "mean" for c in cols}, "_conv": "all"})
    from ..prefilter import question
    B, C = question()
    LB, LC = labels()
    filters = [f for f in sorted(d["filter"].unique()) if f != B]
    if not filters or B not in set(d["filter"]):
        return ""
    rows = []
    for (content, scene, a), h in g.groupby(level=["content", "scene", "roughness"], dropna=False):
        h = h.droplevel([0, 1, 2])
        if B not in h.index:
            continue
        for f in filters:
            if f in h.index:
                rows.append((content, a, f, scene, *(h.loc[f, c] / h.loc[B, c] if h.loc[B, c] else np.nan
                                                     for c in cols), bool(h.loc[f, "_conv"] and h.loc[B, "_conv"])))
    if not rows:
        return ""
    import pandas as pd
    r = pd.DataFrame(rows, columns=["content", "roughness", "filter", "scene", "part", "distance", "total", "converged"])
    out = int((~r.converged).sum())
    lines = [f"## The filter answer per content ({mask} pixels)", "",
             f"Median over each class's scenes of the pre-filter's value over {LB}'s (below 1: better than {LB}): "
             "the cone part (R2-R3 of the budget), the cone's distance to the exact screen-space integral "
             "(relMSE of R3 against R2: the part is a difference of two totals, this is the distance itself) "
             f"and the total (R4 against R0); over the frames whose references converged ({out} "
             f"(frame, filter) pair{'' if out == 1 else 's'} left out).", "",
             f"| content | alpha | filter | scenes | cone part / {LB} | distance / {LB} | total / {LB} |",
             "|---|---|---|---|---|---|---|"]
    med = r[r.converged].groupby(["content", "roughness", "filter"], dropna=False).agg(
        scenes=("scene", "nunique"), part=("part", "median"), distance=("distance", "median"),
        total=("total", "median"))
    for (content, a, f), m in med.iterrows():
        lines.append(f"| {content} | {a if a == a else 'scene'} | {f} | {int(m.scenes)} | {m.part:.3f} | "
                     f"{m.distance:.3f} | {m.total:.3f} |")
    gauss = r[(r["filter"] == C) & r.converged]
    if not gauss.empty:
        from .stats import across
        st = {c: across(h.distance, np.ones(len(h)), (LC, LB)) for c, h in gauss.groupby("content")}
        lines += ["", f"{LC} / {LB} on the distance per class, over its frames whose references converged "
                  f"({int((~r[r['filter'] == C].converged).sum())} left out): median [bootstrap 95% interval], "
                  "answer: " + "; ".join(f"{c} {a.interval()} {a.answer}" for c, a in st.items()) + "."]
        apart = [(a, b) for a in st for b in st if a < b and st[a].n >= 3 and st[b].n >= 3
                 and (st[a].high < st[b].low or st[b].high < st[a].low)]
        lines.append("The answer moves with content: the intervals of " + ", ".join(f"{a} and {b}" for a, b in apart)
                     + " do not overlap." if apart else
                     "Every class's interval overlaps every other's: these rows cannot tell whether the answer "
                     "moves with content.")
    return "\n".join(lines) + "\n"


class Settings:
    """Attribute access to a configuration's settings (a row, a dict or TraceParams), missing
    fields (or NaN, in a table of several methods) at TraceParams' defaults: what a method's
    `label` reads."""

    def __init__(self, src):
        from ..trace import TraceParams
        self._src, self._defaults = src, TraceParams()

    def __getattr__(self, k):
        src = self._src
        # a dict or a pandas row by key (a row's attribute `filter` is a method), else an attribute
        v = src.get(k, None) if hasattr(src, "get") else getattr(src, k, None)
        try:
            bad = v is None or v != v
        except (TypeError, ValueError):
            bad = False
        return getattr(self._defaults, k) if bad else v


def label_of(row, short: bool = False) -> str:
    """A configuration's label from its method's declaration (`trace.methods`)."""
    from ..trace.methods import get
    s = Settings(row)
    return get(str(s.method)).label(s, short)


def config_label(r) -> str:
    """'SSCT mip', 'SSCT gaussian + probe', 'SSSR 4 rays ratio + probe', ... of a row: its
    method's label (`trace.methods`), and the fallback."""
    fb = " + probe" if getattr(r, "fallback", "none") == "probe" else ""
    return label_of(r) + fb


def methods_answer_md(df, metric: str = "relmse", mask: str = "glossy") -> str:
    """SSCT with and without the probe fallback against stochastic SSR (Markdown): per scene
    and roughness, `metric` over `mask` of every configuration, the best in bold, and the
    probe's effect on SSCT (with / without, per filter)."""
    d = df[(df.metric == metric) & (df["mask"] == mask)].copy()
    if d.empty:
        return ""
    d["config"] = [config_label(r) for r in d.itertuples()]
    order = sorted(d.config.unique(), key=lambda c: (not c.startswith("SSCT"), "probe" in c, c))
    piv = d.pivot_table(index=["scene", "roughness"], columns="config", values="value", aggfunc="mean")[order]
    lines = [f"### {metric} over {mask} pixels", "", "| scene | alpha | " + " | ".join(order) + " |",
             "|---|---|" + "---|" * len(order)]
    for (scene, a), row in piv.iterrows():
        best = row.min()
        cells = [(f"**{v:.3g}**" if v == best else f"{v:.3g}") if v == v else "-" for v in row]
        lines.append(f"| {scene} | {a if a == a else 'scene'} | " + " | ".join(cells) + " |")
    from ..prefilter import PREFILTERS
    for flt in PREFILTERS:               # every pre-filter, by its record's rank
        a_, b_ = f"SSCT {flt}", f"SSCT {flt} + probe"
        if a_ in piv and b_ in piv:
            ratio = piv[b_] / piv[a_]
            lines += ["", f"SSCT {flt}: with the probe / without, per scene and alpha: "
                      + ", ".join(f"{s} {a}: {v:.2f}x" for (s, a), v in ratio.items()),
                      f"(median {ratio.median():.2f}x)"]
    return "\n".join(lines) + "\n"


_LAYER_CONFIGS = ((1, "plain"), (1, "edge"), (2, "plain"), (2, "edge"))


def _layer_label(layers, depth_filter) -> str:
    return f"{int(layers)} layer{'s' if int(layers) > 1 else ''}, {depth_filter}"


def layers_answer_md(df, metric: str = "relmse", mask: str = "glossy") -> str:
    """The poster's future work (Markdown): per filter, `metric` over `mask` of 1 and 2 depth
    layers with the plain and the edge-aware depth filter, per scene and roughness (best in
    bold), then the two effects as ratios: 2 layers / 1 (plain depth) and edge / plain (1 layer),
    with their medians and the counts of frames each lowers or raises by more than 1%."""
    need = {"layers", "depth_filter"}
    if not need <= set(df.columns):
        return ""
    d = df[(df.metric == metric) & (df["mask"] == mask)].copy()
    if d.empty:
        return ""
    d["config"] = [_layer_label(r.layers, r.depth_filter) for r in d.itertuples()]
    d["roughness"] = d["roughness"].fillna(-1.0)      # a scene's own roughness (pivots drop NaN)
    order = [_layer_label(*c) for c in _LAYER_CONFIGS if _layer_label(*c) in set(d.config)]
    alpha = lambda a: "scene" if a < 0 else a        # noqa: E731
    lines = [f"### {metric} over {mask} pixels", ""]
    from ..prefilter import question
    for flt in sorted(d["filter"].unique(), key=lambda f: f != question()[0]):     # the baseline first
        piv = d[d["filter"] == flt].pivot_table(index=["scene", "roughness"], columns="config",
                                                values="value", aggfunc="mean")
        cols = [c for c in order if c in piv]
        piv = piv[cols]
        lines += [f"{flt}:", "", "| scene | alpha | " + " | ".join(cols) + " |", "|---|---|" + "---|" * len(cols)]
        for (scene, a), row in piv.iterrows():
            best = row.min()
            cells = [(f"**{v:.3g}**" if v == best else f"{v:.3g}") if v == v else "-" for v in row]
            lines.append(f"| {scene} | {alpha(a)} | " + " | ".join(cells) + " |")
        for num, den, what in (("2 layers, plain", "1 layer, plain", "2 layers / 1 layer (plain depth)"),
                               ("1 layer, edge", "1 layer, plain", "edge-aware / plain depth (1 layer)")):
            if num in piv and den in piv:
                ratio = (piv[num] / piv[den]).dropna()
                better, worse = int((ratio < 0.99).sum()), int((ratio > 1.01).sum())
                lines += ["", f"{flt}, {what}: " + ", ".join(
                    f"{s} {alpha(a)}: {v:.2f}x" for (s, a), v in ratio.items())
                    + f" (median {ratio.median():.2f}x; more than 1% lower on {better}, higher on "
                    f"{worse} of {len(ratio)} frames)"]
        lines.append("")
    return "\n".join(lines) + "\n"
