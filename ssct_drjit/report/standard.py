"""The standard set's table (reports/standard/): every built-in method's error on each frame of
`ssct export --standard` (exchange.STANDARD), its median across the frames with a bootstrap 95%
interval, and its warm frame time, so an engine team can place its own score among them."""
from __future__ import annotations

import math

from .stats import median_interval
from .tables import config_label

SCORED = (("relmse", "glossy"), ("relmse", "onscreen"), ("relmse", "offscreen"), ("flip-hdr", "glossy"))


def is_standard(df) -> bool:
    """Whether a results table is of the standard set: its frames (scene, alpha) and resolution
    are exchange.STANDARD's."""
    from ..outside.exchange import STANDARD
    if not len(df) or not {"scene", "roughness", "width", "height"} <= set(df.columns):
        return False
    frames = set(zip(df.scene, df.roughness.astype(float)))
    res = set(zip(df.width.astype(int), df.height.astype(int)))
    return res == {tuple(STANDARD.res)} and frames == {(s, float(a)) for s, a in STANDARD.frames}


def _frame(r) -> str:
    """The frame's id as `ssct export --standard` names its folder (exchange.frame_id)."""
    a = "own" if r.roughness != r.roughness else f"a{r.roughness:g}"
    return f"{r.scene}-{a}-{int(r.width)}x{int(r.height)}"


def _converged(d):
    c = d["reference_converged"] if "reference_converged" in d else None
    return (c.fillna(False).astype(bool) if c is not None else d.value != d.value)


def _cell(v, se, best: bool, ok: bool) -> str:
    if v != v:
        return "-"
    t = f"{v:.3g}" + (f" ±{se:.1g}" if se == se and se > 0 else "")
    return (f"**{t}**" if best else t) + ("" if ok else " (ref. unconverged)")


def _interval(n, med, lo, hi, digits: str = ".3g") -> str:
    if n == 0:
        return "-"
    return f"{med:{digits}}" + (f" [{lo:{digits}}, {hi:{digits}}]" if lo == lo else "")


def standard_md(df) -> str:
    """The README section of a standard-set sweep (Markdown)."""
    from ..outside.exchange import STANDARD
    d = df.copy()
    d["config"] = [config_label(r) for r in d.itertuples()]
    d["frame"] = [_frame(r) for r in d.itertuples()]
    d["ok"] = _converged(d)
    order = sorted(d.config.unique(), key=lambda c: (not c.startswith("SSCT"), c))
    frames = list(dict.fromkeys(d.sort_values(["content", "scene", "roughness"]).frame))
    w, h = STANDARD.res
    lines = [f"## The standard set ({STANDARD.name} v{STANDARD.version}): every built-in method", "",
             f"{len(frames)} frames at {w}x{h}, every content class among them, the frames `ssct export "
             "--standard -o exports` writes (the same GBuffer and reference settings, so the same "
             "references). To place your own method: write `images/<frame>.exr` for each frame (the "
             "glossy contribution, docs/exchange.md) and score it with `ssct metrics images/<frame>.exr "
             "exports/<frame>/reference/reference.exr --metric relmse --mask glossy` (the numbers below), or gate "
             "it with `ssct check`. A value is relMSE ± its standard error from the reference's noise "
             "(`metrics.relmse_se`); the lowest of a frame in bold; a frame whose reference stopped "
             "above its target is marked and left out of the medians.", ""]
    g = d[(d.metric == "relmse") & (d["mask"] == "glossy")]
    lines += ["### relMSE over glossy pixels, per frame", "",
              "| frame | class | " + " | ".join(order) + " |", "|---|---|" + "---|" * len(order)]
    for fr in frames:
        f = g[g.frame == fr]
        if f.empty:
            continue
        vals = {c: f[f.config == c] for c in order}
        best = min((float(v.value.iloc[0]) for v in vals.values() if len(v)), default=math.nan)
        cells = []
        for c in order:
            v = vals[c]
            if v.empty:
                cells.append("-")
                continue
            x = float(v.value.iloc[0])
            se = float(v.se.iloc[0]) if "se" in v else math.nan
            cells.append(_cell(x, se, x == best, bool(v.ok.iloc[0])))
        lines.append(f"| {fr} | {f.content.iloc[0]} | " + " | ".join(cells) + " |")
    lines += ["", "### Each method across the frames", "",
              "Median over the frames whose reference converged, with its bootstrap 95% interval "
              "(`stats.median_interval`); n frames (a cell's own n where some frames have no pixels of its mask). Frame time: the warm frame's wall clock (kernels "
              "and host work, after the first call's recording and compile), median over the frames "
              "[fastest, slowest], in ms.", "",
              "| method | n | " + " | ".join(f"{m} {mk}" for m, mk in SCORED) + " | frame ms | kernels ms |",
              "|---|---|" + "---|" * (len(SCORED) + 2)]
    for c in order:
        cells, n = [], d[(d.config == c) & d.ok].frame.nunique()
        for m, mk in SCORED:
            s = d[(d.config == c) & (d.metric == m) & (d["mask"] == mk) & d.ok]
            k, med, lo, hi = median_interval(s.value)
            # a frame without pixels of a mask has no value there: that cell's own n
            cells.append(_interval(k, med, lo, hi) + (f" (n {k})" if k != n else ""))
        one = d[(d.config == c)].drop_duplicates("config_id")
        wall, kern = one.wall_s * 1e3, one.kernel_exec_s * 1e3
        t = (f"{wall.median():.0f} [{wall.min():.0f}, {wall.max():.0f}]", f"{kern.median():.0f}")
        lines.append(f"| {c} | {n} | " + " | ".join(cells) + f" | {t[0]} | {t[1]} |")
    lines += ["", _machine_line(d), ""]
    return "\n".join(lines)


def _machine_line(d) -> str:
    """Which CPU the frame times are of and the load they ran under (from the rows)."""
    if "cpu" not in d or d["cpu"].isna().all():
        return "The rows do not record the CPU or load their timings ran under."
    cpus = ", ".join(sorted(set(d["cpu"].dropna())))
    load = d["load_1m"].dropna()
    return (f"Timed on {cpus}: the sweep in one process, its 1-minute load average {load.min():.2f} to "
            f"{load.max():.2f} while the configurations were scored (a busier machine reads slower).")
