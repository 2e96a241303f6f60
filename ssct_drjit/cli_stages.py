"""CLI subcommands of the stages after the GBuffer: `trace` and `run`."""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from .errors import SSCTError
from .files import write_text_atomic


def _add_trace_args(p: argparse.ArgumentParser, with_filter: bool = True) -> None:
    from .prefilter import PREFILTERS
    from .trace import CONE_MAPPINGS, TraceParams
    d = TraceParams()
    if with_filter:
        p.add_argument("--filter", choices=list(PREFILTERS), default=d.filter,
                       help=f"pre-filter ({d.filter})")
    p.add_argument("--cone-mapping", choices=list(CONE_MAPPINGS), default=d.cone_mapping,
                   help=f"roughness -> cone half-angle ({d.cone_mapping})")
    from .trace.params import MARCHES
    p.add_argument("--march", choices=list(MARCHES), default=d.march,
                   help=f"ray march: 'seed' (steps growing x growth, then bisection) or 'hiz' (cell-by-cell "
                        f"min-depth pyramid walk, no depth texel skipped) ({d.march})")
    p.add_argument("--no-first-hit", dest="first_hit", action="store_false",
                   help="seed march as written: a step may jump over an occluder (default: steps that may "
                        "hold one are walked on the min-depth pyramid for their first crossing)")
    p.add_argument("--max-steps", type=int, default=d.max_steps,
                   help=f"march steps (hiz: cells visited) ({d.max_steps})")
    p.add_argument("--growth", type=float, default=d.growth, help=f"step growth per step ({d.growth})")
    p.add_argument("--refine-steps", type=int, default=d.refine_steps,
                   help=f"binary-search steps ({d.refine_steps})")
    p.add_argument("--thickness", type=float, default=d.thickness,
                   help=f"surface thickness, relative to depth ({d.thickness})")
    p.add_argument("--epsilon", type=float, default=d.epsilon,
                   help=f"hit tolerance, relative to depth ({d.epsilon})")
    p.add_argument("--edge-fade", type=float, default=d.edge_fade,
                   help=f"screen-edge fade border, fraction of the screen ({d.edge_fade})")
    p.add_argument("--max-distance", type=float, default=None,
                   help="longest view-space ray length (default: the camera's far clip)")
    p.add_argument("--mode", choices=("symbolic", "evaluated"), default="symbolic",
                   help="Dr.Jit loop mode (symbolic: one kernel per frame)")


def _params(args, filter_name: str | None = None):
    from .trace import TraceParams
    return TraceParams(max_steps=args.max_steps, growth=args.growth, refine_steps=args.refine_steps,
                       thickness=args.thickness, epsilon=args.epsilon, edge_fade=args.edge_fade,
                       cone_mapping=args.cone_mapping, max_distance=args.max_distance,
                       march=args.march, first_hit=args.first_hit,
                       filter=filter_name or args.filter).validate()


def cmd_trace(args) -> int:
    from .gbuffer import load_gbuffer
    from .trace import timed_frames, timing_line, write_trace_outputs
    from .variant import use_variant
    use_variant(args.variant)
    g = load_gbuffer(args.gbuffer)
    if args.warm_frames < 0:
        raise SSCTError(f"--warm-frames: must be >= 0, got {args.warm_frames}")
    result, first, warm = timed_frames(g, _params(args), mode=args.mode, warm=args.warm_frames)
    paths = write_trace_outputs(g, result, args.output)
    print(f"traced {int(result.traced.sum())} glossy pixels of {g.width}x{g.height} with "
          f"{args.filter}, {int(result.hit.sum())} hits; {timing_line(first, warm)}")
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0


def cmd_run(args) -> int:
    """GBuffer -> SSCT with both filters -> reference (cached) -> metrics -> one HTML page."""
    import numpy as np
    from tqdm import tqdm
    from .exr import write_exr
    from .gbuffer import render_gbuffer, save_gbuffer
    from .metrics import evaluate, flip_map, standard_masks
    from .prefilter import PREFILTERS
    from .reference import ReferenceParams, get_reference, save_reference
    from .report import scene_page
    from .scenes import load_scene, parse_overrides
    from .trace import write_png as _write_png, composite_base, timed_frames, write_trace_outputs
    out = Path(args.output)
    rparams = ReferenceParams(target_rel_error=args.target_rel_error, spp_max=args.spp_max,
                              full_spp=args.full_spp).validate()
    quiet = bool(os.environ.get("CI"))
    stages = tqdm(total=3 + len(PREFILTERS), desc=f"ssct run {args.scene}", unit="stage", disable=quiet)
    timings = {}

    stages.set_postfix_str("gbuffer")
    t0 = time.perf_counter()
    loaded = load_scene(args.scene, parse_overrides(args.overrides), args.roughness, args.variant)
    g = render_gbuffer(loaded, *args.res, direct_spp=args.spp, albedo_spp=args.spp)
    save_gbuffer(g, out / "gbuffer.exr")
    timings["gbuffer"] = round(time.perf_counter() - t0, 3)
    stages.update()

    stages.set_postfix_str("reference")
    t0 = time.perf_counter()
    ref_bar = tqdm(total=rparams.spp_max, desc="  reference", unit="spp", leave=False, disable=quiet)

    def progress(spp, rel):
        ref_bar.n = spp
        ref_bar.set_postfix_str(f"noise level {rel:.3f} -> {rparams.target_rel_error}")
        ref_bar.refresh()

    ref, cached = get_reference(loaded, g, rparams, cache_dir=args.cache_dir, progress=progress)
    ref_bar.close()
    save_reference(ref, out / "reference")
    _write_png(out / "reference" / "reference.png", ref.radiance)
    if ref.full is not None:
        _write_png(out / "reference" / "full.png", ref.full)
    timings["reference" + (" (cached)" if cached else "")] = round(time.perf_counter() - t0, 3)
    stages.update()

    masks = standard_masks(ref.glossy, ref.onscreen)
    masks = {k: masks[k] for k in ("glossy", "onscreen", "offscreen")}
    base = composite_base(g)
    images = {}
    if ref.full is not None:
        images["Mitsuba path (context)"] = "reference/full.png"
    images["reference glossy"] = "reference/reference.png"
    from .report import write_colorbar, write_heatmap
    write_colorbar(out / "flip_colorbar.png", "magma", "HDR-FLIP (linear, 0 .. 1)")
    write_colorbar(out / "relerr_colorbar.png", "viridis", "|SSCT - ref| / (ref + 0.01), max over RGB")
    metric_rows, runs = [], []
    _write_png(out / "reference" / "composite.png", base + ref.radiance)
    images["reference composite"] = "reference/composite.png"
    flips, composites = {}, {"reference": base + ref.radiance}
    for name in PREFILTERS:
        stages.set_postfix_str(f"trace {name}")
        result, first, warm = timed_frames(g, _params(args, name), mode=args.mode, warm=2)
        write_trace_outputs(g, result, out / name)
        timings[f"trace {name}: first call"] = round(first["wall_s"], 4)
        timings[f"trace {name}: of which compile"] = round(first["compile_s"], 4)
        timings[f"trace {name}: warm frame"] = round(warm["wall_s"], 4)
        timings[f"trace {name}: warm kernels"] = round(warm["kernel_exec_s"], 4)
        fmap = flip_map(base + result.reflection, base + ref.radiance)   # on the composite
        write_exr(out / name / "flip.exr", {"Y": fmap.astype(np.float32)})
        write_heatmap(out / name / "flip.png", fmap, "magma", 0.0, 1.0)    # FLIP's own colour map, linear
        rel = (np.abs(result.reflection - ref.radiance) / (ref.radiance + 0.01)).max(-1)
        write_heatmap(out / name / "relerr.png", np.where(ref.glossy, rel, 0.0), "viridis", 0.0, 1.0)
        images[f"composite ({name})"] = f"{name}/composite.png"
        images[f"SSCT {name}"] = f"{name}/reflection.png"
        images[f"HDR-FLIP {name}"] = f"{name}/flip.png"
        images[f"relative error {name}"] = f"{name}/relerr.png"
        flips[name], composites[name] = fmap, base + result.reflection
        for r in evaluate(result.reflection, ref.radiance, masks, variance=ref.variance, base=base):
            metric_rows.append({"filter": name, **r.to_dict()})
        runs.append({"filter": name, "traced": int(result.traced.sum()), "hits": int(result.hit.sum()),
                     "first_call": {k: round(v, 4) for k, v in first.items() if isinstance(v, (int, float))},
                     "warm": {k: round(v, 4) for k, v in warm.items()}})
        stages.update()
    stages.set_postfix_str("report")
    crops = _worst_crops(out, composites, flips, ref.glossy)
    summary = {"scene": loaded.name, "hash": loaded.content_hash, "overrides": loaded.overrides,
               "res": list(args.res), "glossy_pixels": int(g.glossy_mask.sum()), "runs": runs,
               "reference": {k: ref.info.get(k) for k in ("spp", "noise_level", "cache_key")},
               "timings": timings, "metrics": metric_rows}
    write_text_atomic(out / "summary.json", json.dumps(summary, indent=2, default=str))
    page = scene_page(out, summary, images, metric_rows, crops=crops,
                      slider=("reference/composite.png", "mip/composite.png", "gaussian/composite.png"))
    stages.update()
    stages.close()
    for r in metric_rows:
        if r["mask"] == "glossy" and r["metric"] in ("relmse", "flip-hdr"):
            print(f"{r['filter']:9s} {r['metric']:9s} glossy {r['value']:.4g}  "
                  f"(reference noise {r['noise_floor']:.2g})")
    print(f"timings (s): {json.dumps(timings)}")
    print(f"wrote {page}")
    return 0


def _worst_crops(out: Path, composites: dict, flips: dict, glossy) -> dict[str, str]:
    """Matched crops (x4, nearest) of the reference and each filter's composite around the
    glossy pixel with the largest HDR-FLIP error of either filter; name -> relative path."""
    import numpy as np
    from .trace import write_png
    err = np.max([np.where(glossy, f, -1.0) for f in flips.values()], axis=0)
    H, W = err.shape
    cy, cx = np.unravel_index(int(np.argmax(err)), err.shape)
    r = max(4, min(H, W) // 8)
    y0, x0 = int(np.clip(cy - r, 0, max(H - 2 * r, 0))), int(np.clip(cx - r, 0, max(W - 2 * r, 0)))
    crops = {}
    for name, img in composites.items():
        c = np.repeat(np.repeat(img[y0:y0 + 2 * r, x0:x0 + 2 * r], 4, 0), 4, 1)
        path = out / "crops" / f"{name}.png"
        path.parent.mkdir(parents=True, exist_ok=True)
        write_png(path, c)
        crops[f"{name} (pixels {x0}..{x0 + 2 * r}, {y0}..{y0 + 2 * r})"] = f"crops/{name}.png"
    return crops


def add_commands(sub) -> None:
    from .cli import _add_scene_args, _res
    tr = sub.add_parser("trace", help="SSCT glossy reflections of a GBuffer EXR")
    tr.add_argument("gbuffer", help="GBuffer .exr written by `ssct gbuffer`")
    _add_trace_args(tr)
    tr.add_argument("--warm-frames", type=int, default=2,
                    help="repeat the frame this many times after the first call and report the warm "
                         "frames' median time apart from the first call's compile (2; 0 = first call only)")
    tr.add_argument("-o", "--output", required=True, help="output folder")
    tr.set_defaults(func=cmd_trace)

    run = sub.add_parser("run", help="the main job on one scene: GBuffer, both filters, HTML page")
    _add_scene_args(run)
    run.add_argument("--res", type=_res, default=(320, 240), metavar="WxH", help="resolution (320x240)")
    run.add_argument("--spp", type=int, default=32, help="samples for direct and albedos (32)")
    run.add_argument("--target-rel-error", type=float, default=0.05,
                     help="reference: mean relative standard error to reach (0.05)")
    run.add_argument("--spp-max", type=int, default=1024, help="reference: sample cap (1024)")
    run.add_argument("--full-spp", type=int, default=32, help="spp of Mitsuba's `path` context image (32)")
    run.add_argument("--cache-dir", default=None, help="reference cache folder")
    _add_trace_args(run, with_filter=False)
    run.add_argument("-o", "--output", required=True, help="output folder")
    run.set_defaults(func=cmd_run)
    add_reference_commands(sub)

    b = sub.add_parser("bench", help="a frame's anatomy (upload, mask, pre-filter, march, readback, "
                                     "compile) beside Mitsuba's path tracer on the same camera")
    b.add_argument("--scene", default="spheres", help="built-in scene (spheres)")
    b.add_argument("--res", type=_res, nargs="+", default=[(256, 192), (512, 384), (1280, 720)],
                   metavar="WxH", help="resolutions (256x192 512x384 1280x720)")
    b.add_argument("--repeats", type=int, default=5, help="warm frames per configuration (5; median)")
    b.add_argument("-o", "--output", default=None, help="folder for frame_time.md / frame_time.json")
    b.set_defaults(func=cmd_bench)


def cmd_bench(args) -> int:
    import platform
    from .frame_bench import anatomy_table, frame_anatomy
    from .variant import use_variant
    mi = use_variant(args.variant)
    if args.repeats < 1:
        raise SSCTError(f"--repeats: must be >= 1, got {args.repeats}")
    res = frame_anatomy(args.scene, [tuple(r) for r in args.res], repeats=args.repeats,
                        numpy_res=args.res[0],
                        progress=lambda s: print(f"  {s}", file=sys.stderr, flush=True))
    head = (f"`ssct bench --scene {args.scene} --res {' '.join(f'{w}x{h}' for w, h in args.res)} "
            f"--repeats {args.repeats}`, variant {mi.variant()}, {platform.machine()}, "
            f"{os.cpu_count()} cores; times in ms")
    table = head + "\n\n" + anatomy_table(res)
    print(table)
    if args.output:
        out = Path(args.output)
        out.mkdir(parents=True, exist_ok=True)
        write_text_atomic(out / "frame_time.md", table + "\n")
        write_text_atomic(out / "frame_time.json", json.dumps({"command": head, **res}, indent=1))
    return 0


def cmd_reference(args) -> int:
    from .gbuffer import render_gbuffer
    from .reference import ReferenceParams, get_reference, save_reference
    from .scenes import load_scene, parse_overrides
    from tqdm import tqdm
    params = ReferenceParams(target_rel_error=args.target_rel_error, spp_max=args.spp_max,
                             spp_batch=args.spp_batch, seed=args.seed, full_spp=args.full_spp)
    params.validate()
    loaded = load_scene(args.scene, parse_overrides(args.overrides), args.roughness, args.variant)
    g = render_gbuffer(loaded, *args.res, direct_spp=1, albedo_spp=16)   # geometry + glossy mask only
    bar = tqdm(total=params.spp_max, desc="reference", unit="spp",
               disable=True if os.environ.get("CI") else None)

    def progress(spp, rel):
        bar.n = spp
        bar.set_postfix_str(f"noise level {rel:.4f} (target {params.target_rel_error})")
        bar.refresh()

    t0 = time.perf_counter()
    ref, cached = get_reference(loaded, g, params, cache_dir=args.cache_dir, progress=progress)
    bar.close()
    paths = save_reference(ref, args.output)
    i = ref.info
    print(f"{'cached' if cached else 'rendered'} reference: {i['glossy_pixels']} glossy px, "
          f"{i['spp']} spp, noise level {i['noise_level']}, "
          f"{time.perf_counter() - t0:.2f} s; wrote {', '.join(str(p) for p in paths.values())}")
    return 0


def cmd_metrics(args) -> int:
    import numpy as np
    from .exr import read_exr
    from .metrics import METRICS, evaluate, standard_masks

    def rgb(path):
        ch, _ = read_exr(path)
        for c in "RGB":
            if c not in ch:
                raise SSCTError(f"{path}: channel '{c}' is missing")
        return np.stack([ch[c] for c in "RGB"], -1).astype(np.float64), ch

    test, _ = rgb(args.test)
    ref, rch = rgb(args.reference)
    if test.shape != ref.shape:
        raise SSCTError(f"{args.test} is {test.shape[1]}x{test.shape[0]} but {args.reference} is "
                        f"{ref.shape[1]}x{ref.shape[0]}")
    variance = None
    if all(f"variance.{c}" in rch for c in "RGB"):
        variance = np.stack([rch[f"variance.{c}"] for c in "RGB"], -1)
    glossy = rch["glossy"] > 0.5 if "glossy" in rch else np.ones(ref.shape[:2], bool)
    masks = standard_masks(glossy, rch.get("onscreen"))
    if args.mask:
        if args.mask not in masks:
            raise SSCTError(f"--mask {args.mask}: this reference has masks {', '.join(masks)}")
        masks = {args.mask: masks[args.mask]}
    names = args.metric or list(METRICS)
    base = None
    if args.base:
        from .gbuffer import load_gbuffer
        from .trace import composite_base
        base = composite_base(load_gbuffer(args.base))
        if base.shape != ref.shape:
            raise SSCTError(f"--base {args.base}: GBuffer is {base.shape[1]}x{base.shape[0]}, "
                            f"images are {ref.shape[1]}x{ref.shape[0]}")
    rows = evaluate(test, ref, masks, names, variance=variance, exposure=args.exposure, base=base)
    if args.json:
        print(json.dumps([r.to_dict() for r in rows], indent=2, default=str))
        return 0
    print(f"{'metric':10s} {'mask':10s} {'value':>12s} {'noise floor':>12s} {'pixels':>7s}")
    for r in rows:
        floor = "" if r.noise_floor is None else f"{r.noise_floor:12.4g}"
        flag = "  (below reference noise)" if r.below_noise else ""
        arrow = "higher better" if r.higher_is_better else ""
        print(f"{r.metric:10s} {r.mask:10s} {r.value:12.5g} {floor:>12s} {r.pixels:7d} {arrow}{flag}")
    return 0


def cmd_sweep(args) -> int:
    from .sweep import load_config, run_sweep, status
    from .variant import use_variant
    use_variant(args.variant)
    sweep = load_config(args.config)
    before, total = status(sweep, args.output)
    print(f"sweep {sweep.name}: {total} configurations, {before} already done in {args.output}")
    path = run_sweep(sweep, args.output, cache_dir=args.cache_dir,
                     progress=not os.environ.get("CI"), limit=args.limit)
    after, _ = status(sweep, args.output)
    print(f"{after}/{total} configurations done; table: {path} and {path.with_suffix('.csv')}")
    return 0


def cmd_report(args) -> int:
    from .report import sweep_report
    page = sweep_report(args.results, args.output)
    print(f"wrote {page}")
    return 0


def add_reference_commands(sub) -> None:
    from .cli import _add_scene_args, _res
    from .metrics import METRICS
    from .reference import ReferenceParams
    d = ReferenceParams()
    rf = sub.add_parser("reference", help="path-traced glossy reference (cached by content hash)")
    _add_scene_args(rf)
    rf.add_argument("--res", type=_res, default=(128, 128), metavar="WxH", help="resolution (128x128)")
    rf.add_argument("--target-rel-error", type=float, default=d.target_rel_error,
                    help=f"stop at this mean relative standard error over glossy pixels ({d.target_rel_error})")
    rf.add_argument("--spp-max", type=int, default=d.spp_max, help=f"sample cap per pixel ({d.spp_max})")
    rf.add_argument("--spp-batch", type=int, default=d.spp_batch, help=f"samples per batch ({d.spp_batch})")
    rf.add_argument("--full-spp", type=int, default=d.full_spp,
                    help=f"spp of the context `path` image full.exr, 0 = skip ({d.full_spp})")
    rf.add_argument("--seed", type=int, default=0)
    rf.add_argument("--cache-dir", default=None,
                    help="cache folder (default $SSCT_CACHE_DIR or ~/.cache/ssct-eval/references)")
    rf.add_argument("-o", "--output", required=True, help="output folder")
    rf.set_defaults(func=cmd_reference)

    me = sub.add_parser("metrics", help="error metrics of a test EXR against a reference EXR")
    me.add_argument("test", help="test image (.exr with R,G,B), e.g. reflection.exr")
    me.add_argument("reference", help="reference.exr (its glossy/onscreen/variance channels give masks and noise)")
    me.add_argument("--mask", default=None, help="all, glossy, onscreen or offscreen (default: every mask)")
    me.add_argument("--metric", action="append", choices=list(METRICS), help="repeatable (default: all)")
    me.add_argument("--exposure", type=float, default=0.0, help="exposure (stops) for tonemapped metrics")
    me.add_argument("--base", default=None, metavar="GBUFFER.exr",
                    help="add this GBuffer's emission + direct to both images for the perceptual "
                         "metrics (PSNR, SSIM, FLIP, CIEDE2000), i.e. judge the composite")
    me.add_argument("--json", action="store_true", help="print JSON rows")
    me.set_defaults(func=cmd_metrics)

    sw = sub.add_parser("sweep", help="run a TOML experiment config into one tidy table (resumable)")
    sw.add_argument("config", help="sweep config, e.g. bench/configs/filters.toml")
    sw.add_argument("-o", "--output", required=True, help="results folder (rows/, results.parquet, results.csv)")
    sw.add_argument("--cache-dir", default=None, help="reference cache (default $SSCT_CACHE_DIR or ~/.cache/ssct-eval/references)")
    sw.add_argument("--limit", type=int, default=None, help="stop after this many new configurations")
    sw.set_defaults(func=cmd_sweep)

    rp = sub.add_parser("report", help="plots and an HTML page from a sweep's results table")
    rp.add_argument("results", help="results folder written by `ssct sweep`")
    rp.add_argument("-o", "--output", required=True, help="report folder (index.html, plots/)")
    rp.set_defaults(func=cmd_report)
