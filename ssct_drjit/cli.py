"""`ssct`: one command-line entry point with a subcommand per stage."""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from .errors import SSCTError


def _res(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--res '{text}': expected WxH, e.g. 64x64") from None
    if w < 1 or h < 1 or w * h > 16384 * 16384:
        raise argparse.ArgumentTypeError(f"--res '{text}': width and height must be >= 1")
    return w, h


def _add_scene_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene", help="built-in scene name (see `ssct scene list`) or a Mitsuba .xml file")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene parameter by its stable key (see `ssct scene info`), "
                        "e.g. floor-bsdf.alpha=0.05; repeatable")
    p.add_argument("--roughness", type=float, default=None,
                   help="GGX alpha for every roughness key of the scene")


def cmd_scene_list(args) -> int:
    from .scenes import BUILTIN
    for s in BUILTIN.values():
        print(f"{s.name:15s} {s.description}")
    return 0


def cmd_scene_info(args) -> int:
    from .scenes import load_scene, parse_overrides, scene_info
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
    from .gbuffer import render_gbuffer, save_gbuffer
    from .scenes import load_scene, parse_overrides
    out = Path(args.output)
    if out.suffix.lower() != ".exr":
        raise SSCTError(f"-o {out}: the GBuffer is an OpenEXR file, name it *.exr")
    loaded = load_scene(args.scene, parse_overrides(args.overrides), args.roughness, args.variant)
    t0 = time.perf_counter()
    g = render_gbuffer(loaded, *args.res, direct_spp=args.spp, albedo_spp=args.albedo_spp,
                       seed=args.seed)
    save_gbuffer(g, out)
    print(f"wrote {out}  ({g.width}x{g.height}, {int(g.glossy_mask.sum())} glossy pixels, "
          f"direct {args.spp} spp, {time.perf_counter() - t0:.2f} s)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="ssct", description="Screen Space Cone Tracing for glossy reflections, "
        "on Dr.Jit, measured against Mitsuba path tracing.")
    p.add_argument("--variant", default=None,
                   help="Mitsuba variant: llvm_ad_rgb (default) or cuda_ad_rgb on a GPU")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    sc = sub.add_parser("scene", help="list built-in scenes or describe one")
    scs = sc.add_subparsers(dest="scene_command", required=True, metavar="ACTION")
    scs.add_parser("list", help="the built-in scenes").set_defaults(func=cmd_scene_list)
    info = scs.add_parser("info", help="shapes, BSDFs, glossy lobes and roughness keys of a scene")
    _add_scene_args(info)
    info.add_argument("--json", action="store_true", help="print JSON")
    info.add_argument("--all-keys", action="store_true", help="also list every parameter key")
    info.set_defaults(func=cmd_scene_info)

    gb = sub.add_parser("gbuffer", help="render a scene's GBuffer to one multi-channel EXR")
    _add_scene_args(gb)
    gb.add_argument("--res", type=_res, default=(128, 128), metavar="WxH", help="resolution (128x128)")
    gb.add_argument("--spp", type=int, default=64, help="emitter+BSDF sample pairs for `direct` (64)")
    gb.add_argument("--albedo-spp", type=int, default=64, help="BSDF samples for the albedos (64)")
    gb.add_argument("--seed", type=int, default=0, help="random seed (0)")
    gb.add_argument("-o", "--output", required=True, help="output .exr path")
    gb.set_defaults(func=cmd_gbuffer)

    _extend(sub)
    return p


def _extend(sub) -> None:
    """Subcommands of later stages register here (trace, run)."""
    from . import cli_stages, thresholds
    cli_stages.add_commands(sub)
    thresholds.add_commands(sub)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except SSCTError as e:
        print(f"ssct: error: {e}", file=sys.stderr)
        return 2
    except (FileExistsError, NotADirectoryError, IsADirectoryError, PermissionError) as e:
        # e.g. -o naming an existing file where a folder is written: one line, no traceback
        print(f"ssct: error: {e.filename or ''}: {e.strerror}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ssct: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
