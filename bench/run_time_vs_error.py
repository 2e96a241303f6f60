"""Run time against error: every SSCT / SSSR configuration against Mitsuba's own Monte Carlo
estimate of the same glossy quantity at 1, 2, 4, ... 64 spp (the equal-time baseline).

    python bench/run_time_vs_error.py [--scenes spheres mirror-wall] [--roughness 0.05 0.2]
                                      [--res 320x240] [-o bench/results]
    python bench/run_time_vs_error.py --config bench/configs/methods.toml -o bench/results/methods

All times are measured in this one run on this machine, warm (each configuration is run
once to compile its kernels, then timed `--repeats` times; the median is reported): the whole
`trace` call (upload, masks, pre-filter, march, shading, readback) for SSCT and SSSR, the
whole `render_fixed_spp` call for Mitsuba. The probe's render and GGX pre-filter are an
offline bake, as in engines, and not in the frame time (rows carry probe_prefilter_s). Rows
also carry the warm frame's kernel time and the first call's compile time.
Writes <out>/pareto.csv, one <scene>-a<alpha>.png Pareto plot per scene and roughness
(relMSE and HDR-FLIP, over all glossy and over on-screen pixels) and <out>/summary.md.
"""
from __future__ import annotations

import itertools
import os
import sys
from pathlib import Path

import numpy as np

from _common import RESULTS, command, parser, simd_cpu
from ssct_drjit import use_variant
from ssct_drjit.base.timing import load_1min, median, warm
from ssct_drjit.measure.metrics import HEADLINE_METRICS, metric
from ssct_drjit.pipeline import RUN_GBUFFER, FrameSpec, prepare_frame, score
from ssct_drjit.reference import ReferenceParams, render_fixed_spp
from ssct_drjit.report.docs import WITHIN_SLACK, _method_kind
from ssct_drjit.trace import TraceParams

SSCT_GRID = [{"filter": f, "fallback": fb} for f in ("mip", "gaussian") for fb in ("none", "probe")] + [
    {"method": "sssr", "rays": n, "resolve": r, "fallback": fb}
    for n in (1, 2, 4, 8) for r in ("none", "ratio") for fb in ("none", "probe")] + [
    {"method": "ssct-subcones", "sub_cones": k, "filter": f, "fallback": fb}
    for k in (2, 4, 8) for f in ("mip", "gaussian") for fb in ("none", "probe")] + [
    {"method": "ssct-coverage", "filter": f, "fallback": fb} for f in ("mip", "gaussian") for fb in ("none", "probe")]
VARIANT_SERIES = {"ssct-subcones": "sub-cones", "ssct-coverage": "coverage"}   # a cone variant's name in the plots
MC_SPP = [1, 2, 4, 8, 16, 32, 64]
MASKS = ("glossy", "onscreen")
METRICS = HEADLINE_METRICS                                # relMSE and HDR-FLIP: the rows of each plot


def series(p) -> str:
    """The plot series of a configuration: method, filter or resolve, fallback, and 'as written'
    where the march skips the first-hit walk."""
    fb = (" + probe" if p.fallback == "probe" else "") + ("" if getattr(p, "first_hit", True) in (True, 1.0) else " as written")
    kind = _method_kind(p.method)
    if kind == "rays":
        return f"SSSR{' ratio' if p.resolve == 'ratio' else ''}{fb}"
    if kind == "variant":
        return f"SSCT {VARIANT_SERIES.get(p.method, p.method)} {p.filter}{fb}"
    return f"SSCT {p.filter}{fb}"


def lanes(p) -> int:
    """Lanes per pixel, as the method's record counts them: SSSR's rays, the sub-cones of
    ssct-subcones, 1 for SSCT."""
    from ssct_drjit.trace.methods import get
    return get(p.method).lanes(p)


def timed(fn, repeats):
    """(median warm wall seconds, last result, first call's result): the first call compiles
    (Dr.Jit caches the kernel)."""
    first, runs = warm(fn, repeats, kernels=False)
    return median(runs), runs[-1].result if runs else None, first.result


def errors(test, ref, mask, mask_name, variance, base):
    """relMSE on the glossy contribution, HDR-FLIP on the composite (emission + direct + it)."""
    return {m: metric(m, test, ref, mask, mask_name, variance=variance, base=base).value
            for m in METRICS}


def pareto_front(points):
    """Indices of the points not dominated in (time, error)."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front, best = [], float("inf")
    for i in order:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


STYLE = {"SSCT mip": ("tab:blue", "o", "--"), "SSCT mip + probe": ("tab:blue", "o", "-"),
         "SSCT gaussian": ("tab:green", "s", "--"), "SSCT gaussian + probe": ("tab:green", "s", "-"),
         "SSSR": ("tab:orange", "^", "--"), "SSSR + probe": ("tab:orange", "^", "-"),
         "SSSR ratio": ("tab:red", "v", "--"), "SSSR ratio + probe": ("tab:red", "v", "-"),
         "SSCT sub-cones mip": ("tab:purple", "D", "--"), "SSCT sub-cones mip + probe": ("tab:purple", "D", "-"),
         "SSCT sub-cones gaussian": ("tab:brown", "P", "--"),
         "SSCT sub-cones gaussian + probe": ("tab:brown", "P", "-"),
         "SSCT coverage mip": ("tab:cyan", "*", "--"), "SSCT coverage mip + probe": ("tab:cyan", "*", "-"),
         "SSCT coverage gaussian": ("tab:olive", "X", "--"),
         "SSCT coverage gaussian + probe": ("tab:olive", "X", "-")}


def plot(df, scene, alpha, out: Path):
    """2 x 2 panels: relMSE and HDR-FLIP (rows) over all glossy and over on-screen pixels
    (columns), time per frame on x; SSSR and sub-cone series are lines over their rays or
    sub-cones per pixel, Mitsuba's
    over its spp; the dotted red line is the Pareto front of every point in the panel (wall
    clock). Each SSCT / SSSR point has a small hollow twin at its kernel time, joined by a grey
    segment: a long segment is a host-bound frame (Python tracing, launches), not the method."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    d = df[(df.scene == scene) & ((df.roughness == alpha) | (df.roughness.isna() & (alpha != alpha)))]
    fig, axes = plt.subplots(2, 2, figsize=(12, 8.5))
    for col, mk in enumerate(MASKS):
        for row, m in enumerate(METRICS):
            ax = axes[row, col]
            dm = d[d["mask"] == mk]
            if not (dm[m] > 0).any():          # e.g. veach-plates: no pixel reflects an on-screen point
                ax.text(0.5, 0.5, f"no {mk} pixels", ha="center", va="center", transform=ax.transAxes)
                ax.set_title(f"{scene}, alpha {alpha}: {m}, {mk} pixels", fontsize=10)
                continue
            mc = dm[dm.method == "mitsuba-mc"].sort_values("time_s")
            ax.plot(mc.time_s, mc[m], "k-o", ms=4, label="Mitsuba MC (1..64 spp)")
            for _, r in mc.iterrows():
                ax.annotate(f"{int(r.spp)}", (r.time_s, r[m]), fontsize=7, xytext=(3, 3), textcoords="offset points")
            for name, g in dm[dm.method != "mitsuba-mc"].groupby("series"):
                color, marker, ls = STYLE.get(name, ("gray", "x", ":"))
                g = g.sort_values(["lanes", "time_s"])
                if name.startswith("SSSR") or "sub-cones" in name:
                    ax.plot(g.time_s, g[m], color=color, marker=marker, ls=ls, ms=5, label=name)
                    for _, r in g.iterrows():
                        ax.annotate(f"{int(r.lanes)}", (r.time_s, r[m]), fontsize=7, color=color,
                                    xytext=(3, -9), textcoords="offset points")
                else:
                    ax.scatter(g.time_s, g[m], color=color, marker=marker, s=36, label=name,
                               facecolors=color if ls == "-" else "none")
            own = dm[(dm.method != "mitsuba-mc") & dm.kernel_s.notna()] if "kernel_s" in dm else dm.iloc[:0]
            for _, r in own.iterrows():     # the frame's kernels alone: the segment to its wall time is host work
                ax.plot([r.kernel_s, r.time_s], [r[m], r[m]], color="0.6", lw=0.6, zorder=0)
            if len(own):
                ax.scatter(own.kernel_s, own[m], s=10, facecolors="none", edgecolors="0.4", lw=0.7,
                           label="its kernels alone (gap to the wall point: host work)", zorder=1)
            pts = list(zip(dm.time_s, dm[m]))
            fp = sorted(pts[i] for i in pareto_front(pts))
            ax.plot([p[0] for p in fp], [p[1] for p in fp], "r:", lw=1, label="Pareto front")
            ax.set_xscale("log")
            ax.set_yscale("log")
            from matplotlib.ticker import FuncFormatter, NullFormatter
            ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x * 1e3:g}"))
            ax.xaxis.set_minor_formatter(NullFormatter())
            ax.set_xlabel("ms per frame (warm median wall; hollow: its kernels; no probe bake)")
            ax.set_ylabel(f"{m} over {mk} pixels (lower is better)")
            ax.set_title(f"{scene}, alpha {alpha}: {m}, {mk} pixels", fontsize=10)
            ax.grid(alpha=0.3, which="both")
    axes[0, 1].legend(fontsize=7, loc="best")
    fig.tight_layout()
    path = out / f"{scene}-a{alpha}.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _fmt_t(t):
    return f"{t * 1e3:.0f} ms" if t >= 0.01 else f"{t * 1e3:.1f} ms"


def summary(df, metric="relmse", mask="glossy") -> str:
    """Per scene and roughness: the best SSCT, cone-variant (ssct-subcones, ssct-coverage) and
    SSSR configurations, SSSR at SSCT's time, the best SSSR with the ratio resolve within the
    best variant's time, and the Mitsuba spp (and time) that reaches each one's error."""
    lines = [f"| scene | alpha | best SSCT ({metric}, time) | SSSR within SSCT's time | best cone variant | "
             f"SSSR ratio within its time | best SSSR | Mitsuba MC reaches SSCT at | ... the variant at | "
             f"... best SSSR at |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    d = df[(df["mask"] == mask) & df[metric].notna()]
    for (scene, alpha), g in d.groupby(["scene", "roughness"], dropna=False):
        kind = g.method.map(_method_kind)
        ss, sr, sc = g[kind == "default"], g[kind == "rays"], g[kind == "variant"]
        mc = g[g.method == "mitsuba-mc"].sort_values("spp")
        if not len(ss) or not len(sr) or not len(mc):
            continue
        bc = ss.loc[ss[metric].idxmin()]
        br = sr.loc[sr[metric].idxmin()]
        bs = sc.loc[sc[metric].idxmin()] if len(sc) else None

        def best_within(rows, t):
            fast = rows[rows.time_s <= t * WITHIN_SLACK]
            return fast.loc[fast[metric].idxmin()] if len(fast) else None

        def mc_at(err):
            hit = mc[mc[metric] <= err]
            return (f"{int(hit.iloc[0].spp)} spp, {_fmt_t(hit.iloc[0].time_s)}" if len(hit)
                    else f"> 64 spp ({mc.iloc[-1][metric]:.3f} at 64)")

        def lab(r):
            return r.series + (f", {int(r.lanes)} {'rays' if _method_kind(r.method) == 'rays' else 'sub-cones'}"
                               if r.lanes > 1 or _method_kind(r.method) == "rays" else "")

        def cell(r, none="none that fast"):
            return f"{r[metric]:.3f} {lab(r)}, {_fmt_t(r.time_s)}" if r is not None else none
        eq = best_within(sr, bc.time_s)
        ratio = best_within(sr[sr.resolve == "ratio"], bs.time_s) if bs is not None else None
        lines.append(
            f"| {scene} | {alpha} | {cell(bc)} | {cell(eq)} | {cell(bs, 'not run')} | "
            f"{cell(ratio) if bs is not None else '-'} | {cell(br)} | {mc_at(bc[metric])} | "
            f"{mc_at(bs[metric]) if bs is not None else '-'} | {mc_at(br[metric])} |")
    return "\n".join(lines)


def write_summary(df, out: Path, argv=None) -> None:
    args = [a for a in (argv if argv is not None else sys.argv[1:]) if a != "--replot"]
    text = ["# Run time against error (written by bench/run_time_vs_error.py)", "",
            f"Command: `{command('run_time_vs_error', args)}`", ""]
    if "load_1min" in df:          # tables written before the column carry no load
        load = df.drop_duplicates(["scene", "roughness"]).load_1min
        text += [f"Machine: {df.machine.iloc[0]}; load average (1 min) at each frame's start "
                 f"{load.min():.2f}-{load.max():.2f} (median {load.median():.2f}).", ""]
    for m_name in METRICS:
        for mk in MASKS:
            text += [f"## {m_name}, {mk} pixels", "", summary(df, m_name, mk), ""]
    (out / "summary.md").write_text("\n".join(text))
    print("\n".join(text))


def main(argv=None):
    import pandas as pd
    ap = parser(__doc__, paragraph=True, res=(320, 240), repeats=5, output=str(RESULTS))
    ap.add_argument("--scenes", nargs="+", default=["spheres", "mirror-wall", "corridor"])
    ap.add_argument("--roughness", nargs="+", type=float, default=[0.05, 0.2])
    ap.add_argument("--target-rel-error", type=float, default=0.02)
    ap.add_argument("--config", default=None,
                    help="take scenes, roughness, resolution and every SSCT configuration from this "
                         "sweep TOML (e.g. bench/configs/filters.toml) instead of the built-in grid")
    ap.add_argument("--replot", action="store_true",
                    help="only redraw the plots and summary.md from <output>/pareto.csv (no measuring)")
    args = ap.parse_args(argv)
    if args.replot:
        out = Path(args.output)
        df = pd.read_csv(out / "pareto.csv")
        mc = df.method == "mitsuba-mc"
        df.loc[~mc, "series"] = [series(r) for r in df[~mc].itertuples()]      # labels of this version
        if "lanes" not in df:       # tables written before the column: rays (SSSR), sub-cones, else 1
            n = df["rays"] if "rays" in df else 1      # (not `lanes`: that name is the function below)
            if "sub_cones" in df:
                n = n.where(df.method != "ssct-subcones", df["sub_cones"])
            df["lanes"] = n.where(df.method.isin(["sssr", "ssct-subcones"]), 1).fillna(1)
        for (scene, alpha), _ in df.groupby(["scene", "roughness"], dropna=False):
            plot(df, scene, alpha, out)
        write_summary(df, out, argv)
        return
    use_variant()
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    reference = ReferenceParams(target_rel_error=args.target_rel_error, spp_max=16384, full_spp=0)
    groups = {}          # FrameSpec -> [TraceParams kwargs]
    if args.config:
        from ssct_drjit.sweeps import frame_spec, load_config
        sweep = load_config(args.config)
        for c in sweep.configs:
            groups.setdefault(frame_spec(sweep, c), []).append(
                {"filter": c.filter, "cone_mapping": c.cone_mapping, **dict(c.quality)})
    else:
        grid = SSCT_GRID
        for name, a in itertools.product(args.scenes, args.roughness):
            groups[FrameSpec(name, a, args.res, gbuffer=RUN_GBUFFER, reference=reference)] = grid
    machine = f"{simd_cpu()}, {os.cpu_count()} cores"
    rows = []
    for spec, configs in groups.items():
        frame = prepare_frame(spec)
        load = load_1min()                 # per frame: what else ran shows in the summary's range
        scene, alpha = Path(spec.scene).stem if spec.scene.endswith(".xml") else spec.scene, spec.roughness
        ref, base = frame.reference, frame.base
        for cfg in configs:
            # warm median over --repeats frames after a first (compiling) call
            p = TraceParams(**cfg)
            s = score(frame, p, metrics=METRICS, masks=MASKS, warm=args.repeats,
                      share_prefilter=False)
            for mk in MASKS:
                rows.append({"scene": scene, "roughness": alpha, "load_1min": load, "machine": machine,
                             **p.to_dict(), "mask": mk,
                             "series": series(p), "lanes": lanes(p), "spp": np.nan,
                             "time_s": s.warm["wall_s"], "kernel_s": s.warm.get("kernel_exec_s"),
                             "prefilter_s": s.warm.get("prefilter_s"),
                             "first_call_s": s.first.get("wall_s"),
                             "first_call_compile_s": s.first.get("compile_s"),
                             "probe_prefilter_s": s.probe_prefilter_s,
                             **{r.metric: r.value for r in s.rows if r.mask == mk}})
        for spp in MC_SPP:
            t, img, _ = timed(lambda: render_fixed_spp(frame.loaded, frame.gbuffer, spp, seed=spp), args.repeats)
            for mk in MASKS:
                rows.append({"scene": scene, "roughness": alpha, "load_1min": load, "machine": machine,
                             "method": "mitsuba-mc", "mask": mk,
                             "series": "Mitsuba MC", "spp": spp, "time_s": t,
                             **errors(img, ref.radiance, frame.masks[mk], mk, ref.variance, base)})
        print(f"{scene} alpha {alpha}: reference {ref.info['spp']} spp "
              f"(noise level {ref.info['noise_level']:.3f})", flush=True)
    df = pd.DataFrame(rows)
    df.to_csv(out / "pareto.csv", index=False)
    for (scene, alpha), _ in df.groupby(["scene", "roughness"], dropna=False):
        plot(df, scene, alpha, out)
    write_summary(df, out, argv)
    print(f"wrote {out / 'pareto.csv'} and plots in {out}")


if __name__ == "__main__":
    main()
