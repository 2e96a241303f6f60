"""The probe's bake: its parameters, the Mitsuba render from one point, its EXR files and its
content-keyed cache (`keys.CACHED['probe']`)."""
from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..base.errors import SSCTError
from .equirect import texel_directions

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

    def content_key(self) -> str:
        """Hex digest of the probe's radiance, distance and position (what its pre-filtered
        levels are built from): the key of the per-process cache of those levels."""
        import hashlib
        h = hashlib.blake2b(digest_size=16)
        for a in (self.radiance, self.distance, np.asarray(self.position, np.float64)):
            a = np.ascontiguousarray(a)
            h.update(f"{a.dtype.str}:{a.shape}".encode())
            h.update(a.data)
        return h.hexdigest()


def render_probe(loaded, params: ProbeParams | None = None, position=None) -> Probe:
    """Render the probe of a loaded scene at `position` (world; default: params.at, else the
    scene camera's origin): `params.spp` jittered rays per texel, one emitter + one BSDF sample
    (MIS) at each hit, emission excluded; distance from the texel-centre ray."""
    import drjit as dr
    import mitsuba as mi
    from ..gbuffer import scene_camera
    from ..base.variant import plugin_module
    SSCTGlossyIntegrator = plugin_module("ssct_drjit.reference.integrator").SSCTGlossyIntegrator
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
    from ..base.exr import write_exr
    info = {**probe.info, "position": [float(c) for c in probe.position]}
    ch = {c: probe.radiance[..., i] for i, c in enumerate("RGB")}
    ch["distance"] = probe.distance
    return write_exr(path, ch, {"ssct.probe": json.dumps(info)})


def load_probe(path: str | Path) -> Probe:
    """Read a probe EXR; errors name the file and the channel. A plain equirectangular RGB
    image (an environment map, 2:1) loads too: its distance is then inf (no parallax) and its
    position the origin."""
    from ..base.exr import read_exr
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

    from ..base import keys
    payload = {"version": PROBE_VERSION, "scene": gbuffer.scene.get("hash"),
               "overrides": gbuffer.scene.get("overrides", {}),
               "params": {k: v for k, v in asdict(params).items() if k != "at"},
               "position": [round(float(c), 9) for c in position],
               "mitsuba": mi.__version__, "variant": mi.variant()}
    return keys.CACHED["probe"].key(payload)


def get_probe(loaded, gbuffer, params: ProbeParams | None = None, cache_dir=None) -> tuple[Probe, bool]:
    """The cached probe of `loaded` at `gbuffer`'s camera (or params.at); (probe, from_cache).
    Cached beside the references (`keys.CACHED['probe']`), written atomically."""
    from ..base import keys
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
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        save_probe(probe, path)
    except (OSError, SSCTError) as e:     # a full or read-only cache: the probe is still this run's
        keys.warn_uncached(path.parent, e, "probe")
    return probe, False
