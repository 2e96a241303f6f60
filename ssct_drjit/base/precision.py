"""float32 against float64: how far one trace's outputs move with the precision.

`compare(a, b)` takes two `TraceResult`s of the same GBuffer and parameters, `a` traced in
float32 and `b` in float64 (`TraceParams.precision`), and returns the figures that
bench/precision.py reports and tests/test_precision.py bounds:

    traced            pixels traced (the same in both: the traced mask is float32 host code)
    hit_diff          traced pixels whose hit flag differs
    hit_diff_share    hit_diff / traced
    both              pixels that hit in both
    max_rel, p99_rel  largest / 99th percentile over `both` of the per-pixel relative
                      reflection difference max_c |a_c - b_c| / max(|b_c|, floor)
    floor             REL_FLOOR x the largest float64 reflection of the frame (any channel)
    max_duv_px        largest hit-position difference over `both`, level-0 pixels
                      (max(|du|, |dv|); both hit positions are float32 outputs)
    steps_diff        traced pixels whose march step count differs

`b.reflection64` (the float64 reflection before its float32 cast) is compared when present,
else `b.reflection`.
"""
from __future__ import annotations

import numpy as np

REL_FLOOR = 1e-3      # relative differences are taken against max(|b|, REL_FLOOR x max radiance)


def compare(a, b, floor_share: float = REL_FLOOR) -> dict:
    """Figures of float32 result `a` against float64 result `b` (see module doc)."""
    if not np.array_equal(a.traced, b.traced):
        raise ValueError("compare: the two results traced different pixels")
    ra = a.reflection.astype(np.float64)
    rb = (b.reflection64 if b.reflection64 is not None else b.reflection).astype(np.float64)
    traced = int(a.traced.sum())
    hit_diff = int(((a.hit != b.hit) & a.traced).sum())
    both = a.hit & b.hit
    floor = floor_share * float(np.abs(rb).max(initial=0.0))
    rel = (np.abs(ra - rb) / np.maximum(np.abs(rb), max(floor, 1e-300))).max(-1)[both]
    duv = np.maximum(np.abs(a.hit_u.astype(np.float64) - b.hit_u),
                     np.abs(a.hit_v.astype(np.float64) - b.hit_v))[both]
    return {
        "traced": traced,
        "hit_diff": hit_diff,
        "hit_diff_share": hit_diff / traced if traced else 0.0,
        "both": int(both.sum()),
        "max_rel": float(rel.max(initial=0.0)),
        "p99_rel": float(np.percentile(rel, 99)) if rel.size else 0.0,
        "floor": floor,
        "max_duv_px": float(duv.max(initial=0.0)),
        "steps_diff": int(((a.steps != b.steps) & a.traced).sum()),
    }
