"""The stage commands: `scene`, `gbuffer`, `probe`, `trace`, `reference`, `metrics`."""
from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from ..base.errors import SSCTError
from . import args as A


def cmd_scene_list(args) -> int:
    from ..scenes import BUILTIN
    for s in BUILTIN.values():
        print(f"{s.name:15s} {s.content:14s} {s.description}{' (needs ../shared/scenes/assets)' if s.assets else ''}")
    return 0


def cmd_scene_sheet(args) -> int:
    from ..report.scene_sheet import write_sheet
    if not str(args.output).lower().endswith(".png"):
        raise SSCTError(f"-o {args.output}: the contact sheet is a .png")
    for p in write_sheet(args.output, args.res):
        print(p)
    return 0


def cmd_scene_info(args) -> int:
    from ..scenes import load_scene, parse_overrides, scene_info
    loaded = load_scene(args.scene, parse_overrides(args.overrides), args.roughness, args.variant)
    rows = scene_info(loaded)
    if args.json:
        print(json.dumps({"scene": loaded.name, "hash": loaded.content_hash,
                          "roughness_keys": list(loaded.roughness_keys), "shapes": rows}, indent=2))
        return 0
    print(f"scene {loaded.name}  (content hash {loaded.content_hash[:16]})")
    print(f"{'shape':22s} {'type':8s} {'bsdf':22s} {'glossy':7s} roughness keys")
    for r in rows:
        bsdf = f"{r['bsdf']} ({r['bsdf_class']})" if r['bsdf_class'] else r['bsdf']
        extra = " [emitter]" if r["emitter"] else ""
        print(f"{r['shape']:22s} {r['type']:8s} {bsdf:22s} {'yes' if r['glossy'] else 'no':7s} "
              f"{', '.join(r['roughness_keys']) or '-'}{extra}")
    print(f"roughness keys (--roughness sets them): {', '.join(loaded.roughness_keys) or 'none'}")
    if args.all_keys:
        print("all parameter keys:")
        for k in loaded.stable_keys:
            print("  " + k)
    return 0


def cmd_gbuffer(args) -> int:
    from ..gbuffer import render_gbuffer, save_gbuffer
    from ..scenes import load_scene, parse_overrides
    out = Path(args.output)
    if out.suffix.lower() != ".exr":
        raise SSCTError(f"-o {out}: the GBuffer is an OpenEXR file, name it *.exr")
    gs = A.gbuffer_settings(args)
    loaded = load_scene(args.scene, parse_overrides(args.overrides), args.roughness, args.variant)
    t0 = time.perf_counter()
    g = render_gbuffer(loaded, *args.res, direct_spp=gs.direct_spp, albedo_spp=gs.albedo_spp, seed=gs.seed,
                       layers=gs.layers)
    save_gbuffer(g, out)
    print(f"wrote {out}  ({g.width}x{g.height}, {g.layers} layer(s), {int(g.glossy_mask.sum())} glossy pixels, "
          f"direct {gs.direct_spp} spp, {time.perf_counter() - t0:.2f} s)")
    return 0


def _position(text: str | None):
    if text is None:
        return None
    try:
        xyz = tuple(float(c) for c in text.split(","))
        assert len(xyz) == 3 and all(map(lambda c: c == c and abs(c) != float("inf"), xyz))
    except (ValueError, AssertionError):
        raise SSCTError(f"--at '{text}': expected three finite numbers x,y,z (world space)") from None
    return xyz


def cmd_probe(args) -> int:
    from ..probe import ProbeParams, prefilter_probe, render_probe, save_probe
    from ..scenes import load_scene, parse_overrides
    out = Path(args.output)
    if out.suffix.lower() != ".exr":
        raise SSCTError(f"-o {out}: the probe is an OpenEXR file, name it *.exr")
    params = ProbeParams(res=args.probe_res, spp=args.probe_spp, seed=args.seed, at=_position(args.at))
    try:
        params.validate()
    except SSCTError as e:              # 'probe res: ...' -> '--res: ...'
        raise SSCTError("--" + str(e)[len("probe "):]) from None
    loaded = load_scene(args.scene, parse_overrides(args.overrides), args.roughness, args.variant)
    probe = render_probe(loaded, params)
    t0 = time.perf_counter()
    prefilter_probe(probe)              # checks that it pre-filters, and times it
    save_probe(probe, out)
    p = ", ".join(f"{c:.3f}" for c in probe.position)
    print(f"wrote {out}  ({probe.width}x{probe.height} equirect at ({p}), {params.spp} rays per texel; "
          f"render {probe.info['render_s']:.2f} s, GGX pre-filter {time.perf_counter() - t0:.2f} s)")
    return 0


def cmd_trace(args) -> int:
    from ..gbuffer import load_gbuffer
    from ..probe import load_probe
    from ..trace import timed_frames, timing_line, write_trace_outputs
    from ..base.variant import use_variant
    use_variant(args.variant)
    params = A.trace_params(args, **({"fallback": "probe"} if args.probe else {}))
    if args.warm_frames < 0:
        raise SSCTError(f"--warm-frames: must be >= 0, got {args.warm_frames}")
    if params.fallback == "probe" and not args.probe:
        raise SSCTError("--fallback probe: needs --probe FILE (made by `ssct probe`)")
    g = load_gbuffer(args.gbuffer)
    if params.layers == 2 and g.layer1 is None:
        raise SSCTError(f"{args.gbuffer}: --layers 2 needs a GBuffer with a second layer "
                        "(layer1.* channels: ssct gbuffer --layers 2)")
    probe = load_probe(args.probe) if args.probe else None
    if probe is not None:
        from ..trace import prefiltered_probe
        probe = prefiltered_probe(probe, params.precision)
    result, first, warm = timed_frames(g, params, mode=args.mode, warm=args.warm_frames, probe=probe)
    paths = write_trace_outputs(g, result, args.output)
    from ..trace.methods import get as get_method
    how = get_method(params.method).label(params)
    how += ", probe fallback" if params.fallback == "probe" else ""
    how += ", 2 depth layers" if params.layers == 2 else ""
    how += ", edge-aware depth" if params.depth_filter == "edge" else ""
    print(f"traced {int(result.traced.sum())} glossy pixels of {g.width}x{g.height} with {how}, "
          f"{int(result.hit.sum())} with a screen-space hit; {timing_line(first, warm)}")
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0


def cmd_reference(args) -> int:
    from tqdm import tqdm
    from ..pipeline import REFERENCE_GBUFFER, prepare_frame
    from ..reference import save_reference
    spec = A.frame_spec(args, gbuffer=REFERENCE_GBUFFER)
    bar = tqdm(total=spec.reference.spp_max, desc="reference", unit="spp",
               disable=True if os.environ.get("CI") else None)

    def progress(spp, rel):
        bar.n = spp
        bar.set_postfix_str(f"noise level {rel:.4f} (target {spec.reference.target_rel_error})")
        bar.refresh()

    t0 = time.perf_counter()
    frame = prepare_frame(spec, cache_dir=args.cache_dir, variant=args.variant, progress=progress)
    bar.close()
    ref = frame.reference
    paths = save_reference(ref, args.output)
    i = ref.info
    print(f"{'cached' if frame.reference_cached else 'rendered'} reference: {i['glossy_pixels']} glossy px, "
          f"{i['spp']} spp (mean {i.get('spp_mean', i['spp'])}), noise level {i['noise_level']}, "
          f"{time.perf_counter() - t0:.2f} s; wrote {', '.join(str(p) for p in paths.values())}")
    from ..reference.status import status, warning
    if warning(status(i)):
        print(f"ssct: warning: {warning(status(i))}", file=sys.stderr)
    return 0


def cmd_metrics(args) -> int:
    import numpy as np
    from ..base.exr import read_exr
    from ..measure.metrics import METRICS, evaluate, standard_masks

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
    if all(f"screen.{c}" in rch for c in "RGB"):          # a reference with R1: the budget's masks
        from ..measure.budget import screen_masks
        screen = np.stack([rch[f"screen.{c}"] for c in "RGB"], -1)
        masks = {"all": np.ones_like(glossy), **screen_masks(glossy, ref, screen)}
    else:
        masks = standard_masks(glossy, rch.get("onscreen"))
    if args.mask:
        if args.mask not in masks:
            raise SSCTError(f"--mask {args.mask}: this reference has masks {', '.join(masks)}")
        masks = {args.mask: masks[args.mask]}
    names = args.metric or list(METRICS)
    base = None
    if args.base:
        from ..gbuffer import load_gbuffer
        from ..trace import composite_base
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


def cmd_budget(args) -> int:
    """Another implementation's reflection image on a run's rungs (budget.external_budget)."""
    import numpy as np
    from ..measure.budget import PART_LABELS, SCREEN_MASKS, external_budget
    from ..outside.exchange import check_test_image, load_export
    from ..base.exr import read_exr
    run = Path(args.run)
    ex = load_export(run, manifest_required=False)
    ref = ex.reference
    test = check_test_image(args.test, ex, args.accept_implausible,
                            warn=lambda line: print(f"ssct: warning: {line}", file=sys.stderr))
    exact = None
    if (run / "exact" / "exact.exr").is_file():
        ech, _ = read_exr(run / "exact" / "exact.exr")
        exact = np.stack([ech[c] for c in "RGB"], -1).astype(np.float64)
    rows = external_budget(test, ref, exact, base=ex.base)
    if args.json:
        print(json.dumps(rows, indent=2, default=str))
        return 0
    labels = {**PART_LABELS, "method": "this method (the rung above -> the image)", "total": "total (R0 -> the image)"}
    print(f"{Path(args.test).name} on the rungs of {run.name}: relMSE parts (they add up to the total) and energy")
    for mask in SCREEN_MASKS:
        for r in rows:
            if r["kind"] == "part" and r["mask"] == mask and r["metric"] == "relmse":
                e = next(x["value"] for x in rows if x["kind"] == "part" and x["mask"] == mask
                         and x["name"] == r["name"] and x["metric"] == "energy")
                print(f"  {mask:9s} {labels.get(r['name'], r['name']):45s} relMSE {r['value']:10.4g}  energy {e:+.4f}")
    return 0


def cmd_methods(args) -> int:
    """The method registry: built-in methods and plug-ins, with what each declares."""
    from ..trace import TraceParams
    from ..trace.methods import registry
    for m in registry().values():
        p = TraceParams(method=m.name)
        print(f"{m.name:16s} {m.help}")
        print(f"{'':16s} label '{m.label(p)}', {m.lanes(p)} lane(s) per pixel at the defaults, "
              f"{'pre-filter levels by cone' if m.reads_cones else 'level 0 only (no cone)'}, "
              f"up to {m.max_layers} depth layer(s), own settings: {', '.join(m.settings) or 'none'}; {m.source}")
    return 0


def add_accept_arg(p) -> None:
    p.add_argument("--accept-implausible", action="store_true",
                   help="score an image that does not look like the glossy contribution (the composite, "
                        "direct light, all black, ...) instead of refusing it (default: refuse)")


def add_cache_arg(p) -> None:
    p.add_argument("--cache-dir", default=None,
                   help="reference cache folder (default $SSCT_CACHE_DIR or ~/.cache/ssct-eval/references)")


def add_commands(sub) -> None:
    from ..measure.metrics import METRICS
    from ..pipeline import DEFAULT_RES, RUN_GBUFFER
    sc = sub.add_parser("scene", help="list built-in scenes or describe one")
    scs = sc.add_subparsers(dest="scene_command", required=True, metavar="ACTION")
    scs.add_parser("list", help="the built-in scenes").set_defaults(func=cmd_scene_list)
    info = scs.add_parser("info", help="shapes, BSDFs, glossy lobes and roughness keys of a scene")
    A.add_scene_args(info)
    info.add_argument("--json", action="store_true", help="print JSON")
    info.add_argument("--all-keys", action="store_true", help="also list every parameter key")
    info.set_defaults(func=cmd_scene_info)
    sheet = scs.add_parser("sheet", help="a contact sheet of every built-in scene (PNG) and its page (.md)")
    sheet.add_argument("-o", "--output", default="docs/scenes.png", help="the sheet (default docs/scenes.png)")
    A.add_res(sheet, (192, 144))
    sheet.set_defaults(func=cmd_scene_sheet)

    gb = sub.add_parser("gbuffer", help="render a scene's GBuffer to one multi-channel EXR")
    A.add_scene_args(gb)
    A.add_res(gb, DEFAULT_RES)
    A.add_gbuffer_args(gb, RUN_GBUFFER)
    gb.add_argument("-o", "--output", required=True, help="output .exr path (overwritten)")
    gb.set_defaults(func=cmd_gbuffer)

    tr = sub.add_parser("trace", help="SSCT glossy reflections of a GBuffer EXR")
    tr.add_argument("gbuffer", help="GBuffer .exr written by `ssct gbuffer`")
    A.add_trace_args(tr)
    tr.add_argument("--probe", default=None, metavar="PROBE.exr",
                    help="reflection probe (`ssct probe`) for the misses; sets --fallback probe")
    tr.add_argument("--warm-frames", type=int, default=2,
                    help="repeat the frame this many times after the first call and report the warm "
                         "frames' median time apart from the first call's compile (2; 0 = first call only)")
    tr.add_argument("-o", "--output", required=True, help="output folder (files in it are overwritten)")
    tr.set_defaults(func=cmd_trace)

    pb = sub.add_parser("probe", help="a reflection probe: equirect image of a scene's direct light from a point")
    A.add_scene_args(pb)
    from ..probe import ProbeParams
    pdef = ProbeParams()
    pb.add_argument("--at", default=None, metavar="X,Y,Z",
                    help="probe position, world space (default: the scene camera's position)")
    pb.add_argument("--res", dest="probe_res", type=int, default=pdef.res, metavar="N",
                    help=f"{ProbeParams.__dataclass_fields__['res'].metadata['help']} ({pdef.res})")
    pb.add_argument("--spp", dest="probe_spp", type=int, default=pdef.spp,
                    help=f"{ProbeParams.__dataclass_fields__['spp'].metadata['help']} ({pdef.spp})")
    pb.add_argument("--seed", type=int, default=pdef.seed, help="random seed (0)")
    pb.add_argument("-o", "--output", required=True, help="output .exr path (overwritten)")
    pb.set_defaults(func=cmd_probe)

    rf = sub.add_parser("reference", help="path-traced glossy reference (cached by content hash)")
    A.add_scene_args(rf)
    A.add_res(rf, DEFAULT_RES)
    A.add_reference_args(rf)
    add_cache_arg(rf)
    rf.add_argument("-o", "--output", required=True, help="output folder (files in it are overwritten)")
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
    me = sub.add_parser("methods", help="the tracing methods (built-in and plug-ins) and what each declares")
    me.set_defaults(func=cmd_methods)
    bu = sub.add_parser("budget", help="another implementation's reflection image on a run's error budget")
    bu.add_argument("test", help="its reflection image (.exr with R,G,B: the glossy contribution, linear)")
    bu.add_argument("--run", required=True, metavar="OUTDIR", help="a folder written by `ssct run` or `ssct export`")
    bu.add_argument("--json", action="store_true", help="print JSON rows")
    add_accept_arg(bu)
    bu.set_defaults(func=cmd_budget)
