"""A sweep's TOML config: `load_config` -> `Sweep` (its `Config`s: one per scene, roughness, resolution,
filter, cone mapping, quality settings and path), checked before anything runs."""
from __future__ import annotations

import itertools
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from ..base.errors import SSCTError
from ..base.files import read_toml
from ..gbuffer.settings import GBufferSettings
from ..pipeline import DEFAULT_MASKS, DEFAULT_METRICS, RUN_GBUFFER, SWEEP_REFERENCE
from ..probe import ProbeParams
from ..reference import ReferenceParams
from ..trace.methods import DEFAULT as DEFAULT_METHOD
from ..trace.methods import get as get_method
from ..trace.methods import method_settings
from ..trace.params import TraceParams
from . import axes as A
from .axes import GRID_KEYS, LEGACY, axis_values, frame_pairs



CONFIG_VERSION = 1


# [quality] keys: every TraceParams field that is not a [grid] axis (declared once, in TraceParams)
QUALITY_KEYS = tuple(k for k in TraceParams.field_names() if k not in A.trace_fields())


@dataclass(frozen=True)
class Config:
    """One SSCT configuration of a sweep (hashable; `config_id` names its row file)."""
    scene: str
    roughness: float | None          # None: the scene's own roughness (e.g. a roughness map)
    res: tuple[int, int]
    filter: str
    cone_mapping: str
    quality: tuple[tuple[str, object], ...]
    path: tuple[tuple[str, object], ...] = ()     # PathParams items of a path sweep, () for frames
    # (field, value) of the axes beyond the named fields (`axes.AXES`) that the config names: an
    # axis added later leaves the ids of configurations that do not name it as they were
    extra: tuple[tuple[str, object], ...] = ()

    def axis_values(self) -> dict:
        """field -> value of every [grid] axis (`axes.AXES`): an axis the config did not name
        takes its default."""
        named = dict(self.extra)
        return {**{f: getattr(self, f) for f in LEGACY},
                **{a.field: named.get(a.field, a.default()[0]) for a in A.AXES if a.field not in LEGACY}}

    def frame_values(self) -> dict:
        """field -> value of the [grid] axes that set the frame (scene, roughness, res)."""
        return {f: v for f, v in self.axis_values().items() if A.by_field(f).target == "frame"}

    @property
    def group(self) -> tuple:
        """The configuration's frame: its frame axes' values and its path."""
        return (*self.frame_values().values(), self.path)

    @property
    def config_id(self) -> str:
        from ..base.keys import digest
        key = [self.scene, self.roughness, list(self.res), self.filter, self.cone_mapping, list(self.quality)]
        key += [list(self.path)] if self.path else []
        key += [[list(x) for x in self.extra]] if self.extra else []     # (absent from older configurations' keys)
        return digest(key, 16)


@dataclass
class Sweep:
    name: str
    path: Path
    configs: list[Config]
    metrics: tuple[str, ...]
    masks: tuple[str, ...]
    gbuffer: dict = field(default_factory=dict)
    reference: dict = field(default_factory=dict)
    probe: dict = field(default_factory=dict)
    camera_path: dict = field(default_factory=dict)     # the [path] section


TOP_LEVEL = ("version", "name", "metrics", "masks", "grid", "quality", "gbuffer", "reference", "probe", "path")


def _path_grid(path: Path, section: dict) -> list[tuple]:
    """The [path] section's PathParams (each key a value or a list of values) as item tuples;
    [()] without one."""
    from ..paths import PathParams
    if not section:
        return [()]
    known = [f for f in PathParams.__dataclass_fields__]
    for k in section:
        if k not in known:
            raise SSCTError(f"{path}: unknown [path] key '{k}' (known: {', '.join(known)})")
    lists = {k: (v if isinstance(v, list) else [v]) for k, v in section.items()}
    out = []
    for values in itertools.product(*lists.values()):
        try:
            p = PathParams(**dict(zip(lists, values))).validate()
        except SSCTError as e:
            raise SSCTError(f"{path}: [path] {e}") from None
        out.append(tuple((k, getattr(p, k)) for k in known))
    return out


def load_config(path: str | Path) -> Sweep:
    """Parse and validate a sweep TOML (see bench/configs/*.toml for the format)."""
    from ..measure.metrics import METRICS
    from ..scenes import BUILTIN
    path = Path(path)
    cfg = read_toml(path, "no such sweep config")
    if cfg.get("version") != CONFIG_VERSION:
        raise SSCTError(f"{path}: 'version' must be {CONFIG_VERSION}, got {cfg.get('version')!r}")
    for k, v in cfg.items():
        if k not in TOP_LEVEL:
            what = f"section [{k}]" if isinstance(v, dict) else f"top-level key '{k}'"
            raise SSCTError(f"{path}: unknown {what} (known: {', '.join(TOP_LEVEL)})")
    grid = cfg.get("grid", {})
    for k in grid:
        if k not in A.grid_keys():
            raise SSCTError(f"{path}: unknown [grid] key '{k}' (known: {', '.join(A.grid_keys())})")
    frames = frame_pairs(path, grid)
    others = [a for a in A.AXES if a.field not in ("scene", "roughness")]
    grid_values = {a.field: axis_values(path, grid, a) for a in others}
    res = grid_values["res"]
    quality = cfg.get("quality", {})
    for k in quality:
        if k not in QUALITY_KEYS:
            raise SSCTError(f"{path}: unknown [quality] key '{k}' (known: {', '.join(QUALITY_KEYS)})")
    q_lists = {k: (v if isinstance(v, list) else [v]) for k, v in quality.items()}
    for k, values in q_lists.items():
        aliases = TraceParams.__dataclass_fields__[k].metadata.get("aliases", {})
        for v in values:
            if isinstance(v, str) and v in aliases:      # the row keeps the config's spelling, TraceParams the new
                print(f"{path}: [quality] {k} = {v!r} is read as {aliases[v]!r}, its name now", file=sys.stderr)
    q_keys = sorted(q_lists)
    metrics = tuple(cfg.get("metrics", DEFAULT_METRICS))
    for m in metrics:
        if m not in METRICS:
            raise SSCTError(f"{path}: unknown metric '{m}' (choose from {', '.join(METRICS)})")
    masks = tuple(cfg.get("masks", DEFAULT_MASKS))
    from ..pipeline import MASK_NAMES
    for m in masks:
        if m not in MASK_NAMES:
            raise SSCTError(f"{path}: unknown mask '{m}' (choose from {', '.join(MASK_NAMES)})")
    known = {"reference": set(ReferenceParams.__dataclass_fields__) - {"furnace"},
             "gbuffer": set(GBufferSettings.__dataclass_fields__),
             "probe": set(ProbeParams.__dataclass_fields__)}
    for section, keys in known.items():
        for k in cfg.get(section, {}):
            if k not in keys:
                raise SSCTError(f"{path}: unknown [{section}] key '{k}' (known: {', '.join(sorted(keys))})")
    configs, seen = [], set()
    defaults = TraceParams()
    paths = _path_grid(path, cfg.get("path", {}))
    frame_axes = [a for a in others if a.target == "frame"]
    trace_axes = [a for a in others if a.target == "trace"]
    nf, nt = len(frame_axes), len(trace_axes)
    for (scene, r), *rest in itertools.product(
            frames, *[grid_values[a.field] for a in frame_axes], paths, *[grid_values[a.field] for a in trace_axes],
            *[q_lists[k] for k in q_keys]):
        if scene in BUILTIN and not BUILTIN[scene].has_roughness_axis:
            r = None              # e.g. roughness-map: its own roughness, one configuration (`seen`)
        fv, pth, tv, qv = rest[:nf], rest[nf], rest[nf + 1:nf + 1 + nt], rest[nf + 1 + nt:]
        q = dict(zip(q_keys, qv))
        # keys that do not act on this configuration take their default (e.g. rays for
        # method 'ssct'), so the product grid holds each distinct configuration once
        for k in irrelevant_keys(q):
            if k in q:
                q[k] = getattr(defaults, k)
        if not get_method(q.get("method", DEFAULT_METHOD)).reads_cones:   # level 0 of any filter, no cone
            tv = [grid_values[a.field][0] if a.cones_only else v for a, v in zip(trace_axes, tv)]
        v = {"scene": scene, "roughness": r, **{a.field: x for a, x in zip(frame_axes, fv)},
             **{a.field: x for a, x in zip(trace_axes, tv)}}
        q = tuple(q.items())
        ident = (tuple(v.items()), pth, q)
        if ident in seen:
            continue
        seen.add(ident)
        try:
            TraceParams(**{f: v[f] for f in A.trace_fields()}, **dict(q)).validate()
        except SSCTError as e:
            raise SSCTError(f"{path}: [quality] {e}") from None
        configs.append(Config(*(v[f] for f in LEGACY), q, pth,
                              tuple((f, x) for f, x in v.items() if f not in LEGACY and A.by_field(f).key in grid)))
    if "at" in cfg.get("probe", {}):
        cfg["probe"]["at"] = tuple(cfg["probe"]["at"])
    try:
        ProbeParams(**cfg.get("probe", {})).validate()
    except (SSCTError, TypeError) as e:
        raise SSCTError(f"{path}: [probe] {e}") from None
    try:
        replace(RUN_GBUFFER, **cfg.get("gbuffer", {})).validate()
    except (SSCTError, TypeError) as e:
        raise SSCTError(f"{path}: [gbuffer] {e}") from None
    _check_memory(path, res, grid_values["filter"], q_lists, cfg.get("reference", {}), paths)
    return Sweep(name=cfg.get("name", path.stem), path=path, configs=configs, metrics=metrics,
                 masks=masks, gbuffer=cfg.get("gbuffer", {}), reference=cfg.get("reference", {}),
                 probe=cfg.get("probe", {}), camera_path=cfg.get("path", {}))


def _check_memory(path, res, filters, q_lists: dict, reference: dict, paths=((),)) -> None:
    """Every resolution's frame (a path: with its held frames) must fit this machine
    (`preflight.check_memory`), before any runs."""
    from ..paths import PathParams
    from ..preflight import check_memory, path_held_bytes
    layers = max(int(v) for v in q_lists.get("layers", [1]))
    lanes = 1
    for name in q_lists.get("method", [DEFAULT_METHOD]):     # each method's widest setting, as it counts lanes
        m = get_method(name)
        widest = {k: max(q_lists[k]) for k in m.settings if k in q_lists
                  and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in q_lists[k])}
        lanes = max(lanes, m.lanes(replace(TraceParams(method=name), **widest)))
    for w, h in res:
        held = max(path_held_bytes((w, h), dict(p)["frames"], layers, PathParams(**dict(p)).references_per_frame)
                   if p else 0.0 for p in paths)
        check_memory((w, h), tuple(filters), layers, int(reference.get("spp_batch", SWEEP_REFERENCE.spp_batch)),
                     lanes, what=f"{path}: [grid] res {w}x{h}" + (" with [path] frames" if held else ""), held=held)


def irrelevant_keys(q: dict) -> set[str]:
    """[quality] keys without effect on a configuration: the settings other methods declare as
    their own (`trace.methods`: e.g. rays for 'ssct', sub_cones for all but 'ssct-subcones'), the
    probe's for fallback 'none'. (For a method that reads no cones, the [grid] filter and cone
    mapping have none either: `load_config` keeps the first of each.)"""
    own = set(get_method(q.get("method", DEFAULT_METHOD)).settings)
    out = method_settings() - own
    if q.get("fallback", "none") == "none":
        out.add("probe_parallax")
    return out
