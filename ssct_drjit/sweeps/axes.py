"""The [grid] axes of a sweep config, one `GridAxis` record each: its key, the field it sets (of
the frame, `pipeline.FrameSpec`, or of the trace, `TraceParams`), its default from those
settings, its check, its row columns and sort order, and its help. `load_config`, `Config`,
`frame_spec`, `config_params`, the rows and docs/sweep-keys.md read these records: a new axis
is one record here (its values travel in `Config.extra`)."""
from __future__ import annotations

import itertools
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from ..base.errors import SSCTError


@dataclass(frozen=True)
class GridAxis:
    """One [grid] axis: `key` in the TOML, `field` of the frame ("frame") or the trace ("trace")
    it sets, `default()` its values without the key (None: required), `parse(path, value)` one
    value checked (a one-line SSCTError naming the key), `columns(value)` its row columns (in
    the rows' sort order), `cones_only`: acts only for a method that reads cones (else its first
    value stands), `sort` the row columns the table sorts by, `help` for docs/sweep-keys.md."""
    key: str
    field: str
    target: str
    default: Callable[[], tuple] | None
    parse: Callable[[Path, object], object]
    columns: Callable[[object], dict]
    sort: tuple[str, ...]
    help: str
    cones_only: bool = False


def _scene(path: Path, s):
    """A built-in name or a Mitsuba file relative to the config (None: its assets are missing,
    said on stderr, the scene left out)."""
    from ..scenes import BUILTIN, assets_missing
    if s in BUILTIN:
        if assets_missing(s):
            print(f"ssct: {assets_missing(s)}", file=sys.stderr)
            return None
        return s
    p = (path.parent / str(s)).resolve()
    if not p.is_file():
        raise SSCTError(f"{path}: scene '{s}' is neither built-in nor a file ({p})")
    return str(p)


def _roughness(path: Path, r):
    from ..scenes import check_roughness
    if isinstance(r, str) and r == "scene":
        return None
    return check_roughness(r, f"{path}: [grid] roughness (or 'scene')")


def _choice(key: str, what: str, choices: Callable[[], object]):
    def parse(path: Path, v):
        known = choices()
        if v not in known:
            raise SSCTError(f"{path}: unknown {what} '{v}' (choose from {', '.join(known)})")
        return v
    return parse


def _res(path: Path, text):
    from ..pipeline import parse_res
    try:
        return parse_res(text)
    except ValueError as e:
        raise SSCTError(f"{path}: [grid] res '{text}': {e}") from None


def _scene_columns(s) -> dict:
    import os

    from ..scenes import content_class
    return {"scene": Path(s).stem if os.sep in s else s, "content": content_class(s)}


def _prefilters():
    from ..prefilter import PREFILTERS
    return PREFILTERS


def _cone_mappings():
    from ..trace import CONE_MAPPINGS
    return CONE_MAPPINGS


def _trace_default(field: str):
    def default():
        from ..trace.params import TraceParams
        return (getattr(TraceParams(), field),)
    return default


AXES: tuple[GridAxis, ...] = (
    GridAxis("scenes", "scene", "frame", None, _scene, _scene_columns, ("scene",),
             "built-in scene names or Mitsuba files (relative to the config)"),
    GridAxis("roughness", "roughness", "frame", lambda: ("scene",), _roughness,
             lambda r: {"roughness": float("nan") if r is None else r}, ("roughness",),
             "GGX alphas in [0, 1], or 'scene' for the scene's own (default)"),
    GridAxis("res", "res", "frame", lambda: ("64x64",), _res,
             lambda wh: {"width": wh[0], "height": wh[1]}, ("width", "height"), "resolutions 'WxH' (default 64x64)"),
    GridAxis("filters", "filter", "trace", None, _choice("filters", "filter", _prefilters),
             lambda f: {"filter": f}, ("filter",), "pre-filters (`ssct_drjit.prefilter.PREFILTERS`)", cones_only=True),
    GridAxis("cone_mappings", "cone_mapping", "trace", _trace_default("cone_mapping"),
             _choice("cone_mappings", "cone mapping", _cone_mappings), lambda c: {"cone_mapping": c},
             ("cone_mapping",), "roughness -> cone half-angle mappings (default TraceParams')", cones_only=True),
)
PAIRS = "frames"      # [grid] frames = [{scene = ..., roughness = ...}, ...]: pairs in place of scenes x roughness
PAIRED = ("scenes", "roughness")
LEGACY = ("scene", "roughness", "res", "filter", "cone_mapping")    # `Config`'s named fields, in its key's order


def by_key(key: str) -> GridAxis:
    return next(a for a in AXES if a.key == key)


def by_field(field: str) -> GridAxis:
    return next(a for a in AXES if a.field == field)


def grid_keys() -> tuple[str, ...]:
    """Every [grid] key, `frames` after the two it replaces."""
    return (*PAIRED, PAIRS, *(a.key for a in AXES if a.key not in PAIRED))


def trace_fields() -> tuple[str, ...]:
    """The TraceParams fields [grid] axes set (not [quality] keys)."""
    return tuple(a.field for a in AXES if a.target == "trace")


GRID_KEYS = grid_keys()


def _listed(path: Path, grid: dict, axis: GridAxis) -> list:
    """An axis's raw values: its list, a single value as one, its default without the key."""
    if axis.key in grid:
        values = grid[axis.key] if isinstance(grid[axis.key], list) else [grid[axis.key]]
    elif axis.default is not None:
        values = list(axis.default())
    else:
        values = []
    if not values:
        raise SSCTError(f"{path}: [grid] needs a non-empty '{axis.key}' list")
    return values


def axis_values(path: Path, grid: dict, axis: GridAxis) -> list:
    """An axis's checked values (its default without the key; a required one must be given)."""
    return [axis.parse(path, v) for v in _listed(path, grid, axis)]


def frame_pairs(path: Path, grid: dict) -> list[tuple]:
    """(scene, roughness) of every frame: `frames`' pairs, else scenes x roughness; a scene whose
    assets are missing is left out (said on stderr)."""
    scene, rough = by_key("scenes"), by_key("roughness")
    if PAIRS in grid:
        if any(k in grid for k in PAIRED):
            raise SSCTError(f"{path}: [grid] 'frames' names (scene, roughness) pairs: it replaces 'scenes' and 'roughness'")
        if not isinstance(grid[PAIRS], list) or not grid[PAIRS]:
            raise SSCTError(f"{path}: [grid] needs a non-empty 'frames' list of {{scene = ..., roughness = ...}} tables")
        raw = []
        for i, fr in enumerate(grid[PAIRS]):
            if not isinstance(fr, dict) or set(fr) != {"scene", "roughness"}:
                raise SSCTError(f"{path}: [grid] frames[{i}] must be a table {{scene = ..., roughness = ...}}, got {fr!r}")
            raw.append((fr["scene"], fr["roughness"]))
    else:
        if not grid.get("scenes"):
            raise SSCTError(f"{path}: [grid] needs a non-empty 'scenes' list")
        raw = list(itertools.product(*(_listed(path, grid, a) for a in (scene, rough))))
    scenes = {s: scene.parse(path, s) for s in dict.fromkeys(s for s, _ in raw)}
    pairs = [(scenes[s], rough.parse(path, r)) for s, r in raw]
    return [(s, r) for s, r in pairs if s is not None]


def row_columns(values: dict) -> dict:
    """The row columns of a configuration's axis values (field -> value), in AXES order."""
    out = {}
    for a in AXES:
        if a.field in values:
            out.update(a.columns(values[a.field]))
    return out


def sort_columns() -> tuple[str, ...]:
    """The row columns the table sorts by, in AXES order."""
    return tuple(c for a in AXES for c in a.sort)


def docs_md() -> list[str]:
    """docs/sweep-keys.md's [grid] section: one line per axis."""
    lines = ["| key | sets | meaning |", "|---|---|---|"]
    for a in AXES:
        lines.append(f"| `{a.key}` | {a.target} `{a.field}` | {a.help} |")
    lines.append(f"| `{PAIRS}` | frame `scene`, `roughness` | a list of {{scene = ..., roughness = ...}} "
                 "tables: those pairs, in place of scenes x roughness |")
    return lines
