"""Run time against error: every SSCT configuration against Mitsuba's own Monte Carlo
estimate of the same glossy quantity at 1, 2, 4, ... spp (the equal-time baseline).

    python bench/run_time_vs_error.py [--scenes spheres mirror-wall] [--roughness 0.05 0.2]
                                      [--res 320x240] [-o bench/results]

All times are measured in this one run on this machine, warm (each configuration is run
once to compile its kernels, then timed `--repeats` times; the median is reported). SSCT
rows also carry the warm frame's kernel time and the first call's compile time.
Writes <out>/pareto.csv and one <scene>-a<alpha>.png Pareto plot per scene and roughness.
"""
from __future__ import annotations

import argparse
import itertools
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ssct_drjit import use_variant                        # noqa: E402
from ssct_drjit.metrics import metric                      # noqa: E402
from ssct_drjit.pipeline import RUN_GBUFFER, FrameSpec, prepare_frame, score  # noqa: E402
from ssct_drjit.reference import ReferenceParams, render_fixed_spp  # noqa: E402
from ssct_drjit.trace import TraceParams                   # noqa: E402

SSCT_GRID = {
    "filter": ["mip", "gaussian"],
    "cone_mapping": ["ggx-energy", "roughness"],
    "max_steps": [25, 50, 100],
    "growth": [1.5, 2.0],
}
MC_SPP = [1, 2, 4, 8, 16, 32, 64]


def timed(fn, repeats):
    """(median warm seconds, last result, first call's result)."""
    first = fn()                          # compile (Dr.Jit caches the kernel)
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out, first


def errors(test, ref, mask, variance, base):
    """relMSE on the glossy contribution, HDR-FLIP on the composite (emission + direct + it)."""
    return {m: metric(m, test, ref, mask, "glossy", variance=variance, base=base).value
            for m in ("relmse", "flip-hdr")}


def pareto_front(points):
    """Indices of the points not dominated in (time, error)."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front, best = [], float("inf")
    for i in order:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


def plot(df, scene, alpha, out: Path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    d = df[(df.scene == scene) & ((df.roughness == alpha) | (df.roughness.isna() & (alpha != alpha)))]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, m in zip(axes, ("relmse", "flip-hdr")):
        mc = d[d.method == "mitsuba-mc"].sort_values("time_s")
        ax.plot(mc.time_s, mc[m], "k-o", label="Mitsuba MC (1..64 spp)")
        for _, r in mc.iterrows():
            ax.annotate(f"{int(r.spp)}", (r.time_s, r[m]), fontsize=7, xytext=(3, 3), textcoords="offset points")
        s = d[d.method == "ssct"]
        for (flt, cone), g in s.groupby(["filter", "cone_mapping"]):
            ax.scatter(g.time_s, g[m], label=f"SSCT {flt} / {cone}", s=18,
                       marker="o" if cone == "ggx-energy" else "^")
        pts = list(zip(d.time_s, d[m]))
        front = pareto_front(pts)
        fp = sorted((pts[i] for i in front))
        ax.plot([p[0] for p in fp], [p[1] for p in fp], "r:", lw=1, label="Pareto front")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("time per frame (s, warm, median)")
        ax.set_ylabel(f"{m} over glossy pixels (lower better)")
        ax.set_title(f"{scene}, alpha {alpha}")
        ax.grid(alpha=0.3, which="both")
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    path = out / f"{scene}-a{alpha}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None):
    import pandas as pd
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", nargs="+", default=["spheres", "mirror-wall", "corridor"])
    ap.add_argument("--roughness", nargs="+", type=float, default=[0.05, 0.2])
    ap.add_argument("--res", default="320x240")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--target-rel-error", type=float, default=0.02)
    ap.add_argument("--config", default=None,
                    help="take scenes, roughness, resolution and every SSCT configuration from this "
                         "sweep TOML (e.g. bench/configs/filters.toml) instead of the built-in grid")
    ap.add_argument("-o", "--output", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    use_variant()
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    reference = ReferenceParams(target_rel_error=args.target_rel_error, spp_max=16384, full_spp=0)
    groups = {}          # FrameSpec -> [TraceParams kwargs]
    if args.config:
        from ssct_drjit.sweep import frame_spec, load_config
        sweep = load_config(args.config)
        for c in sweep.configs:
            groups.setdefault(frame_spec(sweep, c), []).append(
                {"filter": c.filter, "cone_mapping": c.cone_mapping, **dict(c.quality)})
    else:
        w, h = (int(v) for v in args.res.split("x"))
        grid = [dict(zip(SSCT_GRID, v)) for v in itertools.product(*SSCT_GRID.values())]
        for name, a in itertools.product(args.scenes, args.roughness):
            groups[FrameSpec(name, a, (w, h), gbuffer=RUN_GBUFFER, reference=reference)] = grid
    rows = []
    for spec, configs in groups.items():
        frame = prepare_frame(spec)
        scene, alpha = Path(spec.scene).stem if spec.scene.endswith(".xml") else spec.scene, spec.roughness
        ref, mask, base = frame.reference, frame.masks["glossy"], frame.base
        for cfg in configs:
            # warm median over --repeats frames after a first (compiling) call
            s = score(frame, TraceParams(**cfg), metrics=("relmse", "flip-hdr"), masks=("glossy",),
                      warm=args.repeats, share_prefilter=False)
            rows.append({"scene": scene, "roughness": alpha, "method": "ssct", **cfg, "spp": np.nan,
                         "time_s": s.warm["wall_s"], "kernel_s": s.warm.get("kernel_exec_s"),
                         "prefilter_s": s.warm.get("prefilter_s"),
                         "first_call_s": s.first.get("wall_s"),
                         "first_call_compile_s": s.first.get("compile_s"),
                         **{r.metric: r.value for r in s.rows}})
        for spp in MC_SPP:
            t, img, _ = timed(lambda: render_fixed_spp(frame.loaded, frame.gbuffer, spp, seed=spp), args.repeats)
            rows.append({"scene": scene, "roughness": alpha, "method": "mitsuba-mc", "spp": spp,
                         "time_s": t, **errors(img, ref.radiance, mask, ref.variance, base)})
        print(f"{scene} alpha {alpha}: reference {ref.info['spp']} spp "
              f"(noise level {ref.info['noise_level']:.3f})", flush=True)
    df = pd.DataFrame(rows)
    df.to_csv(out / "pareto.csv", index=False)
    for (scene, alpha), _ in df.groupby(["scene", "roughness"], dropna=False):
        plot(df, scene, alpha, out)
    # summary: for each scene/alpha, the fastest SSCT config and the MC spp of equal error
    lines = []
    for (scene, alpha), d in df.groupby(["scene", "roughness"]):
        s, mc = d[d.method == "ssct"], d[d.method == "mitsuba-mc"].sort_values("spp")
        best = s.loc[s["flip-hdr"].idxmin()]
        eq = mc[mc["flip-hdr"] <= best["flip-hdr"]]
        eq_txt = (f"MC reaches it at {int(eq.iloc[0].spp)} spp in {eq.iloc[0].time_s * 1e3:.1f} ms"
                  if len(eq) else f"MC at {int(mc.iloc[-1].spp)} spp is still worse "
                  f"({mc.iloc[-1]['flip-hdr']:.3f}, {mc.iloc[-1].time_s * 1e3:.1f} ms)")
        lines.append(f"{scene} a={alpha}: best SSCT HDR-FLIP {best['flip-hdr']:.3f} "
                     f"({best['filter']}/{best.cone_mapping}, {int(best.max_steps)} steps, growth "
                     f"{best.growth}) in {best.time_s * 1e3:.1f} ms; {eq_txt}")
    (out / "summary.txt").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {out / 'pareto.csv'} and plots in {out}")


if __name__ == "__main__":
    main()
