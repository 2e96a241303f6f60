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
from ..pipeline import DEFAULT_MASKS, DEFAULT_METRICS, RUN_GBUFFER, SWEEP_REFERENCE, parse_res
from ..probe import ProbeParams
from ..reference import ReferenceParams
from ..trace.methods import DEFAULT as DEFAULT_METHOD
from ..trace.methods import get as get_method
from ..trace.methods import method_settings
from ..trace.params import TraceParams



CONFIG_VERSION = 1


GRID_KEYS = ("scenes", "roughness", "frames", "filters", "cone_mappings", "res")
# `frames`: a list of {scene, roughness} tables, in place of scenes x roughness (e.g. the standard
# set, exchange.STANDARD: pairs, not a product)


# [quality] keys: every TraceParams field that is not a [grid] axis (declared once, in TraceParams)
QUALITY_KEYS = tuple(k for k in TraceParams.field_names() if k not in ("filter", "cone_mapping"))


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

    @property
    def group(self) -> tuple:
        return (self.scene, self.roughness, self.res, self.path)

    @property
    def config_id(self) -> str:
        from ..base.keys import digest
        key = [self.scene, self.roughness, list(self.res), self.filter, self.cone_mapping, list(self.quality)]
        return digest(key + [list(self.path)] if self.path else key, 16)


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


def _parse_res(text, where):
    try:
        return parse_res(text)
    except ValueError as e:
        raise SSCTError(f"{where}: [grid] res '{text}': {e}") from None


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
    from ..prefilter import PREFILTERS
    from ..scenes import BUILTIN, assets_missing
    from ..trace import CONE_MAPPINGS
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
        if k not in GRID_KEYS:
            raise SSCTError(f"{path}: unknown [grid] key '{k}' (known: {', '.join(GRID_KEYS)})")
    if "frames" in grid and ("scenes" in grid or "roughness" in grid):
        raise SSCTError(f"{path}: [grid] 'frames' names (scene, roughness) pairs: it replaces 'scenes' and 'roughness'")
    for key in ("frames" if "frames" in grid else "scenes", "filters"):
        if not grid.get(key):
            raise SSCTError(f"{path}: [grid] needs a non-empty '{key}' list")
    if "frames" in grid:
        pairs = []
        for i, fr in enumerate(grid["frames"]):
            if not isinstance(fr, dict) or set(fr) != {"scene", "roughness"}:
                raise SSCTError(f"{path}: [grid] frames[{i}] must be a table {{scene = ..., roughness = ...}}, got {fr!r}")
            pairs.append((fr["scene"], fr["roughness"]))
    else:
        pairs = list(itertools.product(grid["scenes"], grid.get("roughness", ["scene"])))
    kept = {}
    for s in dict.fromkeys(s for s, _ in pairs):
        if s in BUILTIN and assets_missing(s):
            print(f"ssct: {assets_missing(s)}", file=sys.stderr)
        elif s in BUILTIN:
            kept[s] = s
        else:
            p = (path.parent / s).resolve()
            if not p.is_file():
                raise SSCTError(f"{path}: scene '{s}' is neither built-in nor a file ({p})")
            kept[s] = str(p)
    roughness = [None if (isinstance(r, str) and r == "scene") else float(r) for _, r in pairs]
    for r in roughness:
        if r is not None and not (0.0 <= r <= 1.0):
            raise SSCTError(f"{path}: [grid] roughness must lie in [0, 1] (a GGX alpha) or be 'scene', got {r}")
    frames = [(kept[s], r) for (s, _), r in zip(pairs, roughness) if s in kept]
    for f in grid["filters"]:
        if f not in PREFILTERS:
            raise SSCTError(f"{path}: unknown filter '{f}' (choose from {', '.join(PREFILTERS)})")
    cones = grid.get("cone_mappings", ["ggx-energy"])
    for c in cones:
        if c not in CONE_MAPPINGS:
            raise SSCTError(f"{path}: unknown cone mapping '{c}' (choose from {', '.join(CONE_MAPPINGS)})")
    res = [_parse_res(r, path) for r in grid.get("res", ["64x64"])]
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
    for (scene, r), wh, pth, flt, cone, *qv in itertools.product(
            frames, res, paths, grid["filters"], cones, *[q_lists[k] for k in q_keys]):
        if scene in BUILTIN and not BUILTIN[scene].has_roughness_axis:
            r = None              # e.g. roughness-map: its own roughness, one configuration (`seen`)
        q = dict(zip(q_keys, qv))
        # keys that do not act on this configuration take their default (e.g. rays for
        # method 'ssct'), so the product grid holds each distinct configuration once
        for k in irrelevant_keys(q):
            if k in q:
                q[k] = getattr(defaults, k)
        if not get_method(q.get("method", DEFAULT_METHOD)).reads_cones:   # level 0 of any filter, no cone
            flt, cone = grid["filters"][0], cones[0]
        q = tuple(q.items())
        if (scene, r, wh, pth, flt, cone, q) in seen:
            continue
        seen.add((scene, r, wh, pth, flt, cone, q))
        try:
            TraceParams(filter=flt, cone_mapping=cone, **dict(q)).validate()
        except SSCTError as e:
            raise SSCTError(f"{path}: [quality] {e}") from None
        configs.append(Config(scene, r, wh, flt, cone, q, pth))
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
    _check_memory(path, res, grid["filters"], q_lists, cfg.get("reference", {}), paths)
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
