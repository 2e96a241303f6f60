"""Path-traced glossy references (Mitsuba), converged to a stated noise level and cached.

The quantity is `integrators.SSCTGlossyIntegrator`'s: one glossy bounce of direct light,
evaluated for the camera ray through each pixel centre (the GBuffer's ray), only at pixels
with a glossy lobe. Samples are drawn in independent batches; the per-pixel variance of the
mean is estimated from the spread of the batch means (as Mitsuba's render tests keep
variance images), and rendering stops when the relative standard error reaches the target
or the sample cap.
"""
from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .errors import SSCTError
from .files import write_text_atomic
from .exr import read_exr, write_exr
from .gbuffer import GBuffer, pixel_centre_rays

REFERENCE_VERSION = 6        # bump when the reference's definition or storage changes
REL_ERROR_EPS = 1e-3         # radiance floor in the relative standard error (avoids /0 on black)
SAMPLERS = ("ldsampler", "independent")   # Mitsuba samplers a reference batch can use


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
    direct_samples: int = field(default=2, metadata=_doc(
        "calls of Mitsuba's `direct` (one emitter + one BSDF sample each) averaged at each secondary hit"))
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


def reference_key(scene_hash, overrides: dict, camera_json: str, params: ReferenceParams, layers: int = 1) -> str:
    """The reference's content key (`keys.CACHED['reference']`: its code included): the scene's
    content, the overrides, the camera, the parameters, Mitsuba's version and the variant. Not
    the LLVM target: instruction sets move a reference by float rounding, far below its stated
    noise."""
    import mitsuba as mi

    from . import keys
    payload = {"version": REFERENCE_VERSION, "scene": scene_hash, "overrides": dict(overrides or {}),
               "camera": json.loads(camera_json), "params": asdict(params), "mitsuba": mi.__version__,
               "variant": mi.variant()}
    if layers == 2:
        payload["layers"] = 2     # `onscreen` counts layer-1 hits too (one-layer keys unchanged)
    return keys.CACHED["reference"].key(payload)


def cache_key(gbuffer: GBuffer, params: ReferenceParams) -> str:
    """`reference_key` of a GBuffer's scene, camera and layers."""
    return reference_key(gbuffer.scene.get("hash"), gbuffer.scene.get("overrides", {}), gbuffer.camera.to_json(),
                         params, 2 if gbuffer.layer1 is not None else 1)


def default_cache_dir() -> Path:
    """The cache root (`keys.default_root`)."""
    from .keys import default_root
    return default_root()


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


def render_reference(loaded, gbuffer: GBuffer, params: ReferenceParams | None = None,
                     progress=None) -> Reference:
    """Render the glossy reference of `loaded` at `gbuffer`'s camera (no cache).

    Every glossy pixel gets `min_batches` batches; then each round adds batches where they
    lower the noise level most (`params.adaptive`; else one batch to every pixel) until the
    noise level reaches the target or every pixel has `spp_max` samples. Each pixel keeps its
    own count, sum and sum of squares of batch means: its mean and variance of the mean are
    estimates from its own batches, whatever their number."""
    import drjit as dr
    import mitsuba as mi
    from .integrators import SSCTGlossyIntegrator
    params = (params or ReferenceParams()).validate()
    cam = gbuffer.camera
    H, W = gbuffer.height, gbuffer.width
    glossy = gbuffer.glossy_mask
    pixels = np.flatnonzero(glossy.ravel())
    n = len(pixels)
    props = mi.Properties()
    props["furnace"] = params.furnace
    props["direct_samples"] = params.direct_samples
    integ = SSCTGlossyIntegrator(props)
    integ.set_screen(cam, gbuffer.depth, None if gbuffer.layer1 is None
                     else gbuffer.layer1.slab_back(cam, gbuffer.depth))
    sampler, sampler_name = batch_sampler(params)
    spb = params.spp_batch
    t0 = time.perf_counter()
    radiance_m, screen_m, ray_m = _Moments(n), _Moments(n), _Moments(n)
    onscreen_sum, lum_sum = np.zeros(n), np.zeros(n)
    max_batches = params.spp_max // spb
    rel, rounds, launch = np.inf, 0, 0
    mitsuba_s = 0.0

    def run(idx):
        """One batch for each entry of `idx` (glossy-pixel indices, repeats allowed)."""
        nonlocal launch, mitsuba_s
        step = max(1, LAUNCH_SAMPLES_MAX // spb)
        for lo in range(0, len(idx), step):
            part = idx[lo:lo + step]
            m = len(part)
            # an opaque seed: a literal one is compiled into the kernel, one compile per launch
            sampler.seed(dr.opaque(mi.UInt32, params.seed * 1_000_003 + launch), m * spb)
            launch += 1
            tk = time.perf_counter()
            L, _, aovs = integ.sample(loaded.scene, sampler, pixel_centre_rays(cam, pixels[part], spb))
            dr.eval(L, aovs)    # together: read one at a time, each re-ran the integrator (3x slower)
            L = _to_numpy3(L, m, spb)
            on = np.array(aovs[0], dtype=np.float64).reshape(m, spb, 1)
            on_ray = np.array(aovs[3], dtype=np.float64).reshape(m, spb, 1)
            on_lum = np.array(aovs[1], dtype=np.float64).reshape(m, spb).sum(1)
            lum = np.array(aovs[2], dtype=np.float64).reshape(m, spb).sum(1)
            mitsuba_s += time.perf_counter() - tk     # trace, compile, kernels, copy to numpy
            radiance_m.add(part, L.mean(axis=1))
            screen_m.add(part, (L * on).mean(axis=1))
            ray_m.add(part, (L * on_ray).mean(axis=1))
            onscreen_sum[:] += np.bincount(part, weights=on_lum, minlength=n)
            lum_sum[:] += np.bincount(part, weights=lum, minlength=n)

    if n:
        run(np.repeat(np.arange(n), params.min_batches))
        while True:
            rounds += 1
            mean, var = radiance_m.mean(), radiance_m.variance_of_mean()
            rel = noise_level(mean, var)
            if progress:
                progress(int(radiance_m.count.mean() * spb), rel)
            batches = radiance_m.count
            if rel <= params.target_rel_error or (batches >= max_batches).all():
                break
            if params.adaptive:
                bvar = _neighbour_mean(radiance_m.batch_variance().mean(1), pixels, H, W)
                goal = n * (params.target_rel_error * max(float(np.mean(mean)), REL_ERROR_EPS)) ** 2
                add = plan_batches(batches, bvar, goal, max_batches)
            else:
                add = (batches < max_batches).astype(np.int64)
            run(np.repeat(np.arange(n), add))
    radiance, variance, screen, screen_var, screen_ray = (np.zeros((H * W, 3)) for _ in range(5))
    onscreen, spp_map = np.zeros(H * W), np.zeros(H * W)
    if n:
        radiance[pixels] = radiance_m.mean()
        variance[pixels] = radiance_m.variance_of_mean()
        screen[pixels] = screen_m.mean()
        screen_var[pixels] = screen_m.variance_of_mean()
        screen_ray[pixels] = ray_m.mean()
        spp_map[pixels] = radiance_m.count * spb
        # radiance-weighted: the share of the pixel's reference radiance whose secondary hit is
        # on screen and visible (1 where the reference is black: nothing is missing there)
        onscreen[pixels] = np.where(lum_sum > 0, onscreen_sum / np.maximum(lum_sum, 1e-30), 1.0)
    render_s = time.perf_counter() - t0
    full = None
    if params.full_spp > 0:
        t1 = time.perf_counter()
        full = render_full(loaded, cam, params)
        full_s = time.perf_counter() - t1
    else:
        full_s = 0.0
    ref = Reference(radiance=radiance.reshape(H, W, 3).astype(np.float32),
                    variance=variance.reshape(H, W, 3).astype(np.float32),
                    onscreen=onscreen.reshape(H, W).astype(np.float32), glossy=glossy, full=full,
                    screen=screen.reshape(H, W, 3).astype(np.float32),
                    screen_variance=screen_var.reshape(H, W, 3).astype(np.float32),
                    screen_ray=screen_ray.reshape(H, W, 3).astype(np.float32),
                    spp=spp_map.reshape(H, W).astype(np.float32))
    counts = radiance_m.count * spb if n else np.zeros(1)
    ref.info = {"spp": int(counts.max()), "spp_mean": round(float(counts.mean()), 1),
                "spp_min": int(counts.min()), "samples": int(counts.sum()),
                "batches": int(counts.max()) // spb, "rounds": rounds, "launches": launch,
                "spp_batch": spb, "sampler": sampler_name, "direct_samples": params.direct_samples,
                "seed": params.seed, "glossy_pixels": int(n), "pixels": int(H * W),
                "noise_level": None if not np.isfinite(rel) else rel,       # see noise_level()
                "mean_rel_std_error": None if not np.isfinite(rel) else rel,  # older name, same value
                "target_rel_error": params.target_rel_error, "converged": bool(rel <= params.target_rel_error),
                "render_s": round(render_s, 3), "mitsuba_s": round(mitsuba_s, 3), "full_s": round(full_s, 3),
                "mitsuba": mi.__version__, "drjit": dr.__version__, "variant": mi.variant(),
                "scene": gbuffer.scene, "params": asdict(params), "version": REFERENCE_VERSION,
                "layers": gbuffer.layers}
    return ref


def render_fixed_spp(loaded, gbuffer: GBuffer, spp: int, seed: int = 0) -> np.ndarray:
    """Plain Monte Carlo estimate of the same glossy quantity at `spp` samples per glossy
    pixel (the equal-time baseline of bench/): HxWx3, evaluated (dr.eval) before returning."""
    import drjit as dr
    import mitsuba as mi
    from .integrators import SSCTGlossyIntegrator
    H, W = gbuffer.height, gbuffer.width
    pixels = np.flatnonzero(gbuffer.glossy_mask.ravel())
    out = np.zeros((H * W, 3), np.float32)
    if len(pixels) and spp > 0:
        integ = SSCTGlossyIntegrator(mi.Properties())
        sampler = mi.load_dict({"type": "independent", "sample_count": spp})
        sampler.seed(seed, len(pixels) * spp)
        ray = pixel_centre_rays(gbuffer.camera, pixels, spp)
        L, _, _ = integ.sample(loaded.scene, sampler, ray)
        L = mi.Color3f(L)
        dr.eval(L)
        out[pixels] = _to_numpy3(L, len(pixels), spp).mean(1)
    return out.reshape(H, W, 3)


def _to_numpy3(L, n, spp):
    import mitsuba as mi
    a = np.stack([np.array(mi.Float(L[i]), dtype=np.float64) for i in range(3)], axis=-1)
    return a.reshape(n, spp, 3)


def path_sensor(camera, spp: int):
    """A Mitsuba perspective sensor at `camera` (box filter, RGB film, `spp` independent samples)."""
    import mitsuba as mi
    return mi.load_dict({
        "type": "perspective", "fov": camera.fov_x, "fov_axis": "x",
        "near_clip": camera.near_clip, "far_clip": camera.far_clip,
        "to_world": mi.ScalarTransform4f(camera.to_world.tolist()),
        "film": {"type": "hdrfilm", "width": camera.width, "height": camera.height,
                 "rfilter": {"type": "box"}, "pixel_format": "rgb"},
        "sampler": {"type": "independent", "sample_count": spp}})


def render_full(loaded, camera, params: ReferenceParams) -> np.ndarray:
    """Mitsuba's `path` image of the scene at the camera, for context (box filter)."""
    import mitsuba as mi
    sensor = path_sensor(camera, params.full_spp)
    integ = mi.load_dict({"type": "path", "max_depth": params.full_max_depth})
    img = mi.render(loaded.scene, sensor=sensor, integrator=integ, spp=params.full_spp,
                    seed=params.seed)
    return np.array(img, dtype=np.float32)[..., :3]


# --------------------------------------------------------------------------- storage + cache
SCREEN_CHANNELS = ("screen", "screen_variance", "screen_ray")   # Reference fields stored as <name>.R/G/B


def save_reference(ref: Reference, outdir: str | Path) -> dict[str, Path]:
    """reference.exr (R,G,B, variance.R/G/B, onscreen, glossy, spp, screen.R/G/B,
    screen_variance.R/G/B, screen_ray.R/G/B), full.exr, reference.json."""
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    ch = {c: ref.radiance[..., i] for i, c in enumerate("RGB")}
    ch.update({f"variance.{c}": ref.variance[..., i] for i, c in enumerate("RGB")})
    ch["onscreen"] = ref.onscreen
    ch["glossy"] = ref.glossy.astype(np.float32)
    if ref.spp is not None:
        ch["spp"] = ref.spp
    for name in SCREEN_CHANNELS:
        a = getattr(ref, name)
        if a is not None:
            ch.update({f"{name}.{c}": a[..., i] for i, c in enumerate("RGB")})
    attrs = {"ssct.reference": json.dumps(ref.info)}
    paths = {"reference.exr": write_exr(out / "reference.exr", ch, attrs)}
    if ref.full is not None:
        paths["full.exr"] = write_exr(out / "full.exr", {c: ref.full[..., i] for i, c in enumerate("RGB")})
    paths["reference.json"] = write_text_atomic(out / "reference.json", json.dumps(ref.info, indent=2))
    return paths


def load_reference(path: str | Path) -> Reference:
    """Read a reference folder (or its reference.exr), validating channels."""
    path = Path(path)
    folder = path if path.is_dir() else path.parent
    exr = folder / "reference.exr" if path.is_dir() else path
    ch, header = read_exr(exr)
    need = ["R", "G", "B", "variance.R", "variance.G", "variance.B", "onscreen", "glossy"]
    for name in need:
        if name not in ch:
            raise SSCTError(f"{exr}: channel '{name}' is missing (not an ssct reference?)")
    rgb = np.stack([ch[c] for c in "RGB"], -1).astype(np.float32)
    var = np.stack([ch[f"variance.{c}"] for c in "RGB"], -1).astype(np.float32)
    full = None
    if (folder / "full.exr").is_file():
        fch, _ = read_exr(folder / "full.exr")
        full = np.stack([fch[c] for c in "RGB"], -1).astype(np.float32)
    info = json.loads(str(header.get("ssct.reference", "{}")))
    extra = {}
    for name in SCREEN_CHANNELS:
        have = [f"{name}.{c}" in ch for c in "RGB"]
        if any(have) and not all(have):
            raise SSCTError(f"{exr}: channel '{name}.{'RGB'[have.index(False)]}' is missing")
        if all(have):
            extra[name] = np.stack([ch[f"{name}.{c}"] for c in "RGB"], -1).astype(np.float32)
    if "spp" in ch:
        extra["spp"] = ch["spp"].astype(np.float32)
    return Reference(radiance=rgb, variance=var, onscreen=ch["onscreen"].astype(np.float32),
                     glossy=ch["glossy"] > 0.5, full=full, info=info, **extra)


class ReferenceResult(NamedTuple):
    """What `get_reference` returns (a named pair: `ref, cached = get_reference(...)` works)."""
    reference: "Reference"
    from_cache: bool


def get_reference(loaded, gbuffer: GBuffer, params: ReferenceParams | None = None,
                  cache_dir: str | Path | None = None, progress=None) -> ReferenceResult:
    """The cached reference for (scene, overrides, camera, params, Mitsuba), rendering it if
    missing. Returns ReferenceResult(reference, from_cache)."""
    params = (params or ReferenceParams()).validate()
    from . import keys
    key = cache_key(gbuffer, params)
    folder = keys.location("reference", key, cache_dir)
    if keys.is_cached("reference", key, cache_dir):
        ref = load_reference(folder)
        if ref.radiance.shape[:2] == (gbuffer.height, gbuffer.width):
            ref.info["cache_key"] = key
            return ReferenceResult(ref, True)
    ref = render_reference(loaded, gbuffer, params, progress=progress)
    ref.info["cache_key"] = key
    tmp = folder.with_name(folder.name + f".tmp{os.getpid()}")
    if tmp.exists():
        shutil.rmtree(tmp)
    save_reference(ref, tmp)
    folder.parent.mkdir(parents=True, exist_ok=True)
    if folder.exists():
        shutil.rmtree(folder)
    os.replace(tmp, folder)
    return ReferenceResult(ref, False)
