"""`ssct docs`: the parts of README.md and docs/ that are made from committed artefacts, so that no
figure in them is typed by hand.

A generated block sits between `<!-- generated: NAME -->` and `<!-- end: NAME -->` in any of
README.md and docs/*.md; `BLOCKS[NAME](root)` makes its text from the committed reports
(reports/*/results.parquet) and bench results (bench/results/*.md). `FILES` are whole pages
made from the code's own declarations: the CLI reference (argparse) and the sweep keys (the
parameter dataclasses' metadata). `stale(root)` names every block or page whose committed text
differs from what it makes (tests/test_docs.py); `write(root)` rewrites them (`make docs`).
"""
from __future__ import annotations

import re
from pathlib import Path

from .pages import code_versions

MARK = re.compile(r"(<!-- generated: (?P<name>[\w-]+) -->\n)(?P<body>.*?)(<!-- end: (?P=name) -->)", re.S)
PAGES = ("README.md", "docs/*.md", "bench/README.md")          # where blocks may sit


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
    from .tables import _verdict, budget_table, filter_pairs
    out = []
    names = ("Gaussian", "MIP")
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
        out.append({"scene": scene, "roughness": a, "gaussian": g.budget_cone_relmse, "mip": m.budget_cone_relmse,
                    "ratio": g.budget_cone_relmse / m.budget_cone_relmse if m.budget_cone_relmse else float("nan"),
                    "converged": bool(g.reference_converged_all and m.reference_converged_all),
                    "paired_se": has_se, **verdicts})
    return pd.DataFrame(out)


def _counts(verdicts) -> str:
    n = {k: int((verdicts == k).sum()) for k in ("Gaussian", "MIP", "undecided")}
    return f"{n['Gaussian']} / {n['MIP']} / {n['undecided']}"


def answer(root: Path) -> str:
    """README's answer: per roughness, the filter answer over the frames whose references
    converged (median ratio, its bootstrap interval, Wilcoxon p, per-frame paired verdicts;
    reports/filters) and the best estimator with its ties (reports/methods)."""
    from .stats import across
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
        st = across(k.gaussian, k.mip, ("Gaussian", "MIP"))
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
    from .stats import across
    from .tables import budget_rows
    df = _rows(root, "content")
    d = budget_rows(df)
    conv = d.reference_converged.fillna(False).astype(bool)
    d = d.assign(_conv=conv)
    g = d.groupby(["content", "scene", "roughness", "filter"], dropna=False).agg(
        value=("budget_cone_vs_exact_relmse", "mean"), conv=("_conv", "all")).unstack("filter")
    g = g[g["value"]["mip"].notna() & g["value"]["gaussian"].notna()]
    ok = g["conv"]["mip"].astype(bool) & g["conv"]["gaussian"].astype(bool)
    lines = ["Per content ([reports/content](reports/content/README.md), code " + code_versions(df)
             + "): the Gaussian / MIP ratio of the cone's distance to R2 (relMSE of R3 against R2), median over a "
             "class's frames whose reference reached its target, its bootstrap 95% interval and Wilcoxon p; "
             "'undecided' where the interval holds 1 or p >= 0.05:", "",
             "| class | scenes | frames | left out | G / M: median [95% CI] | Wilcoxon p | answer |",
             "|---|---|---|---|---|---|---|"]
    for c, h in g.groupby(level="content"):
        k = h[ok.loc[h.index]]
        st = across(k["value"]["gaussian"], k["value"]["mip"], ("Gaussian", "MIP"))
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
    from .tables import BUDGET_PARTS, budget_table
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
    same0 = int((zero.gaussian == zero.mip).sum())
    lines = [f"On the {len(kept)} frames of reports/filters whose references reached their target "
             f"({out_n} left out), default mapping and march:", "",
             f"- The cone part (R2 -> R3) is the largest part of the budget on {len(largest)} of "
             f"{len(largest) + len(other)} glossy frame-filter budgets (alpha > 0); on the others the largest is: "
             + _others(other) + ".",
             f"- On the cone part the Gaussian is lower on {int((glossy.cone == 'Gaussian').sum())} of {len(glossy)} "
             f"glossy frames ({_frames(zip(glossy.scene[glossy.cone == 'Gaussian'], glossy.roughness[glossy.cone == 'Gaussian']))}), "
             f"MIP on {int((glossy.cone == 'MIP').sum())} "
             f"({_frames(zip(glossy.scene[glossy.cone == 'MIP'], glossy.roughness[glossy.cone == 'MIP']))}), "
             f"undecided on {int((glossy.cone == 'undecided').sum())} "
             f"({_frames(zip(glossy.scene[glossy.cone == 'undecided'], glossy.roughness[glossy.cone == 'undecided']))}).",
             f"- At alpha 0 the two filters give the same cone part on {same0} of {len(zero)} frames.", ""]
    return "\n".join(lines)


def findings_content(root: Path) -> str:
    """docs/findings.md's content paragraph from reports/content's rows: per class, on the
    frames whose references converged, where the Gaussian's and MIP's cone is closer to R2
    (paired verdict on R2's standard errors; without them, the larger R2 noise floor)."""
    from .stats import UNDECIDED, paired_verdict
    from .tables import _verdict, budget_rows
    d = budget_rows(_rows(root, "content"))
    d = d.assign(_conv=d.reference_converged.fillna(False).astype(bool))
    col = "budget_cone_vs_exact_relmse"
    se_col = col + "_se"
    if se_col not in d:
        d = d.assign(**{se_col: float("nan")})
    lines, left = [], 0
    for c, h in d.groupby("content"):
        frames = {"Gaussian": [], "MIP": [], UNDECIDED: []}
        for (scene, a), f in h.groupby(["scene", "roughness"], dropna=False):
            f = f.groupby("filter").agg(v=(col, "mean"), se=(se_col, "mean"), floor=("budget_exact_noise_floor", "max"),
                                        conv=("_conv", "all"))
            if not {"mip", "gaussian"} <= set(f.index):
                continue
            if not (f.loc["mip", "conv"] and f.loc["gaussian", "conv"]):
                left += 1
                continue
            g, m = f.loc["gaussian"], f.loc["mip"]
            if g.se == g.se and m.se == m.se:
                v = paired_verdict(g.v, g.se, m.v, m.se, ("Gaussian", "MIP"))
            else:
                v = _verdict(m.v, g.v, max(g.floor, m.floor))
                v = UNDECIDED if v == "within the noise" else v
            if v in frames:
                frames[v].append((scene, a))
        n = sum(map(len, frames.values()))
        scenes = len({s for v in frames.values() for s, _ in v})
        lines.append(f"- {c} ({scenes} scene{'s' if scenes != 1 else ''}, {n} frames): the Gaussian closer on "
                     f"{len(frames['Gaussian'])} ({_frames(frames['Gaussian'])}), MIP on {len(frames['MIP'])} "
                     f"({_frames(frames['MIP'])}), undecided on {len(frames[UNDECIDED])}.")
    return (f"Frames whose references reached their target ({left} frames left out):\n\n" + "\n".join(lines) + "\n")


def findings_methods(root: Path) -> str:
    """docs/findings.md's methods paragraph from reports/methods' rows (glossy relMSE, converged
    references): where the probe fallback lowers SSCT's error, and where the best stochastic SSR
    with the ratio resolve is lower than the best SSCT with the probe (paired verdicts)."""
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
        for filt in ("mip", "gaussian"):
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


def bench_file(name: str):
    """A block that is bench/results/NAME as committed (the bench writes it with its command)."""
    def make(root: Path) -> str:
        return (root / "bench" / "results" / name).read_text().rstrip() + "\n"
    make.__doc__ = f"bench/results/{name}, as committed."
    return make


EQUAL_TIME_SLACK = 1.15      # "Mitsuba at X's time": the largest spp whose time is within this of X's


def _pareto(root: Path, bench: str = "methods", mask: str = "glossy"):
    """bench/results/<bench>/pareto.csv, the rows of `mask`."""
    import pandas as pd
    df = pd.read_csv(root / "bench" / "results" / bench / "pareto.csv")
    return df[df["mask"] == mask]


def _one(d, series: str, rays=None):
    """The row of `series` (at `rays`, for SSSR) in one frame's rows `d`."""
    return (d[(d.series == series) & (d.rays == rays)] if rays else d[d.series == series]).iloc[0]


def _mitsuba(d):
    """One frame's Mitsuba Monte Carlo rows, by spp."""
    return d[d.series == "Mitsuba MC"].sort_values("spp")


def _at_time(mc, t):
    """Mitsuba's row at the largest spp whose time is within EQUAL_TIME_SLACK of `t`."""
    within = mc[mc.time_s <= EQUAL_TIME_SLACK * t]
    return within.iloc[-1] if len(within) else mc.iloc[0]


def methods_equal_time(metric: str):
    """A block that is bench/results/methods/pareto.csv as the equal-time table of `metric` over
    glossy pixels: per frame, the value (warm frame time) of SSCT MIP with and without the
    probe, SSSR with the ratio resolve and the probe at 1 and 8 rays, and Mitsuba's Monte Carlo
    at the largest spp whose time is within EQUAL_TIME_SLACK of SSCT + probe's and of SSSR-1's."""
    def make(root: Path) -> str:
        def cell(r) -> str:
            return f"{r[metric]:.3g} ({1e3 * r.time_s:.0f} ms)"

        out = ["| scene | alpha | SSCT mip | SSCT mip + probe | SSSR 1 ray ratio + probe | SSSR 8 rays ratio + "
               "probe | Mitsuba at SSCT+probe's time | Mitsuba at SSSR-1's time |", "|---|---|---|---|---|---|---|---|"]
        for (scene, alpha), d in _pareto(root).groupby(["scene", "roughness"], sort=True):
            mc = _mitsuba(d)

            def at(t) -> str:
                r = _at_time(mc, t)
                return f"{r.spp:.0f} spp: {cell(r)}"
            probe, sssr1 = _one(d, "SSCT mip + probe"), _one(d, "SSSR ratio + probe", 1)
            out.append(f"| {scene} | {alpha:g} | {cell(_one(d, 'SSCT mip'))} | {cell(probe)} | {cell(sssr1)} | "
                       f"{cell(_one(d, 'SSSR ratio + probe', 8))} | {at(probe.time_s)} | {at(sssr1.time_s)} |")
        return "\n".join(out) + "\n"
    make.__doc__ = f"bench/results/methods/pareto.csv: {metric} at equal time."
    return make


def _ms(x) -> str:
    return f"{1e3 * x:.0f}"


def methods_frame_times(root: Path) -> str:
    """bench/results/methods/pareto.csv: per series (and rays or spp), the median over the frames
    of the warm frame's wall and kernel time, and the wall time's range."""
    df = _pareto(root)
    keys = df.rays.where(df.series.str.startswith("SSSR"), df.spp)      # rays for SSSR, spp for Mitsuba
    out = ["| series | rays / spp | frames | wall (ms, median) | kernels (ms, median) | wall / kernels | "
           "wall (ms, range) |", "|---|---|---|---|---|---|---|"]
    order = ["SSCT mip", "SSCT mip + probe", "SSCT gaussian", "SSCT gaussian + probe", "SSSR", "SSSR ratio",
             "SSSR + probe", "SSSR ratio + probe", "Mitsuba MC"]
    for series in order + sorted(set(df.series) - set(order)):
        d = df[df.series == series]
        for k, h in d.groupby(keys[d.index].fillna(0)):
            wall, kern = h.time_s.median(), h.kernel_s.median()
            ratio = f"{wall / kern:.2f}" if kern > 0 else "-"
            out.append(f"| {series} | {f'{k:g}' if k else '-'} | {len(h)} | {_ms(wall)} | "
                       f"{_ms(kern) if kern > 0 else '-'} | {ratio} | {_ms(h.time_s.min())}-{_ms(h.time_s.max())} |")
    return "\n".join(out) + "\n"


def methods_counts(root: Path) -> str:
    """bench/results/methods/pareto.csv, glossy pixels: on how many frames each comparison the
    README reads holds, per metric, and the frames where it does not."""
    df = _pareto(root)
    frames = list(df.groupby(["scene", "roughness"], sort=True))

    def screen_best(d, m):
        s = d[~d.series.isin(["Mitsuba MC"])]
        return s.loc[s[m].idxmin()]

    def mitsuba_reaches(d, m):
        r8 = _one(d, "SSSR ratio + probe", 8)
        c = _mitsuba(d)
        c = c[c[m] <= r8[m]]
        return len(c) and c.iloc[0].time_s < r8.time_s

    claims = [
        ("the probe lowers SSCT mip's error", lambda d, m: _one(d, "SSCT mip + probe")[m] < _one(d, "SSCT mip")[m]),
        ("SSCT mip + probe beats Mitsuba at its time",
         lambda d, m: _one(d, "SSCT mip + probe")[m] < _at_time(_mitsuba(d), _one(d, "SSCT mip + probe").time_s)[m]),
        ("SSSR 1 ray ratio + probe beats SSCT mip + probe",
         lambda d, m: _one(d, "SSSR ratio + probe", 1)[m] < _one(d, "SSCT mip + probe")[m]),
        ("SSSR 1 ray ratio + probe beats Mitsuba at its time",
         lambda d, m: _one(d, "SSSR ratio + probe", 1)[m] < _at_time(_mitsuba(d), _one(d, "SSSR ratio + probe", 1).time_s)[m]),
        ("SSSR 8 rays ratio (+ probe or not) is the best screen-space configuration",
         lambda d, m: screen_best(d, m).series.startswith("SSSR ratio") and screen_best(d, m).rays == 8),
        ("Mitsuba reaches SSSR 8 rays ratio + probe's error in less time", mitsuba_reaches),
    ]
    out = ["| comparison (per frame, glossy pixels) | relMSE | HDR-FLIP |", "|---|---|---|"]
    for text, holds in claims:
        cells = []
        for m in ("relmse", "flip-hdr"):
            yes = [f"{s} {a:g}" for (s, a), d in frames if holds(d, m)]
            no = [f"{s} {a:g}" for (s, a), d in frames if not holds(d, m)]
            where = (f" (not on {', '.join(no)})" if len(no) <= len(yes) else f" (only on {', '.join(yes)})") \
                if yes and no else ""
            cells.append(f"{len(yes)} of {len(frames)}{where}")
        out.append(f"| {text} | " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


WITHIN_SLACK = 1.1     # "within its time" of bench/run_time_vs_error.py's summary (which reads it from here)


def _method_kind(name: str) -> str:
    """A Pareto row's method as its record (`trace.methods`) declares it: 'rays' (reads no cone:
    SSSR), 'seed' (the default method), 'variant' (another cone method), or 'other' (Mitsuba's
    Monte Carlo, not a tracing method)."""
    from ..trace.methods import DEFAULT, registry
    m = registry().get(name)
    return "other" if m is None else "rays" if not m.reads_cones else "seed" if m.name == DEFAULT else "variant"


def cone_pareto_counts(root: Path) -> str:
    """bench/results/cone-pareto/pareto.csv, glossy pixels: per metric, the frames where the best
    cone variant (a cone method other than the default, any filter and fallback) is better than, equal to
    (at the summary's 3 decimals) or worse than the best SSSR with the ratio resolve whose time
    is within WITHIN_SLACK of the variant's (better where no such SSSR is that fast)."""
    df = _pareto(root, "cone-pareto")
    kind = df.method.map(_method_kind)
    out = ["| best cone variant against SSSR ratio within its time | better | equal | worse |", "|---|---|---|---|"]
    for m, name in (("relmse", "relMSE"), ("flip-hdr", "HDR-FLIP")):
        verdicts: dict[str, list[str]] = {"better": [], "equal": [], "worse": []}
        for (scene, alpha), g in df[df[m].notna()].groupby(["scene", "roughness"], sort=True):
            sc = g[kind[g.index] == "variant"]
            sr = g[(kind[g.index] == "rays") & (g.resolve == "ratio")]
            if not len(sc):
                continue
            best = sc.loc[sc[m].idxmin()]
            fast = sr[sr.time_s <= WITHIN_SLACK * best.time_s]
            frame = f"{scene} {alpha:g}"
            if not len(fast):
                verdicts["better"].append(frame + " (no SSSR that fast)")
                continue
            a, b = f"{best[m]:.3f}", f"{fast[m].min():.3f}"
            verdicts["equal" if a == b else "better" if float(a) < float(b) else "worse"].append(
                f"{frame} ({a} against {b})")
        out.append(f"| {name} | " + " | ".join(f"{len(v)}: {', '.join(v)}" if v else "0"
                                            for v in verdicts.values()) + " |")
    return "\n".join(out) + "\n"


BLOCKS = {"answer": answer, "content": content, "findings-filters": findings_filters,
          "findings-content": findings_content, "findings-methods": findings_methods, "cone-pareto-counts": cone_pareto_counts,
          "methods-frame-times": methods_frame_times, "methods-counts": methods_counts,
          "methods-equal-time-relmse": methods_equal_time("relmse"),
          "methods-equal-time-flip": methods_equal_time("flip-hdr"),
          "frame-time": bench_file("frame_time.md"), "dry-run": bench_file("dry_run.md"),
          "exact-cost": bench_file("exact_cost.md")}


CLI_PYTHON_LINE = "argparse of Python "     # its help layout changes between Python versions


def cli_reference(root: Path, build_parser) -> str:
    """docs/cli.md: every command's --help, from the parser itself (`build_parser()`: the CLI
    hands it in, the CLI being above this stage)."""
    import argparse
    import os
    import sys
    columns = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "100"            # argparse wraps at the terminal's width
    try:
        p = build_parser()
        sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
        out = ["# Command-line reference", "", "Generated by `make docs` from the parser (`ssct COMMAND --help` "
               f"prints the same), with {CLI_PYTHON_LINE}{sys.version_info.major}.{sys.version_info.minor}.",
               "", "```", p.format_help().rstrip(), "```", ""]
        for name, cmd in sub.choices.items():
            out += [f"## ssct {name}", "", "```", cmd.format_help().rstrip(), "```", ""]
    finally:
        if columns is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = columns
    return "\n".join(out)


def sweep_keys(root: Path, build_parser=None) -> str:
    """docs/sweep-keys.md: a sweep config's sections and keys, from the dataclasses they fill."""
    import dataclasses

    from ..gbuffer.settings import GBufferSettings
    from ..paths import PathParams
    from ..probe import ProbeParams
    from ..reference import ReferenceParams
    from ..sweeps import GRID_KEYS, TOP_LEVEL
    from ..trace import TraceParams
    out = ["# Sweep config keys", "", "Generated by `make docs` from the parameter dataclasses (a key is a "
           "field; its help is the field's). Top-level keys: " + ", ".join(f"`{k}`" for k in TOP_LEVEL) + ".",
           "", "## [grid]", "", "Axes: " + ", ".join(f"`{k}`" for k in GRID_KEYS) + ".", ""]
    sections = (("[quality] (TraceParams; a list is an axis)", TraceParams, ("filter", "cone_mapping")),
                ("[gbuffer] (GBufferSettings)", GBufferSettings, ()),
                ("[reference] (ReferenceParams)", ReferenceParams, ("furnace",)),
                ("[probe] (ProbeParams)", ProbeParams, ()),
                ("[path] (PathParams; a list is an axis)", PathParams, ()))
    for title, cls, skip in sections:
        out += [f"## {title}", "", "| key | default | choices | meaning |", "|---|---|---|---|"]
        defaults = cls()
        for f in dataclasses.fields(cls):
            if f.name in skip:
                continue
            choices = ", ".join(f.metadata.get("choices") or ()) or "-"
            meaning = str(f.metadata.get("help", "-")).replace("|", "\\|")
            out.append(f"| `{f.name}` | `{getattr(defaults, f.name)!r}` | {choices} | {meaning} |")
        out.append("")
    return "\n".join(out)


FILES = {"docs/cli.md": cli_reference, "docs/sweep-keys.md": sweep_keys}


def _pages(root: Path) -> list[Path]:
    return sorted({p for pattern in PAGES for p in root.glob(pattern)})


def made(root: str | Path, build_parser) -> dict[Path, str]:
    """Every generated page and every page with blocks, as `make docs` would write it
    (`build_parser`: `ssct_drjit.cli.build_parser`)."""
    root = Path(root)
    out = {root / rel: make(root, build_parser) for rel, make in FILES.items()}
    for page in _pages(root):
        if page in out:
            continue
        text = page.read_text()

        def fill(m, _page=page):
            name = m.group("name")
            if name not in BLOCKS:
                from ..errors import SSCTError
                raise SSCTError(f"{_page}: unknown generated block '{name}' (known: {', '.join(BLOCKS)})")
            return m.group(1) + BLOCKS[name](root) + m.group(4)
        new = MARK.sub(fill, text)
        if new != text or MARK.search(text):
            out[page] = new
    return out


def stale(root: str | Path, build_parser) -> list[str]:
    """The pages (and blocks) whose committed text is not what `make docs` makes."""
    root = Path(root)
    bad = []
    for path, text in made(root, build_parser).items():
        old = path.read_text() if path.is_file() else ""
        if old == text:
            continue
        olds = {m.group("name"): m.group("body") for m in MARK.finditer(old)}
        news = {m.group("name"): m.group("body") for m in MARK.finditer(text)}
        names = [n for n in news if olds.get(n) != news[n]]
        bad.append(f"{path.relative_to(root)}" + (f" (block {', '.join(names)})" if names else ""))
    return bad


def write(root: str | Path, build_parser) -> list[Path]:
    """Rewrite the pages that are stale; returns them."""
    from ..files import write_text_atomic
    root = Path(root)
    written = []
    for path, text in made(root, build_parser).items():
        if not path.is_file() or path.read_text() != text:
            write_text_atomic(path, text)
            written.append(path)
    return written


TEASER = "docs/teaser.png"
TEASER_PANELS = (("reference/composite.png", "reference"), ("mip/composite.png", "SSCT, MIP"),
                 ("gaussian/composite.png", "SSCT, Gaussian stack"), ("mip/relerr.png", "error, MIP"),
                 ("gaussian/relerr.png", "error, Gaussian"))


def write_teaser(run_dir: str | Path, out: str | Path) -> Path:
    """The README's picture from an `ssct run` folder: `TEASER_PANELS` side by side, labelled."""
    import io

    from PIL import Image, ImageDraw

    from ..errors import SSCTError
    from ..files import write_bytes_atomic
    run_dir = Path(run_dir)
    missing = [f for f, _ in TEASER_PANELS if not (run_dir / f).is_file()]
    if missing:
        raise SSCTError(f"{run_dir}: not an `ssct run` folder ({missing[0]} is missing)")
    panels = [Image.open(run_dir / f).convert("RGB") for f, _ in TEASER_PANELS]
    w, h = panels[0].size
    label = 18
    sheet = Image.new("RGB", (w * len(panels) + 4 * (len(panels) - 1), h + label), "white")
    draw = ImageDraw.Draw(sheet)
    for i, (img, (_, text)) in enumerate(zip(panels, TEASER_PANELS)):
        x = i * (w + 4)
        sheet.paste(img.resize((w, h)), (x, label))
        draw.text((x + 4, 3), text, fill="black")
    buf = io.BytesIO()
    sheet.save(buf, "PNG", optimize=True)
    return write_bytes_atomic(Path(out), buf.getvalue())
