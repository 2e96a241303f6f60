"""Sweep planning: a versioned TOML experiment config -> the configurations to run, how each is
scored, and the rows and table they are written to. The in-process executor (`sweep.run_sweep`)
and the Dask executor (`distributed.distributed_sweep`) both run what this module plans.

One row per (scene, roughness, resolution, filter, cone mapping, quality settings, metric,
mask). Each configuration's rows are written as one file (`rows/<config_id>.json`, via a
temporary file and a rename) the moment it finishes, so a killed sweep, run again, computes
only the configurations that have no file, and the final table (Parquet + CSV, rebuilt from
the row files) has neither duplicates nor gaps. A configuration's group (scene, roughness,
resolution) names its frame (`frame_spec`): one GBuffer and reference shared by every
configuration of the group. With a `[path]` section every configuration is a camera path
instead (`paths`): its group's frame is the path's frames (a `paths.PathSpec`), its rows hold
the still metrics' mean, 95th percentile and max over the frames and the temporal metrics, and
beside its row file it writes paths/<config_id>.webp (the video) and .json (per-frame curves).
"""
from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from . import reference_status
from .errors import SSCTError
from .files import read_toml, write_text_atomic
from .gbuffer_settings import GBufferSettings
from .pipeline import DEFAULT_MASKS, DEFAULT_METRICS, RUN_GBUFFER, SWEEP_REFERENCE, FrameSpec, parse_res
from .probe import ProbeParams
from .reference import ReferenceParams
from .trace.methods import DEFAULT as DEFAULT_METHOD
from .trace.methods import get as get_method
from .trace.methods import method_settings
from .trace.params import TraceParams

CONFIG_VERSION = 1
GRID_KEYS = ("scenes", "roughness", "filters", "cone_mappings", "res")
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
        from .keys import digest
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
    from .paths import PathParams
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
    from .metrics import METRICS
    from .prefilter import PREFILTERS
    from .scenes import BUILTIN, assets_missing
    from .trace import CONE_MAPPINGS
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
    for key in ("scenes", "filters"):
        if not grid.get(key):
            raise SSCTError(f"{path}: [grid] needs a non-empty '{key}' list")
    scenes = []
    for s in grid["scenes"]:
        if s in BUILTIN and assets_missing(s):
            print(f"ssct: {assets_missing(s)}", file=sys.stderr)
        elif s in BUILTIN:
            scenes.append(s)
        else:
            p = (path.parent / s).resolve()
            if not p.is_file():
                raise SSCTError(f"{path}: scene '{s}' is neither built-in nor a file ({p})")
            scenes.append(str(p))
    roughness = [None if (isinstance(r, str) and r == "scene") else float(r)
                 for r in grid.get("roughness", ["scene"])]
    for r in roughness:
        if r is not None and not (0.0 <= r <= 1.0):
            raise SSCTError(f"{path}: [grid] roughness must lie in [0, 1] (a GGX alpha) or be 'scene', got {r}")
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
    q_keys = sorted(q_lists)
    metrics = tuple(cfg.get("metrics", DEFAULT_METRICS))
    for m in metrics:
        if m not in METRICS:
            raise SSCTError(f"{path}: unknown metric '{m}' (choose from {', '.join(METRICS)})")
    masks = tuple(cfg.get("masks", DEFAULT_MASKS))
    from .pipeline import MASK_NAMES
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
    for scene, r, wh, pth, flt, cone, *qv in itertools.product(
            scenes, roughness, res, paths, grid["filters"], cones, *[q_lists[k] for k in q_keys]):
        if scene in BUILTIN and not BUILTIN[scene].has_roughness_axis:
            if r is not roughness[0]:
                continue          # e.g. roughness-map: its own roughness, one configuration
            r = None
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
    from .preflight import check_memory, path_held_bytes
    layers = max(int(v) for v in q_lists.get("layers", [1]))
    lanes = 1
    for name in q_lists.get("method", [DEFAULT_METHOD]):     # each method's widest setting, as it counts lanes
        m = get_method(name)
        widest = {k: max(q_lists[k]) for k in m.settings if k in q_lists
                  and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in q_lists[k])}
        lanes = max(lanes, m.lanes(replace(TraceParams(method=name), **widest)))
    for w, h in res:
        held = max(path_held_bytes((w, h), dict(p)["frames"], layers, 2 if dict(p)["floor"] == "seeds" else 1)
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


def code_version() -> str:
    """git describe of the package's checkout, else the package version."""
    from . import __version__
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True,
                             text=True, cwd=Path(__file__).parent, timeout=5)
        if out.returncode == 0 and out.stdout.strip():
            return f"{__version__}+{out.stdout.strip()}"
    except (OSError, subprocess.SubprocessError):
        pass
    return __version__


def frame_spec(sweep: Sweep, c: Config):
    """The pipeline.FrameSpec of a configuration's group (its [gbuffer], [reference] and [probe]
    settings); for a path configuration the `paths.PathSpec` of that frame and its motion."""
    gb = dict(sweep.gbuffer)
    if "layers" not in gb and any(dict(x.quality).get("layers", 1) == 2 for x in sweep.configs):
        gb["layers"] = 2      # 1- and 2-layer configurations share the frame, its reference and masks
    spec = FrameSpec(scene=c.scene, roughness=c.roughness, res=c.res,
                     gbuffer=replace(RUN_GBUFFER, **gb), reference=replace(SWEEP_REFERENCE, **sweep.reference),
                     probe=ProbeParams(**sweep.probe))
    if not c.path:
        return spec
    from .paths import PathParams, PathSpec
    return PathSpec(spec, PathParams(**dict(c.path)))


def still_spec(spec) -> FrameSpec:
    """A group's frame spec, or for a path the FrameSpec of its first frame."""
    return getattr(spec, "frame", spec)


def prepare_group(sweep: Sweep, spec, cache_dir=None, variant: str | None = None):
    """A group's prepared frame (`pipeline.prepare_frame`), or its prepared path (`paths.prepare_path`,
    with probes where a configuration of the sweep falls back to one)."""
    from .pipeline import prepare_frame
    if isinstance(spec, FrameSpec):
        return prepare_frame(spec, cache_dir=cache_dir, variant=variant)
    from .paths import prepare_path
    probe = any(dict(c.quality).get("fallback") == "probe" for c in sweep.configs)
    return prepare_path(spec, cache_dir=cache_dir, variant=variant, with_probe=probe)


def config_params(c: Config) -> TraceParams:
    """The TraceParams a configuration traces with: its filter, cone mapping and [quality] values."""
    return TraceParams(filter=c.filter, cone_mapping=c.cone_mapping, **dict(c.quality))


def config_rows(sweep_name: str, c: Config, frame, s, version: str, charge_frame: bool) -> list[dict]:
    """The tidy rows of one scored configuration (`s`: pipeline.Score). The frame's GBuffer and
    reference times are charged to one configuration of the group (`charge_frame`)."""
    base = _base_row(sweep_name, c, frame, s, version, charge_frame)
    return [{**base, **{k: v for k, v in r.to_dict().items() if k != "parameters"},
             "metric_parameters": json.dumps(r.parameters, default=str)} for r in s.rows]


def _base_row(sweep_name: str, c: Config, frame, s, version: str, charge_frame: bool) -> dict:
    """The columns every row of a configuration shares (config_rows)."""
    from .scenes import content_class
    params, result, warm, first = s.params, s.result, s.warm, s.first
    ref = frame.reference
    return {
        "sweep": sweep_name, "config_id": c.config_id,
        "scene": Path(c.scene).stem if os.sep in c.scene else c.scene,
        "content": content_class(c.scene),
        "roughness": float("nan") if c.roughness is None else c.roughness,
        "width": c.res[0], "height": c.res[1], "filter": c.filter, "cone_mapping": c.cone_mapping,
        **{k: v for k, v in asdict(params).items() if k in QUALITY_KEYS},
        "levels_built": result.levels, "traced_pixels": int(result.traced.sum()),
        "hit_pixels": int(result.hit.sum()),
        "gbuffer_s": frame.gbuffer_s if charge_frame else 0.0,
        "reference_s": frame.reference_s if charge_frame else 0.0,
        "reference_cached": frame.reference_cached, "trace_wall_s": s.wall_s, "score_s": s.score_s,
        "probe_s": frame.probe_s if charge_frame else 0.0, "probe_prefilter_s": s.probe_prefilter_s,
        # the warm frame's timings; the first call (recording, compile) apart
        **{k: float(v) for k, v in warm.items()},
        "first_call_wall_s": first["wall_s"], "first_call_compile_s": first["compile_s"],
        # one pre-filter per (frame, filter, levels): its build is charged to its first user
        "prefilter_s": s.prefilter_s, "prefilter_shared": s.prefilter_shared,
        "levels_needed": result.levels_needed, "levels_full": result.levels_full,
        "reference_spp": ref.info.get("spp"), "reference_rel_error": ref.info.get("noise_level"),
        **reference_status.row_columns(reference_status.status(ref.info)),   # a path's: all its frames' (score_path_config)
        "code_version": version, "mitsuba": ref.info.get("mitsuba"), "variant": ref.info.get("variant"),
    }


_EXACT: dict = {}      # (frame key, R2 parameters) -> budget.Exact of this process (continued as needed)


def budget_columns(frame, params, result) -> dict[str, dict]:
    """mask -> the error budget's columns of one configuration (budget.py): `budget_<part>_relmse`
    and `budget_<part>_energy` for every part and the total, `budget_cone_vs_exact_<metric>` (R3
    against R2), R2's rays and whether it is converged
    for this configuration's cone part. R2 is made once per frame and march settings
    (`budget.frame_exact`), the same in every process and order."""
    from . import budget as B
    from .pipeline import shared_prefilter
    cone = B.cone_rung(frame.gbuffer, params, prefiltered=shared_prefilter(frame, params)[0])
    key = (frame.spec.key, tuple(sorted(B.exact_params(params).to_dict().items())))
    if key not in _EXACT:
        _EXACT[key] = B.frame_exact(frame.gbuffer, params, frame.masks["glossy"])
        while len(_EXACT) > 4:
            _EXACT.pop(next(iter(_EXACT)))
    ex = _EXACT[key]
    b = B.frame_budget(frame.reference, ex, cone, result.reflection, frame.masks, frame.base)
    out: dict[str, dict] = {}
    for r in b.rows:
        if r["kind"] == "part":
            out.setdefault(r["mask"], {})[f"budget_{r['name']}_{r['metric']}"] = r["value"]
        elif r["kind"] == "rung" and r["name"] == "cone" and r["against"] == "exact":
            # R3 against R2: the cone's distance to the exact screen-space integral (a part is a
            # difference of totals, and goes negative where the cone's error cancels the others')
            out.setdefault(r["mask"], {})[f"budget_cone_vs_exact_{r['metric']}"] = r["value"]
    for cols in out.values():
        cols.update(budget_exact_rays=ex.rays, budget_exact_converged=b.info["exact_converged"],
                    budget_exact_noise_floor=b.info["exact_noise_floor"])
    return out


@dataclass
class ConfigOutput:
    """What one configuration's task returns: its rows and the files written beside its row file
    (name under the results folder -> bytes; a path's video and curves)."""
    rows: list[dict]
    files: dict = field(default_factory=dict)


def score_config(frame, c: Config, sweep_name: str, metrics, masks, version: str,
                 charge_frame: bool) -> ConfigOutput:
    """Trace and score one configuration on its prepared frame: its rows (a task), with the
    error budget's columns on the rows of the budget's masks; on a prepared path,
    `score_path_config`'s."""
    import time

    from .pipeline import score
    if not hasattr(frame, "gbuffer"):
        return score_path_config(frame, c, sweep_name, metrics, masks, version, charge_frame)
    t0 = time.perf_counter()
    s = score(frame, config_params(c), metrics=metrics, masks=masks, warm=1)
    rows = config_rows(sweep_name, c, frame, s, version, charge_frame)
    cols = budget_columns(frame, s.params, s.result)
    config_s = time.perf_counter() - t0     # score and budget: the configuration's whole task
    return ConfigOutput([{**r, **cols.get(r["mask"], {}), "config_s": config_s} for r in rows])


PATH_VIDEO_QUALITY = 70      # lossy WebP quality of a path sweep's videos (a 24-frame 256x192 path: ~0.2 MB)


def score_path_config(prepared, c: Config, sweep_name: str, metrics, masks, version: str,
                      charge_frame: bool) -> ConfigOutput:
    """A path configuration: `paths.score_path` over every frame (no error budget: it is a still
    frame's), the rows of `PathScore.rows` with the configuration's columns and the path's
    (`path_<key>`), and its video and per-frame curves as files."""
    import statistics
    import time

    from .paths import animation_frames, series, webp_bytes
    from .paths import score_path
    t0 = time.perf_counter()
    ps = score_path(prepared, config_params(c), metrics=metrics, masks=masks)
    first = ps.scores[0]
    later = ps.scores[1:] or ps.scores
    # frame 0's first call records and compiles; the later frames' calls are the warm ones
    warm = {k: statistics.median(float(s.first[k]) for s in later) for k in first.first
            if isinstance(first.first[k], (int, float))}
    s0 = replace(first, warm=warm, wall_s=sum(s.wall_s for s in ps.scores), score_s=sum(s.score_s for s in ps.scores))
    charged = replace(prepared.frames[0], gbuffer_s=prepared.gbuffer_s, reference_s=prepared.reference_s,
                      reference_cached=prepared.references_cached == len(prepared.frames),
                      probe_s=sum(f.probe_s for f in prepared.frames))
    rows = [{**_base_row(sweep_name, c, charged, s0, version, charge_frame), **r,
             "metric_parameters": "{}", **{f"path_{k}": v for k, v in c.path},
             "path_references_cached": prepared.references_cached, **path_reference_columns(prepared)}
            for r in ps.rows()]
    config_s = time.perf_counter() - t0
    for r in rows:
        r.pop("parameters", None)
        r["config_s"] = config_s
    video = webp_bytes(animation_frames(prepared, [ps]), quality=PATH_VIDEO_QUALITY)
    curves = json.dumps({"config_id": c.config_id, "filter": c.filter, "series": series(ps)}, default=_json_default)
    return ConfigOutput(rows, {f"paths/{c.config_id}.webp": video, f"paths/{c.config_id}.json": curves.encode()})


def path_reference_columns(prepared) -> dict:
    """`reference_status.COLUMNS` of a prepared path: every frame's references (both seeds) together."""
    refs = [f.reference for f in prepared.frames] + list(prepared.second or [])
    return reference_status.row_columns(reference_status.combined([reference_status.status(r.info) for r in refs]))


def plan(sweep: Sweep, outdir, limit: int | None = None) -> list[tuple[Config, bool]]:
    """The configurations without a row file, in config order (at most `limit`), each with
    whether it is the first of its group here (the one charged with the frame's times)."""
    done = {p.stem for p in (Path(outdir) / "rows").glob("*.json")}
    todo = [c for c in sweep.configs if c.config_id not in done]
    if limit is not None:
        todo = todo[:max(0, int(limit))]
    seen, out = set(), []
    for c in todo:
        out.append((c, c.group not in seen))
        seen.add(c.group)
    return out


def write_rows(outdir, c: Config, output: ConfigOutput) -> Path:
    """One configuration's files, then its rows as one file written atomically, last: a resumed
    sweep skips a configuration with a row file, and one without it is run again in full."""
    from .files import write_bytes_atomic
    for name, data in output.files.items():
        write_bytes_atomic(Path(outdir) / name, data)
    return write_text_atomic(Path(outdir) / "rows" / f"{c.config_id}.json",
                             json.dumps(output.rows, default=_json_default))


def prepare_outdir(sweep: Sweep, outdir) -> Path:
    """The results folder with its rows/ folder and a copy of the sweep's config (config.toml)."""
    out = Path(outdir)
    (out / "rows").mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "config.toml", sweep.path.read_text())
    return out


def _json_default(o):
    import numpy as np
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.bool_):
        return bool(o)
    return str(o)


def build_table(outdir: str | Path, sweep: Sweep | None = None):
    """results.parquet and results.csv from the row files (atomic writes). Returns the path."""
    import pandas as pd
    out = Path(outdir)
    frames = []
    for p in sorted((out / "rows").glob("*.json")):
        frames.append(pd.DataFrame(json.loads(p.read_text())))
    df = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    if not df.empty:       # rows older than the reference's convergence columns: unknown (<NA>)
        df = reference_status.with_columns(df)
    if sweep is not None and not df.empty:   # only this config's configurations
        df = df[df["config_id"].isin({c.config_id for c in sweep.configs})]
    if not df.empty:
        order = [k for k in ("scene", "roughness", "width", "height", "filter", "cone_mapping",
                             *QUALITY_KEYS, "metric", "mask") if k in df]
        df = df.sort_values(order, kind="stable", na_position="first").reset_index(drop=True)
    pq = out / "results.parquet"
    tmp = out / ".results.parquet.tmp"
    df.to_parquet(tmp, index=False)
    os.replace(tmp, pq)
    tmp = out / ".results.csv.tmp"
    df.to_csv(tmp, index=False)
    os.replace(tmp, out / "results.csv")
    return pq


def status(sweep: Sweep, outdir) -> tuple[int, int]:
    """(configurations with a row file in `outdir`, configurations of the sweep)."""
    done = {p.stem for p in (Path(outdir) / "rows").glob("*.json")}
    return sum(c.config_id in done for c in sweep.configs), len(sweep.configs)


def _reference_cached(specs, cache_dir, variant=None) -> dict:
    """FrameSpec -> is its reference in the cache (the key `reference.cache_key` computes from the
    scene's hash, overrides, camera and parameters), each scene loaded once."""
    from . import keys
    from .gbuffer import scene_camera
    from .reference import reference_key
    from .scenes import load_scene
    from .scenes.loading import roughness_overrides
    loaded, out = {}, {}
    from .scenes import BUILTIN
    for spec in specs:
        by_arg = spec.scene in BUILTIN and BUILTIN[spec.scene].roughness_arg   # its hash holds the alpha
        lk = (spec.scene, spec.roughness if by_arg else None)
        if lk not in loaded:
            loaded[lk] = load_scene(spec.scene, None, lk[1], variant)
        ld = loaded[lk]
        overrides = roughness_overrides(ld.roughness_keys, spec.roughness) \
            if spec.roughness is not None and not by_arg else {}
        overrides.update(dict(spec.overrides))
        key = reference_key(ld.content_hash, overrides, scene_camera(ld, *spec.res).to_json(), spec.reference,
                            spec.gbuffer.layers)
        out[spec] = keys.is_cached("reference", key, cache_dir)
    return out


def _row_rates(outdir) -> dict | None:
    """Seconds per stage from the rows already in `outdir`, as (fixed 0, median per level-0
    pixel of one frame): a configuration's whole task (`config_s`; rows older than it: `score_s`,
    which leaves out the budget), a frame's GBuffer where its first configuration was charged
    with it, and a reference where one was rendered (absent when none was: None). A path's row
    holds its frames' sums: divided by its frame count (references: by the references it
    rendered, two a frame with floor 'seeds'). None without rows."""
    import statistics
    rows = []
    for p in sorted((Path(outdir) / "rows").glob("*.json")):
        try:
            rows.append(json.loads(p.read_text())[0])
        except (OSError, ValueError, IndexError, KeyError):
            continue
    if not rows:
        return None

    def frames(r, key) -> int:
        n = r.get("path_frames")
        if not isinstance(n, (int, float)) or n < 1:
            return 1
        return int(n) * (2 if key == "reference_s" and r.get("path_floor") == "seeds" else 1)

    def per_px(key, keep=lambda r: True):
        v = [r[key] / (r["width"] * r["height"] * frames(r, key)) for r in rows
             if isinstance(r.get(key), (int, float)) and keep(r)]
        return (0.0, statistics.median(v)) if v else None

    def rendered(r) -> bool:      # a path's: none of its frames' references came from the cache
        return (r["reference_s"] > 0 and not r.get("reference_cached", True)
                and not r.get("path_references_cached"))
    task = "config_s" if any("config_s" in r for r in rows) else "score_s"
    return {"score": per_px(task), "gbuffer": per_px("gbuffer_s", lambda r: r["gbuffer_s"] > 0) or (0.0, 0.0),
            "reference": per_px("reference_s", rendered),
            "source": f"{len(rows)} earlier rows" + ("" if task == "config_s" else
                                                     " (their score times, without the budget: a lower bound)")}


CALIBRATION_PIXELS = (32 * 24, 96 * 72)     # the two calibration frames' sizes (at most)


CALIBRATION_PATH_FRAMES = 3       # a path sweep calibrates on paths of this many frames (2 frame pairs)


def _calibrated_rates(sweep: Sweep, c: Config, cache_dir, variant=None) -> dict:
    """Seconds per stage as (fixed, per level-0 pixel), fitted through two calibration frames:
    the sweep's first configuration to run at CALIBRATION_PIXELS (its aspect): a frame (scene
    load, GBuffer, probe), its reference (rendered into a scratch cache, so that its rate is
    measured), one scored configuration with its error budget. A path sweep's: a path of
    CALIBRATION_PATH_FRAMES frames each, scored as its rows are (no budget, the frame pairs),
    per frame (references: per reference rendered)."""
    import math
    import tempfile
    import time

    from .pipeline import prepare_frame
    del cache_dir       # the calibration renders its references into a scratch cache: their rate is measured
    scratch = tempfile.TemporaryDirectory(prefix="ssct-calibration-")
    w, h = c.res
    sizes = []
    for target in CALIBRATION_PIXELS:
        s = min(1.0, math.sqrt(target / (w * h)))
        sizes.append((max(2, round(w * s)), max(2, round(h * s))))
    sizes = list(dict.fromkeys(sizes))      # a frame smaller than both: one calibration at its size
    pts, t_start = [], time.perf_counter()
    full = frame_spec(sweep, c)
    for res in sizes:
        t0 = time.perf_counter()
        if hasattr(full, "path"):        # a path: a short one of the same motion, per frame
            from .paths import PathSpec, prepare_path
            n = CALIBRATION_PATH_FRAMES
            small = PathSpec(replace(full.frame, res=res), replace(full.path, frames=n))
            frame = prepare_path(small, cache_dir=scratch.name, variant=variant)
            refs = n * (2 if small.path.floor == "seeds" else 1)
        else:
            n, refs = 1, 1
            frame = prepare_frame(replace(full, res=res), cache_dir=scratch.name, variant=variant)
        t1 = time.perf_counter()
        score_config(frame, replace(c, res=res), sweep.name, sweep.metrics, sweep.masks, "dry-run", True)
        t2 = time.perf_counter()
        pts.append((res[0] * res[1], {"gbuffer": ((t1 - t0) - frame.reference_s) / n,
                                      "reference": frame.reference_s / refs, "score": (t2 - t1) / n}))
    scratch.cleanup()
    (n1, a), (n2, b) = pts[0], pts[-1]

    def fit(k):
        if n2 == n1:
            return (0.0, b[k] / n2)
        slope = max(0.0, (b[k] - a[k]) / (n2 - n1))
        return (max(0.0, b[k] - slope * n2), slope)
    return {k: fit(k) for k in ("gbuffer", "reference", "score")} | {
        "source": f"{len(pts)} calibration frame{'s' if len(pts) > 1 else ''} ({Path(c.scene).stem}, "
                  f"{time.perf_counter() - t_start:.1f} s)"}


def _fmt_s(t: float) -> str:
    return f"{t:.1f} s" if t < 10 else f"{t:.0f} s" if t < 120 else f"{t / 60:.0f} min" if t < 7200 else f"{t / 3600:.1f} h"


def dry_run(sweep: Sweep, outdir, cache_dir=None, calibrate: bool = True, variant=None) -> str:
    """`ssct sweep CONFIG --dry-run`: what the sweep would run (configurations, frames, which
    references are cached) and its time per stage, total and per worker count, from the rates
    of earlier rows in `outdir`, else from a calibration frame (`calibrate`). Writes nothing
    to `outdir`."""
    from .preflight import memory_estimate
    todo = plan(sweep, outdir)
    done, total = status(sweep, outdir)
    specs = list(dict.fromkeys(frame_spec(sweep, c) for c, _ in todo))
    # a path's frames: its frame count of GBuffers and traces, twice the references with floor 'seeds'
    frames = {s: int(s.path.frames) if hasattr(s, "path") else 1 for s in specs}
    refs_per = {s: frames[s] * (2 if hasattr(s, "path") and s.path.floor == "seeds" else 1) for s in specs}
    lines = [f"sweep {sweep.name}: {total} configurations, {done} done in {outdir}, "
             f"{len(todo)} to run on {len(specs)} " + ("paths" if any(hasattr(s, "path") for s in specs) else "frames")
             + (f" ({sum(frames.values())} frames)" if any(hasattr(s, "path") for s in specs) else "")]
    if not todo:
        return "\n".join(lines)
    cached = _reference_cached([still_spec(s) for s in specs], cache_dir, variant)
    cached = {s: cached[still_spec(s)] for s in specs}       # a path: its first frame's (rendered with the rest)
    lines.append(f"references: {sum(refs_per[s] for s in specs if cached[s])} of {sum(refs_per.values())} cached"
                 + (" (a path counted as cached when its first frame is)" if any(hasattr(s, "path") for s in specs) else ""))
    rates = _row_rates(outdir)      # any earlier rows there: a staged config's too
    if calibrate and (rates is None or (rates["reference"] is None and not all(cached.values()))):
        cal = _calibrated_rates(sweep, todo[0][0], cache_dir, variant)
        if rates is None:
            rates = cal
        else:               # the rows rendered no reference: the calibration's rate for those
            rates["reference"] = cal["reference"]
            rates["source"] += f", references from {cal['source']}"
    if rates is not None and rates["reference"] is None:
        rates["reference"] = (0.0, 0.0)
        rates["source"] += " (no reference rendered there: their time left out)"
    from .preflight import path_held_bytes

    def held(s):                  # a path keeps its other frames while it traces
        if not hasattr(s, "path"):
            return 0.0
        return path_held_bytes(s.frame.res, s.path.frames, s.frame.gbuffer.layers, 2 if s.path.floor == "seeds" else 1)
    peak = max((max(memory_estimate(still_spec(s).res, tuple({c.filter for c, _ in todo}), still_spec(s).gbuffer.layers,
                                    still_spec(s).reference.spp_batch).values()) + held(s) for s in specs), default=0)
    lines.append(f"memory: ~{peak / 1024 ** 3:.1f} GiB at the largest frame's peak stage"
                 + (" (a path's other frames included)" if any(hasattr(s, "path") for s in specs) else ""))
    if rates is None:
        return "\n".join(lines)
    def cost(stage, n):
        fixed, per_px = rates[stage]
        return fixed + per_px * n

    def px(s):
        w, h = still_spec(s).res
        return w * h
    per_config = {c: frames[frame_spec(sweep, c)] for c, _ in todo}
    gbuf = sum(frames[s] * cost("gbuffer", px(s)) for s in specs)
    refs = sum(refs_per[s] * cost("reference", px(s)) for s in specs if not cached[s])
    conf = sum(per_config[c] * cost("score", c.res[0] * c.res[1]) for c, _ in todo)
    t = gbuf + refs + conf
    lines.append(f"estimate (rates from {rates['source']}): GBuffers {_fmt_s(gbuf)}, references "
                 f"{_fmt_s(refs)} ({sum(refs_per[s] for s in specs if not cached[s])} to render), "
                 f"configurations {_fmt_s(conf)}; total {_fmt_s(t)} in this process, "
                 + ", ".join(f"~{_fmt_s(t / n)} on {n} workers" for n in (2, 4, 8)))
    return "\n".join(lines)
