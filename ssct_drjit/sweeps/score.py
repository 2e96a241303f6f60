"""Scoring one configuration on its prepared frame or path: the tidy rows (`config_rows`), the
error budget's columns with R2 shared by a frame's configurations (`budget_columns`), a path's
video and curves."""
from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from ..base.timing import load_1min
from ..preflight import cpu_model
from ..reference import status as reference_status

from .axes import row_columns
from .config import Config, QUALITY_KEYS
from .rows import _json_default
from .units import config_params


def config_rows(sweep_name: str, c: Config, frame, s, version: str, charge_frame: bool) -> list[dict]:
    """The tidy rows of one scored configuration (`s`: pipeline.Score). The frame's GBuffer and
    reference times are charged to one configuration of the group (`charge_frame`)."""
    base = _base_row(sweep_name, c, frame, s, version, charge_frame)
    return [{**base, **{k: v for k, v in r.to_dict().items() if k != "parameters"},
             "metric_parameters": json.dumps(r.parameters, default=str)} for r in s.rows]


def _base_row(sweep_name: str, c: Config, frame, s, version: str, charge_frame: bool) -> dict:
    """The columns every row of a configuration shares (config_rows)."""
    params, result, warm, first = s.params, s.result, s.warm, s.first
    ref = frame.reference
    return {
        "sweep": sweep_name, "config_id": c.config_id, **row_columns(c.axis_values()),
        **{k: v for k, v in asdict(params).items() if k in QUALITY_KEYS},
        "levels_built": result.levels, "traced_pixels": int(result.traced.sum()),
        "hit_pixels": int(result.hit.sum()),
        "gbuffer_s": frame.gbuffer_s if charge_frame else 0.0,
        "reference_s": frame.reference_s if charge_frame else 0.0,
        "reference_cached": frame.reference_cached, "trace_wall_s": s.wall_s, "score_s": s.score_s,
        "probe_s": frame.probe_s if charge_frame else 0.0, "probe_prefilter_s": s.probe_prefilter_s,
        # the warm frame's timings; the first call (recording, compile) apart
        **{k: float(v) for k, v in warm.items()},
        "host_s": float(warm["wall_s"] - warm["kernel_exec_s"]) if warm else float("nan"),   # wall_s = kernels + host
        "first_call_wall_s": first["wall_s"], "first_call_compile_s": first["compile_s"],
        # one pre-filter per (frame, filter, levels): its build is charged to its first user
        "prefilter_s": s.prefilter_s, "prefilter_shared": s.prefilter_shared,
        "levels_needed": result.levels_needed, "levels_full": result.levels_full,
        "reference_spp": ref.info.get("spp"), "reference_rel_error": ref.info.get("noise_level"),
        **reference_status.row_columns(reference_status.status(ref.info)),   # a path's: all its frames' (score_path_config)
        "code_version": version, "mitsuba": ref.info.get("mitsuba"), "variant": ref.info.get("variant"),
        # the machine the timings are of: its CPU and 1-minute load average when scored
        "cpu": cpu_model(), "load_1m": load_1min(),
    }


_EXACT: dict = {}      # (GBuffer content key, glossy mask's, R2 parameters) -> budget.Exact of this process (continued as needed)
EXACT_KEPT = 4         # the most R2s a process keeps (oldest out first)


def budget_columns(frame, params, result) -> dict[str, dict]:
    """mask -> the error budget's columns of one configuration (budget.py): `budget_<part>_relmse`
    and `budget_<part>_energy` for every part and the total, `budget_cone_vs_exact_<metric>` (R3
    against R2), R2's rays and whether it is converged
    for this configuration's cone part. R2 is made once per frame and march settings
    (`budget.frame_exact`), the same in every process and order."""
    from ..measure import budget as B
    from ..measure.metrics import relmse_se
    from ..pipeline import shared_prefilter
    cone = B.cone_rung(frame.gbuffer, params, prefiltered=shared_prefilter(frame, params)[0])
    glossy = np.ascontiguousarray(frame.masks["glossy"])
    key = (frame.gbuffer.content_key(), hashlib.blake2b(glossy.data, digest_size=16).hexdigest(), glossy.shape,
           tuple(sorted(B.exact_params(params).to_dict().items())))
    if key not in _EXACT:
        _EXACT[key] = B.frame_exact(frame.gbuffer, params, frame.masks["glossy"])
        while len(_EXACT) > EXACT_KEPT:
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
    ref = frame.reference
    for mask, cols in out.items():
        m = frame.masks[mask]
        cols.update(budget_exact_rays=ex.rays, budget_exact_converged=b.info["exact_converged"],
                    budget_exact_noise_floor=b.info["exact_noise_floor"],
                    # standard errors from the references' noise: of relMSE(R3, R0) and relMSE(R4, R0)
                    # (a frame's configurations share R2 and R0, so the cone part's and the total's
                    # difference between two of them has the difference of these relMSEs), and of
                    # relMSE(R3, R2) from R2's noise
                    budget_cone_relmse_se=relmse_se(cone, ref.radiance, ref.variance, m),
                    budget_total_relmse_se=relmse_se(result.reflection, ref.radiance, ref.variance, m),
                    budget_cone_vs_exact_relmse_se=relmse_se(cone, ex.radiance, ex.variance, m))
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

    from ..pipeline import score
    if frame.is_path:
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

    from ..paths import animation_frames, series, webp_bytes
    from ..paths import score_path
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
