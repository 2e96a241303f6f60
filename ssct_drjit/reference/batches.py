"""The reference's sample batches: the batch sampler, per-pixel moments of batch means and the
adaptive allocation of batches to pixels (numpy; Mitsuba only in `batch_sampler`)."""
from __future__ import annotations

import numpy as np

from .params import ReferenceParams

LAUNCH_BATCHES_MIN = 1024       # pixel-batches a later adaptive round launches at least (launch efficiency)
LAUNCH_SAMPLES_MAX = 1 << 23    # samples of one Mitsuba launch at most (memory); a round splits above it


def batch_sampler(params: ReferenceParams):
    """The Mitsuba sampler of one batch (`params.sampler`), or 'independent' where the
    low-discrepancy one would round spp_batch (it needs a power of 4): (sampler, its name)."""
    import mitsuba as mi
    name = params.sampler
    if name == "ldsampler" and not _power_of_4(params.spp_batch):
        name = "independent"
    sampler = mi.load_dict({"type": name, "sample_count": params.spp_batch})
    sampler.set_samples_per_wavefront(params.spp_batch)    # a pixel's batch is one scrambled sequence
    return sampler, name


def _power_of_4(n: int) -> bool:
    return n >= 1 and (n & (n - 1)) == 0 and (n.bit_length() - 1) % 2 == 0


class _Moments:
    """Per-pixel count, sum and sum of squares of batch means (each shifted by the pixel's
    first-round mean, so the variance does not cancel in float64)."""

    def __init__(self, n: int, channels: int = 3):
        self.count = np.zeros(n)
        self.shift = None
        self.sum = np.zeros((n, channels))
        self.sum2 = np.zeros((n, channels))

    def add(self, idx, x):
        """Batch means `x` (m x C) of pixels `idx` (m, repeats allowed; the first call covers all)."""
        if self.shift is None:
            cnt = np.bincount(idx, minlength=len(self.count))
            self.shift = _scatter_sum(idx, x, len(self.count)) / np.maximum(cnt, 1)[:, None]
        d = x - self.shift[idx]
        self.count += np.bincount(idx, minlength=len(self.count))
        self.sum += _scatter_sum(idx, d, len(self.count))
        self.sum2 += _scatter_sum(idx, d * d, len(self.count))

    def mean(self):
        return self.shift + self.sum / self.count[:, None]

    def batch_variance(self):
        """Variance of one batch mean (unbiased, ddof 1), per pixel and channel."""
        n = self.count[:, None]
        return np.maximum(self.sum2 - self.sum ** 2 / n, 0.0) / np.maximum(n - 1, 1)

    def variance_of_mean(self):
        return self.batch_variance() / self.count[:, None]


def _scatter_sum(idx, x, n):
    return np.stack([np.bincount(idx, weights=x[:, c], minlength=n) for c in range(x.shape[1])], -1)


def _neighbour_mean(values, pixels, H, W, radius: int = 1):
    """Mean of `values` (one per glossy pixel) over each pixel's glossy neighbours within
    `radius` (the pixel itself left out; the mean over all pixels where it has none). What the
    allocation reads: a pixel's batch count does not depend on its own batches (but through the
    image's mean and noise level, 1/N of them), so its mean and variance of the mean stay those
    of a fixed number of independent batches (a pixel that
    chose by its own spread would stop early where it drew no outlier, and bias its mean low:
    measured -0.3% at a 5% target on veach-plates)."""
    img, cnt = np.zeros(H * W), np.zeros(H * W)
    img[pixels], cnt[pixels] = values, 1.0
    pi, pc = np.pad(img.reshape(H, W), radius), np.pad(cnt.reshape(H, W), radius)
    si, sc = np.zeros((H, W)), np.zeros((H, W))
    for dy in range(2 * radius + 1):
        for dx in range(2 * radius + 1):
            si += pi[dy:dy + H, dx:dx + W]
            sc += pc[dy:dy + H, dx:dx + W]
    si, sc = si.ravel()[pixels] - values, sc.ravel()[pixels] - 1.0
    return np.where(sc > 0, si / np.maximum(sc, 1.0), float(np.mean(values)))


def plan_batches(batches, batch_var, target_var_sum, max_batches: int, min_launch: int = LAUNCH_BATCHES_MIN):
    """Batches to add per pixel this round: toward n_i proportional to sigma_i (the allocation
    that minimises the summed variance of the means, sum_i sigma_i^2 / n_i, per sample) scaled
    so the sum reaches `target_var_sum`, at most doubling a pixel per round (its variance is
    re-estimated before it grows further); topped up to `min_launch` batches with the pixels of
    largest marginal gain sigma_i^2 / (n_i (n_i + 1)). `batch_var` is the allocation's variance
    of one batch mean per pixel (its neighbours', `_neighbour_mean`)."""
    sigma = np.sqrt(np.maximum(batch_var, 0.0))
    room = np.maximum(max_batches - batches, 0)
    want = np.zeros_like(batches)
    if target_var_sum > 0 and sigma.sum() > 0:
        c = sigma.sum() / target_var_sum                       # n_i = c sigma_i meets the target
        want = np.clip(np.ceil(c * sigma) - batches, 0, None)
    add = np.minimum(np.minimum(want, batches), room)
    short = int(min(min_launch, room.sum()) - add.sum())
    if short > 0:
        gain = np.where(room - add > 0, batch_var / ((batches + add) * (batches + add + 1)), -1.0)
        top = np.argsort(-gain, kind="stable")[:short]
        add[top[gain[top] >= 0]] += 1
    return add.astype(np.int64)
