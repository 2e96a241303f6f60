"""The dry run: what a sweep would run, which references are cached, its memory and time
(rates from the results folder's rows, else calibration frames)."""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

from .config import Config, Sweep
from .rows import plan, status
from .score import score_config
from .units import frame_spec, still_spec


def _reference_cached(specs, cache_dir, variant=None) -> dict:
    """FrameSpec -> is its reference in the cache (the key `reference.cache_key` computes from the
    scene's hash, overrides, camera and parameters), each scene loaded once."""
    from ..base import keys
    from ..gbuffer import scene_camera
    from ..reference import reference_key
    from ..scenes import load_scene
    from ..scenes.loading import roughness_overrides
    loaded, out = {}, {}
    from ..scenes import BUILTIN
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
        if key != "reference_s":
            return int(n)
        from ..paths import PathParams
        return int(n) * PathParams(floor=r.get("path_floor") or "seeds").references_per_frame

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

    from ..pipeline import prepare_frame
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
        if full.is_path:                 # a path: a short one of the same motion, per frame
            from ..paths import PathSpec, prepare_path
            n = CALIBRATION_PATH_FRAMES
            small = PathSpec(replace(full.frame, res=res), replace(full.path, frames=n))
            frame = prepare_path(small, cache_dir=scratch.name, variant=variant)
            refs = n * small.references_per_frame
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
    from ..preflight import memory_estimate
    todo = plan(sweep, outdir)
    done, total = status(sweep, outdir)
    specs = list(dict.fromkeys(frame_spec(sweep, c) for c, _ in todo))
    # a path's frames: its frame count of GBuffers and traces, twice the references with floor 'seeds'
    frames = {s: s.frames for s in specs}
    refs_per = {s: s.frames * s.references_per_frame for s in specs}
    paths = any(s.is_path for s in specs)
    lines = [f"sweep {sweep.name}: {total} configurations, {done} done in {outdir}, "
             f"{len(todo)} to run on {len(specs)} " + ("paths" if paths else "frames")
             + (f" ({sum(frames.values())} frames)" if paths else "")]
    if not todo:
        return "\n".join(lines)
    cached = _reference_cached([still_spec(s) for s in specs], cache_dir, variant)
    cached = {s: cached[still_spec(s)] for s in specs}       # a path: its first frame's (rendered with the rest)
    lines.append(f"references: {sum(refs_per[s] for s in specs if cached[s])} of {sum(refs_per.values())} cached"
                 + (" (a path counted as cached when its first frame is)" if paths else ""))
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
    from ..preflight import path_held_bytes

    def held(s):                  # a path keeps its other frames while it traces
        if not s.is_path:
            return 0.0
        return path_held_bytes(s.still.res, s.frames, s.still.gbuffer.layers, s.references_per_frame)
    peak = max((max(memory_estimate(still_spec(s).res, tuple({c.filter for c, _ in todo}), still_spec(s).gbuffer.layers,
                                    still_spec(s).reference.spp_batch).values()) + held(s) for s in specs), default=0)
    lines.append(f"memory: ~{peak / 1024 ** 3:.1f} GiB at the largest frame's peak stage"
                 + (" (a path's other frames included)" if paths else ""))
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
