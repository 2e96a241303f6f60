"""The commands for an implementation outside the suite: `export` (frames in the exchange
format), `check` (the CI gate over its images) and `thresholds record` (the gate's thresholds
from a baseline's images); thin loops over `exchange` and `gate`."""
from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

from ..base.errors import SSCTError
from . import args as A
from .stages import add_accept_arg, add_cache_arg


def _warn(line: str) -> None:
    print(f"ssct: warning: {line}", file=sys.stderr)


def cmd_export(args) -> int:
    """One export folder per roughness value: GBuffer, reference (R0, R1), camera, manifest."""
    from ..outside.exchange import export_frame, frame_id
    from ..preflight import check_spec
    from ..base.variant import use_variant
    from ..scenes import check_roughness
    use_variant(args.variant)
    if args.standard and (args.config or args.scene):
        raise SSCTError("ssct export: --standard writes the standard set; give no scene or --config with it")
    if args.standard:
        from ..outside.exchange import STANDARD
        specs = STANDARD.specs()
    elif args.config:
        specs = config_specs(args.config)
    else:
        if not args.scene:
            raise SSCTError("ssct export: give a scene (built-in name or .xml) or --config SWEEP.toml")
        if args.roughness_values and args.roughness is not None:
            raise SSCTError("--roughness and --roughness-values: give one (--roughness-values A B ... "
                            "makes one frame per alpha)")
        rough = args.roughness_values or [args.roughness]
        for a in rough:
            check_roughness(a, "--roughness-values" if args.roughness_values else "--roughness")
        args.roughness = None
        base = A.frame_spec(args)
        specs = [replace(base, roughness=a) for a in rough]
    for s in specs:
        check_spec(s)                              # every frame's settings before any render
    out = Path(args.output)
    for s in specs:
        d = export_frame(s, out / frame_id(s), cache_dir=args.cache_dir)
        print(f"wrote {d}")
        ref = json.loads((d / "manifest.json").read_text())["reference"]
        if ref.get("warning"):
            _warn(f"{frame_id(s)}: {ref['warning']}")
    if args.standard:
        from ..outside.exchange import standard_index
        from ..base.files import write_text_atomic
        write_text_atomic(out / "standard.json", json.dumps(standard_index(specs), indent=2) + "\n")
    print(f"{len(specs)} frame(s) in {out}: render each GBuffer, write <frame>.exr holding L_glossy "
          "(docs/exchange.md), then `ssct check IMAGES --exports " + str(out) + " --thresholds T.toml`")
    return 0


def config_specs(path) -> list:
    """The still frames of a sweep config (scene x roughness x resolution, its [gbuffer] and
    [reference] settings), each once."""
    from ..sweeps import frame_spec, load_config, still_spec
    sweep = load_config(path)
    out = []
    for c in sweep.configs:
        s = frame_spec(sweep, c)
        s = still_spec(s) if c.path else s
        s = replace(s, gbuffer=replace(s.gbuffer, layers=1))
        if s not in out:
            out.append(s)
    return out


def cmd_check(args) -> int:
    """Score images against recorded thresholds: exit 0 when all pass, 1 when any fails."""
    from ..outside import gate
    results = gate.check(args.images, args.exports, args.thresholds, args.accept_implausible, _warn,
                         frames=args.frame)
    width = max(len(r.name) for r in results)
    for r in results:
        cmp_ = ">=" if r.higher_is_better else "<="
        if args.verbose or not r.passed:
            print(f"{r.name:{width}s}  {r.state}  {r.value:.5g} (threshold {cmp_} {r.threshold:.5g})")
    if args.junit_xml:
        gate.junit_xml(results, args.junit_xml)
    print(gate.summary(results))
    return 0 if all(r.passed for r in results) else 1


def cmd_record(args) -> int:
    from ..outside import gate
    cmd = (f"ssct thresholds record {' '.join(map(str, args.images))} --exports {args.exports}"
           + "".join(f" --metric {m}" for m in args.metric or []) + "".join(f" --mask {m}" for m in args.mask or []))
    path = gate.record(args.images, args.exports, args.output, metrics=args.metric or gate.DEFAULT_METRICS,
                       masks=args.mask or gate.DEFAULT_MASKS, accept_implausible=args.accept_implausible,
                       warn=_warn, command=cmd + "".join(f" --frame {f}" for f in args.frame or []),
                       frames=args.frame)
    _, entries = gate.load(path)
    print(f"wrote {path} ({len(entries)} thresholds over {len({e['frame'] for e in entries})} frame(s))")
    return 0


def add_commands(sub) -> None:
    from ..pipeline import DEFAULT_RES, RUN_GBUFFER, RUN_REFERENCE
    ex = sub.add_parser("export", help="frames in the exchange format for another implementation: GBuffer, "
                                       "reference, camera, manifest (docs/exchange.md)")
    A.add_scene_args(ex, optional=True)
    ex.add_argument("--config", default=None, metavar="SWEEP.toml",
                    help="export every still frame of a sweep config (scene x roughness x res, its [gbuffer] "
                         "and [reference]) instead of one scene")
    ex.add_argument("--standard", action="store_true",
                    help="export the standard frame set (exchange.STANDARD: versioned, two or three frames of each "
                         "content class, 256x192) with its standard.json index")
    ex.add_argument("--roughness-values", type=float, nargs="+", default=None, metavar="ALPHA",
                    help="one frame per GGX alpha (instead of --roughness)")
    A.add_res(ex, DEFAULT_RES)
    A.add_gbuffer_args(ex, RUN_GBUFFER, with_layers=False)
    A.add_reference_args(ex, RUN_REFERENCE)
    add_cache_arg(ex)
    ex.add_argument("-o", "--output", required=True, help="folder: one sub-folder per frame")
    ex.set_defaults(func=cmd_export)

    ck = sub.add_parser("check", help="CI gate: score an implementation's images against recorded thresholds "
                                      "(exit 0 all pass, 1 any fails, 2 bad input)")
    ck.add_argument("images", help="one .exr (one export) or a folder of <frame>.exr")
    ck.add_argument("--exports", required=True, help="an export folder or a folder of them (`ssct export`)")
    ck.add_argument("--thresholds", required=True, help="TOML from `ssct thresholds record`")
    ck.add_argument("--junit-xml", default=None, metavar="FILE", help="also write the results as JUnit XML")
    ck.add_argument("-v", "--verbose", action="store_true", help="print every result, not only the failures")
    ck.add_argument("--frame", action="append", default=None, metavar="FRAME",
                    help="check this frame only (repeatable): a subset of a multi-frame gate; with one image, "
                         "the frame it shows")
    add_accept_arg(ck)
    ck.set_defaults(func=cmd_check)


def add_record_command(ts) -> None:
    from ..outside import gate
    from ..measure.metrics import METRICS
    from ..pipeline import MASK_NAMES
    rc = ts.add_parser("record", help="thresholds for `ssct check` from a baseline implementation's images")
    rc.add_argument("images", nargs="+", help="one .exr (one export) or a folder of <frame>.exr; several: "
                                             "runs of the baseline (seeds), whose spread widens the thresholds")
    rc.add_argument("--exports", required=True, help="an export folder or a folder of them (`ssct export`)")
    rc.add_argument("--metric", action="append", choices=list(METRICS),
                    help=f"metric to gate (repeatable; default {' '.join(gate.DEFAULT_METRICS)})")
    rc.add_argument("--mask", action="append", choices=[m for m in MASK_NAMES if m != "discontinuity"],
                    help=f"mask (repeatable; default {' '.join(gate.DEFAULT_MASKS)})")
    rc.add_argument("--frame", action="append", default=None, metavar="FRAME",
                    help="record this frame only (repeatable); with one image, the frame it shows")
    rc.add_argument("-o", "--output", required=True, help="thresholds TOML to write")
    add_accept_arg(rc)
    rc.set_defaults(func=cmd_record)
