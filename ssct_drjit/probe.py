"""The reflection probe: what engines fall back to where screen-space reflections miss.

A probe is an equirectangular image of the scene seen from one point (the camera position by
default), rendered by Mitsuba: per texel the radiance of the surface seen in that direction
toward the probe point, direct light without emission (the quantity SSCT reflects: the
GBuffer's `direct`, seen from elsewhere; 0 where the ray leaves the scene), and the distance
to that surface (inf for sky), which the lookup uses for parallax correction.

Directions and texels follow Mitsuba's `envmap` convention in world space (the image loads
as an envmap with an identity transform): texel (x, y) of a W x H image (W = 2 H) holds the
direction with u = (x + 0.5) / W, v = (y + 0.5) / H, phi = 2 pi u, theta = pi v,
d = (sin phi sin theta, cos theta, -cos phi sin theta).

Pre-filtering (`prefilter_probe`, Dr.Jit, on the device) is the split-sum approximation as
engines ship it (Karis 2013): level k holds the radiance convolved with the GGX lobe of
alpha_k = (k / (PROBE_LEVELS - 1))^2 under n = v = r, weighted by n.l, by GGX importance
sampling with a fixed Hammersley set per texel (PREFILTER_SAMPLES), read bilinearly from the
image itself. (Filtered importance sampling from box mips, Krivanek & Colbert 2008, was
tried: on the `dome` probe it biased the alpha >= 0.25 levels 3-8% dark against the brute-force
convolution, where plain sampling stays within 2-4%.) The trace multiplies the looked-up radiance by
the pixel's glossy albedo (the split sum's second factor) and blends it by (1 - confidence).
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .errors import SSCTError

PROBE_VERSION = 1
PROBE_LEVELS = 7               # GGX levels of the pre-filtered probe, alpha_k = (k / 6)^2
PREFILTER_SAMPLES = 512        # GGX importance samples per texel and level
PARALLAX_STEPS = 32            # march points of the parallax correction (t from 0.01 to 1000 x |origin - probe|)
PARALLAX_BISECTIONS = 6        # bisections of its crossing
PARALLAX_MARGIN = 0.02         # a march point counts as in front of the probe's surface below (1 - this) x its distance


def _doc(text: str) -> dict:
    return {"help": text}


@dataclass(frozen=True)
class ProbeParams:
    """How a probe is rendered. `at`: world position (None = the camera's)."""
    res: int = field(default=128, metadata=_doc("probe height in texels (the equirect image is 2N x N)"))
    spp: int = field(default=16, metadata=_doc("jittered rays per probe texel"))
    seed: int = field(default=0, metadata=_doc("random seed of the probe's samples"))
    at: tuple[float, float, float] | None = None

    def validate(self) -> "ProbeParams":
        if int(self.res) < 4:
            raise SSCTError(f"probe res: must be >= 4 texels, got {self.res}")
        if int(self.spp) < 1:
            raise SSCTError(f"probe spp: must be >= 1, got {self.spp}")
        if self.at is not None and (len(self.at) != 3 or not all(math.isfinite(float(c)) for c in self.at)):
            raise SSCTError(f"probe at: expected three finite coordinates x,y,z, got {self.at!r}")
        return self


@dataclass
class Probe:
    """An equirectangular probe (row 0 = theta 0 = world +y), linear radiance, float32."""
    radiance: np.ndarray        # H x 2H x 3
    distance: np.ndarray        # H x 2H distance from `position` to the surface (inf = sky)
    position: np.ndarray        # (3,) world position of the probe point
    info: dict = field(default_factory=dict)

    @property
    def height(self) -> int:
        return self.radiance.shape[0]

    @property
    def width(self) -> int:
        return self.radiance.shape[1]


def texel_directions(height: int, width: int, jitter: np.ndarray | None = None) -> np.ndarray:
    """HxWx3 world directions of the texel centres (or of centre + jitter - 0.5, jitter HxWx2)."""
    y, x = np.mgrid[0:height, 0:width].astype(np.float64)
    if jitter is not None:
        x, y = x + jitter[..., 0], y + jitter[..., 1]
    else:
        x, y = x + 0.5, y + 0.5
    return equirect_to_dir(x / width, y / height)


def equirect_to_dir(u, v) -> np.ndarray:
    phi, theta = 2.0 * np.pi * np.asarray(u), np.pi * np.asarray(v)
    st = np.sin(theta)
    return np.stack([np.sin(phi) * st, np.cos(theta), -np.cos(phi) * st], -1)


def render_probe(loaded, params: ProbeParams | None = None, position=None) -> Probe:
    """Render the probe of a loaded scene at `position` (world; default: params.at, else the
    scene camera's origin): `params.spp` jittered rays per texel, one emitter + one BSDF sample
    (MIS) at each hit, emission excluded; distance from the texel-centre ray."""
    import drjit as dr
    import mitsuba as mi
    from .gbuffer import scene_camera
    from .integrators import SSCTGlossyIntegrator
    params = (params or ProbeParams()).validate()
    if position is None:
        position = params.at if params.at is not None else scene_camera(loaded, 1, 1).origin
    p = np.asarray(position, np.float64).reshape(3)
    H, W, spp = int(params.res), 2 * int(params.res), int(params.spp)
    t0 = time.perf_counter()
    rng = np.random.default_rng(params.seed)
    integ = SSCTGlossyIntegrator(mi.Properties())
    sampler = mi.load_dict({"type": "independent", "sample_count": 1})
    total = np.zeros((H * W, 3))
    for s in range(spp):
        d = texel_directions(H, W, rng.random((H, W, 2))).reshape(-1, 3)
        ray = mi.Ray3f(mi.Point3f(*[mi.Float(np.full(H * W, c, np.float32)) for c in p]),
                       mi.Vector3f(*[mi.Float(d[:, i].astype(np.float32)) for i in range(3)]))
        sampler.seed(params.seed * 1_000_003 + s, H * W)
        L, _, _ = integ.l_direct(loaded.scene, sampler, ray)
        L = mi.Color3f(L)
        dr.eval(L)
        total += np.stack([np.array(L[i], np.float64) for i in range(3)], -1)
    d = texel_directions(H, W).reshape(-1, 3)
    ray = mi.Ray3f(mi.Point3f(*[mi.Float(np.full(H * W, c, np.float32)) for c in p]),
                   mi.Vector3f(*[mi.Float(d[:, i].astype(np.float32)) for i in range(3)]))
    si = loaded.scene.ray_intersect(ray)
    dist = np.where(np.array(si.is_valid()), np.array(si.t, np.float64), np.inf)
    radiance = (total / spp).reshape(H, W, 3).astype(np.float32)
    info = {"version": PROBE_VERSION, "params": {k: v for k, v in asdict(params).items() if k != "at"},
            "position": p.tolist(), "render_s": round(time.perf_counter() - t0, 4),
            "scene": {"name": loaded.name, "hash": loaded.content_hash, "overrides": loaded.overrides},
            "mitsuba": mi.__version__, "variant": mi.variant()}
    return Probe(radiance=radiance, distance=dist.reshape(H, W).astype(np.float32), position=p, info=info)


# --------------------------------------------------------------------------- storage + cache
def save_probe(probe: Probe, path: str | Path) -> Path:
    """probe.exr: R, G, B, distance (inf = sky) and the header attribute ssct.probe (atomic)."""
    from .exr import write_exr
    info = {**probe.info, "position": [float(c) for c in probe.position]}
    ch = {c: probe.radiance[..., i] for i, c in enumerate("RGB")}
    ch["distance"] = probe.distance
    return write_exr(path, ch, {"ssct.probe": json.dumps(info)})


def load_probe(path: str | Path) -> Probe:
    """Read a probe EXR; errors name the file and the channel. A plain equirectangular RGB
    image (an environment map, 2:1) loads too: its distance is then inf (no parallax) and its
    position the origin."""
    from .exr import read_exr
    path = Path(path)
    ch, header = read_exr(path)
    for c in "RGB":
        if c not in ch:
            raise SSCTError(f"{path}: channel '{c}' is missing (not a probe or RGB environment map?)")
    rgb = np.stack([ch[c] for c in "RGB"], -1).astype(np.float32)
    H, W = rgb.shape[:2]
    if W != 2 * H:
        raise SSCTError(f"{path}: a probe is equirectangular, 2:1; this image is {W}x{H}")
    bad = int((~np.isfinite(rgb)).any(-1).sum())
    if bad:
        raise SSCTError(f"{path}: channels R, G, B have {bad} non-finite texel(s)")
    if (rgb < 0).any():
        raise SSCTError(f"{path}: channels R, G, B have negative radiance")
    dist = ch.get("distance")
    if dist is None:
        dist = np.full((H, W), np.inf, np.float32)
    elif np.isnan(dist).any() or (dist <= 0).any():
        raise SSCTError(f"{path}: channel 'distance' has NaN or non-positive values")
    try:
        info = json.loads(str(header.get("ssct.probe", "{}")))
    except ValueError as e:
        raise SSCTError(f"{path}: header attribute 'ssct.probe' is not JSON ({e})") from None
    pos = np.asarray(info.get("position", [0.0, 0.0, 0.0]), np.float64)
    if pos.shape != (3,) or not np.isfinite(pos).all():
        raise SSCTError(f"{path}: header attribute 'ssct.probe' has a bad position {info.get('position')!r}")
    return Probe(radiance=rgb, distance=dist.astype(np.float32), position=pos, info=info)


def probe_key(gbuffer, params: ProbeParams, position) -> str:
    """The probe's content key (`keys.CACHED['probe']`: the code of the integrator that renders
    it included): the scene, overrides, parameters, position, Mitsuba's version and variant."""
    import mitsuba as mi

    from . import keys
    payload = {"version": PROBE_VERSION, "scene": gbuffer.scene.get("hash"),
               "overrides": gbuffer.scene.get("overrides", {}),
               "params": {k: v for k, v in asdict(params).items() if k != "at"},
               "position": [round(float(c), 9) for c in position],
               "mitsuba": mi.__version__, "variant": mi.variant()}
    return keys.CACHED["probe"].key(payload)


def get_probe(loaded, gbuffer, params: ProbeParams | None = None, cache_dir=None) -> tuple[Probe, bool]:
    """The cached probe of `loaded` at `gbuffer`'s camera (or params.at); (probe, from_cache).
    Cached beside the references (`keys.CACHED['probe']`), written atomically."""
    from . import keys
    params = (params or ProbeParams()).validate()
    position = np.asarray(params.at if params.at is not None else gbuffer.camera.origin, np.float64)
    key = probe_key(gbuffer, params, position)
    path = keys.files("probe", key, cache_dir)[0]
    if path.is_file():
        try:
            return load_probe(path), True
        except SSCTError:
            pass                     # a damaged cache entry is rendered again
    probe = render_probe(loaded, params, position)
    probe.info["cache_key"] = key
    path.parent.mkdir(parents=True, exist_ok=True)
    save_probe(probe, path)
    return probe, False


# --------------------------------------------------------------------------- pre-filter
@dataclass
class PrefilteredProbe:
    """GGX-convolved probe levels on the device (flat, level-major, row-major RGB), with the
    level-0 distance; host copies of the levels in `levels_np` (K x H x W x 3) for tests."""
    radiance: object            # Float, K * H * W * 3
    distance: object            # Float, H * W (inf = sky)
    height: int
    width: int
    levels: int
    position: np.ndarray        # (3,) world
    alphas: tuple
    levels_np: np.ndarray
    prefilter_s: float = 0.0
    precision: str = "float32"


def level_alphas(levels: int = PROBE_LEVELS) -> tuple[float, ...]:
    return tuple((k / (levels - 1)) ** 2 for k in range(levels))


def prefilter_probe(probe: Probe, samples: int = PREFILTER_SAMPLES, levels: int = PROBE_LEVELS,
                    precision: str = "float32") -> PrefilteredProbe:
    """GGX-convolve the probe into `levels` levels on the device (see the module doc)."""
    import drjit as dr
    from .jit_types import jit_types
    T = jit_types(precision)
    t0 = time.perf_counter()
    H, W = probe.height, probe.width
    atlas = T.Float(probe.radiance.reshape(-1).astype(T.numpy))
    alphas = level_alphas(levels)
    out = [probe.radiance.astype(np.float64)]
    if levels > 1:
        n_tex = H * W
        k_lane = dr.arange(T.UInt32, (levels - 1) * n_tex)
        level = k_lane // n_tex + 1
        tex = k_lane % n_tex
        alpha = dr.square(T.Float(level) / (levels - 1))
        u = (T.Float(tex % W) + 0.5) / W
        v = (T.Float(tex // W) + 0.5) / H
        n = _dir(T, u, v)
        i = np.arange(int(samples), dtype=np.uint64)
        rev = np.zeros_like(i)                 # Hammersley: (i + 0.5) / M, radical inverse of i
        for b in range(32):
            rev |= ((i >> np.uint64(b)) & np.uint64(1)) << np.uint64(31 - b)
        xi1 = T.Float(((np.arange(int(samples)) + 0.5) / int(samples)).astype(T.numpy))
        xi2 = T.Float((rev / 2.0 ** 32).astype(T.numpy))
        out_rgb = _convolve(T, n, alpha, atlas, H, W, int(samples), xi1, xi2)
        dr.eval(out_rgb)
        arr = np.stack([np.asarray(out_rgb[c], np.float64) for c in range(3)], -1)
        out += list(arr.reshape(levels - 1, H, W, 3))
    levels_np = np.stack(out).astype(np.float32)
    radiance = T.Float(levels_np.ravel().astype(T.numpy))
    dist = T.Float(np.where(np.isfinite(probe.distance), probe.distance, np.inf).ravel().astype(T.numpy))
    dr.eval(radiance, dist)
    return PrefilteredProbe(radiance=radiance, distance=dist, height=H, width=W, levels=levels,
                            position=np.asarray(probe.position, np.float64), alphas=alphas,
                            levels_np=levels_np, prefilter_s=time.perf_counter() - t0, precision=precision)


def _dir(T, u, v):
    import drjit as dr
    phi, theta = 2.0 * dr.pi * u, dr.pi * v
    st = dr.sin(theta)
    return T.Vector3f(dr.sin(phi) * st, dr.cos(theta), -dr.cos(phi) * st)


def _to_uv(d):
    import drjit as dr
    u = dr.atan2(d.x, -d.z) * (0.5 / dr.pi)
    return u - dr.floor(u), dr.acos(dr.clip(d.y, -1.0, 1.0)) / dr.pi


def _bilinear(T, atlas, base, w, h, u, v, active=True):
    """RGB bilinear lookup of an equirect level stored at `base` (texels), u wrapped, v clamped."""
    import drjit as dr
    Int32 = dr.int32_array_t(T.Float)
    UInt32 = T.UInt32
    x = u * T.Float(w) - 0.5
    y = dr.clip(v * T.Float(h) - 0.5, 0.0, T.Float(h) - 1.0)
    x0, y0 = dr.floor(x), dr.floor(y)
    fx, fy = x - x0, y - y0
    xi = Int32(x0)
    yi0 = Int32(y0)
    xa = UInt32(xi + Int32(w)) % UInt32(w)          # x in [-1, w - 1]: wrap around in phi
    xb = UInt32(xi + 1 + Int32(w)) % UInt32(w)
    ya = UInt32(yi0)
    yb = UInt32(dr.minimum(yi0 + 1, Int32(h) - 1))

    def texel(xx, yy):
        i = (base + yy * UInt32(w) + xx) * 3
        return T.Vector3f(dr.gather(T.Float, atlas, i, active), dr.gather(T.Float, atlas, i + 1, active),
                          dr.gather(T.Float, atlas, i + 2, active))

    top = texel(xa, ya) * (1.0 - fx) + texel(xb, ya) * fx
    bot = texel(xa, yb) * (1.0 - fx) + texel(xb, yb) * fx
    return top * (1.0 - fy) + bot * fy


@__import__("drjit").syntax
def _convolve(T, n, alpha, atlas, H, W, samples, xi1_set, xi2_set):
    """sum L(l) n.l / sum n.l over `samples` GGX half-vectors (Hammersley) about n = v."""
    import drjit as dr
    a2 = dr.square(alpha)
    up = dr.select(dr.abs(n.y) < 0.999, T.Vector3f(0, 1, 0), T.Vector3f(1, 0, 0))
    t_axis = dr.normalize(dr.cross(up, n))
    b_axis = dr.cross(n, t_axis)
    # --- loop state ----------------------------------------------------------
    total = T.Vector3f(0.0)                   # sum of L(l) n.l
    weight = T.Float(0.0)                     # sum of n.l
    i = T.UInt32(0)                           # sample index
    # -------------------------------------------------------------------------
    while i < samples:
        xi1 = dr.gather(T.Float, xi1_set, i)
        xi2 = dr.gather(T.Float, xi2_set, i)
        cos_h = dr.sqrt((1.0 - xi1) / (1.0 + (a2 - 1.0) * xi1))
        sin_h = dr.sqrt(dr.maximum(1.0 - cos_h * cos_h, 0.0))
        phi = 2.0 * dr.pi * xi2
        h = t_axis * (sin_h * dr.cos(phi)) + b_axis * (sin_h * dr.sin(phi)) + n * cos_h
        l = 2.0 * dr.dot(n, h) * h - n
        nl = dr.dot(n, l)
        u, v = _to_uv(l)
        L = _bilinear(T, atlas, 0, W, H, u, v, nl > 0)
        ok = nl > 0
        total += dr.select(ok, L * nl, 0.0)
        weight += dr.select(ok, nl, 0.0)
        i += 1
    return total / dr.maximum(weight, 1e-12)


# --------------------------------------------------------------------------- lookup (trace)
@dataclass
class ProbeView:
    """What the trace kernels read of a PrefilteredProbe: device arrays and opaque scalars
    (another probe or camera reuses the kernels). `view_to_world`: 3x3 rotation + origin of
    the camera; `position`: the probe point; all world space."""
    radiance: object
    distance: object
    width: object
    height: object
    levels: object
    rot: tuple
    origin: tuple
    position: tuple


def probe_view(pp: PrefilteredProbe, camera, T) -> ProbeView:
    import drjit as dr
    o = lambda x: dr.opaque(T.Float, float(x))   # noqa: E731
    R = camera.to_world
    return ProbeView(pp.radiance, pp.distance, dr.opaque(T.UInt32, pp.width), dr.opaque(T.UInt32, pp.height),
                     o(pp.levels), tuple(o(R[i, j]) for i in range(3) for j in range(3)),
                     tuple(o(R[i, 3]) for i in range(3)), tuple(o(c) for c in pp.position))


def _rotate(pv, d, T):
    r = pv.rot
    return T.Vector3f(r[0] * d.x + r[1] * d.y + r[2] * d.z, r[3] * d.x + r[4] * d.y + r[5] * d.z,
                      r[6] * d.x + r[7] * d.y + r[8] * d.z)


def _distance(T, pv: ProbeView, q, active):
    """The probe's distance (nearest texel) in world direction q; inf = sky."""
    import drjit as dr
    u, v = _to_uv(q)
    xi = T.UInt32(dr.clip(u * T.Float(pv.width), 0.0, T.Float(pv.width) - 1.0))
    yi = T.UInt32(dr.clip(v * T.Float(pv.height), 0.0, T.Float(pv.height) - 1.0))
    return dr.gather(T.Float, pv.distance, yi * pv.width + xi, active)


@__import__("drjit").syntax
def parallax_direction(T, pv: ProbeView, c, d, active):
    """Where the ray c + t d (probe-relative origin c, world direction d) meets the surface the
    probe saw, as a probe direction: the ray is marched through the probe's distance image
    (Szirmay-Kalos et al. 2005's distance impostors, marched rather than iterated: a fixed point
    started from d fails where the probe sees sky along d but the ray, from elsewhere, meets a
    surface), PARALLAX_STEPS points at t = |c| 10^(-2 + 5 k / (steps - 1)), and the first step
    that passes behind the probe's surface (|x| >= distance(x)) bisected PARALLAX_BISECTIONS
    times; a crossing counts only after a point clearly in front (|x| < (1 - PARALLAX_MARGIN)
    distance), so the ray's own surface, where it starts, is not its hit. No crossing (sky) or
    c = 0: the ray's direction d."""
    import drjit as dr
    scale = dr.norm(c)
    ratio = 10.0 ** (5.0 / (PARALLAX_STEPS - 1))
    # --- loop state ----------------------------------------------------------
    t_prev = scale * 0.0                      # ray parameter of the last point in front of the surface
    t = scale * 0.01                          # current point
    found = active & False                    # crossed behind the probe's surface
    armed = active & False                    # a point was clearly in front of it (not the ray's own surface)
    k = T.UInt32(0)                           # march step
    marching = active & (scale > 0)
    # -------------------------------------------------------------------------
    while dr.hint(marching, label="probe_march"):
        x = c + t * d
        r = dr.norm(x)
        dist = _distance(T, pv, x / dr.maximum(r, 1e-30), marching)
        armed |= r < dist * (1.0 - PARALLAX_MARGIN)
        behind = armed & (r >= dist)
        found |= marching & behind
        t_prev = dr.select(behind, t_prev, t)
        t = dr.select(behind, t, t * ratio)
        k += 1
        marching &= ~behind & (k < PARALLAX_STEPS)
    # --- loop state ----------------------------------------------------------
    lo = T.Float(t_prev)                      # bisection bracket: lo in front, hi behind
    hi = T.Float(t)
    j = T.UInt32(0)
    bisecting = T.Bool(found)
    # -------------------------------------------------------------------------
    while dr.hint(bisecting, label="probe_bisect"):
        mid = 0.5 * (lo + hi)
        x = c + mid * d
        r = dr.norm(x)
        behind = r >= _distance(T, pv, x / dr.maximum(r, 1e-30), bisecting)
        hi = dr.select(behind, mid, hi)
        lo = dr.select(behind, lo, mid)
        j += 1
        bisecting &= j < PARALLAX_BISECTIONS
    x = c + hi * d
    return dr.select(found, dr.normalize(x), d)


def lookup(T, pv: ProbeView, P_view, R_view, alpha, active, parallax: bool = True):
    """Pre-filtered probe radiance (Vector3f) for the reflected ray P + t R (view space) of GGX
    `alpha`: level interpolated linearly in sqrt(alpha); with `parallax`, along the probe
    direction of the ray's hit on the probe's surfaces (`parallax_direction`), else along the
    ray's direction (an infinitely distant probe)."""
    import drjit as dr
    d = _rotate(pv, R_view, T)
    if parallax:
        X = _rotate(pv, P_view, T) + T.Vector3f(*pv.origin)
        d = parallax_direction(T, pv, X - T.Vector3f(*pv.position), d, active)
    u, v = _to_uv(d)
    lvl = dr.clip(dr.sqrt(dr.maximum(alpha, 0.0)) * (pv.levels - 1.0), 0.0, pv.levels - 1.0)
    k0 = dr.floor(lvl)
    k1 = dr.minimum(k0 + 1.0, pv.levels - 1.0)
    f = lvl - k0
    n_tex = pv.width * pv.height
    L0 = _bilinear(T, pv.radiance, T.UInt32(k0) * n_tex, pv.width, pv.height, u, v, active)
    L1 = _bilinear(T, pv.radiance, T.UInt32(k1) * n_tex, pv.width, pv.height, u, v, active)
    return L0 * (1.0 - f) + L1 * f


# --------------------------------------------------------------------------- numpy check
def ggx_convolve_numpy(radiance: np.ndarray, dirs: np.ndarray, alpha: float) -> np.ndarray:
    """Brute-force split-sum GGX convolution of an equirect image (H x W x 3) at world
    directions `dirs` (N x 3): sum over every texel l of L(l) D(h) n.l dOmega / sum D n.l dOmega,
    h = normalize(n + l), n = v = dir (the definition `prefilter_probe` estimates). float64."""
    H, W = radiance.shape[:2]
    L = texel_directions(H, W).reshape(-1, 3)
    theta = (np.arange(H) + 0.5) / H * np.pi
    omega = np.repeat((2 * np.pi / W) * (np.pi / H) * np.sin(theta), W)
    rad = radiance.reshape(-1, 3).astype(np.float64)
    out = np.zeros((len(dirs), 3))
    a2 = alpha * alpha
    for i, n in enumerate(np.asarray(dirs, np.float64)):
        nl = L @ n
        h = L + n
        h /= np.maximum(np.linalg.norm(h, axis=-1, keepdims=True), 1e-300)
        nh = h @ n
        D = a2 / (np.pi * (nh * nh * (a2 - 1) + 1) ** 2)
        # density of l: D(h) n.h / (4 v.h) = D(h) / 4 with n = v; weighted by n.l
        w = np.where(nl > 0, D * nl, 0.0) * omega
        out[i] = (w[:, None] * rad).sum(0) / max(w.sum(), 1e-300)
    return out
