"""Sweeps: a versioned TOML experiment config -> one tidy, resumable results table.

One row per (scene, roughness, resolution, filter, cone mapping, quality settings, metric,
mask). Each configuration's rows are written as one file (`rows/<config_id>.json`, via a
temporary file and a rename) the moment it finishes, so a killed sweep, run again, computes
only the configurations that have no file, and the final table (Parquet + CSV, rebuilt from
the row files) has neither duplicates nor gaps. GBuffers and references are made once per
(scene, roughness, resolution) and shared by every configuration of that group.
"""
from __future__ import annotations

import hashlib
import itertools
import json

import os
import subprocess
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from .errors import SSCTError
from .files import read_toml, write_text_atomic

CONFIG_VERSION = 1
QUALITY_KEYS = ("march", "first_hit", "max_steps", "growth", "refine_steps", "levels", "thickness", "epsilon",
                "edge_fade", "max_rejections", "min_f0", "max_roughness")
DEFAULT_METRICS = ("relmse", "flip-hdr", "flip-ldr", "psnr", "ssim", "smape", "ciede2000", "rmse")
DEFAULT_MASKS = ("glossy", "onscreen", "offscreen")


@dataclass(frozen=True)
class Config:
    """One SSCT configuration of a sweep (hashable; `config_id` names its row file)."""
    scene: str
    roughness: float | None          # None: the scene's own roughness (e.g. a roughness map)
    res: tuple[int, int]
    filter: str
    cone_mapping: str
    quality: tuple[tuple[str, object], ...]

    @property
    def group(self) -> tuple:
        return (self.scene, self.roughness, self.res)

    @property
    def config_id(self) -> str:
        key = json.dumps([self.scene, self.roughness, list(self.res), self.filter,
                          self.cone_mapping, list(self.quality)], sort_keys=True)
        return hashlib.sha256(key.encode()).hexdigest()[:16]


@dataclass
class Sweep:
    name: str
    path: Path
    configs: list[Config]
    metrics: tuple[str, ...]
    masks: tuple[str, ...]
    gbuffer: dict = field(default_factory=dict)
    reference: dict = field(default_factory=dict)


def _parse_res(text, where):
    try:
        w, h = (int(v) for v in str(text).lower().split("x"))
        assert w >= 1 and h >= 1
        return (w, h)
    except (ValueError, AssertionError):
        raise SSCTError(f"{where}: resolution '{text}' is not WxH") from None


def load_config(path: str | Path) -> Sweep:
    """Parse and validate a sweep TOML (see bench/configs/*.toml for the format)."""
    from .metrics import METRICS
    from .prefilter import PREFILTERS
    from .scenes import BUILTIN
    from .trace import CONE_MAPPINGS, TraceParams
    path = Path(path)
    cfg = read_toml(path, "no such sweep config")
    if cfg.get("version") != CONFIG_VERSION:
        raise SSCTError(f"{path}: 'version' must be {CONFIG_VERSION}, got {cfg.get('version')!r}")
    grid = cfg.get("grid", {})
    grid_keys = ("scenes", "roughness", "filters", "cone_mappings", "res")
    for k in grid:
        if k not in grid_keys:
            raise SSCTError(f"{path}: unknown [grid] key '{k}' (known: {', '.join(grid_keys)})")
    for key in ("scenes", "filters"):
        if not grid.get(key):
            raise SSCTError(f"{path}: [grid] needs a non-empty '{key}' list")
    scenes = []
    for s in grid["scenes"]:
        if s in BUILTIN:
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
    from .reference import ReferenceParams
    known = {"reference": set(ReferenceParams.__dataclass_fields__) - {"furnace"},
             "gbuffer": {"direct_spp", "albedo_spp"}}
    for section, keys in known.items():
        for k in cfg.get(section, {}):
            if k not in keys:
                raise SSCTError(f"{path}: unknown [{section}] key '{k}' (known: {', '.join(sorted(keys))})")
    for k in cfg:
        if k not in {"version", "name", "grid", "quality", "metrics", "masks", "gbuffer", "reference"}:
            raise SSCTError(f"{path}: unknown top-level key '{k}'")
    configs = []
    for scene, r, wh, flt, cone, *qv in itertools.product(
            scenes, roughness, res, grid["filters"], cones, *[q_lists[k] for k in q_keys]):
        if scene in BUILTIN and not BUILTIN[scene].roughness_keys:
            if r is not roughness[0]:
                continue          # e.g. roughness-map: its own roughness, one configuration
            r = None
        q = tuple(zip(q_keys, qv))
        try:
            TraceParams(filter=flt, cone_mapping=cone, **dict(q)).validate()
        except SSCTError as e:
            raise SSCTError(f"{path}: [quality] {e}") from None
        configs.append(Config(scene, r, wh, flt, cone, q))
    return Sweep(name=cfg.get("name", path.stem), path=path, configs=configs, metrics=metrics,
                 masks=masks, gbuffer=cfg.get("gbuffer", {}), reference=cfg.get("reference", {}))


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


class _Group:
    """GBuffer + reference of one (scene, roughness, resolution), made on first use, and one
    pre-filter per (filter, levels cap), shared by every cone mapping / quality setting."""

    def __init__(self, sweep: Sweep, scene, roughness, res, cache_dir):
        self.sweep, self.scene, self.roughness, self.res, self.cache_dir = sweep, scene, roughness, res, cache_dir
        self._made = None
        self._prefilters: dict[tuple, tuple] = {}

    def prefilter(self, flt: str, levels, params_list) -> tuple[object, float, bool]:
        """(Prefiltered, build seconds, built now?) for filter `flt` and levels cap `levels`,
        with as many levels as the most demanding of `params_list` (TraceParams) needs."""
        key = (flt, levels)
        if key in self._prefilters:
            return (*self._prefilters[key], False)
        from .prefilter import build_prefilter
        from .trace import TRACE_CHANNELS, levels_needed
        g = self.get()["gbuffer"]
        n = max(levels_needed(g, p) for p in params_list)
        t0 = time.perf_counter()
        pref = build_prefilter(g, flt, n, channels=TRACE_CHANNELS)
        self._prefilters[key] = (pref, time.perf_counter() - t0)
        return (*self._prefilters[key], True)

    def get(self):
        if self._made is None:
            from .gbuffer import render_gbuffer
            from .metrics import standard_masks
            from .reference import ReferenceParams, get_reference
            from .scenes import load_scene
            t0 = time.perf_counter()
            loaded = load_scene(self.scene, roughness=self.roughness)
            g = render_gbuffer(loaded, *self.res, direct_spp=int(self.sweep.gbuffer.get("direct_spp", 32)),
                               albedo_spp=int(self.sweep.gbuffer.get("albedo_spp", 32)))
            gbuffer_s = time.perf_counter() - t0
            t1 = time.perf_counter()
            rp = ReferenceParams(**{k: v for k, v in self.sweep.reference.items()})
            ref, cached = get_reference(loaded, g, rp, cache_dir=self.cache_dir)
            masks = standard_masks(ref.glossy, ref.onscreen)
            from .trace import composite_base
            self._made = dict(gbuffer=g, reference=ref, masks=masks, base=composite_base(g), gbuffer_s=gbuffer_s,
                              reference_s=time.perf_counter() - t1, reference_cached=cached)
        return self._made


def run_sweep(sweep: Sweep, outdir: str | Path, cache_dir=None, progress: bool = True,
              limit: int | None = None) -> Path:
    """Run every configuration that has no row file yet, then (re)build the table.

    `limit` stops after that many new configurations (used by tests). Returns the Parquet path.
    """
    from tqdm import tqdm
    from .metrics import evaluate
    from .trace import TraceParams, timed_frames
    out = Path(outdir)
    rows_dir = out / "rows"
    rows_dir.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "config.toml", sweep.path.read_text())
    done = {p.stem for p in rows_dir.glob("*.json")}
    todo = [c for c in sweep.configs if c.config_id not in done]
    version = code_version()
    groups: dict[tuple, _Group] = {}
    bar = tqdm(todo, desc=f"sweep {sweep.name}", unit="config", disable=not progress,
               initial=0, total=len(todo))
    new = 0
    for c in bar:
        if limit is not None and new >= limit:
            break
        bar.set_postfix_str(f"{Path(c.scene).stem} a={c.roughness} {c.filter}/{c.cone_mapping}")
        grp = groups.setdefault(c.group, _Group(sweep, c.scene, c.roughness, c.res, cache_dir))
        made = grp.get()
        g, ref = made["gbuffer"], made["reference"]
        params = TraceParams(filter=c.filter, cone_mapping=c.cone_mapping, **dict(c.quality))
        share_key = (c.filter, dict(c.quality).get("levels"))
        pref, pref_s, built = grp.prefilter(*share_key, [
            TraceParams(filter=o.filter, cone_mapping=o.cone_mapping, **dict(o.quality)) for o in todo
            if o.group == c.group and (o.filter, dict(o.quality).get("levels")) == share_key])
        t0 = time.perf_counter()
        result, first, warm = timed_frames(g, params, prefiltered=pref, warm=1)
        wall = time.perf_counter() - t0
        masks = {m: made["masks"][m] for m in sweep.masks if m in made["masks"]}
        rows = evaluate(result.reflection, ref.radiance, masks, sweep.metrics, variance=ref.variance,
                        base=made["base"])
        base = {
            "sweep": sweep.name, "config_id": c.config_id, "scene": Path(c.scene).stem if os.sep in c.scene else c.scene,
            "roughness": float("nan") if c.roughness is None else c.roughness,
            "width": c.res[0], "height": c.res[1], "filter": c.filter, "cone_mapping": c.cone_mapping,
            **{k: v for k, v in asdict(params).items() if k in QUALITY_KEYS},
            "levels_built": result.levels, "traced_pixels": int(result.traced.sum()),
            "hit_pixels": int(result.hit.sum()),
            "gbuffer_s": made["gbuffer_s"], "reference_s": made["reference_s"],
            "reference_cached": made["reference_cached"], "trace_wall_s": wall,
            # the warm frame's timings; the first call (recording, compile) apart
            **{k: float(v) for k, v in warm.items()},
            "first_call_wall_s": first["wall_s"], "first_call_compile_s": first["compile_s"],
            # one pre-filter per (group, filter, levels): its build is charged to its first user
            "prefilter_s": pref_s if built else 0.0, "prefilter_shared": not built,
            "levels_needed": result.levels_needed, "levels_full": result.levels_full,
            "reference_spp": ref.info.get("spp"), "reference_rel_error": ref.info.get("noise_level"),
            "code_version": version, "mitsuba": ref.info.get("mitsuba"), "variant": ref.info.get("variant"),
        }
        made["gbuffer_s"] = 0.0      # charged once, to the group's first configuration
        made["reference_s"] = 0.0
        payload = [{**base, **{k: v for k, v in r.to_dict().items() if k != "parameters"},
                    "metric_parameters": json.dumps(r.parameters, default=str)} for r in rows]
        write_text_atomic(rows_dir / f"{c.config_id}.json", json.dumps(payload, default=_json_default))
        new += 1
    bar.close()
    return build_table(out, sweep)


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
    done = {p.stem for p in (Path(outdir) / "rows").glob("*.json")}
    return sum(c.config_id in done for c in sweep.configs), len(sweep.configs)
