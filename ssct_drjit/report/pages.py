"""Self-contained HTML pages (open from disk, no server): `sweep_report` writes a sweep's
index.html, README.md (the answers of `tables`), plots and results table; `scene_page` is the
one-scene page of `ssct run`, with the reference slider and the error budget (`budget_section`).
"""
from __future__ import annotations

import html
from pathlib import Path

import numpy as np

from ..measure.budget import SCREEN_MASKS
from ..base.files import write_table_atomic, write_text_atomic
from ..reference.status import counts, counts_line, mark, unconverged
from ..measure.metrics import HEADLINE_METRICS, HIGHER_IS_BETTER
from .plots import budget_ratio_plot, error_vs_roughness
from .standard import is_standard, standard_md
from .tables import budget_answer_md, content_answer_md, filter_answer_md, layers_answer_md, methods_answer_md, swept_keys, winners
from .markup import _HEAD, _md_cells, _md_table_html, md_html
from .temporal import temporal_answer_md, temporal_section


LOWER_BETTER = "&darr; lower is better"
HIGHER_BETTER = "&uarr; higher is better"


def summary_table(df, metrics=("relmse", "flip-hdr", "ssim"), mask="glossy") -> str:
    """HTML table: mean metric per (filter, cone mapping, swept keys) over scenes and roughness
    whose reference converged (the rows on one that missed its target are left out and counted),
    best in bold; a swept key that does not act on a row's configuration shows '-'."""
    from ..sweeps import irrelevant_keys
    d = df[(df["mask"] == mask) & df.metric.isin(metrics)]
    bad = unconverged(d)
    left_out, d = int(bad.sum()), d[~bad]
    if d.empty:
        return "<p>(no rows)</p>" if not left_out else f"<p>(every one of {left_out} rows rests on an unconverged reference)</p>"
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
        cols = ["filter", "cone_mapping", *keys]
        q = dict(zip(cols, idx))
        idle = irrelevant_keys(q)          # e.g. sub_cones for a method that traces one cone: shown as -
        names = "".join(f"<td>{'-' if c in idle else html.escape(str(v))}</td>" for c, v in zip(cols, idx))
        body.append(f"<tr>{names}{''.join(cells)}</tr>")
    key_heads = "".join(f"<th>{html.escape(k)}</th>" for k in keys)
    return (f"<table><tr><th>filter</th><th>cone mapping</th>{key_heads}{head}</tr>{''.join(body)}</table>"
            f"<p><small>mean over scenes and roughness values, mask '{html.escape(mask)}'; "
            f"rows on a reference that missed its target, left out: {left_out}</small></p>")


def methods_html(df) -> str:
    """The methods tables (`methods_answer_md`) as HTML, relMSE and HDR-FLIP over glossy pixels."""
    out = ["<h2>Methods: SSCT, probe fallback, stochastic SSR</h2>"]
    for m in HEADLINE_METRICS:
        md = methods_answer_md(df, m, "glossy").splitlines()
        rows = [ln for ln in md if ln.startswith("|") and not ln.startswith("|---")]
        if not rows:
            continue
        out.append(f"<h3>{m}, glossy pixels (lower is better, best in bold)</h3>"
                   + _md_table_html([_md_cells(ln) for ln in rows]))
    return "".join(out)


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
                    block.append(_md_cells(ln))
                elif block:
                    out.append(f"<h3>{html.escape(m)} over {mk} pixels, {html.escape(title or '')} "
                               f"(lower is better, best in bold)</h3>" + _md_table_html(block))
                    block = []
                elif ln.startswith(title or "\0") and "x" in ln:
                    out.append(f"<p>{html.escape(ln)}</p>")
    return "".join(out)


def _budget_html(df, out: Path, plots: bool) -> str:
    md = budget_answer_md(df)
    if not md:
        return ""
    img = budget_ratio_plot(df, out / "plots") if plots else None
    body = md_html(md.split("\n", 1)[1])         # its own first heading is the section's h2
    content = content_answer_md(df) if "content" in df and df["content"].nunique() > 1 else ""
    if content:                                  # the README's per-content section, on the page too
        body += "<h2>The filter answer per content</h2>" + md_html(content.split("\n", 1)[1])
    return ("<h2>Where the error comes from</h2>"
            + (f'<img src="plots/{html.escape(img.name)}" alt="budget ratios">' if img else "") + body)


_INFO_LABELS = {"code_version": "code", "mitsuba": "Mitsuba", "variant": "variant"}


def regeneration(df) -> str:
    """The commands that remake a committed report (`bench/configs/<sweep>.toml`, the Makefile's
    convention) and the code versions of its rows."""
    name = str(df["sweep"].iloc[0]) if "sweep" in df and len(df) else "NAME"
    return (f"Regenerate: `ssct sweep bench/configs/{name}.toml -o results/{name}` (the rows; resumable, "
            f"`--dry-run` estimates it), then `ssct report results/{name} -o reports/{name}`. "
            f"The rows are of code {code_versions(df)}.")


def code_versions(df) -> str:
    """The code versions of a table's rows, sorted, comma-separated ('?' where none is recorded)."""
    versions = sorted(df["code_version"].dropna().astype(str).unique()) if "code_version" in df else []
    return ", ".join(versions) or "?"


def sweep_report(results_dir: str | Path, out_dir: str | Path, metrics=HEADLINE_METRICS,
                 plots: bool = True, videos: str = "all") -> Path:
    """plots/, index.html, README.md (the filter answer in tables, `filter_answer_md`) and a copy
    of the sweep's results table as results.parquet and results.csv. `results_dir` may also be
    a report folder (its results.parquet). `videos`: which of a path sweep's videos the report
    carries (`report.temporal.VIDEO_CHOICES`). Returns the HTML path."""
    import pandas as pd
    results_dir, out = Path(results_dir), Path(out_dir)
    pq = results_dir / "results.parquet"
    if (results_dir / "rows").is_dir():       # rebuild: a sweep still running or killed has rows only
        from ..sweeps import build_table
        pq = build_table(results_dir)
    if not pq.is_file() and (results_dir / "results.csv").is_file():
        pq = results_dir / "results.csv"
    if not pq.is_file():
        from ..base.errors import SSCTError
        raise SSCTError(f"{pq}: no results table (run `ssct sweep` first)")
    from ..sweeps import current_names
    df = current_names(pd.read_parquet(pq) if pq.suffix == ".parquet" else pd.read_csv(pq))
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
    # every value a column takes across the rows (a sweep resumed under newer code has several)
    info = {k: ", ".join(sorted(df[k].dropna().astype(str).unique())) for k in
            ("sweep", "code_version", "mitsuba", "variant") if k in df and len(df)}
    standard = standard_md(df) if is_standard(df) else ""        # its medians are bootstrapped: once
    page = (_HEAD.format(title=html.escape(f"ssct sweep {info.get('sweep', '')}"))
            + f"<h1>Sweep {html.escape(info.get('sweep', ''))}</h1>"
            + md_html(regeneration(df))
            + f"<p>{len(df)} rows, {df.config_id.nunique() if len(df) else 0} configurations; "
            + html.escape(", ".join(f"{_INFO_LABELS[k]} {v}" for k, v in info.items() if k in _INFO_LABELS)) + "</p>"
            + f"<p{' class=warn' if counts(df)[1] else ''}>References: {html.escape(counts_line(df))}</p>"
            + (f"<p>Swept besides filter and cone mapping (kept apart in every table and plot): "
               f"{html.escape(', '.join(swept_keys(df)))}</p>" if swept_keys(df) else "")
            + (md_html(standard) if standard else "")
            + "<h2>Summary</h2>" + summary_table(df) + summary_table(df, mask="onscreen" if (df["mask"] == "onscreen").any() or "discontinuity" not in set(df["mask"])
                                  else "discontinuity")
            + _budget_html(df, out, plots)
            + (methods_html(df) if {"method", "fallback"} & set(swept_keys(df)) else "")
            + (layers_html(df) if {"layers", "depth_filter"} & set(swept_keys(df)) else "")
            + temporal_section(df, results_dir, out, plots, videos)
            + "".join(sections))
    res = sorted({f"{int(w)}x{int(h)}" for w, h in zip(df.width, df.height)}) if "width" in df else []
    methods = bool({"method", "fallback"} & set(swept_keys(df)))
    layers = bool({"layers", "depth_filter"} & set(swept_keys(df)))
    paths = "path_motion" in df
    answer = ("## Temporal stability on camera paths\n\n"
              + "\n".join(temporal_answer_md(df, mk) for mk in ("glossy", "discontinuity")) + "\n") if paths else ""
    tail = "\n## MIP against Gaussian (SSCT)" + (", still metrics (mean over each path's frames)" if paths else "") + "\n\n"
    if methods and not standard:
        answer += ("## Methods" + (" (still metrics, mean over each path's frames)" if paths else "") + "\n\n"
                   + "\n".join(methods_answer_md(df, m, mk) for m in metrics for mk in SCREEN_MASKS))
    if layers:
        answer += ("## Depth layers and the edge-aware depth filter\n\n"
                   + "\n".join(layers_answer_md(df, m, mk) for m in metrics
                               for mk in SCREEN_MASKS))
    if standard:
        answer += standard + "\n"
    budget = budget_answer_md(df)
    content = content_answer_md(df) if "content" in df and df["content"].nunique() > 1 else ""
    still = (budget + "\n" if budget else "") + (content + "\n" if content else "") + filter_answer_md(df)
    if still.strip():
        answer += (tail if (methods or layers or paths) else "") + still
    from ..trace.methods import DEFAULT as DEFAULT_METHOD
    from ..trace.methods import registry
    others = (set(df["method"].unique()) if "method" in df else set()) - {DEFAULT_METHOD}
    known = registry()
    cone_variants = others and all(m in known and known[m].reads_cones for m in others)
    title = ("every built-in method on the standard frame set" if standard else
             "temporal stability on camera paths" if "path_motion" in df else
             "SSCT and its cone variants" if cone_variants else
             "SSCT, its probe fallback and stochastic SSR" if methods else
             "two depth layers and an edge-aware depth filter" if layers else "MIP against Gaussian")
    regenerate = regeneration(df) + "\n\n"
    readme = (f"# Sweep {info.get('sweep', '')}: {title}\n\n" + regenerate +
              f"{len(df)} rows at {', '.join(res) or '?'}; code {info.get('code_version', '?')}. "
              "Generated by `ssct report`; plots in plots/, every row in results.parquet (compact, "
              "committed) and results.csv (the same rows as text; `ssct report` on this folder "
              "writes it again), index.html for the page.\n\n"
              f"References: {counts_line(df)}\n\n" + answer + "\n")
    write_text_atomic(out / "README.md", readme)
    write_table_atomic(df, out / "results.parquet", out / "results.csv")
    return write_text_atomic(out / "index.html", page)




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
    """'Where the error comes from': the filters' stacked bars of the relMSE parts (R0 -> R4,
    budget.PARTS; a negative part, which lowers the error, is drawn hatched) first, then per
    filter a table of both additive forms and each rung against R0 and the rung above."""
    from ..measure.budget import PART_LABELS, PARTS, RUNG_LABELS, RUNGS
    if not rows:
        return ""
    filters = list(dict.fromkeys(r["filter"] for r in rows))
    val = {(r["filter"], r["kind"], r["name"], r.get("against"), r["mask"], r["metric"]): r["value"] for r in rows}
    out = [f"<h2>Where the error comes from ({html.escape(mask)} pixels)</h2>",
           "<p><small>Rungs: " + "; ".join(html.escape(RUNG_LABELS[k]) for k in RUNGS) + ". Each part is the "
           "relMSE (against R0) gained from one rung to the next, so the parts add up to SSCT's relMSE; "
           "'energy' is the signed luminance change over the mask as a share of R0's. Masks: on screen where "
           "R1 carries at least 90% of R0's energy, off screen the other lit pixels.</small></p>"]
    bars, tables = [], []
    for f in filters:
        parts = [(p, val.get((f, "part", p, a, mask, "relmse"), float("nan"))) for p, a, _ in PARTS]
        total = val.get((f, "part", "total", "reference", mask, "relmse"), float("nan"))
        span = sum(abs(v) for _, v in parts if np.isfinite(v)) or 1.0
        segs = "".join(
            f'<span title="{html.escape(PART_LABELS[p])}: {v:+.4g}" style="display:inline-block;height:18px;'
            f'width:{100 * abs(v) / span:.2f}%;background:{_PART_COLOURS[p]};'
            + ('background-image:repeating-linear-gradient(45deg,#fff8 0 3px,transparent 3px 6px);' if v < 0 else "")
            + '"></span>' for p, v in parts if np.isfinite(v))
        bars.append(f"<p style='margin:.3em 0'>{html.escape(f)}: relMSE {total:.4g}</p>"
                    f"<div style='width:640px;display:flex;border:1px solid #ccc'>{segs}</div>")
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
        tables.append(f"<h3>{html.escape(f)}</h3>")
        tables.append("<table><tr><th>part</th><th>relMSE share</th><th>energy</th><th>relMSE of the lower rung vs R0</th>"
                   "<th>... vs the rung above</th><th>HDR-FLIP vs R0</th><th>... vs the rung above</th></tr>"
                   + "".join(trs) + "</table>")
        i = (info or {}).get(f)
        if i:
            tables.append(f"<p><small>R2: {i['exact_runs']} runs, {i['exact_rays']} rays per pixel, its noise floor "
                       f"{_fmt(i['exact_noise_floor'])} against the cone part {_fmt(i['cone_relmse_vs_exact'])} "
                       f"({'converged' if i['exact_converged'] else 'NOT converged: more rays needed'}); the "
                       f"reference's noise floor {_fmt(i['reference_noise_floor'])}.</small></p>")
    legend = " ".join(f"<span style='color:{_PART_COLOURS[p]}'>&#9632;</span> {html.escape(PART_LABELS[p])}"
                      for p, _, _ in PARTS)
    return "".join(out[:1] + bars + [f"<p><small>{legend}</small></p>"] + out[1:] + tables)


def _overrides_text(overrides) -> str:
    """'no scene overrides', or 'floor-bsdf.alpha = 0.3, ...' (the scene keys the run set)."""
    items = overrides.items() if isinstance(overrides, dict) else (overrides or [])
    pairs = [f"{k} = {v}" for k, v in items]
    return "scene overrides " + ", ".join(pairs) if pairs else "no scene overrides"


def _spp_text(ref: dict) -> str:
    """'256 spp', or with adaptive batches 'up to 1024 spp per pixel (mean 312)'."""
    spp, mean = ref.get("spp"), ref.get("spp_mean")
    if mean is None or spp is None or abs(float(mean) - float(spp)) < 0.5:
        return f"{spp} spp"
    return f"up to {spp} spp per pixel (mean {float(mean):.0f})"


def scene_page(out: Path, summary: dict, images: dict[str, str], metric_rows: list[dict],
               crops: dict[str, str] | None = None, slider: tuple[str, ...] | None = None) -> Path:
    """The one-scene page of `ssct run`, the verdict first: the winner per metric and mask, the
    error budget, the metrics table; then the images (name -> relative path; click to enlarge),
    an image comparison slider (reference against each composite), matched crops of the worst
    region, and the timings."""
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
    unconverged = summary.get("reference", {}).get("converged") is False
    win = {k: mark(v, unconverged) for k, v in winners(metric_rows).items()}
    verdict = []
    for mask in dict.fromkeys(r["mask"] for r in metric_rows):
        tds = "".join(f"<td><b>{html.escape(win.get((mask, m), '-'))}</b></td>" for m in metrics)
        rows.append(f"<tr class=win><td>winner</td><td>{html.escape(mask)}</td><td></td>{tds}</tr>")
        verdict.append(f"<tr class=win><td>{html.escape(mask)}</td>{tds}</tr>")
    verdict_table = (f"<table><tr><th>mask</th>{head}</tr>" + "".join(verdict) + "</table>"
                     "<p><small>the pre-filter with the better value per metric and mask; 'within the noise' "
                     "where they differ by less than the reference's own noise</small></p>")
    table = (f"<table><tr><th>filter</th><th>mask</th><th>pixels</th>{head}</tr>" + "".join(rows) + "</table>"
             "<p><small>&darr; lower is better, &uarr; higher is better; 'noise': the same metric between "
             "the reference and itself with its own noise added again. relMSE, RMSE, SMAPE compare the "
             "glossy contribution; PSNR, SSIM, FLIP, CIEDE2000 the composites (emission + direct + "
             "reflection).</small></p>")
    timing = "".join(f"<li>{html.escape(k)}: {html.escape(str(v))}</li>" for k, v in summary.get("timings", {}).items())
    page = (_HEAD.format(title=html.escape(f"ssct run {summary['scene']}"))
            + f"<h1>{html.escape(summary['scene'])}</h1>"
            + "".join(f"<p class=warn><b>{html.escape(w)}</b></p>" for w in summary.get("warnings", []))
            + f"<p>{summary['res'][0]}x{summary['res'][1]}, {summary['glossy_pixels']} glossy pixels, "
            + f"{html.escape(_overrides_text(summary.get('overrides')))}; reference "
            + f"{html.escape(_spp_text(summary.get('reference', {})))}, noise level "
            + f"{_fmt(summary.get('reference', {}).get('noise_level'))}</p>"
            + "<h2>Verdict</h2>" + verdict_table
            + budget_section(summary.get("budget", []), summary.get("budget_info"))
            + "<h2>Errors against the path-traced reference</h2>" + table
            + "<h2>Images</h2>" + figs
            + f"<h2>Timings (s)</h2><ul>{timing}</ul>")
    return write_text_atomic(out / "index.html", page)
