"""A path's animation (reference and methods side by side, their temporal-error maps) and its
per-frame curves."""
from __future__ import annotations

import numpy as np

from .score import PathScore
from .spec import PreparedPath

ERROR_MAP_MAX = 0.1     # the temporal-error maps' colour scale: |dS - dR|^2 / (R^2 + eps), 0 .. this


def animation_frames(prepared: PreparedPath, columns: list, exposure: float = 0.0) -> list:
    """Per frame from frame 1 (the first with a frame pair) an RGB uint8 image: one column per
    PathScore of `columns`, its composite above its temporal-error map of the pair ending there
    (viridis, 0 .. ERROR_MAP_MAX; black where disoccluded), then the reference's composite above
    black."""
    from matplotlib import colormaps

    from ..measure.metrics import tonemap
    cmap = colormaps["viridis"]
    out = []
    for k, fr in enumerate(prepared.frames):
        if k == 0:
            continue
        tops, bottoms = [], []
        for s in columns:
            tops.append(tonemap(fr.base + s.reflections[k], exposure))
            e = s.error_maps[k]
            rgb = cmap(np.clip(np.nan_to_num(e, nan=0.0) / ERROR_MAP_MAX, 0, 1))[..., :3]
            bottoms.append(np.where(np.isfinite(e)[..., None], rgb, 0.0))
        tops.append(tonemap(fr.base + fr.reference.radiance, exposure))
        bottoms.append(np.zeros_like(tops[-1]))
        img = np.concatenate([np.concatenate(tops, axis=1), np.concatenate(bottoms, axis=1)], axis=0)
        out.append((np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8))
    return out


def webp_bytes(images: list, ms_per_frame: int = 125, quality: int = 80) -> bytes:
    """An animated WebP (Pillow, lossy at `quality`, looping) of RGB uint8 frames."""
    import io

    from PIL import Image
    frames = [Image.fromarray(a) for a in images]
    buf = io.BytesIO()
    frames[0].save(buf, save_all=True, append_images=frames[1:], duration=ms_per_frame, loop=0,
                   quality=quality, method=4, format="WEBP")
    return buf.getvalue()


def _curves() -> list[tuple[str, str]]:
    """(curve name, pair key) of every temporal metric (`metrics.TEMPORAL_METRIC_RECORDS`): its
    value, and the first metric's noise floor as '<name> floor'."""
    from ..measure.metrics import TEMPORAL_METRIC_RECORDS
    out = []
    for i, t in enumerate(TEMPORAL_METRIC_RECORDS):
        out.append((t.name, t.value))
        if i == 0 and t.floor:
            out.append((f"{t.name} floor", t.floor))
    return out


def series(score: PathScore) -> dict:
    """The per-frame curves of a PathScore: mask -> metric -> [value per frame] (temporal ones
    from frame 1, NaN at frame 0), with the temporal floors."""
    n = len(score.reflections)
    out: dict = {}
    for r in score.still:
        out.setdefault(r["mask"], {}).setdefault(r["metric"], [float("nan")] * n)[r["frame"]] = r["value"]
    for r in score.temporal:
        d = out.setdefault(r["mask"], {})
        for name, key in _curves():
            d.setdefault(name, [float("nan")] * n)[r["frame"]] = r[key]
    return out
