"""Skips (issue 7): time SSCT with and without each skip in ONE run, as ratios, and check that
the skipped runs' results are identical where they apply.

    python bench/skips.py [--res 256x192] [--reps 5] [--ref-res 64x48]

1. pixels: a synthetic room (floor, ceiling, back wall; every pixel glossy) with the glossy
   lobe kept on 5% / 25% / 100% of the pixels (seeded random pattern, glossy_albedo and f0
   zeroed elsewhere) against the 100% frame ("no skip": every pixel traced); and built-in
   scenes traced as they are vs with every surface pixel traced (non-glossy ones given a
   1e-30 albedo). Target: time(share) / time(no skip) <= 1.3 x share.
2. min_f0 / max_roughness: traced pixels and time with the cut-offs on and off.
3. levels: pre-filter build of the needed levels vs the full pyramid (MIP, Gaussian).
4. references: glossy pixels only vs every surface pixel (fixed spp), cached vs not.

Kernel time is `dr.kernel_history()` (TraceResult.timings['kernel_exec_s']), wall is the
Dr.Jit stage's wall clock (trace_s), JIT compile is reported from the warm-up call; every
configuration is run once first (kernel cache warm), then the variants alternate `--reps`
times and the median is reported.
"""
from __future__ import annotations

import sys
import tempfile
from dataclasses import replace

import numpy as np

from _common import parser
import ssct_drjit

mi = ssct_drjit.use_variant()

from ssct_drjit import prefilter as pf  # noqa: E402
from ssct_drjit.base.timing import interleaved, median, median_timings, repeat, timed  # noqa: E402
from ssct_drjit.gbuffer.camera import Camera  # noqa: E402
from ssct_drjit.cli.args import res_type  # noqa: E402
from ssct_drjit.gbuffer import GBuffer  # noqa: E402
from ssct_drjit.gbuffer.settings import GBufferSettings  # noqa: E402
from ssct_drjit.pipeline import FrameSpec, prepare_frame  # noqa: E402
from ssct_drjit.scenes import BUILTIN  # noqa: E402
from ssct_drjit.trace import TRACE_CHANNELS, TraceParams, levels_needed, trace  # noqa: E402

TARGET = 1.3
OUT = ("reflection", "confidence", "hit_u", "hit_v", "steps")
GBUFFER = GBufferSettings(direct_spp=4, albedo_spp=8)   # cheap: the skips act on geometry and masks, not on noise


def scene_frame(scene: str, roughness, W: int, H: int):
    """A built-in scene's frame at W x H, GBuffer only (`.gbuffer`; `.loaded`: its Mitsuba scene)."""
    return prepare_frame(FrameSpec(scene, roughness, (W, H), gbuffer=GBUFFER), with_reference=False)


def room(W, H):
    """Floor y = -1, ceiling y = 2, back wall z = 6, camera at the origin looking along +z:
    every pixel is a glossy surface (GGX alpha 0.05..0.25, smooth texture)."""
    cam = Camera(np.eye(4), 70.0, 0.05, 100.0, W, H)
    px, py = cam.pixel_grid()
    dx = (1 - 2 * px / W) * cam.tan_half_fov_x
    dy = (1 - 2 * py / H) * cam.tan_half_fov_y
    with np.errstate(divide="ignore"):
        t_floor = np.where(dy < 0, -1.0 / dy, np.inf)
        t_ceil = np.where(dy > 0, 2.0 / dy, np.inf)
    depth = np.minimum(np.minimum(t_floor, t_ceil), 6.0)
    n = np.where((depth == t_floor)[..., None], [0.0, 1.0, 0.0],
                 np.where((depth == t_ceil)[..., None], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]))
    x, y = dx * depth, dy * depth
    tex = np.stack([0.5 + 0.4 * np.sin(1.3 * x) * np.cos(1.1 * y + depth),
                    0.5 + 0.3 * np.cos(0.9 * x + 0.5 * y),
                    0.3 + 0.2 * np.sin(0.7 * y + 0.3 * depth)], axis=-1)
    rough = 0.15 + 0.1 * np.sin(2.0 * x + depth)
    z3 = np.zeros(depth.shape + (3,), np.float32)
    return GBuffer(depth=depth.astype(np.float32), normal=n.astype(np.float32), emission=z3,
                   direct=tex.astype(np.float32), glossy_albedo=np.full_like(z3, 0.5),
                   roughness=rough.astype(np.float32), f0=np.full_like(z3, 0.5), albedo=z3, camera=cam)


def with_share(g, share, seed=0):
    """Copy of `g` with the glossy lobe (glossy_albedo, f0) kept on `share` of the pixels."""
    keep = np.random.default_rng(seed).random(g.depth.shape) < share
    return replace(g, glossy_albedo=np.where(keep[..., None], g.glossy_albedo, 0).astype(np.float32),
                   f0=np.where(keep[..., None], g.f0, 0).astype(np.float32)), keep


def trace_all_surfaces(g):
    """Copy of `g` whose every surface pixel is traced (non-glossy ones get a 1e-30 albedo)."""
    ga = np.where((g.glossy_albedo.max(-1) > 0)[..., None], g.glossy_albedo, np.float32(1e-30))
    return replace(g, glossy_albedo=ga.astype(np.float32))


def timed_variants(fn, variants, reps):
    """Warm every variant once (JIT compile), then alternate them `reps` times.
    Returns name -> dict(median kernel/wall seconds, compile seconds of the warm-up, last result)."""
    first, runs = interleaved({name: (lambda a=arg: fn(a)) for name, arg in variants.items()}, reps)
    out = {}
    for name, r0 in first.items():
        m = median_timings([r.timings for r in runs[name]])
        out[name] = dict(compile=r0.timings["jit_compile_s"] + r0.timings["jit_codegen_s"],
                         kernel=m["kernel_exec_s"], wall=m["trace_s"], result=runs[name][-1])
    return out


def identical(a, b, sel):
    """Largest |a - b| over every output on the pixels `sel` (0.0 = bitwise identical)."""
    return max(float(np.max(np.abs(getattr(a, k)[sel].astype(np.float64) - getattr(b, k)[sel]), initial=0.0))
               for k in OUT)


def section_pixels(args, W, H):
    print(f"\n## 1. pixels (res {W}x{H}, {args.reps} reps, medians; ratio = time / time without skip)")
    print("| frame | traced share | kernel ratio | wall ratio | target 1.3 x share | met | max |diff| | compile (warm-up) |")
    print("|---|---|---|---|---|---|---|---|")
    p = TraceParams()
    base = room(W, H)
    frames = {"room 100%": (base, np.ones(base.depth.shape, bool))}
    for share in (0.05, 0.25):
        frames[f"room {share:.0%}"] = with_share(base, share)
    t = timed_variants(lambda g: trace(g, p), {k: v[0] for k, v in frames.items()}, args.reps)
    ref = t["room 100%"]
    rows = []
    for name, (g, keep) in frames.items():
        r = t[name]
        share = r["result"].traced.sum() / r["result"].traced.size
        kr, wr = r["kernel"] / ref["kernel"], r["wall"] / ref["wall"]
        met = kr <= TARGET * share
        d = identical(r["result"], ref["result"], r["result"].traced)
        rows.append((name, share, kr, wr, met, d))
        print(f"| {name} | {share:.3f} | {kr:.3f} | {wr:.3f} | {TARGET * share:.3f} | {'yes' if met else 'NO'} "
              f"| {d:.1e} | {r['compile']:.2f} s |")
    print(f"(room 100%: kernel {ref['kernel'] * 1e3:.1f} ms, wall {ref['wall'] * 1e3:.1f} ms)")
    for scene in args.scenes:
        rough = 0.1 if BUILTIN[scene].has_roughness_axis else None
        g = scene_frame(scene, rough, W, H).gbuffer
        t = timed_variants(lambda x: trace(x, p), {"skip": g, "all": trace_all_surfaces(g)}, args.reps)
        a, b = t["skip"], t["all"]
        share = a["result"].traced.sum() / b["result"].traced.sum()
        kr, wr = a["kernel"] / b["kernel"], a["wall"] / b["wall"]
        met = kr <= TARGET * share
        d = identical(a["result"], b["result"], a["result"].traced)
        rows.append((scene, share, kr, wr, met, d))
        print(f"| {scene} (vs all {b['result'].traced.sum()} surface px) | {share:.3f} | {kr:.3f} | {wr:.3f} "
              f"| {TARGET * share:.3f} | {'yes' if met else 'NO'} | {d:.1e} | {a['compile']:.2f} s |")
    return rows


def section_cutoffs(args, W, H):
    print("\n## 2. min_f0 / max_roughness (traced pixels, kernel time; identical on the still-traced pixels)")
    print("| frame | cut-off | traced px (off -> on) | kernel ratio | wall ratio | max |diff| |")
    print("|---|---|---|---|---|---|")
    base = room(W, H)
    iy, ix = np.indices(base.depth.shape)
    dim = (ix // 8 + iy // 8) % 4 == 0                       # a quarter of the room is dim (f0 0.02)
    g = replace(base, f0=np.where(dim[..., None], 0.02, base.f0).astype(np.float32))
    rm = scene_frame("roughness-map", None, W, H).gbuffer
    cases = [("room, 1/4 dim", g, "min_f0=0.04", TraceParams(min_f0=0.04)),
             ("room", base, "max_roughness=0.2", TraceParams(max_roughness=0.2)),
             ("roughness-map", rm, "max_roughness=0.25", TraceParams(max_roughness=0.25))]
    for name, gb, label, on in cases:
        off = TraceParams()
        t = timed_variants(lambda pp: trace(gb, pp), {"off": off, "on": on}, args.reps)
        a, b = t["on"]["result"], t["off"]["result"]
        d = identical(a, b, a.traced)
        print(f"| {name} | {label} | {b.traced.sum()} -> {a.traced.sum()} ({a.traced.sum() / b.traced.sum():.3f}) "
              f"| {t['on']['kernel'] / t['off']['kernel']:.3f} | {t['on']['wall'] / t['off']['wall']:.3f} | {d:.1e} |")
    return rm


def section_levels(args, W, H):
    print("\n## 3. pre-filter levels (host build + upload, median of reps; trace identical with the full pyramid)")
    print("| frame | filter | levels needed / full | build needed | build full | ratio | max |diff| |")
    print("|---|---|---|---|---|---|---|")
    frames = {"spheres a=0.05": scene_frame("spheres", 0.05, W, H).gbuffer,
              "room (a 0.05..0.25)": room(W, H)}
    for fname, g in frames.items():
        for method in pf.PREFILTERS:
            p = TraceParams(filter=method)
            n = levels_needed(g, p)
            builds = {"needed": [], "full": []}
            for _ in range(max(3, args.reps // 2)):
                for k, lv in (("needed", n), ("full", None)):
                    b = timed(lambda: pf.build_prefilter(g, method, lv, channels=TRACE_CHANNELS), kernels=False, sync=False)
                    builds[k].append(b)
                    if k == "full":
                        full_pref = b.result
            a, b = trace(g, p), trace(g, p, prefiltered=full_pref)
            d = identical(a, b, np.ones(a.traced.shape, bool))
            bn, bf = median(builds["needed"]), median(builds["full"])
            print(f"| {fname} | {method} | {n} / {full_pref.levels} | {bn * 1e3:.1f} ms | {bf * 1e3:.1f} ms "
                  f"| {bn / bf:.3f} | {d:.1e} |")


def section_references(args, rm_unused=None):
    from ssct_drjit.reference import ReferenceParams, get_reference, render_reference
    W, H = args.ref_res
    print(f"\n## 4. references (res {W}x{H}, {args.ref_spp} spp fixed: 4 batches, target never reached)")
    frame = scene_frame("spheres", 0.1, W, H)
    loaded, g = frame.loaded, frame.gbuffer
    rp = ReferenceParams(target_rel_error=1e-9, spp_batch=args.ref_spp // 4, spp_max=args.ref_spp,
                         min_batches=4, full_spp=0)
    g_all = replace(g, f0=np.where(g.surface_mask[..., None], np.maximum(g.f0, 1.0), g.f0).astype(np.float32))
    render_reference(loaded, g, rp)                      # warm the kernels
    render_reference(loaded, g_all, rp)
    ts = {"glossy": [], "all": []}
    refs = {}
    for _ in range(max(2, args.reps // 2)):
        for k, gb in (("glossy", g), ("all", g_all)):
            t = timed(lambda: render_reference(loaded, gb, rp), kernels=False, sync=False)
            refs[k] = t.result
            ts[k].append(t)
    tg, ta = median(ts["glossy"]), median(ts["all"])
    share = g.glossy_mask.sum() / g.surface_mask.sum()
    sel = g.glossy_mask
    z = np.abs(refs["glossy"].radiance[sel] - refs["all"].radiance[sel]) / np.sqrt(
        refs["glossy"].variance[sel] + refs["all"].variance[sel] + 1e-12)
    print("| reference | pixels rendered | time | ratio |")
    print("|---|---|---|---|")
    print(f"| glossy pixels only | {sel.sum()} | {tg:.2f} s | {tg / ta:.3f} (share {share:.3f}) |")
    print(f"| every surface pixel | {g.surface_mask.sum()} | {ta:.2f} s | 1 |")
    print(f"(glossy pixels: the two estimates differ by < 3 sigma on {np.mean(z < 3):.3f} of them; "
          "different sample streams, so not bitwise)")
    with tempfile.TemporaryDirectory() as d:
        first, again = repeat(lambda: get_reference(loaded, g, rp, cache_dir=d), 2, kernels=False, sync=False)
        (r1, c1), t_render = first.result, first.wall_s
        (r2, c2), t_cached = again.result, again.wall_s
    same = np.array_equal(r1.radiance, r2.radiance) and np.array_equal(r1.variance, r2.variance)
    print(f"| get_reference, not cached (render + save) | | {t_render:.2f} s | 1 |")
    print(f"| get_reference, cached (load) | | {t_cached:.3f} s | {t_cached / t_render:.4f} (identical: {same}, "
          f"from cache: {c2 and not c1}) |")


def main(argv=None):
    ap = parser(__doc__, res=(256, 192))
    ap.add_argument("--ref-res", type=res_type, default=(64, 48), metavar="WxH",
                    help="resolution of the reference frames (64x48)")
    ap.add_argument("--ref-spp", type=int, default=64, help="reference samples per pixel (4 batches)")
    ap.add_argument("--reps", type=int, default=5, help="timed repetitions per variant (median)")
    ap.add_argument("--scenes", nargs="*", default=["spheres", "corridor"], help="built-in scenes for section 1")
    args = ap.parse_args(argv)
    W, H = args.res
    print(f"# bench/skips.py  {' '.join(sys.argv[1:])}  (variant {mi.variant()})")
    rows = section_pixels(args, W, H)
    section_cutoffs(args, W, H)
    section_levels(args, W, H)
    section_references(args)
    met = all(r[4] for r in rows)
    print(f"\n1.3x target (kernel time <= 1.3 x traced share) met on every frame: {'yes' if met else 'NO'}")


if __name__ == "__main__":
    main()
