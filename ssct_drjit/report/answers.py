"""The README's and docs/findings.md's answers, made from committed report rows as statistics
(`stats`): the filter answer per roughness, the estimator answer with its ties, the answer per
content class, and findings.md's statements with their counter-examples. Rows whose reference
missed its target are left out and counted. `docs.BLOCKS` places them."""
from __future__ import annotations

from pathlib import Path

from .pages import code_versions


def _rows(root: Path, report: str):
    import pandas as pd

    from ..sweeps import current_names
    return current_names(pd.read_parquet(root / "reports" / report / "results.parquet"))


def _se(row, col: str) -> float:
    """A row's standard-error column, NaN where the table predates it."""
    v = row.get(col, float("nan")) if hasattr(row, "get") else getattr(row, col, float("nan"))
    return float(v) if v == v and v is not None else float("nan")


def filter_verdicts(df, cone: str = "ggx-energy", mask: str = "glossy"):
    """One row per (scene, roughness) of a budget table: the Gaussian / MIP ratio of the cone
    part, whether both references converged, and the paired verdicts (`stats.paired_verdict`)
    on the cone part and on the total. The standard errors are those of relMSE(R3, R0) and
    relMSE(R4, R0) (R2 cancels in the difference); a table without them is judged by the larger
    noise floor (`tables._verdict`, 'within the noise' read as undecided)."""
    import pandas as pd

    from .stats import UNDECIDED, paired_verdict
    from .tables import _verdict, budget_table, filter_pairs, labels
    out = []
    names = labels()[::-1]          # (candidate, baseline): ('Gaussian', 'MIP')
    for scene, a, m, g, floor in filter_pairs(budget_table(df, cone, mask)):
        has_se = _se(g, "budget_cone_relmse_se") == _se(g, "budget_cone_relmse_se")
        verdicts = {}
        for part in ("cone", "total"):
            col = f"budget_{part}_relmse"
            if has_se:
                verdicts[part] = paired_verdict(g[col], _se(g, col + "_se"), m[col], _se(m, col + "_se"), names)
            else:
                v = _verdict(m[col], g[col], floor)
                verdicts[part] = UNDECIDED if v == "within the noise" else v
        out.append({"scene": scene, "roughness": a, "cand": g.budget_cone_relmse, "base": m.budget_cone_relmse,
                    "ratio": g.budget_cone_relmse / m.budget_cone_relmse if m.budget_cone_relmse else float("nan"),
                    "converged": bool(g.reference_converged_all and m.reference_converged_all),
                    "paired_se": has_se, **verdicts})
    return pd.DataFrame(out)


def _counts(verdicts) -> str:
    """'candidate / baseline / undecided' counts of per-frame verdicts."""
    from .tables import labels
    return " / ".join(str(int((verdicts == k).sum())) for k in (*labels()[::-1], "undecided"))


def answer(root: Path) -> str:
    """README's answer: per roughness, the filter answer over the frames whose references
    converged (median ratio, its bootstrap interval, Wilcoxon p, per-frame paired verdicts;
    reports/filters) and the best estimator with its ties (reports/methods)."""
    from .stats import across
    from .tables import labels
    df = _rows(root, "filters")
    v = filter_verdicts(df)
    v = v[v.roughness == v.roughness]          # the roughness axis (roughness-map has its own)
    kept = v[v.converged]
    se_note = ("the paired z of the two relMSEs, standard errors from the reference's noise, |z| < 1.96 "
               "undecided" if kept.paired_se.all() else "within the larger reference noise floor: undecided")
    lines = ["Pre-filter, Gaussian stack against MIP, on SSCT's glossy pixels ([reports/filters]"
             "(reports/filters/README.md), 256x192, code " + code_versions(df) + "), on the part the pre-filter "
             "controls (cone and pre-filter, R2 -> R3) and on the whole error (R0 -> R4). Only frames whose "
             f"reference reached its noise target: {len(kept)} of {len(v)} ({len(v) - len(kept)} left out). "
             "The Gaussian / MIP ratio of the cone part's relMSE: median over frames, its bootstrap 95% interval "
             "over frames and the Wilcoxon signed-rank p of the paired differences; the answer is 'undecided' "
             "where the interval holds 1 or p >= 0.05 (or fewer than 3 frames). Per frame, which is lower "
             f"({se_note}):", "",
             "| alpha | frames | left out | cone part, G / M: median [95% CI] | Wilcoxon p | answer | "
             "cone part: G / M / undecided | total: G / M / undecided |",
             "|---|---|---|---|---|---|---|---|"]
    for a, h in v.groupby("roughness"):
        k = h[h.converged]
        st = across(k.cand, k.base, labels()[::-1])
        lines.append(f"| {a:g} | {len(k)} | {len(h) - len(k)} | {st.interval()} | {st.p_text()} | {st.answer} | "
                     f"{_counts(k.cone)} | {_counts(k.total)} |")
    lines += ["", *_methods_answer(root)]
    return "\n".join(lines) + "\n"


def _methods_answer(root: Path) -> list[str]:
    """The estimator answer: per roughness, the configurations with the lowest glossy relMSE on
    most scenes (converged references only), where every configuration within the paired 95%
    bound of a scene's lowest counts as lowest there too; configurations tied on that count are
    all named."""
    from .stats import Z
    from .tables import config_label
    m = _rows(root, "methods")
    m = m[(m.metric == "relmse") & (m["mask"] == "glossy")].copy()
    conv = m.reference_converged.fillna(False).astype(bool) if "reference_converged" in m else m.value != m.value
    m["config"] = [config_label(r) for r in m.itertuples()]
    m["se"] = m["se"].astype(float) if "se" in m else float("nan")
    out_n = int((~conv).sum())
    m = m[conv]
    lines = ["Estimator ([reports/methods](reports/methods/README.md), 320x240, code " + code_versions(m)
             + f"): per roughness, the configuration with the lowest glossy relMSE on most scenes, on references "
             f"that reached their target ({out_n} rows left out); on a scene, every configuration within "
             "1.96 x the two standard errors of the lowest counts as lowest too, and configurations "
             "tied on the count are all named:", "",
             "| alpha | scenes | lowest | scenes it is lowest on | lowest SSCT configuration | scenes |",
             "|---|---|---|---|---|---|"]
    if m.empty:
        return lines + ["| - | 0 | - | - | - | - |"]

    def lowest(h):
        counts: dict[str, int] = {}
        for _, s in h.groupby("scene"):
            s = s.groupby("config").agg(value=("value", "mean"), se=("se", "mean"))
            b = s.value.idxmin()
            se = s.se.fillna(0.0) + (s.se[b] if s.se[b] == s.se[b] else 0.0)
            for c in s.index[(s.value - s.value[b]) <= Z * se]:
                counts[c] = counts.get(c, 0) + 1
        top = max(counts.values())
        return " = ".join(sorted(c for c, n in counts.items() if n == top)), top

    for a, h in m.groupby("roughness"):
        best, n = lowest(h)
        s = h[h.config.str.startswith("SSCT")]
        best_s, n_s = lowest(s)
        lines.append(f"| {a:g} | {h.scene.nunique()} | {best} | {n} of {h.scene.nunique()} | {best_s} | "
                     f"{n_s} of {s.scene.nunique()} |")
    return lines


def content(root: Path) -> str:
    """README's per-content answer (reports/content): per class, the Gaussian / MIP ratio of the
    cone's distance to R2 over its converged frames, median with its bootstrap interval, and
    how many scenes and frames stand behind it."""
    from ..prefilter import question
    from .stats import across
    from .tables import budget_rows, labels
    B, C = question()
    df = _rows(root, "content")
    d = budget_rows(df)
    conv = d.reference_converged.fillna(False).astype(bool)
    d = d.assign(_conv=conv)
    g = d.groupby(["content", "scene", "roughness", "filter"], dropna=False).agg(
        value=("budget_cone_vs_exact_relmse", "mean"), conv=("_conv", "all")).unstack("filter")
    g = g[g["value"][B].notna() & g["value"][C].notna()]
    ok = g["conv"][B].astype(bool) & g["conv"][C].astype(bool)
    lines = ["Per content ([reports/content](reports/content/README.md), code " + code_versions(df)
             + "): the Gaussian / MIP ratio of the cone's distance to R2 (relMSE of R3 against R2), median over a "
             "class's frames whose reference reached its target, its bootstrap 95% interval and Wilcoxon p; "
             "'undecided' where the interval holds 1 or p >= 0.05:", "",
             "| class | scenes | frames | left out | G / M: median [95% CI] | Wilcoxon p | answer |",
             "|---|---|---|---|---|---|---|"]
    for c, h in g.groupby(level="content"):
        k = h[ok.loc[h.index]]
        st = across(k["value"][C], k["value"][B], labels()[::-1])
        scenes = k.index.get_level_values("scene").nunique()
        lines.append(f"| {c} | {scenes} | {len(k)} | {len(h) - len(k)} | {st.interval()} | {st.p_text()} | "
                     f"{st.answer}{'' if scenes >= 3 else ' (fewer than 3 scenes)'} |")
    return "\n".join(lines) + "\n"


def _frames(pairs) -> str:
    """'look-down 0.02, 0.05; spheres 0.2' from (scene, roughness) pairs ('none' if empty)."""
    by: dict[str, list] = {}
    for scene, a in pairs:
        by.setdefault(scene, []).append(a)
    return "; ".join(f"{s} " + ", ".join("map" if a != a else f"{a:g}" for a in sorted(v)) for s, v in sorted(by.items())) \
        or "none"


def _others(other) -> str:
    """(scene, roughness, filter, part) budgets grouped as 'screen: look-down 0.02, 0.05 (both
    filters); veach-plates 0.1 (mip)'."""
    by: dict[tuple, set] = {}
    for scene, a, f, part in other:
        by.setdefault((part, scene, a), set()).add(f)
    parts: dict[str, list] = {}
    for (part, scene, a), fs in sorted(by.items(), key=lambda kv: (kv[0][0], kv[0][1], -1 if kv[0][2] != kv[0][2] else kv[0][2])):
        parts.setdefault(part, []).append(f"{scene} {'map' if a != a else f'{a:g}'}"
                                          + ("" if len(fs) > 1 else f" ({next(iter(fs))} only)"))
    return "; ".join(f"{part} on " + ", ".join(v) for part, v in parts.items()) or "none"


def findings_filters(root: Path) -> str:
    """docs/findings.md's filters paragraph from reports/filters' rows: which part of the budget
    is largest (the Gaussian's and MIP's budgets, default mapping and march) and where each
    filter wins the cone part (paired verdicts), on the frames whose references converged; every
    statement names its counter-examples."""
    from .tables import BUDGET_PARTS, budget_table, labels
    df = _rows(root, "filters")
    t = budget_table(df)
    v = filter_verdicts(df)
    kept = v[v.converged]
    out_n = len(v) - len(kept)
    if t is None or kept.empty:
        return (f"No frame of reports/filters has a converged reference on both filters ({out_n} left out): "
                "the report states no finding.\n")
    keys = set(zip(kept.scene, kept.roughness, strict=True))
    largest, other = [], []
    for (scene, a, f), r in t.iterrows():
        if (scene, a) not in keys or not (a != a or a > 0):
            continue
        top = max(BUDGET_PARTS, key=lambda p: r[f"budget_{p}_relmse"])
        (largest if top == "cone" else other).append((scene, a, f, top))
    glossy = kept[(kept.roughness != kept.roughness) | (kept.roughness > 0)]
    zero = kept[kept.roughness == 0]
    same0 = int((zero.cand == zero.base).sum())
    LB, LC = labels()
    lines = [f"On the {len(kept)} frames of reports/filters whose references reached their target "
             f"({out_n} left out), default mapping and march:", "",
             f"- The cone part (R2 -> R3) is the largest part of the budget on {len(largest)} of "
             f"{len(largest) + len(other)} glossy frame-filter budgets (alpha > 0); on the others the largest is: "
             + _others(other) + ".",
             f"- On the cone part the {LC} is lower on {int((glossy.cone == LC).sum())} of {len(glossy)} "
             f"glossy frames ({_frames(zip(glossy.scene[glossy.cone == LC], glossy.roughness[glossy.cone == LC]))}), "
             f"{LB} on {int((glossy.cone == LB).sum())} "
             f"({_frames(zip(glossy.scene[glossy.cone == LB], glossy.roughness[glossy.cone == LB]))}), "
             f"undecided on {int((glossy.cone == 'undecided').sum())} "
             f"({_frames(zip(glossy.scene[glossy.cone == 'undecided'], glossy.roughness[glossy.cone == 'undecided']))}).",
             f"- At alpha 0 the two filters give the same cone part on {same0} of {len(zero)} frames.", ""]
    return "\n".join(lines)


def findings_content(root: Path) -> str:
    """docs/findings.md's content paragraph from reports/content's rows: per class, on the
    frames whose references converged, where the Gaussian's and MIP's cone is closer to R2
    (paired verdict on R2's standard errors; without them, the larger R2 noise floor)."""
    from ..prefilter import question
    from .stats import UNDECIDED, paired_verdict
    from .tables import _verdict, budget_rows, labels
    B, C = question()
    LB, LC = labels()
    d = budget_rows(_rows(root, "content"))
    d = d.assign(_conv=d.reference_converged.fillna(False).astype(bool))
    col = "budget_cone_vs_exact_relmse"
    se_col = col + "_se"
    if se_col not in d:
        d = d.assign(**{se_col: float("nan")})
    lines, left = [], 0
    for c, h in d.groupby("content"):
        frames = {LC: [], LB: [], UNDECIDED: []}
        for (scene, a), f in h.groupby(["scene", "roughness"], dropna=False):
            f = f.groupby("filter").agg(v=(col, "mean"), se=(se_col, "mean"), floor=("budget_exact_noise_floor", "max"),
                                        conv=("_conv", "all"))
            if not {B, C} <= set(f.index):
                continue
            if not (f.loc[B, "conv"] and f.loc[C, "conv"]):
                left += 1
                continue
            g, m = f.loc[C], f.loc[B]
            if g.se == g.se and m.se == m.se:
                v = paired_verdict(g.v, g.se, m.v, m.se, (LC, LB))
            else:
                v = _verdict(m.v, g.v, max(g.floor, m.floor))
                v = UNDECIDED if v == "within the noise" else v
            if v in frames:
                frames[v].append((scene, a))
        n = sum(map(len, frames.values()))
        scenes = len({s for v in frames.values() for s, _ in v})
        lines.append(f"- {c} ({scenes} scene{'s' if scenes != 1 else ''}, {n} frames): the {LC} closer on "
                     f"{len(frames[LC])} ({_frames(frames[LC])}), {LB} on {len(frames[LB])} "
                     f"({_frames(frames[LB])}), undecided on {len(frames[UNDECIDED])}.")
    return (f"Frames whose references reached their target ({left} frames left out):\n\n" + "\n".join(lines) + "\n")


def findings_methods(root: Path) -> str:
    """docs/findings.md's methods paragraph from reports/methods' rows (glossy relMSE, converged
    references): where the probe fallback lowers SSCT's error, and where the best stochastic SSR
    with the ratio resolve is lower than the best SSCT with the probe (paired verdicts)."""
    from ..prefilter import PREFILTERS
    from .stats import UNDECIDED, paired_verdict
    from .tables import config_label
    m = _rows(root, "methods")
    m = m[(m.metric == "relmse") & (m["mask"] == "glossy")].copy()
    m["config"] = [config_label(r) for r in m.itertuples()]
    m["se"] = m["se"].astype(float) if "se" in m else float("nan")
    m["_conv"] = m.reference_converged.fillna(False).astype(bool) if "reference_converged" in m else False
    probe = {"lower": [], "higher": [], UNDECIDED: []}
    sssr = {"SSSR": [], "SSCT": [], UNDECIDED: []}
    left = 0
    for (scene, a), f in m.groupby(["scene", "roughness"]):
        if not f._conv.all():
            left += 1
            continue
        c = f.groupby("config").agg(v=("value", "mean"), se=("se", "mean"), floor=("noise_floor", "max"))
        se = c.se.fillna(0.0)
        for filt in PREFILTERS:               # every pre-filter, by its record's rank
            a_, b_ = f"SSCT {filt} + probe", f"SSCT {filt}"
            if a_ in c.index and b_ in c.index:
                v = paired_verdict(c.v[a_], se[a_], c.v[b_], se[b_], ("lower", "higher"))
                probe.setdefault(v, []).append((f"{scene} ({filt})", a))
        ratio = c[c.index.str.startswith("SSSR") & c.index.str.contains("ratio")]
        ssct = c[c.index.str.startswith("SSCT") & c.index.str.contains("probe")]
        if len(ratio) and len(ssct):
            r, s_ = ratio.v.idxmin(), ssct.v.idxmin()
            v = paired_verdict(c.v[r], se[r], c.v[s_], se[s_], ("SSSR", "SSCT"))
            sssr.setdefault(v, []).append((scene, a))
    n_p, n_s = sum(map(len, probe.values())), sum(map(len, sssr.values()))
    return (f"Frames whose references reached their target ({left} frames left out), glossy relMSE:\n\n"
            f"- The probe fallback lowers SSCT's error on {len(probe['lower'])} of {n_p} frame-filter pairs and raises it "
            f"on {len(probe['higher'])} ({_frames(probe['higher'])}); undecided on {len(probe[UNDECIDED])}.\n"
            f"- The lowest stochastic SSR with the ratio resolve is below the lowest SSCT with the probe on "
            f"{len(sssr['SSSR'])} of {n_s} frames, above it on {len(sssr['SSCT'])} ({_frames(sssr['SSCT'])}), "
            f"undecided on {len(sssr[UNDECIDED])}.\n")
