"""Camera paths in pages: per-frame curves (matplotlib PNG), the temporal answer in
Markdown (per scene and roughness, each filter's temporal error against its noise floor, the
Gaussian / MIP ratio) and the HTML of a path's videos, curves and table, for `ssct path`'s page
and a path sweep's report.
"""
from __future__ import annotations

import html
import math
from pathlib import Path

import numpy as np

from ..base.files import write_text_atomic
from ..prefilter import question
from ..reference.status import base_verdict, mark, unconverged
from ..trace.methods import DEFAULT as DEFAULT_METHOD
from .tables import labels

VIDEO_CHOICES = ("all", DEFAULT_METHOD, "none")   # a report's path videos: every configuration's, the default method's, none
CURVES = (("relmse", "relMSE per frame (still)"), ("temporal-relmse", "temporal error per frame pair"))


def curves_plot(series_by_label: dict, mask: str, out: Path, title: str = "") -> Path | None:
    """Two panels over the frames, one line per label: the still relMSE, and the temporal error
    with its noise floor dashed (`paths.series` dicts)."""
    from .plots import _plt, _savefig
    if not any(mask in s for s in series_by_label.values()):
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.0))
    for ax, (metric, label) in zip(axes, CURVES):
        for name, s in series_by_label.items():
            y = s.get(mask, {}).get(metric)
            if y is None:
                continue
            line, = ax.plot(range(len(y)), y, marker=".", label=name)
            if metric == "temporal-relmse" and "temporal-relmse floor" in s.get(mask, {}):
                ax.plot(range(len(y)), s[mask]["temporal-relmse floor"], ls="--", color=line.get_color(), lw=0.8)
        ax.set_yscale("log")
        ax.set_xlabel("frame")
        ax.set_title(f"{label}, {mask}" + ("  (dashed: noise floor)" if metric == "temporal-relmse" else ""),
                     fontsize=9)
        ax.legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    out.parent.mkdir(parents=True, exist_ok=True)
    p = _savefig(fig, out)
    plt.close(fig)
    return p


def _ratio(a, b) -> str:
    return f"{a / b:.2f}x" if b and math.isfinite(a) and math.isfinite(b) and b > 0 else "-"


EQUAL_SHARE = 0.05      # filters whose temporal errors above the floor differ by less than this share: equal


def filter_verdict(mip, gauss, floor, mip2=float("nan"), gauss2=float("nan")) -> str:
    """Which filter changes closer to the truth. With both filters' temporal errors against the
    second reference too (floor 'seeds'): the Gaussian - MIP difference against each reference,
    D1 and D2, are two measurements whose disagreement is the references' noise in it; 'within
    the noise' unless they agree in sign and their mean exceeds |D1 - D2| (about twice the mean's
    noise). Without them: 'within the noise' where the two differ by less than the floor. Then
    'equal' where the difference is below EQUAL_SHARE of the larger error above the floor (the
    filters' own parts), else the filter with the smaller error."""
    if not (math.isfinite(mip) and math.isfinite(gauss)):
        return "-"
    d = gauss - mip
    if math.isfinite(mip2) and math.isfinite(gauss2):
        d2 = gauss2 - mip2
        if d * d2 <= 0 or abs(d + d2) / 2 <= abs(d - d2):
            return "within the noise"
        d = (d + d2) / 2
    elif math.isfinite(floor) and abs(d) <= floor:
        return "within the noise"
    if abs(d) <= EQUAL_SHARE * max(mip - floor, gauss - floor):
        return "equal"
    lb, lc = labels()
    return lc if d < 0 else lb


def ssct_filter_pairs(df, mask: str = "glossy") -> list[dict]:
    """Per path (scene, roughness, motion) of a path sweep's rows: each configuration's mean
    temporal error over `mask` (`by`, by `_config_name`), SSCT's MIP and Gaussian errors against
    the first and the second reference, the path's floor and `filter_verdict`'s answer."""
    d = df[(df.metric == "temporal-relmse") & (df["mask"] == mask)]
    if d.empty or "path_motion" not in d:
        return []
    d = d.assign(config=[_config_name(r) for _, r in d.iterrows()])
    out = []
    for (scene, r, motion), g in d.groupby(["scene", "roughness", "path_motion"], dropna=False):
        by = g.groupby("config").value.mean()
        by2 = g.groupby("config")["value_second_ref"].mean() if "value_second_ref" in g else {}
        floor = float(g.noise_floor.max())
        mip, gauss = (float(by.get(f, float("nan"))) for f in question())
        mip2, gauss2 = (float(by2.get(f, float("nan"))) for f in question())
        unc = bool(unconverged(g).any())
        out.append({"scene": scene, "roughness": r, "motion": motion, "by": by, "floor": floor, "mip": mip,
                    "gauss": gauss, "mip2": mip2, "gauss2": gauss2, "unconverged": unc,
                    "verdict": mark(filter_verdict(mip, gauss, floor, mip2, gauss2), unc)})
    return out


def temporal_answer_md(df, mask: str = "glossy") -> str:
    """The poster's temporal claim per scene and roughness (Markdown): each configuration's mean
    temporal error over the path (`temporal-relmse`; one column per filter and method), its noise
    floor, SSCT's Gaussian / MIP ratio, the same ratio of what lies above the floor (the
    references' noise adds about the floor to every method's error, so the part above it is the
    method's own), the ratio against the second reference, and which of the two changes closer to
    the truth (`filter_verdict`); then per roughness the median ratios and the verdicts' counts."""
    pairs = ssct_filter_pairs(df, mask)
    if not pairs:
        return ""
    d = df[(df.metric == "temporal-relmse") & (df["mask"] == mask)]
    d = d.assign(config=[_config_name(r) for _, r in d.iterrows()])
    fl = df[(df.metric == "flicker") & (df["mask"] == mask)]
    fl = fl[fl.get("method", DEFAULT_METHOD) == DEFAULT_METHOD] if "method" in fl else fl
    flick = fl.groupby(["scene", "roughness", "path_motion", "filter"], dropna=False).value.mean()
    names = sorted(d.config.unique(), key=lambda n: (n not in question(), n))
    lb, lc = labels()
    lines = [f"### Temporal error over {mask} pixels (lower is better; floor: the references' own change noise)", "",
             "| scene | alpha | motion | " + " | ".join(names)
             + f" | floor | {lc} / {lb} | the same against the second reference | above the floor: {lc} / {lb}"
             " | closer to the truth |",
             "|---|---|---|" + "---|" * (len(names) + 5)]
    ratios, fratios, verdicts = {}, {}, {}
    for p in pairs:
        scene, r, motion, by, floor, verdict = p["scene"], p["roughness"], p["motion"], p["by"], p["floor"], p["verdict"]
        mip, gauss, mip2, gauss2 = p["mip"], p["gauss"], p["mip2"], p["gauss2"]
        alpha = "scene" if r != r else f"{r:g}"
        ratios.setdefault(alpha, []).append(gauss / mip if mip > 0 else float("nan"))
        fm, fg = (float(flick.get((scene, r, motion, f), float("nan"))) for f in question())
        fratios.setdefault(alpha, []).append(fg / fm if fm > 0 else float("nan"))
        verdicts.setdefault(alpha, []).append(verdict)
        cells = " | ".join(f"{by[n]:.3g}" if n in by else "-" for n in names)
        excess = _ratio(max(gauss - floor, 0.0), mip - floor) if mip > floor else "-"     # at the floor: 0
        lines.append(f"| {scene} | {alpha} | {motion} | {cells} | {floor:.2g} | {_ratio(gauss, mip)} | "
                     f"{_ratio(gauss2, mip2)} | {excess} | {verdict} |")
    extra = any(p["unconverged"] for p in pairs)     # verdicts on unconverged references: counted apart
    lines += ["", f"| alpha | median {lc} / {lb} temporal error (SSCT) | median {lc} / {lb} flicker | scenes "
              f"| closer to the truth: {lc} / {lb} / equal / within the noise |"
              + (" on an unconverged reference |" if extra else ""), "|---|---|---|---|---|" + ("---|" if extra else "")]

    def med(v):
        a = np.asarray([x for x in v if x == x])
        return (f"{np.median(a):.2f}x" if a.size else "-"), a.size
    for alpha in sorted(ratios, key=_alpha_key):
        (t, n), (f, _) = med(ratios[alpha]), med(fratios[alpha])
        v = verdicts[alpha]
        lines.append(f"| {alpha} | {t} | {f} | {n} | {v.count(lc)} / {v.count(lb)} / "
                     f"{v.count('equal')} / {v.count('within the noise')} |"
                     + (f" {sum(x != base_verdict(x) for x in v)} |" if extra else ""))
    return "\n".join(lines) + "\n" + _methods_md(df, d, mask, names, med)


def _alpha_key(alpha: str):
    return (alpha == "scene", float(alpha) if alpha != "scene" else 0.0)


def _methods_md(df, d, mask: str, names: list, med) -> str:
    """Every configuration against SSCT with MIP, per roughness (Markdown): the median over scenes
    of its temporal error above the floor over MIP's (where MIP's lies above it), and of its
    flicker over MIP's."""
    B = question()[0]
    if B not in names or len(names) < 2:
        return ""
    fl = df[(df.metric == "flicker") & (df["mask"] == mask)]
    fl = fl.assign(config=[_config_name(r) for _, r in fl.iterrows()])
    keys = ["scene", "roughness", "path_motion"]
    err = d.groupby(keys + ["config"], dropna=False).value.mean()
    floor = d.groupby(keys, dropna=False).noise_floor.max()
    flick = fl.groupby(keys + ["config"], dropna=False).value.mean()
    others = [n for n in names if n != B]
    table = {}
    for key, f in floor.items():
        alpha = "scene" if key[1] != key[1] else f"{key[1]:g}"
        m, fm = err.get((*key, B), float("nan")), flick.get((*key, B), float("nan"))
        for n in others:
            e, fk = err.get((*key, n), float("nan")), flick.get((*key, n), float("nan"))
            t = table.setdefault(alpha, {}).setdefault(n, ([], []))
            t[0].append((e - f) / (m - f) if m > f else float("nan"))
            t[1].append(fk / fm if fm > 0 else float("nan"))
    lines = ["", f"Each configuration against SSCT with MIP over {mask} pixels, median over scenes: temporal error "
             "above the floor / MIP's, and flicker / MIP's.", "",
             "| alpha | quantity | " + " | ".join(others) + " |", "|---|---|" + "---|" * len(others)]
    for alpha in sorted(table, key=_alpha_key):
        for i, q in enumerate(("temporal error above the floor", "flicker")):
            lines.append(f"| {alpha} | {q} | " + " | ".join(med(table[alpha][n][i])[0] if n in table[alpha] else "-"
                                                           for n in others) + " |")
    return "\n".join(lines) + "\n"


def path_html(videos: list[tuple[str, str]], curves: list[str], table_md: str = "") -> str:
    """A path's section: each (caption, WebP file) as an animated image (it plays in the page),
    the curve plots and the Markdown table."""
    from .markup import md_html
    vids = "".join(f'<figure class=video><img src="{html.escape(src)}" alt="{html.escape(cap)}">'
                   f"<figcaption>{html.escape(cap)}</figcaption></figure>" for cap, src in videos)
    plots = "".join(f'<img src="{html.escape(p)}" alt="per-frame curves">' for p in curves)
    return vids + "<br>" + plots + (md_html(table_md) if table_md else "")


def path_table_md(summary: dict, jods: dict | None = None, reference_unconverged: bool = False) -> str:
    """`ssct path`'s table (Markdown) from `PathResult.summary()`: per filter and mask the still
    relMSE (mean, p95, max), the temporal error against each reference, its floor, the temporal
    HDR-FLIP, flicker (and JOD); then, with both MIP and the Gaussian, `path_verdicts`."""
    lines = ["| filter | mask | relMSE mean | p95 | max | temporal error | against the second reference | floor "
             "| temporal HDR-FLIP | flicker |" + (" JOD (ColorVideoVDP, higher is better) |" if jods else ""),
             "|---|---|---|---|---|---|---|---|---|---|" + ("---|" if jods else "")]
    for f, by_mask in summary.items():
        for mk, s in by_mask.items():
            t, fl, fk, rel = s["temporal-relmse"], s["temporal-flip"], s["flicker"], s["relmse"]
            second = t.get("second_ref", float("nan"))
            lines.append(f"| {f} | {mk} | {rel['mean']:.4g} | {rel['p95']:.4g} | {rel['max']:.4g} | {t['mean']:.4g} | "
                         f"{second:.4g} | {t['noise_floor']:.2g} | {fl['mean']:.4g} | {fk['mean']:.4g} |"
                         + (f" {jods[f]:.3f} |" if jods else ""))
    verdicts = path_verdicts(summary, reference_unconverged)
    if verdicts:
        lines.append("")
        lines += [f"Closer to the true change over {mk} pixels: {v}." for mk, v in verdicts.items()]
    return "\n".join(lines)


def path_verdicts(summary: dict, reference_unconverged: bool = False) -> dict:
    """mask -> `filter_verdict` of MIP against the Gaussian on one path (`PathResult.summary()`),
    marked where a reference of the path did not converge; empty without both filters."""
    B, C = question()
    if not {B, C} <= set(summary):
        return {}
    out = {}
    for mk in summary[B]:
        m, g = summary[B][mk]["temporal-relmse"], summary[C][mk]["temporal-relmse"]
        v = filter_verdict(m["mean"], g["mean"], max(m["noise_floor"], g["noise_floor"]),
                           m.get("second_ref", float("nan")), g.get("second_ref", float("nan")))
        out[mk] = mark(v, reference_unconverged)
    return out


def path_page(out: Path, title: str, info: str, videos, curves, table_md: str) -> Path:
    """`ssct path`'s index.html: the videos, per-frame curves and the summary table."""
    from .markup import _HEAD
    body = (_HEAD.format(title=html.escape(title)) + "<style>figure.video img{width:auto;max-width:100%}</style>"
            + f"<h1>{html.escape(title)}</h1><p>{html.escape(info)}</p>" + path_html(videos, curves, table_md))
    return write_text_atomic(Path(out) / "index.html", body)


def temporal_section(df, results_dir: Path, out: Path, plots: bool = True, videos: str = "all") -> str:
    """A path sweep's report section: the temporal tables (glossy and discontinuity pixels), and
    per path (scene, roughness, motion) each configuration's video from results_dir/paths/
    (copied into out/paths/; `videos` 'ssct': SSCT's filters' only, 'none': no videos; a video
    left out is removed from out/paths/) and the curves of every configuration of the path."""
    import json
    import shutil

    from .markup import md_html
    if "path_motion" not in df:
        return ""
    parts = ["<h2>Temporal stability on camera paths</h2>",
             "<p>Temporal error: the frame-to-frame change of SSCT against the reference's change, after "
             "reprojecting the previous frame (disocclusions masked), relMSE at the reference's scale; the floor "
             "is what the references' own noise puts into their change. Closer to the truth: the Gaussian - MIP "
             "difference of temporal errors measured against each of the two references (seeds 0 and 1) must agree "
             "in sign and exceed their disagreement, else 'within the noise'; 'equal' under 5% of the larger error "
             "above the floor. Videos: SSCT's composite above its "
             "temporal-error map (viridis, 0 .. 0.1), the reference's composite to the right.</p>"]
    for mk in ("glossy", "discontinuity"):
        md = temporal_answer_md(df, mk)
        if md:
            parts.append(md_html(md))
    src, dst = Path(results_dir) / "paths", Path(out) / "paths"
    dst.mkdir(parents=True, exist_ok=True)
    keys = ["scene", "roughness", "path_motion", "path_frames", "path_step_px"]
    first = df.drop_duplicates("config_id")
    for gkey, g in first.groupby(keys, dropna=False):
        scene, r, motion, n, step = gkey
        alpha = "scene" if r != r else f"{r:g}"
        title = f"{scene}, alpha {alpha}: {motion}, {int(n)} frames, {step:g} px a frame"
        shown, curves = [], {}
        for _, row in g.sort_values("filter").iterrows():
            cid, label = row.config_id, _config_name(row)
            keep = videos == "all" or (videos == DEFAULT_METHOD and str(row.get("method", DEFAULT_METHOD)) == DEFAULT_METHOD)
            for ext in ("webp", "json") if keep else ("json",):
                f = src / f"{cid}.{ext}"
                if f.is_file() and f.resolve() != (dst / f.name).resolve():
                    shutil.copyfile(f, dst / f.name)
            if not keep and (dst / f"{cid}.webp").is_file() and src.resolve() != dst.resolve():
                (dst / f"{cid}.webp").unlink()
            if keep and (dst / f"{cid}.webp").is_file():
                shown.append((label, f"paths/{cid}.webp"))
            if (dst / f"{cid}.json").is_file():
                curves[label] = json.loads((dst / f"{cid}.json").read_text())["series"]
        imgs = []
        if plots and curves:
            name = f"curves-{scene}-a{alpha}-{motion}".replace("/", "_")
            p = curves_plot(curves, "glossy", Path(out) / "plots" / f"{name}.png", title)
            imgs = [f"plots/{p.name}"] if p else []
        parts.append(f"<h3>{html.escape(title)}</h3>" + path_html(shown, imgs))
    return "".join(parts)


def _config_name(row) -> str:
    """A configuration's short name in a path's tables and section: its method's short label
    (`trace.methods`: the filter for SSCT, else the method with what sets it apart)."""
    from .tables import label_of
    return label_of(row, short=True)
