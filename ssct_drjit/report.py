"""Reports: plots and a self-contained HTML page (opens from disk, no server).

`sweep_report` turns a sweep's tidy table into error-vs-roughness plots per scene and a
summary table (direction of better marked); `scene_page` is the one-scene page of `ssct run`.
"""
from __future__ import annotations

import html
import json
import os
from pathlib import Path

import numpy as np

from .budget import SCREEN_MASKS
from .files import write_text_atomic
from .metrics import HEADLINE_METRICS, HIGHER_IS_BETTER

LOWER_BETTER = "&darr; lower is better"
HIGHER_BETTER = "&uarr; higher is better"


def _direction(metric: str) -> str:
    """'  (higher better)' or '  (lower better)': an axis label's suffix."""
    return "  (higher better)" if metric in HIGHER_IS_BETTER else "  (lower better)"


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _savefig(fig, path: Path) -> Path:
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    os.replace(tmp, path)
    return path


def swept_keys(df) -> list[str]:
    """Configuration columns beyond filter and cone mapping that take more than one value in
    the table (e.g. march, max_roughness, growth, resolution): every report line keeps them
    apart instead of averaging over them."""
    from .sweep_plan import QUALITY_KEYS
    keys = [k for k in (*QUALITY_KEYS, "width", "height") if k in df.columns]
    return [k for k in keys if df[k].astype(str).nunique() > 1]


def _label(flt, cone, keys, values) -> str:
    extra = ", ".join(f"{k}={v}" for k, v in zip(keys, values))
    return f"{flt} / {cone}" + (f" ({extra})" if extra else "")


def write_heatmap(path: Path, values, cmap: str, vmin: float, vmax: float) -> Path:
    """An HxW scalar map as a PNG in a colour map, on its linear values (no sRGB curve)."""
    plt = _plt()
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")
    plt.imsave(tmp, np.clip(np.nan_to_num(np.asarray(values, float)), vmin, vmax), cmap=cmap, vmin=vmin, vmax=vmax)
    os.replace(tmp, path)
    return path


def write_colorbar(path: Path, cmap: str, label: str, vmin: float = 0.0, vmax: float = 1.0) -> Path:
    """A horizontal colour bar for `write_heatmap` images."""
    plt = _plt()
    import matplotlib as mpl
    fig, ax = plt.subplots(figsize=(4.0, 0.55))
    fig.colorbar(mpl.cm.ScalarMappable(norm=mpl.colors.Normalize(vmin, vmax), cmap=cmap), cax=ax,
                 orientation="horizontal", label=label)
    path.parent.mkdir(parents=True, exist_ok=True)
    p = _savefig(fig, path)
    plt.close(fig)
    return p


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


def _roughness_axis(ax, dm, scene, mask, metric, first: bool) -> None:
    """The reference's noise floor (dotted), title, labels, log scale for relMSE/RMSE, grid."""
    floor = dm.groupby("roughness", as_index=False).noise_floor.mean()
    if floor.noise_floor.notna().any():
        ax.plot(floor.roughness, floor.noise_floor, "k:", label="reference noise")
    ax.set_title(f"{scene}: {mask}")
    ax.set_xlabel("GGX alpha")
    if first:
        ax.set_ylabel(metric + _direction(metric))
    if metric in ("relmse", "rmse"):
        ax.set_yscale("log")
    ax.grid(alpha=0.3)


def error_vs_roughness(df, scene: str, metric: str, out: Path) -> Path | None:
    """One panel per mask: metric against roughness, a line per (filter, cone mapping, and
    every other swept key, `swept_keys`). A scene with its own roughness (a roughness map: no
    alpha axis) gets one bar per line instead."""
    plt = _plt()
    d = df[(df.scene == scene) & (df.metric == metric)]
    if d.empty:
        return None
    keys = swept_keys(df)
    if not np.isfinite(d.roughness).any():
        return _bars(d, scene, metric, keys, out)
    d = d[np.isfinite(d.roughness)]
    masks = [m for m in SCREEN_MASKS if m in set(d["mask"])]
    if {"method", "fallback"} & set(keys):
        return _methods_vs_roughness(d, scene, metric, masks, out)
    fig, axes = plt.subplots(1, len(masks), figsize=(4.2 * len(masks), 3.2), squeeze=False)
    for ax, mask in zip(axes[0], masks):
        dm = d[d["mask"] == mask]
        for key, g in dm.groupby(["filter", "cone_mapping", *keys]):
            flt, cone, *vals = key
            g = g.groupby("roughness", as_index=False).agg(value=("value", "mean"), floor=("noise_floor", "mean"))
            ax.plot(g.roughness, g.value, label=_label(flt, cone, keys, vals), alpha=0.85,
                    linestyle="--" if flt == "gaussian" else "-",
                    marker="o" if cone == "ggx-energy" else "^", markersize=4)
        _roughness_axis(ax, dm, scene, mask, metric, first=ax is axes[0][0])
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    path = _savefig(fig, out / f"{scene}-{metric}.png")
    plt.close(fig)
    return path


_FAMILY = {"SSCT mip": "tab:blue", "SSCT gaussian": "tab:green", "SSSR": "tab:orange", "SSSR ratio": "tab:red"}


def _methods_vs_roughness(d, scene, metric, masks, out: Path) -> Path:
    """A methods sweep: a line per configuration labelled as in `methods_answer_md`; colour per
    family (SSCT MIP / Gaussian, SSSR, SSSR with the ratio resolve), solid with the probe and
    dashed without, SSSR's rays per pixel as line weight; the legend below the panels."""
    plt = _plt()
    d = d.copy()
    d["config"] = [_config_label(r) for r in d.itertuples()]
    fig, axes = plt.subplots(1, len(masks), figsize=(4.6 * len(masks), 4.8), squeeze=False)
    for ax, mask in zip(axes[0], masks):
        dm = d[d["mask"] == mask]
        for name, g in sorted(dm.groupby("config"), key=lambda kv: (not kv[0].startswith("SSCT"), kv[0])):
            r0 = g.iloc[0]
            fam = (f"SSSR{' ratio' if r0.resolve == 'ratio' else ''}" if r0.method == "sssr"
                   else f"SSCT {r0['filter']}")
            rays = int(r0.rays) if r0.method == "sssr" else 4
            g = g.groupby("roughness", as_index=False).agg(value=("value", "mean"))
            ax.plot(g.roughness, g.value, label=name, color=_FAMILY.get(fam, "gray"),
                    linestyle="-" if r0.fallback == "probe" else "--", linewidth=0.6 + 0.45 * np.log2(2 * rays),
                    marker="o" if r0.method == "ssct" else "^", markersize=4, alpha=0.9)
        _roughness_axis(ax, dm, scene, mask, metric, first=ax is axes[0][0])
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.3, 1, 1))
    path = _savefig(fig, out / f"{scene}-{metric}.png")
    plt.close(fig)
    return path


def _bars(d, scene, metric, keys, out: Path) -> Path:
    """A scene without an alpha axis: one bar per (filter, cone mapping, swept keys) and mask."""
    plt = _plt()
    masks = [m for m in SCREEN_MASKS if m in set(d["mask"])]
    fig, axes = plt.subplots(1, len(masks), figsize=(4.2 * len(masks), 3.4), squeeze=False)
    for ax, mask in zip(axes[0], masks):
        g = d[d["mask"] == mask].groupby(["filter", "cone_mapping", *keys]).value.mean()
        labels = [_label(k[0], k[1], keys, k[2:]) for k in g.index]
        ax.bar(range(len(g)), g.values, color=["#4477aa" if k[0] == "mip" else "#ee6677" for k in g.index])
        ax.set_xticks(range(len(g)), labels, rotation=60, ha="right", fontsize=7)
        ax.set_title(f"{scene}: {mask} (its own roughness)")
        if ax is axes[0][0]:
            ax.set_ylabel(metric + _direction(metric))
        ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    path = _savefig(fig, out / f"{scene}-{metric}.png")
    plt.close(fig)
    return path


def summary_table(df, metrics=("relmse", "flip-hdr", "ssim"), mask="glossy") -> str:
    """HTML table: mean metric per (filter, cone mapping, swept keys) over scenes and roughness,
    best in bold."""
    d = df[(df["mask"] == mask) & df.metric.isin(metrics)]
    if d.empty:
        return "<p>(no rows)</p>"
    keys = swept_keys(df)
    piv = d.pivot_table(index=["filter", "cone_mapping", *keys], columns="metric", values="value", aggfunc="mean")
    head = "".join(f"<th>{html.escape(m)}<br><small>{HIGHER_BETTER if m in HIGHER_IS_BETTER else LOWER_BETTER}</small></th>"
                   for m in piv.columns)
    body = []
    for idx, row in piv.iterrows():
        cells = []
        for m in piv.columns:
            col = piv[m]
            best = col.max() if m in HIGHER_IS_BETTER else col.min()
            v = row[m]
            txt = f"{v:.4g}"
            cells.append(f"<td><b>{txt}</b></td>" if v == best else f"<td>{txt}</td>")
        idx = idx if isinstance(idx, tuple) else (idx,)
        names = "".join(f"<td>{html.escape(str(v))}</td>" for v in idx)
        body.append(f"<tr>{names}{''.join(cells)}</tr>")
    key_heads = "".join(f"<th>{html.escape(k)}</th>" for k in keys)
    return (f"<table><tr><th>filter</th><th>cone mapping</th>{key_heads}{head}</tr>{''.join(body)}</table>"
            f"<p><small>mean over scenes and roughness values, mask '{html.escape(mask)}'</small></p>")


def _verdict(mip, gauss, floor) -> str:
    if not (mip == mip and gauss == gauss):
        return "-"
    if floor == floor and abs(mip - gauss) <= floor:
        return "within the noise"
    return "Gaussian" if gauss < mip else "MIP"


def filter_answer_md(df, metric: str = "relmse", cone: str = "ggx-energy") -> str:
    """The filter question in words and tables (Markdown): per swept key value (e.g. march), per
    roughness (median over scenes, share of scenes the Gaussian wins) and per scene, on- and
    off-screen, with the reference noise floor; differences within the larger noise floor of the
    two are marked "within the noise"."""
    keys = swept_keys(df)
    d = df[(df.metric == metric) & (df.cone_mapping == cone) & df["mask"].isin(["onscreen", "offscreen"])]
    lines = []
    groups = d.groupby(keys) if keys else [((), d)]
    for gkey, g in groups:
        gkey = gkey if isinstance(gkey, tuple) else (gkey,)
        title = ", ".join(f"{k} = {v}" for k, v in zip(keys, gkey)) or "all configurations"
        piv = g.pivot_table(index=["scene", "roughness", "mask"], columns="filter", values="value", aggfunc="mean")
        fl = g.groupby(["scene", "roughness", "mask"]).noise_floor.max()
        if not {"mip", "gaussian"} <= set(piv.columns):
            continue
        piv = piv.assign(floor=fl)
        piv["verdict"] = [_verdict(r.mip, r.gaussian, r.floor) for r in piv.itertuples()]
        lines += [f"### {title}", "", f"{metric}, cone mapping {cone}; per roughness, median over scenes:", "",
                  "| alpha | mask | MIP | Gaussian | Gaussian better | within the noise | scenes |", "|---|---|---|---|---|---|---|"]
        for (a, mask), h in piv.groupby(level=["roughness", "mask"]):
            n = len(h)
            lines.append(f"| {a if a == a else 'scene'} | {mask} | {h.mip.median():.4g} | {h.gaussian.median():.4g} | "
                         f"{(h.verdict == 'Gaussian').sum()} | {(h.verdict == 'within the noise').sum()} | {n} |")
        lines += ["", "Per scene:", "", "| scene | alpha | mask | MIP | Gaussian | noise floor | better |",
                  "|---|---|---|---|---|---|---|"]
        for (scene, a, mask), r in piv.iterrows():
            lines.append(f"| {scene} | {a if a == a else 'scene'} | {mask} | {r.mip:.4g} | {r.gaussian:.4g} | "
                         f"{r.floor:.2g} | {r.verdict} |")
        lines.append("")
    return "\n".join(lines)


BUDGET_PARTS = ("screen", "march", "cone", "fade")


def _budget_table(df, cone: str = "ggx-energy", mask: str = "glossy"):
    """(scene, roughness, filter) -> the budget columns of the relMSE rows (seed march, SSCT,
    default quality), or None when the table has no budget."""
    if "budget_cone_relmse" not in df:
        return None
    d = df[(df.metric == "relmse") & (df["mask"] == mask) & (df.cone_mapping == cone)
           & df["budget_cone_relmse"].notna()]
    for k, v in (("method", "ssct"), ("march", "seed"), ("fallback", "none"), ("layers", 1),
                 ("depth_filter", "plain")):
        if k in d:
            d = d[d[k] == v]
    if d.empty:
        return None
    cols = [f"budget_{p}_relmse" for p in (*BUDGET_PARTS, "total")] + ["budget_exact_noise_floor", "noise_floor"]
    return d.groupby(["scene", "roughness", "filter"], dropna=False)[cols].mean()


def budget_answer_md(df, cone: str = "ggx-energy", mask: str = "glossy") -> str:
    """The error budget in words and tables: per roughness (median over scenes) the relMSE of
    each part (budget.py) and which dominates; the filter answer on the cone-and-pre-filter part
    (Gaussian / MIP, within the noise of R2 and the reference) beside the answer on the total."""
    t = _budget_table(df, cone, mask)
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
    lines += ["", "The filter question on the part the filter controls (cone and pre-filter) beside the total; "
              "'within the noise' where the filters differ by less than R2's and the reference's noise floors:", "",
              "| scene | alpha | cone part MIP | Gaussian | Gaussian / MIP | on the cone part | on the total |",
              "|---|---|---|---|---|---|---|"]
    for (scene, a), h in t.groupby(level=["scene", "roughness"], dropna=False):
        h = h.droplevel([0, 1])
        if not {"mip", "gaussian"} <= set(h.index):
            continue
        m, g = h.loc["mip"], h.loc["gaussian"]
        floor = max(m.budget_exact_noise_floor, g.budget_exact_noise_floor) + max(m.noise_floor, g.noise_floor)
        lines.append(f"| {scene} | {a if a == a else 'scene'} | {m.budget_cone_relmse:.4g} | {g.budget_cone_relmse:.4g} | "
                     f"{g.budget_cone_relmse / m.budget_cone_relmse if m.budget_cone_relmse else float('nan'):.3f} | "
                     f"{_verdict(m.budget_cone_relmse, g.budget_cone_relmse, floor)} | "
                     f"{_verdict(m.budget_total_relmse, g.budget_total_relmse, max(m.noise_floor, g.noise_floor))} |")
    return "\n".join(lines) + "\n"


def budget_ratio_plot(df, out: Path, cone: str = "ggx-energy", mask: str = "glossy") -> Path | None:
    """Gaussian / MIP of each relMSE part and the total against roughness (median over scenes,
    the band: the smallest and largest scene), one panel per part."""
    t = _budget_table(df, cone, mask)
    if t is None:
        return None
    plt = _plt()
    parts = (*BUDGET_PARTS[2:], "total")
    fig, axes = plt.subplots(1, len(parts), figsize=(4.2 * len(parts), 3.2), squeeze=False)
    for ax, p in zip(axes[0], parts):
        col = f"budget_{p}_relmse"
        r = t[col].unstack("filter")
        if not {"mip", "gaussian"} <= set(r.columns):
            continue
        ratio = (r["gaussian"] / r["mip"]).replace([np.inf, -np.inf], np.nan).dropna()
        by = ratio.groupby(level="roughness")
        a = np.array(sorted(k for k in by.groups if k == k and k > 0))
        ax.set_title(f"{p}: Gaussian / MIP relMSE")
        if not len(a):
            continue
        ax.fill_between(a, by.min().reindex(a), by.max().reindex(a), alpha=0.25, label="scenes' range")
        ax.plot(a, by.median().reindex(a), "o-", label="median over scenes")
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_xscale("log")
        ax.set_xlabel("GGX alpha")
        ax.legend(fontsize=7)
    return _savefig(fig, out / "budget_ratio.png")


def _config_label(r) -> str:
    """'SSCT mip', 'SSCT gaussian + probe', 'SSSR 4 rays ratio + probe', ... of a row."""
    fb = " + probe" if getattr(r, "fallback", "none") == "probe" else ""
    if getattr(r, "method", "ssct") == "sssr":
        res = " ratio" if getattr(r, "resolve", "none") == "ratio" else ""
        return f"SSSR {int(r.rays)} rays{res}{fb}"
    return f"SSCT {r.filter}{fb}"


def methods_answer_md(df, metric: str = "relmse", mask: str = "glossy") -> str:
    """SSCT with and without the probe fallback against stochastic SSR (Markdown): per scene
    and roughness, `metric` over `mask` of every configuration, the best in bold, and the
    probe's effect on SSCT (with / without, per filter)."""
    d = df[(df.metric == metric) & (df["mask"] == mask)].copy()
    if d.empty:
        return ""
    d["config"] = [_config_label(r) for r in d.itertuples()]
    order = sorted(d.config.unique(), key=lambda c: (not c.startswith("SSCT"), "probe" in c, c))
    piv = d.pivot_table(index=["scene", "roughness"], columns="config", values="value", aggfunc="mean")[order]
    lines = [f"### {metric} over {mask} pixels", "", "| scene | alpha | " + " | ".join(order) + " |",
             "|---|---|" + "---|" * len(order)]
    for (scene, a), row in piv.iterrows():
        best = row.min()
        cells = [(f"**{v:.3g}**" if v == best else f"{v:.3g}") if v == v else "-" for v in row]
        lines.append(f"| {scene} | {a if a == a else 'scene'} | " + " | ".join(cells) + " |")
    for flt in ("mip", "gaussian"):
        a_, b_ = f"SSCT {flt}", f"SSCT {flt} + probe"
        if a_ in piv and b_ in piv:
            ratio = piv[b_] / piv[a_]
            lines += ["", f"SSCT {flt}: with the probe / without, per scene and alpha: "
                      + ", ".join(f"{s} {a}: {v:.2f}x" for (s, a), v in ratio.items()),
                      f"(median {ratio.median():.2f}x)"]
    return "\n".join(lines) + "\n"


def methods_html(df) -> str:
    """The methods tables (`methods_answer_md`) as HTML, relMSE and HDR-FLIP over glossy pixels."""
    out = ["<h2>Methods: SSCT, probe fallback, stochastic SSR</h2>"]
    for m in HEADLINE_METRICS:
        md = methods_answer_md(df, m, "glossy").splitlines()
        rows = [ln for ln in md if ln.startswith("|") and not ln.startswith("|---")]
        if not rows:
            continue
        cells = [[c.strip() for c in ln.strip("|").split("|")] for ln in rows]
        head = "".join(f"<th>{html.escape(c)}</th>" for c in cells[0])
        body = "".join("<tr>" + "".join(
            f"<td><b>{html.escape(c.strip('*'))}</b></td>" if c.startswith("**") else f"<td>{html.escape(c)}</td>"
            for c in r) + "</tr>" for r in cells[1:])
        out.append(f"<h3>{m}, glossy pixels (lower is better, best in bold)</h3><table><tr>{head}</tr>{body}</table>")
    return "".join(out)


_LAYER_CONFIGS = ((1, "plain"), (1, "edge"), (2, "plain"), (2, "edge"))


def _layer_label(layers, depth_filter) -> str:
    return f"{int(layers)} layer{'s' if int(layers) > 1 else ''}, {depth_filter}"


def layers_answer_md(df, metric: str = "relmse", mask: str = "glossy") -> str:
    """The seed's future work (Markdown): per filter, `metric` over `mask` of 1 and 2 depth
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
    for flt in sorted(d["filter"].unique(), key=lambda f: f != "mip"):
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


def layers_html(df) -> str:
    """The layers / depth-filter tables (`layers_answer_md`) as HTML: relMSE and HDR-FLIP over
    glossy and on-screen pixels."""
    out = ["<h2>Depth layers and the edge-aware depth filter</h2>"]
    for m in HEADLINE_METRICS:
        for mk in ("glossy", "onscreen"):
            md = layers_answer_md(df, m, mk).splitlines()
            block, title = [], None
            for ln in md + [""]:
                if ln.startswith("|---"):
                    continue                      # the Markdown separator row
                if ln.endswith(":") and not ln.startswith("|"):
                    title = ln[:-1]
                elif ln.startswith("|") and not ln.startswith("|---"):
                    block.append([c.strip() for c in ln.strip("|").split("|")])
                elif block:
                    head = "".join(f"<th>{html.escape(c)}</th>" for c in block[0])
                    body = "".join("<tr>" + "".join(
                        f"<td><b>{html.escape(c.strip('*'))}</b></td>" if c.startswith("**")
                        else f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in block[1:])
                    out.append(f"<h3>{html.escape(m)} over {mk} pixels, {html.escape(title or '')} "
                               f"(lower is better, best in bold)</h3><table><tr>{head}</tr>{body}</table>")
                    block = []
                elif ln.startswith(title or "\0") and "x" in ln:
                    out.append(f"<p>{html.escape(ln)}</p>")
    return "".join(out)


def _budget_html(df, out: Path, plots: bool) -> str:
    md = budget_answer_md(df)
    if not md:
        return ""
    img = budget_ratio_plot(df, out / "plots") if plots else None
    pre = f"<pre>{html.escape(md)}</pre>"
    return ("<h2>Where the error comes from</h2>"
            + (f'<img src="plots/{html.escape(img.name)}" alt="budget ratios">' if img else "") + pre)


def sweep_report(results_dir: str | Path, out_dir: str | Path, metrics=HEADLINE_METRICS,
                 plots: bool = True) -> Path:
    """plots/, index.html, README.md (the filter answer in tables, `filter_answer_md`) and a copy
    of the sweep's results table as results.parquet and results.csv. `results_dir` may also be
    a report folder (its results.parquet). Returns the HTML path."""
    import pandas as pd
    results_dir, out = Path(results_dir), Path(out_dir)
    pq = results_dir / "results.parquet"
    if (results_dir / "rows").is_dir():       # rebuild: a sweep still running or killed has rows only
        from .sweep_plan import build_table
        pq = build_table(results_dir)
    if not pq.is_file() and (results_dir / "results.csv").is_file():
        pq = results_dir / "results.csv"
    if not pq.is_file():
        from .errors import SSCTError
        raise SSCTError(f"{pq}: no results table (run `ssct sweep` first)")
    df = pd.read_parquet(pq) if pq.suffix == ".parquet" else pd.read_csv(pq)
    (out / "plots").mkdir(parents=True, exist_ok=True)
    sections = []
    for scene in sorted(df.scene.unique()):
        imgs = []
        for m in metrics if plots else ():       # plots=False: the tables only (tests)
            p = error_vs_roughness(df, scene, m, out / "plots")
            if p:
                imgs.append(f'<img src="plots/{html.escape(p.name)}" alt="{html.escape(scene)} {m}">')
        d = df[df.scene == scene]
        note = ""
        if "below_noise" in d and d.below_noise.any():
            note = f"<p class=warn>{int(d.below_noise.sum())} rows are below the reference's noise floor.</p>"
        sections.append(f"<h2>{html.escape(scene)}</h2>{note}{''.join(imgs)}")
    meta = df.iloc[0] if len(df) else {}
    info = {k: str(meta[k]) for k in ("sweep", "code_version", "mitsuba", "variant") if k in meta}
    page = (_HEAD.format(title=html.escape(f"ssct sweep {info.get('sweep', '')}"))
            + f"<h1>Sweep {html.escape(info.get('sweep', ''))}</h1>"
            + f"<p>{len(df)} rows, {df.config_id.nunique() if len(df) else 0} configurations; "
            + html.escape(json.dumps(info)) + "</p>"
            + (f"<p>Swept besides filter and cone mapping (kept apart in every table and plot): "
               f"{html.escape(', '.join(swept_keys(df)))}</p>" if swept_keys(df) else "")
            + "<h2>Summary</h2>" + summary_table(df) + summary_table(df, mask="onscreen")
            + _budget_html(df, out, plots)
            + (methods_html(df) if {"method", "fallback"} & set(swept_keys(df)) else "")
            + (layers_html(df) if {"layers", "depth_filter"} & set(swept_keys(df)) else "")
            + "".join(sections))
    res = sorted({f"{int(w)}x{int(h)}" for w, h in zip(df.width, df.height)}) if "width" in df else []
    methods = bool({"method", "fallback"} & set(swept_keys(df)))
    layers = bool({"layers", "depth_filter"} & set(swept_keys(df)))
    answer = (("## Methods\n\n" + "\n".join(methods_answer_md(df, m, mk) for m in metrics
                                              for mk in SCREEN_MASKS)
               + "\n## MIP against Gaussian (SSCT)\n\n") if methods else "")
    if layers:
        answer += ("## Depth layers and the edge-aware depth filter\n\n"
                   + "\n".join(layers_answer_md(df, m, mk) for m in metrics
                               for mk in SCREEN_MASKS)
                   + "\n## MIP against Gaussian (SSCT)\n\n")
    budget = budget_answer_md(df)
    answer += (budget + "\n" if budget else "") + filter_answer_md(df)
    title = ("SSCT, its probe fallback and stochastic SSR" if methods else
             "two depth layers and an edge-aware depth filter" if layers else "MIP against Gaussian")
    readme = (f"# Sweep {info.get('sweep', '')}: {title}\n\n"
              f"{len(df)} rows at {', '.join(res) or '?'}; code {info.get('code_version', '?')}. "
              "Generated by `ssct report`; plots in plots/, every row in results.parquet (compact, "
              "committed) and results.csv (the same rows as text; `ssct report` on this folder "
              "writes it again), index.html for the page.\n\n" + answer + "\n")
    write_text_atomic(out / "README.md", readme)
    df.to_parquet(out / ".results.parquet.tmp", index=False)
    os.replace(out / ".results.parquet.tmp", out / "results.parquet")
    df.to_csv(out / "results.csv.tmp", index=False)
    os.replace(out / "results.csv.tmp", out / "results.csv")
    return write_text_atomic(out / "index.html", page)


_HEAD = ("<!doctype html><meta charset=utf-8><title>{title}</title><style>"
         "body{{font-family:system-ui,sans-serif;margin:2em;max-width:1400px}}"
         "img{{max-width:100%;margin:0 .5em .5em 0}} table{{border-collapse:collapse;margin:.5em 0}}"
         "td,th{{border:1px solid #ccc;padding:.25em .6em;text-align:right}} .warn{{color:#a60}}"
         "figure{{display:inline-block;margin:0 1em 1em 0}} figure img{{width:320px}} "
         "tr.win td{{background:#f4f8ff}} .cmp{{position:relative;display:inline-block;width:320px}}"
         ".cmp img{{width:320px;display:block;margin:0}} .cmp .top{{position:absolute;top:0;left:0;width:50%;"
         "overflow:hidden}} .cmp .top img{{max-width:none}} .cmp input{{width:320px}} "
         "figure.crop img{{width:auto;image-rendering:pixelated}}"
         "</style>")


def _fmt(v) -> str:
    return f"{v:.3g}" if isinstance(v, (int, float)) else html.escape(str(v))


def _slider_name(path: str) -> str:
    """'mip/composite.png' -> 'mip'; a rung's composite names its rung ('mip/cone_composite.png'
    -> 'mip R3 cone')."""
    folder, _, name = path.rpartition("/")
    rung = {"screen_composite.png": "R1 screen", "exact_composite.png": "R2 exact",
            "cone_composite.png": "R3 cone"}.get(name)
    return f"{folder} {rung}".strip() if rung and folder not in ("reference", "exact") else (rung or folder)


def _slider(ref: str, others: tuple[str, ...]) -> str:
    """Reference under a filter's composite; the range input moves the split (no server, no JS file)."""
    out = []
    for other in others:
        out.append(
            f'<figure><div class=cmp><img src="{html.escape(ref)}" alt="reference">'
            f'<div class=top><img src="{html.escape(other)}" alt="{html.escape(other)}"></div>'
            '<input type=range min=0 max=100 value=50 '
            'oninput="this.previousElementSibling.style.width=this.value+\'%\'"></div>'
            f'<figcaption>left: {html.escape(_slider_name(other))}, right: reference (drag)</figcaption></figure>')
    return "".join(out)


_PART_COLOURS = {"screen": "#8c8c8c", "march": "#4c72b0", "cone": "#dd8452", "fade": "#55a868"}


def budget_section(rows: list[dict], info: dict | None = None, mask: str = "glossy") -> str:
    """'Where the error comes from': per filter a stacked bar of the relMSE parts (R0 -> R4,
    budget.PARTS; a negative part, which lowers the error, is drawn hatched) and a table of both
    additive forms and each rung against R0 and the rung above."""
    from .budget import PART_LABELS, PARTS, RUNG_LABELS, RUNGS
    if not rows:
        return ""
    filters = list(dict.fromkeys(r["filter"] for r in rows))
    val = {(r["filter"], r["kind"], r["name"], r.get("against"), r["mask"], r["metric"]): r["value"] for r in rows}
    out = [f"<h2>Where the error comes from ({html.escape(mask)} pixels)</h2>",
           "<p><small>Rungs: " + "; ".join(html.escape(RUNG_LABELS[k]) for k in RUNGS) + ". Each part is the "
           "relMSE (against R0) gained from one rung to the next, so the parts add up to SSCT's relMSE; "
           "'energy' is the signed luminance change over the mask as a share of R0's. Masks: on screen where "
           "R1 carries at least 90% of R0's energy, off screen the other lit pixels.</small></p>"]
    for f in filters:
        parts = [(p, val.get((f, "part", p, a, mask, "relmse"), float("nan"))) for p, a, _ in PARTS]
        total = val.get((f, "part", "total", "reference", mask, "relmse"), float("nan"))
        span = sum(abs(v) for _, v in parts if np.isfinite(v)) or 1.0
        segs = "".join(
            f'<span title="{html.escape(PART_LABELS[p])}: {v:+.4g}" style="display:inline-block;height:18px;'
            f'width:{100 * abs(v) / span:.2f}%;background:{_PART_COLOURS[p]};'
            + ('background-image:repeating-linear-gradient(45deg,#fff8 0 3px,transparent 3px 6px);' if v < 0 else "")
            + '"></span>' for p, v in parts if np.isfinite(v))
        out.append(f"<h3>{html.escape(f)}: relMSE {total:.4g}</h3><div style='width:640px;display:flex;border:1px solid #ccc'>"
                   f"{segs}</div>")
        trs = []
        for p, a, b in PARTS:
            trs.append(f"<tr><td><span style='color:{_PART_COLOURS[p]}'>&#9632;</span> {html.escape(PART_LABELS[p])}</td>"
                       f"<td>{_fmt(val.get((f, 'part', p, a, mask, 'relmse')))}</td>"
                       f"<td>{_fmt(val.get((f, 'part', p, a, mask, 'energy')))}</td>"
                       f"<td>{_fmt(val.get((f, 'rung', b, 'reference', mask, 'relmse')))}</td>"
                       f"<td>{_fmt(val.get((f, 'rung', b, a, mask, 'relmse')))}</td>"
                       f"<td>{_fmt(val.get((f, 'rung', b, 'reference', mask, 'flip-hdr')))}</td>"
                       f"<td>{_fmt(val.get((f, 'rung', b, a, mask, 'flip-hdr')))}</td></tr>")
        trs.append(f"<tr class=total><td>total (R0-R4)</td><td>{_fmt(total)}</td>"
                   f"<td>{_fmt(val.get((f, 'part', 'total', 'reference', mask, 'energy')))}</td><td></td><td></td><td></td><td></td></tr>")
        out.append("<table><tr><th>part</th><th>relMSE share</th><th>energy</th><th>relMSE of the lower rung vs R0</th>"
                   "<th>... vs the rung above</th><th>HDR-FLIP vs R0</th><th>... vs the rung above</th></tr>"
                   + "".join(trs) + "</table>")
        i = (info or {}).get(f)
        if i:
            out.append(f"<p><small>R2: {i['exact_runs']} runs, {i['exact_rays']} rays per pixel, its noise floor "
                       f"{_fmt(i['exact_noise_floor'])} against the cone part {_fmt(i['cone_relmse_vs_exact'])} "
                       f"({'converged' if i['exact_converged'] else 'NOT converged: more rays needed'}); the "
                       f"reference's noise floor {_fmt(i['reference_noise_floor'])}.</small></p>")
    return "".join(out)


def scene_page(out: Path, summary: dict, images: dict[str, str], metric_rows: list[dict],
               crops: dict[str, str] | None = None, slider: tuple[str, ...] | None = None) -> Path:
    """The one-scene page of `ssct run`: images (name -> relative path; click to enlarge), an
    image comparison slider (reference against each composite), matched crops of the worst
    region, and a metrics table with a winner row per mask."""
    figs = "".join(f'<figure><a href="{html.escape(p)}"><img src="{html.escape(p)}" alt="{html.escape(k)}"></a>'
                   f'<figcaption>{html.escape(k)}</figcaption></figure>' for k, p in images.items())
    # the colour bars of the FLIP and relative-error maps, right under them
    figs += ('<p><img src="flip_colorbar.png" alt="FLIP colour bar" style="width:320px">'
             '<img src="relerr_colorbar.png" alt="relative error colour bar" style="width:320px"></p>')
    if slider:
        figs += "<h2>Compare with the reference</h2>" + _slider(slider[0], slider[1:])
    if crops:
        figs += ("<h2>Where the error is largest (HDR-FLIP, matched crops, x4)</h2>"
                 + "".join(f'<figure class=crop><img src="{html.escape(p)}" alt="{html.escape(k)}">'
                           f'<figcaption>{html.escape(k)}</figcaption></figure>' for k, p in crops.items()))
    metrics = list(dict.fromkeys(r["metric"] for r in metric_rows))
    cells: dict[tuple, dict] = {}
    for r in metric_rows:
        cells.setdefault((r["filter"], r["mask"]), {})[r["metric"]] = r
    head = "".join(f"<th>{html.escape(m)} {'&uarr;' if m in HIGHER_IS_BETTER else '&darr;'}</th>" for m in metrics)
    rows = []
    for (flt, mask), by_metric in cells.items():
        tds = []
        for m in metrics:
            r = by_metric.get(m)
            if r is None:
                tds.append("<td></td>")
                continue
            floor = "" if r.get("noise_floor") is None else f"<br><small>noise {r['noise_floor']:.3g}</small>"
            warn = " class=warn title='below the reference noise'" if r.get("below_noise") else ""
            tds.append(f"<td{warn}>{r['value']:.4g}{floor}</td>")
        px = next(iter(by_metric.values()))["pixels"]
        rows.append(f"<tr><td>{html.escape(flt)}</td><td>{html.escape(mask)}</td><td>{px}</td>{''.join(tds)}</tr>")
    win = winners(metric_rows)
    for mask in dict.fromkeys(r["mask"] for r in metric_rows):
        tds = "".join(f"<td><b>{html.escape(win.get((mask, m), '-'))}</b></td>" for m in metrics)
        rows.append(f"<tr class=win><td>winner</td><td>{html.escape(mask)}</td><td></td>{tds}</tr>")
    table = (f"<table><tr><th>filter</th><th>mask</th><th>pixels</th>{head}</tr>" + "".join(rows) + "</table>"
             "<p><small>&darr; lower is better, &uarr; higher is better; 'noise': the same metric between "
             "the reference and itself with its own noise added again. relMSE, RMSE, SMAPE compare the "
             "glossy contribution; PSNR, SSIM, FLIP, CIEDE2000 the composites (emission + direct + "
             "reflection).</small></p>")
    timing = "".join(f"<li>{html.escape(k)}: {html.escape(str(v))}</li>" for k, v in summary.get("timings", {}).items())
    page = (_HEAD.format(title=html.escape(f"ssct run {summary['scene']}"))
            + f"<h1>{html.escape(summary['scene'])}</h1>"
            + f"<p>{summary['res'][0]}x{summary['res'][1]}, {summary['glossy_pixels']} glossy pixels, "
            + f"overrides {html.escape(json.dumps(summary.get('overrides', {})))}; reference "
            + f"{summary.get('reference', {}).get('spp')} spp, noise level "
            + f"{_fmt(summary.get('reference', {}).get('noise_level'))}</p>"
            + figs + budget_section(summary.get("budget", []), summary.get("budget_info"))
            + "<h2>Errors against the path-traced reference</h2>" + table
            + f"<h2>Timings (s)</h2><ul>{timing}</ul>")
    return write_text_atomic(out / "index.html", page)
