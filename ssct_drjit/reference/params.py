"""The reference's parameters (`ReferenceParams`, the CLI flags come from them), the `Reference`
image with its noise estimate, and the noise level it stops at."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..base.errors import SSCTError

REFERENCE_VERSION = 6        # bump when the reference's definition or storage changes
REL_ERROR_EPS = 1e-3         # radiance floor in the relative standard error (avoids /0 on black)
SAMPLERS = ("ldsampler", "independent")   # Mitsuba samplers a reference batch can use
ESTIMATORS = ("direct", "split")         # how the reference estimates the direct light at a glossy ray's hit


def _doc(text: str) -> dict:
    """A field's help (the CLI flags come from it); fields without one are not flags."""
    return {"help": text}


@dataclass(frozen=True)
class ReferenceParams:
    target_rel_error: float = field(default=0.02, metadata=_doc(
        "stop at this noise level: RMS standard error over glossy pixels / their mean radiance"))
    spp_max: int = field(default=4096, metadata=_doc("sample cap per pixel"))
    spp_batch: int = field(default=64, metadata=_doc("samples per pixel per batch"))
    min_batches: int = field(default=4, metadata=_doc("batches every glossy pixel gets (>= 2)"))
    seed: int = field(default=0, metadata=_doc("random seed of the reference"))
    full_spp: int = field(default=64, metadata=_doc("spp of Mitsuba's `path` context image, 0 = skip"))
    full_max_depth: int = field(default=8, metadata=_doc("path depth of the context image"))
    adaptive: bool = field(default=True, metadata=_doc(
        "after min_batches, spend batches on the pixels that dominate the noise level "
        "(off: every pixel gets every batch)"))
    sampler: str = field(default="ldsampler", metadata={**_doc(
        "sample pattern of a pixel's batch: a scrambled low-discrepancy set (independent across "
        "batches; needs spp_batch a power of 4, else independent) or independent samples"),
        "choices": SAMPLERS})
    direct_samples: int = field(default=1, metadata=_doc(
        "estimates of the direct light averaged at each secondary hit (each: the estimator's emitter "
        "sample(s) + one BSDF sample; 1 with 'split', where more bought no noise, bench/results/reference_cost.md)"))
    estimator: str = field(default="split", metadata={**_doc(
        "how the direct light at the surface a glossy ray hits is estimated: 'direct' (Mitsuba's: "
        "one emitter chosen at random + one BSDF sample, MIS) or 'split' (one sample of every "
        "emitter + one BSDF sample, MIS; 'direct' above 16 emitters)"), "choices": ESTIMATORS})
    furnace: bool = False            # test-only: L_direct := 1 (no flag)

    def validate(self) -> "ReferenceParams":
        if not (self.target_rel_error > 0):
            raise SSCTError(f"--target-rel-error must be > 0, got {self.target_rel_error}")
        if self.spp_max < self.spp_batch * self.min_batches:
            raise SSCTError(f"--spp-max must be >= {self.spp_batch * self.min_batches} "
                            f"({self.min_batches} batches of {self.spp_batch}), got {self.spp_max}")
        if self.spp_batch < 1 or self.full_spp < 0:
            raise SSCTError("spp_batch must be >= 1 and full_spp >= 0")
        if self.min_batches < 2:
            raise SSCTError(f"--min-batches must be >= 2 (a variance needs two batches), got {self.min_batches}")
        if self.sampler not in SAMPLERS:
            raise SSCTError(f"--sampler must be one of {', '.join(SAMPLERS)}, got {self.sampler!r}")
        if self.estimator not in ESTIMATORS:
            raise SSCTError(f"--estimator must be one of {', '.join(ESTIMATORS)}, got {self.estimator!r}")
        if self.direct_samples < 1:
            raise SSCTError(f"--direct-samples must be >= 1, got {self.direct_samples}")
        return self


@dataclass
class Reference:
    """A glossy reference image with its noise estimate (HxWx3 linear radiance)."""
    radiance: np.ndarray          # HxWx3 estimate of L_glossy (0 where no glossy lobe)
    variance: np.ndarray          # HxWx3 variance of that estimate (of the mean, not per sample)
    onscreen: np.ndarray          # HxW share of the radiance whose secondary hit is on screen and visible
                                  # (on layer 0, or on layer 1 where the GBuffer has one: `Layer1.slab_back`)
    glossy: np.ndarray            # HxW bool, pixels that were rendered
    full: np.ndarray | None       # HxWx3 Mitsuba `path` image for context (None if not rendered)
    info: dict = field(default_factory=dict)   # spp, seed, time, versions, noise level, key
    screen: np.ndarray | None = None           # HxWx3 R1: the same samples, only those whose secondary
                                               # hit is the surface a GBuffer pixel shows (`onscreen`)
    screen_variance: np.ndarray | None = None  # HxWx3 variance of `screen` (of the mean)
    screen_ray: np.ndarray | None = None       # HxWx3 the same, visibility by a shadow ray from the
                                               # camera instead of the GBuffer (an independent check)
    spp: np.ndarray | None = None              # HxW samples each pixel got (adaptive allocation)

    def rung1(self) -> np.ndarray:
        """R1 (`screen`), or onscreen x radiance for a reference stored without it."""
        return self.screen if self.screen is not None else self.radiance * self.onscreen[..., None]


def noise_level(mean, var) -> float:
    """The reference's stated noise level: RMS standard error over the glossy pixels divided
    by their mean radiance (one number for the image; per-pixel relative errors would be
    dominated by nearly black pixels, where they are meaningless)."""
    mu = float(np.mean(mean))
    return float(np.sqrt(np.mean(var))) / max(mu, REL_ERROR_EPS)
