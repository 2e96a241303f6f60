"""A path's scores: still metrics per frame and temporal ones per frame pair, for one TraceParams
(`score_path`) or several filters (`render_path`)."""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .spec import PathParams, PathSpec, PreparedPath, prepare_path

from ..measure.metrics import TEMPORAL_METRIC_RECORDS, TEMPORAL_METRICS  # noqa: F401  (the records)


@dataclass
class PathScore:
    """One TraceParams on a prepared path: each frame's `pipeline.Score`, the per-frame still
    rows and the per-pair temporal rows, the reflections (HxWx3 per frame) and the per-pair
    temporal-error maps."""
    params: object
    scores: list
    still: list                 # {frame, mask, metric, value, noise_floor}
    temporal: list              # {frame, mask, error, error_second, floor, flip, flip_floor, flicker, ref_change, pixels}
    reflections: list
    error_maps: list            # [None, HxW |dS - dR|^2 / (R^2 + eps) mean over RGB, ...]

    def rows(self) -> list[dict]:
        """The path's tidy rows, one per (metric, mask): a still metric's mean over frames
        (`value`, with `value_p95`, `value_max` and the mean noise floor), and the temporal
        metrics' means over frame pairs (`temporal-relmse` and `temporal-flip` with their
        floors, `flicker` with the reference's own change as `ref_change`; `temporal-relmse` also
        against the second reference's change as `value_second_ref`, NaN without one)."""
        from ..measure.metrics import HIGHER_IS_BETTER
        from ..measure.temporal import path_summary
        out = []
        keys = list(dict.fromkeys((r["metric"], r["mask"]) for r in self.still))
        for m, mk in keys:
            rs = [r for r in self.still if r["metric"] == m and r["mask"] == mk]
            s = path_summary([r["value"] for r in rs])
            floors = [r["noise_floor"] for r in rs if r["noise_floor"] is not None]
            out.append(_row(m, mk, s["mean"], s, _nanmean(floors) if floors else None,
                            _nanmean([r["pixels"] for r in rs]), m in HIGHER_IS_BETTER))
        for mk in dict.fromkeys(r["mask"] for r in self.temporal):
            rs = [r for r in self.temporal if r["mask"] == mk]
            px = _nanmean([r["pixels"] for r in rs])
            for t in TEMPORAL_METRIC_RECORDS:
                s = path_summary([r[t.value] for r in rs])
                floor = None if t.floor is None else _nanmean([r[t.floor] for r in rs])
                row = _row(t.name, mk, s["mean"], s, floor, px, t.higher_is_better)
                for col, key in t.extra:       # e.g. against the second reference (floor 'seeds'; else NaN)
                    row[col] = _nanmean([r.get(key) for r in rs])
                out.append(row)
        return out


def _nanmean(values) -> float:
    a = np.asarray([v for v in values if v is not None], np.float64)
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else float("nan")


def _row(metric, mask, value, s, floor, pixels, higher) -> dict:
    below = (floor is not None and np.isfinite(value) and np.isfinite(floor)
             and (value >= floor if higher else value <= floor))
    return {"metric": metric, "mask": mask, "value": float(value), "value_p95": s["p95"], "value_max": s["max"],
            "pixels": float(pixels), "noise_floor": floor, "higher_is_better": higher, "below_noise": bool(below),
            "parameters": {}}


def score_path(prepared: PreparedPath, params, metrics=("relmse", "flip-hdr"), masks=("glossy", "discontinuity"),
               warm: int = 0) -> PathScore:
    """Trace every frame of `prepared` with `params` (`pipeline.score`: first call plus `warm`
    timed calls) and score it per frame and per frame pair (module doc)."""
    from ..measure.metrics import RELMSE_EPS, flip_map
    from ..pipeline import score
    from ..measure.temporal import temporal_score, warp
    scores, still, temporal, refl, maps = [], [], [], [], []
    for k, fr in enumerate(prepared.frames):
        s = score(fr, params, metrics=metrics, masks=masks, warm=warm)
        scores.append(s)
        img = s.result.reflection.astype(np.float64)
        refl.append(img)
        for r in s.rows:
            still.append({"frame": k, "mask": r.mask, "metric": r.metric, "value": r.value,
                          "noise_floor": r.noise_floor, "pixels": r.pixels})
        if k == 0:
            maps.append(None)
            continue
        prev, rp = prepared.frames[k - 1], prepared.reprojections[k]
        R, Rp = fr.reference.radiance, prev.reference.radiance
        moved = warp(refl[k - 1], rp)
        d_s = img - moved
        d_r = R - warp(Rp, rp)
        maps.append(np.where(rp.valid, np.mean((d_s - d_r) ** 2 / (np.asarray(R, np.float64) ** 2 + RELMSE_EPS),
                                               axis=-1), np.nan))
        followed = np.maximum(moved + d_r, 0.0)   # the frame had SSCT changed as the reference
        fmap = None                               # HDR-FLIP map of the pair, once for every mask
        for mk in masks:
            mask = fr.masks.get(mk)
            if mask is None:
                continue
            t = temporal_score(img, refl[k - 1], R, Rp, fr.reference.variance, prev.reference.variance, rp, mask)
            m = np.asarray(mask, bool) & rp.valid
            if m.any() and fmap is None:
                fmap = flip_map(fr.base + img, fr.base + followed)
            flip = float(fmap[m].mean()) if m.any() else float("nan")
            floor, flip_floor, error2 = t.floor, float("nan"), float("nan")
            if prepared.second is not None:
                floor, flip_floor = prepared.seeds_floor(k, mk, d_r)
                s2, s2p = prepared.second[k], prepared.second[k - 1]
                error2 = temporal_score(img, refl[k - 1], s2.radiance, s2p.radiance, s2.variance, s2p.variance,
                                        rp, mask).error
            temporal.append({"frame": k, "mask": mk, "error": t.error, "error_second": error2, "floor": floor,
                             "flip": flip, "flip_floor": flip_floor, "flicker": t.flicker,
                             "ref_change": t.ref_change, "pixels": t.pixels})
    return PathScore(params, scores, still, temporal, refl, maps)


@dataclass
class PathResult:
    """`render_path`'s output: the prepared path and each filter's PathScore."""
    path: PathParams
    prepared: PreparedPath
    scores: dict                # filter -> PathScore

    @property
    def still(self) -> list:
        return [{"filter": f, **{k: r[k] for k in ("frame", "mask", "metric", "value")}}
                for f, s in self.scores.items() for r in s.still]

    @property
    def temporal(self) -> list:
        return [{"filter": f, **r} for f, s in self.scores.items() for r in s.temporal]

    def summary(self) -> dict:
        """filter -> mask -> metric -> {mean, p95, max, noise_floor; flicker: ref_change;
        temporal-relmse: second_ref} (the rows of PathScore)."""
        out = {}
        for f, s in self.scores.items():
            for r in s.rows():
                out.setdefault(f, {}).setdefault(r["mask"], {})[r["metric"]] = {
                    "mean": r["value"], "p95": r["value_p95"], "max": r["value_max"], "noise_floor": r["noise_floor"],
                    **({"ref_change": r["ref_change"]} if "ref_change" in r else {}),
                    **({"second_ref": r["value_second_ref"]} if "value_second_ref" in r else {})}
        return out


def render_path(spec, path: PathParams, params, filters=("mip", "gaussian"), cache_dir=None,
                variant: str | None = None, progress=None, masks=("glossy", "discontinuity")) -> PathResult:
    """Prepare the path of `spec` (frame 0's FrameSpec) and score `params` with each of
    `filters` on it (module doc)."""
    from ..preflight import check_spec
    path.validate()
    check_spec(spec, filters=tuple(filters), path=path)
    params = params.validate()
    prepared = prepare_path(PathSpec(spec, path), cache_dir=cache_dir, variant=variant, progress=progress,
                            with_probe=params.fallback == "probe")
    scores = {f: score_path(prepared, replace(params, filter=f), masks=masks) for f in filters}
    return PathResult(path, prepared, scores)
