"""Where SSCT's error comes from: rungs between the reference and SSCT, each an HxWx3 image of
glossy radiance over the same pixels, and the parts between consecutive rungs.

- R0 `reference`: the path-traced glossy reference.
- R1 `screen`: the same samples, only those whose secondary hit is the surface a GBuffer
  pixel inside the frame shows (`Reference.screen`); R0 - R1 is what no screen-space method sees.
- R2 `exact`: the lobe integrated with exact rays on the GBuffer as SSCT sees it: stochastic
  SSR (GGX visible-normal directions, level-0 lookups) with no edge fade, resolve or fallback,
  averaged over runs of `EXACT_RAYS` stratified rays (one jittered ray per cell of a 4 x 8 grid
  of the lobe's sample square) with independent seeds until its noise is below
  `EXACT_NOISE_SHARE` of the cone part (or `EXACT_MAX_RUNS`). Each run is an independent
  randomisation, so the spread of the run means still estimates R2's noise
  (bench/exact_cost.py: the cost against independent 64-ray runs). SSSR's weights are the GGX
  sample weights of the lobe (F G2 / G1), so its mean over many rays is the lobe's integral
  of the GBuffer colour the rays hit.
- R3 `cone`: SSCT with its cone and pre-filter, no edge fade (`edge_fade` 0) or fallback.
- R4 `ssct`: SSCT as traced (edge fade, and the probe fallback where it is on).

Parts: `screen` R0->R1, `march` R1->R2 (march, GBuffer radiance), `cone` R2->R3 (one filtered
lookup for the lobe: what the pre-filter controls), `fade` R3->R4. Two additive forms, each
summing exactly to the total R0->R4: `energy` (signed luminance sum of R_b - R_a over the mask
/ R0's) and `relmse` (relMSE(R_b, R0) - relMSE(R_a, R0): squared-error shares that telescope).
Each rung is also scored against R0 and against the rung above it (relMSE, HDR-FLIP).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .metrics import HEADLINE_METRICS

RUNGS = ("reference", "screen", "exact", "cone", "ssct")           # R0 .. R4
RUNG_LABELS = {"reference": "R0 reference", "screen": "R1 screen-visible reference",
               "exact": "R2 exact screen-space integral", "cone": "R3 SSCT, no edge fade",
               "ssct": "R4 SSCT as traced"}
PARTS = (("screen", "reference", "screen"), ("march", "screen", "exact"),
         ("cone", "exact", "cone"), ("fade", "cone", "ssct"))      # (part, from rung, to rung)
PART_LABELS = {"screen": "screen limit (R0-R1)", "march": "march and GBuffer radiance (R1-R2)",
               "cone": "cone and pre-filter (R2-R3)", "fade": "edge fade and fallback (R3-R4)"}
METRICS = HEADLINE_METRICS     # each rung scored against R0 and the rung above
EXACT_RAYS = 32                # SSSR directions per run of R2 (<= trace.MAX_RAYS)
EXACT_SAMPLING = "stratified"  # their TraceParams.ray_sampling
EXACT_MIN_RUNS = 2             # runs every pixel gets (the spread of two estimates its noise; the
                               # floor is a mean over many pixels, so one degree of freedom each will do)
EXACT_MAX_RUNS = 64            # at most this many runs (2048 rays per pixel)
EXACT_NOISE_SHARE = 0.1        # R2 converged: its relMSE noise floor <= this x the cone part
ONSCREEN_SHARE = 0.9           # mask 'onscreen': R1 carries >= 90% of R0's energy at the pixel
BLACK = 1e-6                   # a reference luminance at or below this is black (in no screen mask)
SCREEN_MASKS = ("glossy", "onscreen", "offscreen")   # the masks of `screen_masks`, in report order


def luminance(rgb: np.ndarray) -> np.ndarray:
    return rgb @ np.array([0.2126, 0.7152, 0.0722])


def screen_masks(glossy: np.ndarray, r0: np.ndarray, r1: np.ndarray) -> dict[str, np.ndarray]:
    """glossy / onscreen (R1 >= ONSCREEN_SHARE x R0 in luminance) / offscreen (the rest); pixels
    whose reference is black are in neither screen mask: there is nothing to see or miss."""
    glossy = np.asarray(glossy, bool)
    l0, l1 = luminance(r0.astype(np.float64)), luminance(r1.astype(np.float64))
    lit = glossy & (l0 > BLACK)
    on = lit & (l1 >= ONSCREEN_SHARE * l0)
    return dict(zip(SCREEN_MASKS, (glossy, on, lit & ~on)))


@dataclass
class Exact:
    """R2 and how converged it is: the sums over its SSSR runs (each `rays_per_run` rays) at
    each pixel; `counts` (HxW) is how many runs each pixel had (None: every pixel `runs`)."""
    total: np.ndarray             # HxWx3 sum of the run means
    total_sq: np.ndarray          # HxWx3 sum of their squares
    runs: int                     # rounds drawn: the most runs any pixel had
    seconds: float = 0.0
    key: tuple = ()               # what R2 depends on (gbuffer identity aside): `exact_params`
    rays_per_run: int = EXACT_RAYS
    counts: np.ndarray | None = None
    rays_traced: int = 0          # rays traced over the frame (adaptive runs: less than runs x pixels)

    def _n(self) -> np.ndarray:
        n = np.full(self.total.shape[:2], self.runs, float) if self.counts is None else self.counts.astype(float)
        return n[..., None]

    @property
    def rays(self) -> int:
        """Rays per pixel: the most any pixel had (runs x rays per run)."""
        return self.runs * self.rays_per_run

    @property
    def radiance(self) -> np.ndarray:
        return self.total / np.maximum(self._n(), 1)

    @property
    def variance(self) -> np.ndarray:
        """Variance of each pixel's mean, from the spread of its run means (0 below two runs)."""
        n = self._n()
        m = self.radiance
        var = np.maximum(self.total_sq / np.maximum(n, 1) - m * m, 0.0) * n / np.maximum(n - 1, 1) / np.maximum(n, 1)
        return np.where(n >= 2, var, 0.0)


def exact_params(params, rays: int = EXACT_RAYS, sampling: str = EXACT_SAMPLING):
    """The SSSR parameters of R2 for a configuration: its march, thickness, epsilon, layers and
    step settings; no edge fade, resolve or fallback; level-0 lookups (filter-independent);
    `rays` directions per run drawn by `sampling` (TraceParams.ray_sampling)."""
    from ..trace import sssr
    return replace(params, method=sssr.NAME, rays=int(rays), resolve="none", fallback="none", edge_fade=0.0,
                   filter="mip", depth_filter="plain", levels=None, cone_mapping="ggx-energy",
                   min_f0=0.0, max_roughness=None, ray_seed=0, ray_sampling=sampling).validate()


def exact_integral(gbuffer, params, cones=(), mask=None, runs: int | None = None, rays: int = EXACT_RAYS,
                   sampling: str = EXACT_SAMPLING, max_runs: int = EXACT_MAX_RUNS,
                   noise_share: float = EXACT_NOISE_SHARE, adaptive: bool = True,
                   min_runs: int = EXACT_MIN_RUNS) -> Exact:
    """R2: mean of SSSR runs (`rays` rays each drawn by `sampling`, seeds 0, 1, ...;
    `exact_params`). Stops after `runs` runs of every pixel when given; else once its relMSE
    noise floor over `mask` is <= `noise_share` x the smallest relMSE of the `cones` (R3
    images) against it. Every pixel has `min_runs` runs; with `adaptive` the further runs
    go to the pixels that lower the floor most per run (n_i ~ sqrt of a pixel's relative
    per-run variance, the allocation that meets the floor with the fewest runs), one more run
    per round, at most `max_runs`; else every pixel gets each run. A pixel's mean is the mean
    of its own runs, so where its runs stop does not bias it (its seeds are the rounds')."""
    import time

    from .metrics import RELMSE_EPS, relmse
    from ..prefilter import max_levels
    from ..trace import prefilter_gbuffer, trace
    p = exact_params(params, rays, sampling)
    key = tuple(sorted(p.to_dict().items(), key=lambda kv: kv[0]))
    H, W = gbuffer.height, gbuffer.width
    ex = Exact(np.zeros((H, W, 3)), np.zeros((H, W, 3)), 0, 0.0, key, int(rays), np.zeros((H, W), np.int64))
    mask = gbuffer.glossy_mask if mask is None else np.asarray(mask, bool)
    n_mask = int(mask.sum())

    def floor_target():
        cone = min((relmse(c, ex.radiance, mask)[0] for c in cones), default=0.0)
        return noise_floor(ex.variance, ex.radiance, mask), noise_share * cone

    def next_pixels():
        """The pixels the next run traces (None: every pixel), or False when R2 is done."""
        if runs is not None:
            return None if ex.runs < runs else False
        if ex.runs < min_runs:
            return None
        if ex.runs >= max_runs or not n_mask:
            return False
        floor, target = floor_target()
        if floor <= target:
            return False
        if not adaptive:
            return None
        n = ex.counts.astype(float)
        w = np.where(mask, (ex.variance * n[..., None] / (ex.radiance ** 2 + RELMSE_EPS)).mean(-1), 0.0)
        # a pixel's variance from a few runs can be near 0 by chance: allocate by the larger of
        # it and its 3x3 neighbourhood's mean, so such pixels still get their runs
        pad = np.pad(w, 1, mode="edge")
        local = sum(pad[dy:dy + H, dx:dx + W] for dy in range(3) for dx in range(3)) / 9.0
        root = np.sqrt(np.where(mask, np.maximum(w, local), 0.0))
        need = root * root.sum() / (n_mask * max(target, 1e-300))    # n_i meeting the floor with fewest runs
        sel = mask & (need > n) & (ex.counts < max_runs)
        return sel if sel.any() else None

    t0, pref = time.perf_counter(), None
    while (pixels := next_pixels()) is not False:
        if pref is None:
            pref = prefilter_gbuffer(gbuffer, p, max_levels(H, W))
        res = trace(gbuffer, replace(p, ray_seed=ex.runs), prefiltered=pref, pixels=pixels)
        r = res.reflection.astype(np.float64)
        sel = np.ones((H, W), bool) if pixels is None else pixels
        ex.total += np.where(sel[..., None], r, 0.0)
        ex.total_sq += np.where(sel[..., None], r * r, 0.0)
        ex.counts += sel
        ex.rays_traced += int(res.traced.sum()) * int(rays)     # `pixels` already limits what is traced
        ex.runs += 1
    ex.seconds += time.perf_counter() - t0
    return ex


def frame_exact(gbuffer, params, mask=None, **kw) -> Exact:
    """R2 of a frame for every configuration that shares its march settings (sweeps): converged
    against the cone parts of SSCT with those settings and each pre-filter (seed defaults
    otherwise), so it depends on nothing but the frame and `exact_params(params)`. `kw`:
    `exact_integral`'s sampling settings (bench/exact_cost.py)."""
    from ..trace.params import FILTERS
    from ..trace.methods import DEFAULT as DEFAULT_METHOD
    base = replace(exact_params(params), method=DEFAULT_METHOD, rays=1, ray_sampling="random")
    cones = [cone_rung(gbuffer, replace(base, filter=f)) for f in FILTERS]
    return exact_integral(gbuffer, params, cones=cones, mask=mask, **kw)


def noise_floor(variance, ref, mask) -> float:
    """The relMSE a noise-free image would score against one with this variance (metrics'
    relMSE denominator)."""
    from .metrics import RELMSE_EPS
    m = np.asarray(mask, bool)
    if not m.any():
        return 0.0
    return float((np.asarray(variance) / (ref.astype(np.float64) ** 2 + RELMSE_EPS)).mean(-1)[m].mean())


@dataclass
class Budget:
    """The rungs of one traced configuration and the rows that split its error."""
    rungs: dict[str, np.ndarray]
    rows: list[dict] = field(default_factory=list)   # {'kind', 'name', 'against', 'mask', 'metric', 'value'}
    info: dict = field(default_factory=dict)

    def value(self, kind: str, name: str, mask: str, metric: str, against: str = "reference") -> float:
        for r in self.rows:
            if (r["kind"], r["name"], r["mask"], r["metric"]) == (kind, name, mask, metric) and \
                    (kind == "part" or r["against"] == against):
                return r["value"]
        raise KeyError((kind, name, mask, metric, against))


_SCORED: dict = {}      # content digests of (test, ref, masks, base, metrics) -> metric rows (this process)
_SCORED_MAX = 64
SCORING_THREADS: int | None = None      # threads for new rung pairs (None: one per core; bench/budget_scoring.py sets 1)


def _digest(a) -> str:
    import hashlib
    if a is None:
        return "-"
    a = np.ascontiguousarray(a)
    return hashlib.blake2b(a.data, digest_size=16).hexdigest() + str(a.shape) + a.dtype.str


def _scored_all(pairs, masks, metrics: tuple, base) -> list[list]:
    """`metrics.evaluate` of each (test, ref) pair of rungs, each pair scored once per process
    (a frame's configurations share R0, R1 and R2, so their pairs among those are not scored
    again) and the new ones on a thread per core (FLIP, most of the budget's host time, runs
    outside the GIL)."""
    import os
    from concurrent.futures import ThreadPoolExecutor

    from .metrics import evaluate
    rungs = {id(a): a for pair in pairs for a in pair}
    digests = {k: _digest(a) for k, a in rungs.items()}                 # each rung hashed once
    mkey = tuple((k, _digest(m)) for k, m in masks.items())
    bkey = _digest(base)
    keys = [(digests[id(t)], digests[id(r)], mkey, bkey, metrics) for t, r in pairs]
    todo = {k: p for k, p in zip(keys, pairs, strict=True) if k not in _SCORED}
    if todo:
        def one(p):
            return evaluate(p[0], p[1], masks, list(metrics), base=base)
        with ThreadPoolExecutor(max(1, min(len(todo), SCORING_THREADS or os.cpu_count() or 1))) as ex:
            for k, rows in zip(todo, ex.map(one, todo.values()), strict=True):
                _SCORED[k] = rows
    out = [_SCORED[k] for k in keys]
    while len(_SCORED) > _SCORED_MAX:
        _SCORED.pop(next(iter(_SCORED)))
    return out


def split(rungs: dict[str, np.ndarray], masks: dict[str, np.ndarray], base: np.ndarray | None = None,
          metrics=METRICS, order=RUNGS, parts=PARTS) -> list[dict]:
    """Rows of the budget: each rung against R0 and against the rung above it (every metric),
    and each part in its additive forms (`energy`, `relmse`); the parts of a form sum to its
    `total` row (R0 against the last rung of `order`; `parts`: (name, from, to) along it)."""
    rows = []
    r0 = rungs["reference"]
    last = order[-1]
    pairs = [(name, against) for i, name in enumerate(order[1:], 1)
             for against in dict.fromkeys(("reference", order[i - 1]))]
    scored = _scored_all([(rungs[n], rungs[a]) for n, a in pairs], masks, tuple(metrics), base)
    for (name, against), metric_rows in zip(pairs, scored, strict=True):
        for r in metric_rows:
            rows.append({"kind": "rung", "name": name, "against": against, "mask": r.mask,
                         "metric": r.metric, "value": r.value,
                         "image": r.parameters.get("image", "reflection")})   # 'composite': + emission + direct
    rel = {(r["name"], r["mask"]): r["value"] for r in rows
           if r["kind"] == "rung" and r["against"] == "reference" and r["metric"] == "relmse"}
    l0 = luminance(r0.astype(np.float64))
    for mname, m in masks.items():
        m = np.asarray(m, bool)
        e0 = float(l0[m].sum())
        for part, a, b in parts:
            d = luminance(rungs[b].astype(np.float64) - rungs[a].astype(np.float64))
            rows.append({"kind": "part", "name": part, "against": a, "mask": mname, "metric": "energy",
                         "value": float(d[m].sum()) / e0 if e0 > 0 else float("nan")})
            ra = 0.0 if a == "reference" else rel[(a, mname)]
            rows.append({"kind": "part", "name": part, "against": a, "mask": mname, "metric": "relmse",
                         "value": rel[(b, mname)] - ra})
        d = luminance(rungs[last].astype(np.float64) - r0.astype(np.float64))
        rows.append({"kind": "part", "name": "total", "against": "reference", "mask": mname,
                     "metric": "energy", "value": float(d[m].sum()) / e0 if e0 > 0 else float("nan")})
        rows.append({"kind": "part", "name": "total", "against": "reference", "mask": mname,
                     "metric": "relmse", "value": rel[(last, mname)]})
    return rows


def cone_rung(gbuffer, params, prefiltered=None, mode: str = "symbolic") -> np.ndarray:
    """R3 of a configuration: `params` with no edge fade and no fallback (HxWx3)."""
    from ..trace import trace
    return trace(gbuffer, replace(params, edge_fade=0.0, fallback="none"), mode=mode,
                 prefiltered=prefiltered).reflection


def frame_budget(reference, exact: Exact, cone: np.ndarray, ssct: np.ndarray, masks=None,
                 base=None) -> Budget:
    """The budget of one configuration: R0, R1 from `reference`, R2 `exact` (shared by the
    configurations of a frame), R3 `cone`, R4 `ssct` (its reflection)."""
    rungs = {"reference": reference.radiance, "screen": reference.rung1(), "exact": exact.radiance,
             "cone": cone, "ssct": ssct}
    masks = masks or screen_masks(reference.glossy, reference.radiance, reference.rung1())
    rows = split(rungs, masks, base)
    cone_vs_exact = [r["value"] for r in rows if r["kind"] == "rung" and r["name"] == "cone"
                     and r["against"] == "exact" and r["metric"] == "relmse" and r["mask"] == "glossy"][0]
    floor = noise_floor(exact.variance, exact.radiance, masks["glossy"])
    info = {"exact_runs": exact.runs, "exact_rays": exact.rays, "exact_s": round(exact.seconds, 3),
            "exact_noise_floor": floor, "cone_relmse_vs_exact": cone_vs_exact,
            "exact_converged": bool(floor <= EXACT_NOISE_SHARE * cone_vs_exact),
            "reference_noise_floor": noise_floor(reference.variance, reference.radiance, masks["glossy"])}
    return Budget(rungs, rows, info)


def external_budget(test: np.ndarray, reference, exact: np.ndarray | None = None, masks=None,
                    base=None) -> list[dict]:
    """Rows of another implementation's reflection image (HxWx3, the same glossy quantity) on a
    run's rungs: R0 -> R1 (screen limit: the same for every screen-space method) -> [R2] -> the
    image (its method error), as `split` rows."""
    rungs = {"reference": reference.radiance, "screen": reference.rung1(), "test": np.asarray(test, np.float64)}
    order, parts = ("reference", "screen", "test"), (("screen", "reference", "screen"), ("method", "screen", "test"))
    if exact is not None:
        rungs["exact"] = exact
        order = ("reference", "screen", "exact", "test")
        parts = (("screen", "reference", "screen"), ("march", "screen", "exact"), ("method", "exact", "test"))
    masks = masks or screen_masks(reference.glossy, reference.radiance, reference.rung1())
    return split(rungs, masks, base, order=order, parts=parts)
