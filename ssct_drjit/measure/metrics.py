"""Error metrics: one registry, one dispatcher, tidy rows.

Every metric takes linear HDR RGB images (HxWx3, test and reference) and a boolean mask
(HxW) and returns a `MetricRow`. Metrics that need a display image tonemap both images the
same way (`tonemap`: exposure, clip to [0,1], sRGB transfer). Lower is better for all but
PSNR and SSIM (`higher_is_better`).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np

from ..base.errors import SSCTError
from ..base.srgb import srgb_encode

RELMSE_EPS = 1e-2          # relMSE = mean((t - r)^2 / (r^2 + eps)), eps in radiance^2 units
SMAPE_EPS = 1e-3           # SMAPE = mean(|t - r| / (|t| + |r| + eps))
PSNR_PEAK = 1.0            # PSNR on the tonemapped image, peak 1


@dataclass
class MetricRow:
    metric: str
    mask: str
    value: float
    pixels: int
    noise_floor: float | None = None      # the reference's own expected error for this metric
    parameters: dict = field(default_factory=dict)
    higher_is_better: bool = False
    se: float | None = None               # the value's standard error from the reference's noise (`Metric.se`)

    @property
    def below_noise(self) -> bool:
        """True when the error cannot be told from the reference's noise."""
        if self.noise_floor is None or not math.isfinite(self.value):
            return False
        return self.value >= self.noise_floor if self.higher_is_better else self.value <= self.noise_floor

    def to_dict(self) -> dict:
        d = asdict(self)
        d["below_noise"] = self.below_noise
        return d


def tonemap(rgb: np.ndarray, exposure: float = 0.0) -> np.ndarray:
    """Linear RGB -> display sRGB in [0,1]: scale by 2^exposure, clip, sRGB OETF."""
    return srgb_encode(np.clip(np.asarray(rgb, dtype=np.float64) * 2.0 ** exposure, 0.0, 1.0))


def _check(test, ref, mask, name):
    test = np.asarray(test, dtype=np.float64)
    ref = np.asarray(ref, dtype=np.float64)
    if test.shape != ref.shape or test.ndim != 3 or test.shape[-1] != 3:
        raise SSCTError(f"{name}: test {test.shape} and reference {ref.shape} must both be HxWx3")
    mask = np.ones(test.shape[:2], bool) if mask is None else np.asarray(mask, bool)
    if mask.shape != test.shape[:2]:
        raise SSCTError(f"{name}: mask {mask.shape} does not match the images {test.shape[:2]}")
    for label, a in (("test", test), ("reference", ref)):
        bad = int((~np.isfinite(a)).any(-1).sum())
        if bad:
            raise SSCTError(f"{name}: the {label} image has {bad} NaN/Inf pixel(s)")
    return test, ref, mask


def _masked_mean(per_pixel: np.ndarray, mask: np.ndarray) -> float:
    return float(per_pixel[mask].mean()) if mask.any() else float("nan")


# Every metric is a per-pixel map of the whole image (HxW) and its reduction over a mask. The
# map does not depend on the mask, so `evaluate` computes it once for all masks, and a noise
# floor's map once per reference (`floor_maps`). Maps take checked float64 images.
def _se(t, r):
    return ((t - r) ** 2).mean(-1)


def _rel_se(t, r):
    return ((t - r) ** 2 / (r ** 2 + RELMSE_EPS)).mean(-1)


def relmse_se(test, ref, variance, mask=None) -> float:
    """The standard error of relMSE(test, ref) over `mask` that the reference's own noise gives
    (`variance`: its per-pixel, per-channel variance of the mean): first order, each pixel's
    term differentiated in the reference, pixels and channels independent. Two images scored
    on one reference: the standard error of their relMSEs' difference is at most the sum of
    theirs (the errors share the reference's noise, so their covariance is at most the product)."""
    t, r = np.asarray(test, np.float64), np.asarray(ref, np.float64)
    v = np.nan_to_num(np.maximum(np.asarray(variance, np.float64), 0.0))
    m = np.ones(t.shape[:2], bool) if mask is None else np.asarray(mask, bool)
    if not m.any():
        return float("nan")
    d = r ** 2 + RELMSE_EPS
    g = (-2.0 * (t - r) / d - 2.0 * r * (t - r) ** 2 / d ** 2) / t.shape[-1]   # d/dr of the channel mean
    return float(np.sqrt((g[m] ** 2 * v[m]).sum()) / m.sum())


def _smape_map(t, r):
    return (np.abs(t - r) / (np.abs(t) + np.abs(r) + SMAPE_EPS)).mean(-1)


def _psnr_reduce(se, m):
    mse = _masked_mean(se, m)
    return float("inf") if mse == 0 else 10 * math.log10(PSNR_PEAK ** 2 / mse)


def _ssim_map(t, r, exposure=0.0):
    """SSIM map (scikit-image, 7x7 window, mean over channels) of the tonemapped images."""
    from skimage.metrics import structural_similarity
    tt, rr = tonemap(t, exposure), tonemap(r, exposure)
    win = min(7, *[s if s % 2 else s - 1 for s in t.shape[:2]])
    if win < 3:
        raise SSCTError(f"ssim: image {t.shape[1]}x{t.shape[0]} is smaller than a 3x3 window")
    _, smap = structural_similarity(rr, tt, data_range=1.0, channel_axis=-1, full=True, win_size=win)
    return smap.mean(-1), {"exposure": exposure, "win_size": win, "on": "tonemapped sRGB"}


def _flip_map(t, r, mode, exposure=0.0, ppd=67.0):
    import flip_evaluator
    if mode == "HDR":
        t, r = np.maximum(t, 0), np.maximum(r, 0)   # FLIP requires nonnegative HDR input
        a, b = r.astype(np.float32), t.astype(np.float32)
    else:
        a, b = tonemap(r, exposure).astype(np.float32), tonemap(t, exposure).astype(np.float32)
    if min(t.shape[:2]) < 1:
        raise SSCTError(f"flip-{mode.lower()}: empty image")
    # flip_evaluator calls sys.exit on bad arguments: everything was validated above
    fmap, _, params = flip_evaluator.evaluate(np.ascontiguousarray(a), np.ascontiguousarray(b), mode,
                                              inputsRGB=mode == "LDR", applyMagma=False,
                                              computeMeanError=False, parameters={"ppd": ppd})
    fmap = np.asarray(fmap, dtype=np.float64)
    fmap = fmap[..., 0] if fmap.ndim == 3 else fmap
    params = {k: (float(v) if isinstance(v, (int, float, np.floating)) else v) for k, v in params.items()}
    if mode == "LDR":   # exposure range and tonemapper are HDR-FLIP's; LDR-FLIP only uses ppd
        params = {"ppd": params.get("ppd", ppd), "exposure": exposure, "tonemapper": "sRGB clip"}
    return fmap, params


def _ciede2000_map(t, r, exposure=0.0):
    """CIEDE2000 (colour-science) between the tonemapped sRGB images."""
    import colour
    lab = [colour.XYZ_to_Lab(colour.sRGB_to_XYZ(tonemap(x, exposure))) for x in (t, r)]
    return np.asarray(colour.delta_E(lab[0], lab[1], method="CIE 2000")), {
        "exposure": exposure, "on": "tonemapped sRGB", "illuminant": "D65"}


@dataclass(frozen=True)
class Metric:
    """One metric, declared once: `pixel_map(test, ref, **kwargs) -> (HxW map, parameters)`,
    `reduce(map, mask) -> value`, `floor(ref, variance, mask)` where its noise floor has a
    closed form (else `noise_floor` scores a re-noised reference); which way is better;
    `perceptual`: it judges what a viewer sees (with a base image: the composites); `default`:
    its place among the metrics commands score by default (`DEFAULT_METRICS`), None = not one.
    Adding a metric is adding one record to `METRIC_RECORDS`."""
    name: str
    pixel_map: Callable
    reduce: Callable = _masked_mean
    floor: Callable | None = None
    se: Callable | None = None            # (test, ref, variance, mask) -> the value's standard error
    higher_is_better: bool = False
    perceptual: bool = False
    headline: bool = False
    default: int | None = None
    help: str = ""

    def __call__(self, test, ref, mask=None, variance=None, **kwargs):
        """(value over the mask, closed-form noise floor or None, parameters)."""
        t, r, m = _check(test, ref, mask, self.name)
        pmap, params = self.pixel_map(t, r, **kwargs)
        floor = None if variance is None or self.floor is None else self.floor(r, variance, m)
        return self.reduce(pmap, m), floor, params


METRIC_RECORDS = (
    Metric("rmse", lambda t, r, **_: (_se(t, r), {}),
           lambda se, m: math.sqrt(_masked_mean(se, m)),
           lambda r, var, m: math.sqrt(_masked_mean(np.asarray(var).mean(-1), m)), default=7,
           help="root mean squared error of the linear radiance"),
    Metric("relmse", lambda t, r, **_: (_rel_se(t, r), {"eps": RELMSE_EPS}),
           floor=lambda r, var, m: _masked_mean((np.asarray(var) / (r ** 2 + RELMSE_EPS)).mean(-1), m),
           se=relmse_se, headline=True, default=0, help="relative MSE, mean((t - r)^2 / (r^2 + eps))"),
    Metric("smape", lambda t, r, **_: (_smape_map(t, r), {"eps": SMAPE_EPS}), default=5,
           help="symmetric mean absolute percentage error"),
    Metric("psnr", lambda t, r, exposure=0.0, **_: (
        _se(tonemap(t, exposure), tonemap(r, exposure)),
        {"exposure": exposure, "peak": PSNR_PEAK, "on": "tonemapped sRGB"}), _psnr_reduce,
        higher_is_better=True, perceptual=True, default=3, help="PSNR of the tonemapped images, peak 1"),
    Metric("ssim", lambda t, r, exposure=0.0, **_: _ssim_map(t, r, exposure), higher_is_better=True,
           perceptual=True, default=4, help="mean SSIM (scikit-image, 7x7 window, per channel), tonemapped"),
    Metric("flip-hdr", lambda t, r, ppd=67.0, **_: _flip_map(t, r, "HDR", 0.0, ppd), perceptual=True,
           headline=True, default=1, help="HDR-FLIP (NVIDIA flip-evaluator)"),
    Metric("flip-ldr", lambda t, r, exposure=0.0, ppd=67.0, **_: _flip_map(t, r, "LDR", exposure, ppd),
           perceptual=True, default=2, help="LDR-FLIP of the tonemapped images"),
    Metric("ciede2000", lambda t, r, exposure=0.0, **_: _ciede2000_map(t, r, exposure), perceptual=True,
           default=6, help="mean CIEDE2000 (colour-science) between the tonemapped sRGB images"),
)
PIXEL_METRICS: dict[str, Metric] = {m.name: m for m in METRIC_RECORDS}
METRICS: dict[str, Callable] = PIXEL_METRICS            # name -> callable record
HIGHER_IS_BETTER = {m.name for m in METRIC_RECORDS if m.higher_is_better}
PERCEPTUAL = {m.name for m in METRIC_RECORDS if m.perceptual}
# what every summary leads with: the error of the glossy contribution and what a viewer sees
# (HDR-FLIP on the composite); the CI thresholds, the error budget and the reports use these
HEADLINE_METRICS = tuple(m.name for m in METRIC_RECORDS if m.headline)
DEFAULT_METRICS = tuple(m.name for m in sorted((m for m in METRIC_RECORDS if m.default is not None),
                                               key=lambda m: m.default))



@dataclass(frozen=True)
class TemporalMetric:
    """One temporal metric of a camera path, declared once: its `name`, the key of a frame
    pair's row (`paths.PathScore.temporal`) that holds its value and its noise floor's (None:
    none), the extra columns its path row carries ((column, pair key) pairs, means over the
    pairs), which way is better, and `help`. Computed per pair by `measure.temporal`."""
    name: str
    value: str
    floor: str | None = None
    extra: tuple[tuple[str, str], ...] = ()
    higher_is_better: bool = False
    help: str = ""


TEMPORAL_METRIC_RECORDS = (
    TemporalMetric("temporal-relmse", "error", "floor", (("value_second_ref", "error_second"),),
                   help="relMSE of the method's change between frames against the reference's change"),
    TemporalMetric("temporal-flip", "flip", "flip_floor", help="HDR-FLIP of the method's change against the reference's"),
    TemporalMetric("flicker", "flicker", None, (("ref_change", "ref_change"),),
                   help="the method's own change at the reference's scale (its instability)"),
)
TEMPORAL_METRICS = tuple(m.name for m in TEMPORAL_METRIC_RECORDS)

rmse, relmse, smape, psnr, ssim = (PIXEL_METRICS[n] for n in ("rmse", "relmse", "smape", "psnr", "ssim"))
flip_hdr, flip_ldr, ciede2000 = (PIXEL_METRICS[n] for n in ("flip-hdr", "flip-ldr", "ciede2000"))


def flip_map(test, ref, mode="HDR", exposure=0.0, ppd=67.0) -> np.ndarray:
    """The HxW FLIP error map (for reports and failure artifacts)."""
    name = f"flip-{mode.lower()}"
    t, r, _ = _check(test, ref, None, name)
    return _flip_map(t, r, mode, exposure, ppd)[0]


def metric(name: str, test, ref, mask=None, mask_name: str = "all", variance=None, base=None,
           **kwargs) -> MetricRow:
    """Compute one registered metric over a mask; `variance` (HxWx3, the reference's) gives
    the noise floor.

    `base` (HxWx3, e.g. emission + direct): the perceptual metrics (PSNR, SSIM, FLIP,
    CIEDE2000) then compare the images a viewer sees, base + test against base + ref,
    while the pointwise ones (RMSE, relMSE, SMAPE) stay on test against ref. Without it a
    black surround makes HDR-FLIP judge a reflection-only image at exposures where the
    noise of nearly black pixels dominates."""
    m = np.ones(np.shape(test)[:2], bool) if mask is None else mask
    return _rows(name, test, ref, {mask_name: m}, variance, base, None, kwargs)[mask_name]


def _compared(name: str, test, ref, base):
    """(test, ref, 'composite' | 'reflection'): the images metric `name` compares."""
    if base is not None and name in PERCEPTUAL:
        base = np.asarray(base, dtype=np.float64)
        _check(base, np.asarray(ref), None, f"{name} (base image)")
        return base + np.asarray(test, dtype=np.float64), base + np.asarray(ref, dtype=np.float64), "composite"
    return test, ref, "reflection"


def _noisy(ref, variance, seed: int = 0) -> np.ndarray:
    """The reference with its own noise added again (Gaussian, its per-pixel variance, >= 0)."""
    ref = np.asarray(ref, dtype=np.float64)
    var = np.nan_to_num(np.maximum(np.asarray(variance, dtype=np.float64), 0.0))
    return np.maximum(ref + np.random.default_rng(seed).standard_normal(ref.shape) * np.sqrt(var), 0.0)


def _rows(name, test, ref, masks, variance, base, floor_maps, kwargs) -> dict:
    """{mask name: MetricRow} of one metric: its map once, reduced over every non-empty mask;
    the re-noised floor's map once, or from `floor_maps` (the caller's, for this reference)."""
    if name not in METRICS:
        raise SSCTError(f"unknown metric '{name}': choose from {', '.join(METRICS)}")
    pm, higher = PIXEL_METRICS[name], name in HIGHER_IS_BETTER
    test, ref, on = _compared(name, test, ref, base)
    masks = {k: np.asarray(m, bool) for k, m in masks.items()}
    live = {k: m for k, m in masks.items() if m.any()}
    rows = {k: MetricRow(name, k, float("nan"), 0, higher_is_better=higher) for k in masks if k not in live}
    if not live:
        return rows
    t, r, _ = _check(test, ref, None, name)
    for m in live.values():
        if m.shape != t.shape[:2]:
            raise SSCTError(f"{name}: mask {m.shape} does not match the images {t.shape[:2]}")
    pmap, params = pm.pixel_map(t, r, **kwargs)
    params = {**params, "image": on}
    fmap = None
    if variance is not None and pm.floor is None:
        key = (name, tuple(sorted(kwargs.items())))
        if floor_maps is not None and key in floor_maps:
            fmap = floor_maps[key]
        else:
            fmap = pm.pixel_map(*_check(_noisy(r, variance), r, None, name)[:2], **kwargs)[0]
            if floor_maps is not None:
                floor_maps[key] = fmap
    for k, m in live.items():
        floor = (pm.floor(r, variance, m) if pm.floor is not None else pm.reduce(fmap, m)) \
            if variance is not None else None
        se = pm.se(t, r, variance, m) if variance is not None and pm.se is not None else None
        rows[k] = MetricRow(metric=name, mask=k, value=float(pm.reduce(pmap, m)), pixels=int(m.sum()),
                            noise_floor=None if floor is None else float(floor), parameters=params,
                            higher_is_better=higher, se=se)
    return rows


def noise_floor(name: str, ref, variance, mask=None, seed: int = 0, **kwargs) -> float:
    """The metric between the reference and a copy with its own noise added again (Gaussian,
    the reference's per-pixel variance, clamped at 0): what the reference's noise alone scores.
    Metrics with a closed form (rmse, relmse) use it instead."""
    return float(METRICS[name](_noisy(ref, variance, seed), ref, mask=mask, variance=None, **kwargs)[0])


def standard_masks(glossy: np.ndarray, onscreen: np.ndarray | None = None,
                   threshold: float = 0.5) -> dict[str, np.ndarray]:
    """all / glossy / onscreen (glossy, >= threshold of the reference's secondary hits on
    screen) / offscreen (glossy, below it)."""
    glossy = np.asarray(glossy, bool)
    masks = {"all": np.ones_like(glossy), "glossy": glossy}
    if onscreen is not None:
        on = np.asarray(onscreen) >= threshold
        masks["onscreen"] = glossy & on
        masks["offscreen"] = glossy & ~on
    return masks


def evaluate(test, ref, masks: dict[str, np.ndarray] | None = None, metrics=None, variance=None,
             base=None, floor_maps: dict | None = None, **kwargs) -> list[MetricRow]:
    """Every metric over every mask (tidy rows, mask-major, as `metric` gives them). Each
    metric's per-pixel map is computed once for all masks; `floor_maps`, a dict the caller
    keeps for one (reference, variance, base), holds the re-noised floors' maps for every
    test image scored against them. Empty masks give NaN values with 0 pixels."""
    masks = masks or {"all": None}
    shape = np.shape(test)[:2]
    masks = {k: np.ones(shape, bool) if m is None else m for k, m in masks.items()}
    per = {name: _rows(name, test, ref, masks, variance, base, floor_maps, kwargs) for name in metrics or METRICS}
    return [per[name][k] for k in masks for name in per]
