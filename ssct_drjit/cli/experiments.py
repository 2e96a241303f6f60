"""The experiment commands: `run`, `sweep`, `report`, `thresholds`, `bench` (each a thin
loop over `pipeline`, through `runpage`, `sweep`, `thresholds` and `frame_bench`)."""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from ..reference import status as reference_status
from ..ci.case_inputs import DATA_DIR, GOLDEN_FILE, THRESHOLD_FILE
from ..base.errors import SSCTError
from ..base.files import write_bytes_atomic, write_text_atomic
from . import args as A
from .stages import add_cache_arg


def cmd_run(args) -> int:
    """GBuffer -> SSCT with every pre-filter -> reference (cached) -> metrics -> one HTML page."""
    from ..runpage import console_summary, run_scene
    from ..base.variant import use_variant
    use_variant(args.variant)
    params = A.trace_params(args)
    spec = A.frame_spec(args, layers=params.layers)      # the GBuffer has the layers the tracer reads
    page, summary = run_scene(spec, params, args.output, cache_dir=args.cache_dir, mode=args.mode)
    print(console_summary(summary))
    print(f"wrote {page}")
    for w in summary.get("warnings", []):
        print(f"ssct: warning: {w}", file=sys.stderr)
    return 0


def cmd_path(args) -> int:
    """A camera path: GBuffer, references and SSCT per filter each frame; still and temporal
    scores, path.json, frames.csv, an animated path.webp, per-frame curves and index.html."""
    import csv
    import io
    from dataclasses import asdict

    from ..paths import PathParams, animation_frames, render_path, series, webp_bytes
    from ..preflight import scene_label
    from ..report.temporal import curves_plot, path_page, path_table_md, path_verdicts
    from ..base.variant import use_variant
    use_variant(args.variant)
    params = A.trace_params(args)
    try:
        path = A.collect(args, PathParams, dest_prefix="path_").validate()
    except SSCTError as e:               # name the flag: --motion, --frames, --step, --floor
        name, _, rest = str(e).partition(":")
        raise SSCTError(f"--{'step' if name == 'step_px' else name}:{rest}") from None
    spec = A.frame_spec(args, layers=params.layers)
    filters = tuple(args.filters)
    if args.jod:
        from ..measure.video_quality import INSTALL, available
        if not available():                    # before any render
            raise SSCTError(f"--jod needs ColorVideoVDP: {INSTALL}")
    result = render_path(spec, path, params, filters=filters, cache_dir=args.cache_dir, variant=args.variant)
    jods = {}
    if args.jod:
        from ..measure.video_quality import path_jod
        jods = {f: path_jod(result.prepared, result.scores[f]) for f in filters}
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    label = scene_label(spec.scene)
    refs = [f.reference for f in result.prepared.frames] + list(result.prepared.second or [])
    ref_status = reference_status.combined([reference_status.status(r.info) for r in refs])
    unconverged = ref_status["converged"] is False
    summary = {"scene": label, "res": list(spec.res), "roughness": spec.roughness, "path": asdict(path),
               "filters": list(filters), "summary": result.summary(), "temporal": result.temporal,
               "gbuffer_s": round(result.prepared.gbuffer_s, 3), "reference_s": round(result.prepared.reference_s, 3),
               "references_cached": result.prepared.references_cached, "reference": ref_status,
               "warnings": [w for w in (reference_status.warning(ref_status),) if w],
               **({"jod": jods} if jods else {})}
    write_text_atomic(out / "path.json", json.dumps(summary, indent=1))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=["frame", "filter", "mask", "metric", "value"])
    w.writeheader()
    w.writerows(result.still)
    write_text_atomic(out / "frames.csv", buf.getvalue())
    frames = animation_frames(result.prepared, [result.scores[f] for f in filters])
    write_bytes_atomic(out / "path.webp", webp_bytes(frames))
    curves = [p.name for mk in ("glossy", "discontinuity")
              if (p := curves_plot({f: series(result.scores[f]) for f in filters}, mk, out / f"curves_{mk}.png"))]
    for f, by_mask in summary["summary"].items():
        if jods:
            print(f"{f:9s} JOD {jods[f]:.3f} (ColorVideoVDP, 10 = the reference)")
        for mk, s in by_mask.items():
            t, fk, rel = s["temporal-relmse"], s["flicker"], s["relmse"]
            print(f"{f:9s} {mk:13s} relMSE mean {rel['mean']:.4g} max {rel['max']:.4g}; "
                  f"temporal error {t['mean']:.4g} (floor {t['noise_floor']:.2g}), flicker {fk['mean']:.4g}")
    for mk, v in path_verdicts(summary["summary"], unconverged).items():
        print(f"closer to the true change over {mk} pixels: {v}")
    cols = " | ".join(filters)
    info = (f"{label}, alpha {spec.roughness if spec.roughness is not None else 'scene'}, {spec.res[0]}x{spec.res[1]}, "
            f"{path.motion} over {path.frames} frames, {path.step_px:g} px a frame, floor '{path.floor}'. "
            f"Video: {cols} | reference composites above, each filter's temporal error |dS - dR|^2 / (R^2 + eps) "
            "below (viridis, 0 .. 0.1; black where disoccluded), from frame 1.")
    info += "".join(f" WARNING: {w}." for w in summary["warnings"])
    page = path_page(out, f"ssct path {label}", info, [("SSCT per filter and the reference", "path.webp")],
                     curves, path_table_md(summary["summary"], jods, unconverged))
    print(f"wrote {out / 'path.json'}, {out / 'frames.csv'}, {out / 'path.webp'} and {page}")
    for w in summary["warnings"]:
        print(f"ssct: warning: {w}", file=sys.stderr)
    return 0


def cmd_sweep(args) -> int:
    from ..sweeps import run_sweep
    from ..sweeps import load_config, status
    if args.workers is not None and args.scheduler is not None:
        raise SSCTError("--workers and --scheduler: give one (a local cluster, or an existing one)")
    sweep = load_config(args.config)
    if args.dry_run:
        from ..sweeps import dry_run
        from ..base.variant import use_variant
        use_variant(args.variant)
        print(dry_run(sweep, args.output, cache_dir=args.cache_dir, calibrate=not args.no_calibrate,
                      variant=args.variant))
        return 0
    before, total = status(sweep, args.output)
    where = (f" on {args.workers} local Dask workers" if args.workers is not None else
             f" on the Dask cluster at {args.scheduler}" if args.scheduler else "")
    print(f"sweep {sweep.name}: {total} configurations, {before} already done in {args.output}{where}",
          flush=True)
    path = run_sweep(sweep, args.output, cache_dir=args.cache_dir, progress=not os.environ.get("CI"),
                     limit=args.limit, workers=args.workers, scheduler=args.scheduler,
                     dashboard=args.dashboard, variant=args.variant)
    after, _ = status(sweep, args.output)
    print(f"{after}/{total} configurations done; table: {path} and {path.with_suffix('.csv')}")
    return 0


def cmd_report(args) -> int:
    from ..report import sweep_report
    page = sweep_report(args.results, args.output, videos=args.videos)
    print(f"wrote {page}")
    return 0


def _size(path: Path) -> str:
    return f"{path.stat().st_size / 2 ** 20:.2f} MiB"


def inputs_dir(given: str | None) -> Path:
    """The folder of the committed inputs: `given`, else tests/data (relative to the current
    directory, whose tests/ must exist)."""
    if given is not None:
        return Path(given)
    if not DATA_DIR.parent.is_dir():
        raise SSCTError(f"{DATA_DIR.parent}: no such folder in {Path.cwd()} (run from the repository root, "
                        "or give --inputs)")
    return DATA_DIR


def repo_file(given: str | None, default: Path, flag: str) -> Path:
    """`given`, else `default` (relative to the current directory), which must exist there."""
    if given is not None:
        return Path(given)
    if not default.is_file():
        raise SSCTError(f"{default}: no such file in {Path.cwd()} (run from the repository root, or give {flag})")
    return default


def cmd_thresholds_update(args) -> int:
    """Re-measure the error thresholds (over reference seeds) and the golden outputs, write
    both, and print what changed against the files they replace."""
    from ..ci import golden
    from ..ci import thresholds as th
    from ..base.variant import use_variant
    use_variant(args.variant)
    command = (f"ssct thresholds update --sigmas {args.sigmas} --seeds {' '.join(map(str, args.seeds))} "
               f"--res {args.res[0]}x{args.res[1]}"
               + "".join(f" --scene {s}" for s in args.scene or [])
               + "".join(f" --filter {f}" for f in args.filter or []))

    def progress(i, n, c):
        if not os.environ.get("CI"):
            print(f"  [{i}/{n}] {getattr(c, 'id', c)}", file=sys.stderr)
    if not args.golden_only:
        args.output = repo_file(args.output, th.REPO_FILE, "-o")
    if not args.no_golden:
        args.golden = repo_file(args.golden, golden.REPO_FILE, "--golden")
    args.inputs = inputs_dir(args.inputs)
    args.command = command + (" --keep-inputs" if args.keep_inputs else "")
    if args.golden_only:
        return _golden_update(args, progress)
    old = {th.entry_case(e).id: e for e in th.load(args.output)[1]} if args.output.is_file() else {}
    path = th.update(args.output, sigmas=args.sigmas, seeds=args.seeds, scenes=args.scene or None,
                     filters=args.filter or None, res=args.res, command=args.command, progress=progress,
                     inputs=args.inputs / THRESHOLD_FILE.name, render=not args.keep_inputs)
    print(f"{'kept' if args.keep_inputs else 'wrote'} {args.inputs / THRESHOLD_FILE.name} "
          f"({_size(args.inputs / THRESHOLD_FILE.name)})")
    _, entries = th.load(path)
    print(f"wrote {path} ({len(entries)} thresholds); review the diff before committing")
    for e in entries:
        cid = th.entry_case(e).id
        parts = []
        for m in th.METRICS:
            k = th._key(m)
            was = old.get(cid, {}).get(k)
            parts.append(f"{m} {e[k]:.4g}" + ("" if was is None else f" (was {was:.4g}, {e[k] / was - 1:+.1%})"
                                              if was else f" (was {was})"))
        print(f"  {cid}: " + ", ".join(parts) + ("" if cid in old else "  [new]"))
    return 0 if args.no_golden else _golden_update(args, progress)


def _golden_update(args, progress) -> int:
    """Re-record the golden outputs and their per-case allowances (measured across loop modes,
    thread counts and every LLVM target this CPU runs), and print what changed."""
    from ..ci import golden
    from ..ci import thresholds as th
    cases = th.cases(args.scene or None, args.filter or None)
    ipath = args.inputs / GOLDEN_FILE.name
    gpath, diffs = golden.update(args.golden, case_list=cases, progress=progress, inputs=ipath,
                                 render=not args.keep_inputs, command=args.command)
    print(f"{'kept' if args.keep_inputs else 'wrote'} {ipath} ({_size(ipath)})")
    if not args.keep_inputs and not args.scene and not args.filter:
        from ..ci import case_inputs
        spath = args.inputs / case_inputs.SCENES_FILE.name
        case_inputs.save(spath, case_inputs.render_scene_gbuffers(progress=progress), case_inputs.SCENES_RES, (),
                         args.command)
        print(f"wrote {spath} ({_size(spath)}: the GBuffers tests/test_trace_scenes.py compares Dr.Jit and numpy on)")
    meta, _ = golden.load(gpath)
    tol = meta["tolerance"]
    print(f"wrote {gpath} ({len(cases)} cases at {meta['res']}, base {tol['base_target']}; allowances "
          f"{tol['margin']:g} x the largest count measured per case, from {', '.join(tol['sources'])})")
    for src, m in tol["measured"].items():
        print(f"  {src}: {m['cases_differing']} cases differ; max flips {m['max_flips']}, max px beyond "
              + ", ".join(f"{lv:g}: {n}" for lv, n in zip(tol["levels"], m["max_over"]))
              + f"; max |ratio-1| {m['max_ratio']:.2g}; max rel {m['max_rel']:.3g}")
    changed = [d for d in diffs if not d.ok]
    for d in changed:
        print("  " + d.line())
    print(f"  golden outputs changed in {len(changed)} of {len(diffs)} cases that existed before")
    return 0


def cmd_bench(args) -> int:
    """A frame's anatomy (`frame_bench`) at each resolution, as a Markdown table (and JSON)."""
    import platform
    from ..measure.frame_bench import anatomy_table, frame_anatomy
    from ..base.variant import use_variant
    mi = use_variant(args.variant)
    if args.repeats < 1:
        raise SSCTError(f"--repeats: must be >= 1, got {args.repeats}")
    from ..base.timing import load_1min, load_header
    load0 = load_1min()
    res = frame_anatomy(args.scene, [tuple(r) for r in args.res], repeats=args.repeats,
                        numpy_res=args.res[0],
                        progress=lambda s: print(f"  {s}", file=sys.stderr, flush=True))
    load1 = load_1min()
    from ..preflight import cpu_model
    cpu = cpu_model()
    cmd = f"ssct bench --scene {args.scene} --res {' '.join(f'{w}x{h}' for w, h in args.res)} --repeats {args.repeats}"
    head = load_header(cmd, f"variant {mi.variant()}, {platform.machine()}{' (' + cpu + ')' if cpu else ''}",
                       load0, load1, sep=",") + "; times in ms"
    table = head + "\n\n" + anatomy_table(res)
    print(table)
    if args.output:
        out = Path(args.output)
        out.mkdir(parents=True, exist_ok=True)
        write_text_atomic(out / "frame_time.md", table + "\n")
        write_text_atomic(out / "frame_time.json", json.dumps({"command": head, **res}, indent=1))
    return 0


def cmd_docs(args) -> int:
    from ..report import docs
    root = Path(args.root)
    if not (root / "README.md").is_file() or not (root / "reports").is_dir():
        raise SSCTError(f"{root}: not a checkout of ssct-eval (no README.md and reports/; --root names one)")
    if args.teaser:
        print(docs.write_teaser(args.teaser, root / docs.TEASER))
    build_parser = args.build_parser        # the CLI's own (set in cli.build_parser)
    if args.check:
        bad = docs.stale(root, build_parser)
        for b in bad:
            print(f"{b}: differs from what `make docs` makes from the committed artefacts")
        return 1 if bad else 0
    for path in docs.write(root, build_parser):
        print(path.relative_to(root))
    return 0


def add_commands(sub) -> None:
    from ..ci import golden
    from ..ci import thresholds as th
    from ..pipeline import DEFAULT_RES, RUN_GBUFFER, RUN_REFERENCE
    run = sub.add_parser("run", help="the main job on one scene: GBuffer, every pre-filter, HTML page")
    A.add_scene_args(run)
    A.add_res(run, DEFAULT_RES)
    A.add_gbuffer_args(run, RUN_GBUFFER, with_layers=False)
    A.add_reference_args(run, RUN_REFERENCE)
    add_cache_arg(run)
    A.add_trace_args(run, with_filter=False)
    run.add_argument("-o", "--output", required=True, help="output folder (files in it are overwritten)")
    run.set_defaults(func=cmd_run)

    dc = sub.add_parser("docs", help="the generated parts of README.md and docs/, from the committed artefacts")
    dc.add_argument("--check", action="store_true", help="only say which are stale (exit 1 if any)")
    dc.add_argument("--teaser", metavar="RUN_DIR", help="also docs/teaser.png from an `ssct run` folder")
    dc.add_argument("--root", default=".", help="the checkout (.)")
    dc.set_defaults(func=cmd_docs)

    from ..paths import PathParams
    from ..prefilter import PREFILTERS
    pa = sub.add_parser("path", help="a camera path: SSCT per filter and the reference each frame, still and temporal error")
    A.add_scene_args(pa)
    A.add_res(pa, (128, 96))
    A.add_dataclass_args(pa, PathParams, dest_prefix="path_", group="path",
                         rename={"step_px": "step"})
    pa.add_argument("--filters", nargs="+", choices=list(PREFILTERS), default=["mip", "gaussian"],
                    help="pre-filters to trace (mip gaussian)")
    A.add_gbuffer_args(pa, RUN_GBUFFER, with_layers=False)
    A.add_reference_args(pa, RUN_REFERENCE)
    add_cache_arg(pa)
    A.add_trace_args(pa, with_filter=False)
    pa.add_argument("--jod", action="store_true",
                    help="also ColorVideoVDP's JOD of each filter's sequence against the reference's "
                         "(optional: pip install 'ssct-eval[video]') (default: off)")
    pa.add_argument("-o", "--output", required=True, help="output folder (index.html, path.json, frames.csv, path.webp, curves_*.png)")
    pa.set_defaults(func=cmd_path)

    sw = sub.add_parser("sweep", help="run a TOML experiment config into one tidy table (resumable)")
    sw.add_argument("config", help="sweep config, e.g. bench/configs/filters.toml")
    sw.add_argument("-o", "--output", required=True,
                    help="results folder (rows/, results.parquet, results.csv); an existing one is resumed")
    add_cache_arg(sw)
    sw.add_argument("--limit", type=int, default=None, help="stop after this many new configurations")
    sw.add_argument("--workers", type=int, default=None, metavar="N",
                    help="run on a local Dask cluster of N worker processes (default: in this process)")
    sw.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="run on an existing Dask cluster, e.g. tcp://10.0.0.5:8786 (see the README)")
    sw.add_argument("--dashboard", action="store_true", help="print the address of Dask's dashboard")
    sw.add_argument("--dry-run", action="store_true",
                    help="print what the sweep would run, which references are cached and its estimated time; "
                         "run nothing (rates from the results folder's rows, else one small calibration frame)")
    sw.add_argument("--no-calibrate", action="store_true",
                    help="with --dry-run: no calibration frame (no time estimate without earlier rows)")
    sw.set_defaults(func=cmd_sweep)

    rp = sub.add_parser("report", help="plots and an HTML page from a sweep's results table")
    rp.add_argument("results", help="results folder written by `ssct sweep`")
    rp.add_argument("-o", "--output", required=True, help="report folder (index.html, plots/; overwritten)")
    from ..report.temporal import VIDEO_CHOICES
    rp.add_argument("--videos", choices=VIDEO_CHOICES, default="all",
                    help="a path sweep's videos in the report: every configuration's, SSCT's filters' only, or none "
                         "(the curves and tables stay) (all)")
    rp.set_defaults(func=cmd_report)

    t = sub.add_parser("thresholds",
                       help=f"CI metric thresholds ({th.REPO_FILE}) and golden outputs ({golden.REPO_FILE})")
    ts = t.add_subparsers(dest="thresholds_command", required=True, metavar="ACTION")
    up = ts.add_parser("update", help="the suite's own: render the CI inputs, measure the baseline, write "
                                      "the thresholds TOML and the golden outputs")
    up.add_argument("-o", "--output", default=None,
                    help=f"TOML path (default {th.REPO_FILE}, relative to the current directory)")
    up.add_argument("--sigmas", type=float, default=th.DEFAULT_SIGMAS,
                    help=f"threshold = mean + SIGMAS sd + noise floor over the seeds ({th.DEFAULT_SIGMAS})")
    up.add_argument("--seeds", type=int, nargs="+", default=list(th.DEFAULT_SEEDS),
                    help=f"reference seeds of the baseline ({' '.join(map(str, th.DEFAULT_SEEDS))})")
    up.add_argument("--golden", default=None,
                    help=f"golden-output file (default {golden.REPO_FILE}, relative to the current directory)")
    up.add_argument("--no-golden", action="store_true", help="leave the golden outputs as they are")
    up.add_argument("--golden-only", action="store_true",
                    help="re-record the golden outputs and their allowances only (no reference renders)")
    up.add_argument("--scene", action="append", help="built-in scene (repeatable; default: all)")
    up.add_argument("--filter", action="append", help="pre-filter (repeatable; default: all)")
    up.add_argument("--inputs", default=None, metavar="DIR",
                    help=f"folder of the committed inputs ({GOLDEN_FILE.name}, {THRESHOLD_FILE.name}; "
                         f"default {DATA_DIR}, relative to the current directory)")
    up.add_argument("--keep-inputs", action="store_true",
                    help="re-measure on the inputs already there (render nothing)")
    A.add_res(up, th.CI_RES)
    up.set_defaults(func=cmd_thresholds_update)
    from .external import add_record_command
    add_record_command(ts)

    b = sub.add_parser("bench", help="a frame's anatomy (upload, mask, pre-filter, march, readback, "
                                     "compile) beside Mitsuba's path tracer on the same camera")
    b.add_argument("--scene", default="spheres", help="built-in scene (spheres)")
    A.add_res(b, [(160, 120), (256, 192), (512, 384), (1280, 720)], multiple=True)
    b.add_argument("--repeats", type=int, default=5, help="warm frames per configuration (5; median)")
    b.add_argument("-o", "--output", default=None, help="folder for frame_time.md / frame_time.json")
    b.set_defaults(func=cmd_bench)
