"""Matplotlib plots of a sweep (PNG, written atomically): a metric against GGX alpha per scene and
mask, bars for a scene with its own roughness, the budget's Gaussian / MIP ratios; and the run
page's heat maps (linear values in a colour map) and their colour bars.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..measure.budget import SCREEN_MASKS
from ..measure.metrics import HIGHER_IS_BETTER
from ..trace.methods import DEFAULT as DEFAULT_METHOD
from ..trace.methods import get as get_method
from .tables import BUDGET_PARTS, Settings, budget_table, config_label, labels, swept_keys


def _direction(metric: str) -> str:
    """'  (higher better)' or '  (lower better)': an axis label's suffix."""
    return "  (higher better)" if metric in HIGHER_IS_BETTER else "  (lower better)"


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _savefig(fig, path: Path) -> Path:
    import io
    from ..base.files import write_bytes_atomic
    buf = io.BytesIO()
    fig.savefig(buf, dpi=110, bbox_inches="tight", format=path.suffix.lstrip(".") or "png")
    return write_bytes_atomic(path, buf.getvalue())


def _label(flt, cone, keys, values) -> str:
    extra = ", ".join(f"{k}={v}" for k, v in zip(keys, values))
    return f"{flt} / {cone}" + (f" ({extra})" if extra else "")


def write_heatmap(path: Path, values, cmap: str, vmin: float, vmax: float) -> Path:
    """An HxW scalar map as a PNG in a colour map, on its linear values (no sRGB curve)."""
    plt = _plt()
    import io
    from ..base.files import write_bytes_atomic
    buf = io.BytesIO()
    plt.imsave(buf, np.clip(np.nan_to_num(np.asarray(values, float)), vmin, vmax), cmap=cmap, vmin=vmin,
               vmax=vmax, format="png")
    return write_bytes_atomic(path, buf.getvalue())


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
                    linestyle=_style(flt, ("-", "--", ":", "-.")),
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
    d["config"] = [config_label(r) for r in d.itertuples()]
    fig, axes = plt.subplots(1, len(masks), figsize=(4.6 * len(masks), 4.8), squeeze=False)
    for ax, mask in zip(axes[0], masks):
        dm = d[d["mask"] == mask]
        for name, g in sorted(dm.groupby("config"), key=lambda kv: (not kv[0].startswith("SSCT"), kv[0])):
            r0 = g.iloc[0]
            m = get_method(str(r0.method))
            # a family's colour: the filter for the methods that read cones, else the method's rays
            fam = f"SSCT {r0['filter']}" if m.reads_cones else \
                f"{m.name.upper()}{' ratio' if getattr(r0, 'resolve', 'none') == 'ratio' else ''}"
            rays = m.lanes(Settings(r0)) if not m.reads_cones else 4
            g = g.groupby("roughness", as_index=False).agg(value=("value", "mean"))
            ax.plot(g.roughness, g.value, label=name, color=_FAMILY.get(fam, "gray"),
                    linestyle="-" if r0.fallback == "probe" else "--", linewidth=0.6 + 0.45 * np.log2(2 * rays),
                    marker="o" if r0.method == DEFAULT_METHOD else "^", markersize=4, alpha=0.9)
        _roughness_axis(ax, dm, scene, mask, metric, first=ax is axes[0][0])
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.3, 1, 1))
    path = _savefig(fig, out / f"{scene}-{metric}.png")
    plt.close(fig)
    return path


def _style(flt: str, choices: tuple):
    """A pre-filter's line style or colour: by its record's rank (MIP first, the Gaussian second)."""
    from ..prefilter import PREFILTERS
    rank = PREFILTERS[flt].rank if flt in PREFILTERS else len(choices) - 1
    return choices[rank % len(choices)]


def _bars(d, scene, metric, keys, out: Path) -> Path:
    """A scene without an alpha axis: one bar per (filter, cone mapping, swept keys) and mask."""
    plt = _plt()
    masks = [m for m in SCREEN_MASKS if m in set(d["mask"])]
    fig, axes = plt.subplots(1, len(masks), figsize=(4.2 * len(masks), 3.4), squeeze=False)
    for ax, mask in zip(axes[0], masks):
        g = d[d["mask"] == mask].groupby(["filter", "cone_mapping", *keys]).value.mean()
        labels = [_label(k[0], k[1], keys, k[2:]) for k in g.index]
        ax.bar(range(len(g)), g.values, color=[_style(k[0], ("#4477aa", "#ee6677", "#228833", "#ccbb44")) for k in g.index])
        ax.set_xticks(range(len(g)), labels, rotation=60, ha="right", fontsize=7)
        ax.set_title(f"{scene}: {mask} (its own roughness)")
        if ax is axes[0][0]:
            ax.set_ylabel(metric + _direction(metric))
        ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    path = _savefig(fig, out / f"{scene}-{metric}.png")
    plt.close(fig)
    return path


def budget_ratio_plot(df, out: Path, cone: str = "ggx-energy", mask: str = "glossy") -> Path | None:
    """Gaussian / MIP of each relMSE part and the total against roughness (median over scenes,
    the band: the smallest and largest scene; grey: the noise of the ratio, R2's and the
    reference's floors over MIP's part, median over scenes), one panel per part; frames whose
    reference missed its target are left out, and the figure says how many."""
    from ..prefilter import question
    t = budget_table(df, cone, mask)
    if t is None:
        return None
    bad = t.reference_unconverged > 0
    left_out = bad.groupby(level=["scene", "roughness"], dropna=False).any().sum()
    t = t[~bad]
    B, C = question()
    LB, LC = labels()
    plt = _plt()
    parts = (*BUDGET_PARTS[2:], "total")
    fig, axes = plt.subplots(1, len(parts), figsize=(4.2 * len(parts), 3.2), squeeze=False)
    for ax, p in zip(axes[0], parts):
        col = f"budget_{p}_relmse"
        r = t[col].unstack("filter")
        if not {B, C} <= set(r.columns):
            continue
        ratio = (r[C] / r[B]).replace([np.inf, -np.inf], np.nan).dropna()
        by = ratio.groupby(level="roughness")
        a = np.array(sorted(k for k in by.groups if k == k and k > 0))
        ax.set_title(f"{p}: {LC} / {LB} relMSE")
        if not len(a):
            continue
        ax.fill_between(a, by.min().reindex(a), by.max().reindex(a), alpha=0.25, label="scenes' range")
        ax.plot(a, by.median().reindex(a), "o-", label="median over scenes")
        # the noise of a ratio near 1: the two floors (R2's, the reference's) over MIP's part
        floor = (t["budget_exact_noise_floor"] + t["noise_floor"]).unstack("filter")[B]
        rel = (floor / r[B].abs()).replace([np.inf, -np.inf], np.nan).groupby(level="roughness").median()
        rel = rel.reindex(a).fillna(0.0).clip(upper=1.0)
        ax.fill_between(a, 1.0 - rel, 1.0 + rel, color="0.6", alpha=0.5, label="noise (median over scenes)")
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_xscale("log")
        ax.set_xticks(a)
        ax.set_xticklabels([f"{x:g}" for x in a])
        ax.minorticks_off()
        ax.set_xlabel("GGX alpha")
        ax.legend(fontsize=7)
    if left_out:
        fig.text(0.5, -0.07, f"{left_out} frame{'' if left_out == 1 else 's'} (scene, alpha) on a reference "
                 "that missed its target left out", ha="center", va="top", fontsize=7)
    return _savefig(fig, out / "budget_ratio.png")
