"""The arguments the subcommands share, generated from the parameter dataclasses
(`TraceParams`, `GBufferSettings`, `ReferenceParams`): a field added there is a flag here."""
from __future__ import annotations

import argparse
import dataclasses
import typing

from ..base.errors import SSCTError


def res_type(text: str) -> tuple[int, int]:
    """'WxH' -> (W, H) pixels (`pipeline.parse_res`), as an argparse type."""
    from ..pipeline import parse_res
    try:
        return parse_res(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"--res '{text}': {e}") from None


def add_res(p, default: tuple[int, int], multiple: bool = False) -> None:
    p.add_argument("--res", type=res_type, default=default, metavar="WxH",
                   nargs="+" if multiple else None,
                   help=f"resolution ({' '.join(f'{w}x{h}' for w, h in default) if multiple else '%dx%d' % default})")


def add_scene_args(p: argparse.ArgumentParser, optional: bool = False) -> None:
    p.add_argument("scene", nargs="?" if optional else None, default=None,
                   help="built-in scene name (see `ssct scene list`) or a Mitsuba .xml file")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene parameter by its stable key (see `ssct scene info`), "
                        "e.g. floor-bsdf.alpha=0.05; repeatable")
    p.add_argument("--roughness", type=float, default=None,
                   help="GGX alpha in [0, 1] for every roughness key of the scene")


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _scalar_type(cls, name: str):
    """int / float / str / bool of a field, `X | None` unwrapped."""
    hint = typing.get_type_hints(cls)[name]
    args = [a for a in typing.get_args(hint) if a is not type(None)] or [hint]
    return args[0]


def add_dataclass_args(p, cls, defaults=None, skip=(), rename: dict[str, str] | None = None,
                       dest_prefix: str = "", group: str | None = None) -> None:
    """One flag per field of dataclass `cls` (help and choices from the field's metadata,
    defaults from `defaults`, an instance); booleans that default to true get `--no-NAME`."""
    defaults = defaults if defaults is not None else cls()
    target = p.add_argument_group(group) if group else p
    rename = rename or {}
    for f in dataclasses.fields(cls):
        if f.name in skip or "help" not in f.metadata:
            continue
        default = getattr(defaults, f.name)
        flag = _flag(rename.get(f.name, f.name))
        dest = dest_prefix + f.name
        help_ = f.metadata.get("help", "")
        choices = f.metadata.get("choices")
        typ = _scalar_type(cls, f.name)
        if typ is bool:
            if default:
                target.add_argument("--no-" + flag[2:], dest=dest, action="store_false",
                                    help=f"{help_} (default: on; this turns it off)")
            else:
                target.add_argument(flag, dest=dest, action="store_true", help=f"{help_} (default: off)")
            target.set_defaults(**{dest: default})
            continue
        shown = "none" if default is None else default
        aliases = f.metadata.get("aliases")
        if aliases:
            typ = lambda v, _a=aliases, _t=typ: _t(_a.get(v, v))   # noqa: E731 - an old name reads as its value
        target.add_argument(flag, dest=dest, type=typ, default=default,
                            choices=list(choices) if choices else None,
                            metavar=None if choices else f.name.upper(), help=f"{help_} ({shown})")


def collect(args, cls, dest_prefix: str = "", **fixed):
    """An instance of `cls` from the flags `add_dataclass_args` added (and `fixed` values)."""
    values = {}
    for f in dataclasses.fields(cls):
        dest = dest_prefix + f.name
        if f.name in fixed:
            values[f.name] = fixed[f.name]
        elif hasattr(args, dest):
            values[f.name] = getattr(args, dest)
    return cls(**values)


def add_trace_args(p, with_filter: bool = True) -> None:
    """Every `TraceParams` field as a flag (`--filter` unless the command runs every filter),
    plus the Dr.Jit loop mode."""
    from ..trace import TraceParams
    from ..trace.params import MODES
    add_dataclass_args(p, TraceParams, skip=() if with_filter else ("filter",), group="tracer")
    p.add_argument("--mode", choices=MODES, default=MODES[0],
                   help="Dr.Jit loop mode (symbolic: one kernel per frame)")


def trace_params(args, **fixed):
    """TraceParams from the flags, validated; an error names the flag."""
    from ..trace import TraceParams
    params = collect(args, TraceParams, **fixed)
    try:
        return params.validate()
    except SSCTError as e:
        name, _, rest = str(e).partition(":")
        if name in TraceParams.field_names():
            raise SSCTError(f"{_flag(name)}:{rest}") from None
        raise


def add_gbuffer_args(p, defaults, seed_flag: str = "--gbuffer-seed", with_layers: bool = True) -> None:
    """--spp (direct samples), --albedo-spp, the seed and --layers of
    `gbuffer.settings.GBufferSettings`, defaulting to `defaults` (without --layers where the
    tracer's --layers decides what the GBuffer needs: `ssct run`)."""
    from ..gbuffer.settings import GBufferSettings
    add_dataclass_args(p, GBufferSettings, defaults, dest_prefix="gb_", group="GBuffer",
                       rename={"direct_spp": "spp", "seed": seed_flag[2:]},
                       skip=() if with_layers else ("layers",))


def gbuffer_settings(args, **fixed):
    """GBufferSettings from the flags of `add_gbuffer_args` (and `fixed` values), validated."""
    from ..gbuffer.settings import GBufferSettings
    return collect(args, GBufferSettings, dest_prefix="gb_", **fixed).validate()


def add_reference_args(p, defaults=None, seed_flag: str = "--reference-seed") -> None:
    """One flag per documented `ReferenceParams` field (the test-only furnace mode has none)."""
    from ..reference import ReferenceParams
    add_dataclass_args(p, ReferenceParams, defaults, dest_prefix="ref_", group="reference",
                       rename={"seed": seed_flag[2:]})


def reference_params(args):
    from ..reference import ReferenceParams
    return collect(args, ReferenceParams, dest_prefix="ref_").validate()


def frame_spec(args, gbuffer=None, reference=None, layers: int | None = None):
    """pipeline.FrameSpec from the scene, --set, --roughness and --res flags."""
    from ..pipeline import FrameSpec
    from ..scenes import check_roughness, parse_overrides
    check_roughness(args.roughness)
    from ..preflight import check_scene
    check_scene(args.scene)
    return FrameSpec(scene=args.scene, roughness=args.roughness, res=tuple(args.res),
                     overrides=tuple(sorted(parse_overrides(args.overrides).items())),
                     gbuffer=gbuffer or gbuffer_settings(args, **({} if layers is None else {"layers": layers})),
                     reference=reference or reference_params(args))
