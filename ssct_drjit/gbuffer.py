"""The GBuffer: what SSCT reads, exported from Mitsuba through its AOV machinery.

All arrays are HxW (scalars) or HxWx3, float32, row 0 at the top of the image.
Geometry is in view space (Mitsuba camera space: x left, y up, z forward, see camera.py).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .camera import Camera
from .errors import SSCTError
from .exr import read_exr, write_exr
from .gbuffer_settings import DEFAULT_GBUFFER, DEPTH_LAYERS

RGB = ("R", "G", "B")
XYZ = ("X", "Y", "Z")

# channel layer -> component suffixes ('' for a single channel), in file order
LAYERS: dict[str, tuple[str, ...]] = {
    "depth": ("",),
    "normal": XYZ,
    "emission": RGB,
    "direct": RGB,
    "glossy_albedo": RGB,
    "roughness": ("",),
    "f0": RGB,
    "albedo": RGB,
}

# the second layer (`render_gbuffer(layers=2)`): channel "layer1.<name>[.<c>]"
LAYER1: dict[str, tuple[str, ...]] = {
    "depth": ("",),
    "normal": XYZ,
    "direct": RGB,
}
LAYER1_PREFIX = "layer1."

NORMAL_TOLERANCE = 1e-3   # | |n| - 1 | allowed on surface pixels


def channel_names(layer: str, comps: tuple[str, ...] | None = None) -> list[str]:
    comps = LAYERS[layer] if comps is None else comps
    return [layer if not c else f"{layer}.{c}" for c in comps]


@dataclass
class Layer1:
    """The second surface along each pixel-centre camera ray: the next hit behind layer 0
    (what depth peeling gives a rasteriser). View space, like layer 0.

    `direct` is the direct light the surface reflects toward the side its normal faces
    (its outside): a back face (the far side of a closed object) is seen by reflected rays
    from outside, never by the camera."""
    depth: np.ndarray          # HxW view-space z, inf where the ray leaves the scene after layer 0
    normal: np.ndarray         # HxWx3 unit shading normal, view space, as the scene orients it (not flipped)
    direct: np.ndarray         # HxWx3 direct illumination reflected to the outside (no emission)

    def slab_back(self, camera: Camera, depth0: np.ndarray) -> np.ndarray:
        """HxW depth of the back of layer 0's slab where layer 1 closes it: where layer 1 is a
        back face (normal pointing away from the camera) behind a layer-0 surface; +inf
        elsewhere (no layer 1, or a front face of another object: the `thickness` rule then).
        The tracer applies the same rule on the device (`trace.skips.upload`)."""
        px, py = camera.pixel_grid()
        d = camera.pixel_to_view(px, py, np.ones_like(depth0, dtype=np.float64))
        back = np.sum(self.normal.astype(np.float64) * d, axis=-1) > 0
        ok = np.isfinite(self.depth) & np.isfinite(depth0) & (depth0 > 0) & (self.depth > depth0) & back
        return np.where(ok, self.depth, np.inf).astype(np.float32)


@dataclass
class GBuffer:
    """One frame's GBuffer (view space, linear radiance)."""
    depth: np.ndarray          # HxW view-space z (scene units), inf where no surface
    normal: np.ndarray         # HxWx3 unit shading normal, view space; 0 where no surface
    emission: np.ndarray       # HxWx3 emitted radiance toward the camera
    direct: np.ndarray         # HxWx3 direct illumination reflected toward the camera (no emission)
    glossy_albedo: np.ndarray  # HxWx3 directional albedo of the glossy+delta reflection lobe
    roughness: np.ndarray      # HxW GGX alpha of the glossy lobe, 0 where none
    f0: np.ndarray             # HxWx3 specular reflectance at normal incidence, 0 where no lobe
    albedo: np.ndarray         # HxWx3 directional albedo of the diffuse lobe
    camera: Camera
    scene: dict = field(default_factory=dict)   # {'hash':..., 'name':..., 'overrides':{...}}
    meta: dict = field(default_factory=dict)    # sample counts, seed, timings
    layer1: Layer1 | None = None                # the second layer (render_gbuffer(layers=2)), or None

    @property
    def layers(self) -> int:
        return 1 if self.layer1 is None else 2

    @property
    def height(self) -> int:
        return self.depth.shape[0]

    @property
    def width(self) -> int:
        return self.depth.shape[1]

    @property
    def surface_mask(self) -> np.ndarray:
        return np.isfinite(self.depth) & (self.depth > 0)

    @property
    def glossy_mask(self) -> np.ndarray:
        """Pixels with a glossy (or mirror) reflection lobe.

        Decided by F0 (deterministic) as well as the sampled albedo: with few albedo samples a
        GGX lobe can draw only below-horizon directions (weight 0) at a glossy pixel."""
        return self.surface_mask & ((self.glossy_albedo.max(axis=-1) > 0) | (self.f0.max(axis=-1) > 0))

    def layer(self, name: str) -> np.ndarray:
        return getattr(self, name)

    def channels(self) -> dict[str, np.ndarray]:
        out = {}
        for layer, comps in LAYERS.items():
            a = self.layer(layer)
            if comps == ("",):
                out[layer] = a
            else:
                for i, c in enumerate(comps):
                    out[f"{layer}.{c}"] = a[..., i]
        if self.layer1 is not None:
            for layer, comps in LAYER1.items():
                a = getattr(self.layer1, layer)
                for name, i in zip(channel_names(LAYER1_PREFIX + layer, comps), range(len(comps))):
                    out[name] = a if comps == ("",) else a[..., i]
        return out

    def view_positions(self) -> np.ndarray:
        """HxWx3 view-space surface points (inf where no surface)."""
        px, py = self.camera.pixel_grid()
        return self.camera.pixel_to_view(px, py, self.depth)


def save_gbuffer(g: GBuffer, path: str | Path) -> Path:
    """Write `g` as one multi-channel EXR (atomic: temporary file, then rename)."""
    attrs = {
        "ssct.camera": g.camera.to_json(),
        "ssct.scene": json.dumps(g.scene),
        "ssct.meta": json.dumps(g.meta),
    }
    return write_exr(path, g.channels(), attrs)


def load_gbuffer(path: str | Path) -> GBuffer:
    """Read a GBuffer EXR and validate it; errors name the file and the channel."""
    path = Path(path)
    channels, header = read_exr(path)
    if "ssct.camera" not in header:
        raise SSCTError(f"{path}: header attribute 'ssct.camera' is missing (not an ssct GBuffer?)")
    camera = Camera.from_json(str(header["ssct.camera"]), where=f"{path}: ssct.camera")
    shape = (camera.height, camera.width)
    # An external GBuffer may lack glossy_albedo: it is then looked up in the GGX albedo
    # table (brdf_table) from roughness, f0 and the view angle, if those are present.
    albedo_from_table = (not any(n in channels for n in channel_names("glossy_albedo"))
                         and all(n in channels for n in channel_names("roughness") + channel_names("f0")))
    layers = {}
    for layer in LAYERS:
        if layer == "glossy_albedo" and albedo_from_table:
            continue
        for name in channel_names(layer):
            if name not in channels:
                raise SSCTError(f"{path}: channel '{name}' is missing")
        layers[layer] = _read_layer(path, channels, channel_names(layer), shape, float32=layer == "depth")
    depth = layers["depth"]
    _check_geometry(path, "", depth, layers["normal"])
    if albedo_from_table:
        layers["glossy_albedo"] = table_glossy_albedo(camera, depth, layers["normal"],
                                                      layers["roughness"], layers["f0"])
    for layer in LAYERS:
        if layer != "depth" and np.isinf(layers[layer]).any():
            raise SSCTError(f"{path}: channel '{layer}' has Inf values")
    try:
        scene = json.loads(str(header.get("ssct.scene", "{}")))
        meta = json.loads(str(header.get("ssct.meta", "{}")))
    except ValueError as e:
        raise SSCTError(f"{path}: header attribute 'ssct.scene'/'ssct.meta' is not JSON ({e})") from None
    if albedo_from_table:
        meta["glossy_albedo_source"] = "table"
    layer1 = _load_layer1(path, channels, shape)
    return GBuffer(camera=camera, scene=scene, meta=meta, layer1=layer1, **layers)


def _read_layer(path: Path, channels: dict, names: list[str], shape, float32: bool = False) -> np.ndarray:
    """The channels `names` of a file as one float32 HxW (or HxWxC) array: shape, dtype
    (float16 allowed unless `float32`) and NaN checked, errors naming file and channel."""
    arrays = []
    for name in names:
        a = channels[name]
        if a.shape != shape:
            raise SSCTError(f"{path}: channel '{name}' has shape {a.shape}, camera says {shape}")
        if a.dtype not in (np.float32, np.float16) or (float32 and a.dtype != np.float32):
            want = "float32" if float32 else "float32 or float16"
            raise SSCTError(f"{path}: channel '{name}' is {a.dtype}, expected {want}")
        nan = int(np.isnan(a).sum())
        if nan:
            raise SSCTError(f"{path}: channel '{name}' has {nan} NaN pixel(s)")
        arrays.append(a.astype(np.float32))
    return arrays[0] if len(arrays) == 1 else np.stack(arrays, axis=-1)


def _check_geometry(path: Path, prefix: str, depth: np.ndarray, normal: np.ndarray) -> None:
    """Depth > 0 or +inf; unit normals where depth is finite (channel names with `prefix`)."""
    bad = int(((depth <= 0) | (np.isinf(depth) & (depth < 0))).sum())
    if bad:
        raise SSCTError(f"{path}: channel '{prefix}depth' has {bad} pixel(s) <= 0 (expected > 0 or +inf)")
    norm = np.linalg.norm(normal, axis=-1)
    bad = int((np.abs(norm - 1) > NORMAL_TOLERANCE)[np.isfinite(depth)].sum())
    if bad:
        raise SSCTError(f"{path}: channel '{prefix}normal' has {bad} non-unit normal(s) on surface pixels")


def _load_layer1(path: Path, channels: dict, shape) -> Layer1 | None:
    """The `layer1.*` channels of a GBuffer file (all or none), validated like layer 0's."""
    names = {layer: channel_names(LAYER1_PREFIX + layer, comps) for layer, comps in LAYER1.items()}
    present = [n for ns in names.values() for n in ns if n in channels]
    if not present:
        return None
    arrays = {}
    for layer, ns in names.items():
        for name in ns:
            if name not in channels:
                raise SSCTError(f"{path}: channel '{name}' is missing (a second layer needs every "
                                f"layer1.* channel; found {present[0]})")
        arrays[layer] = _read_layer(path, channels, ns, shape)
    _check_geometry(path, LAYER1_PREFIX, arrays["depth"], arrays["normal"])
    if np.isinf(arrays["direct"]).any():
        raise SSCTError(f"{path}: channel 'layer1.direct' has Inf values")
    return Layer1(**arrays)


def table_glossy_albedo(camera: Camera, depth: np.ndarray, normal: np.ndarray,
                        roughness: np.ndarray, f0: np.ndarray) -> np.ndarray:
    """HxWx3 glossy albedo from the GGX table (`brdf_table.directional_albedo`) at the view
    cosine |dot(N, -V)| (V from the pixel centre through its depth); 0 where there is no
    surface or no glossy lobe (f0 = 0)."""
    from .brdf_table import directional_albedo
    surface = np.isfinite(depth) & (depth > 0)
    px, py = camera.pixel_grid()
    p = camera.pixel_to_view(px, py, np.where(surface, depth, 1.0))
    v = p / np.linalg.norm(p, axis=-1, keepdims=True)
    cos = np.abs(np.sum(normal.astype(np.float64) * -v, axis=-1))
    lobe = surface & (f0.max(axis=-1) > 0)
    a = directional_albedo(np.where(lobe, roughness, 0.0), np.where(lobe, cos, 1.0), f0)
    return np.where(lobe[..., None], a, 0.0).astype(np.float32)


# --------------------------------------------------------------------------- rendering
GEOMETRY_AOVS = "dd:depth,nn:sh_normal,pp:position"


def scene_camera(loaded, width: int, height: int) -> Camera:
    """The scene's first sensor as a `Camera` at the requested resolution."""
    import mitsuba as mi
    sensor = loaded.sensor()
    if "Perspective" not in type(sensor).__name__ and "Perspective" not in str(sensor).split("[")[0]:
        raise SSCTError(f"scene {loaded.name}: sensor is {str(sensor).split('[')[0]}, "
                        "only a perspective camera is supported")
    p = mi.traverse(sensor)
    for k in ("principal_point_offset_x", "principal_point_offset_y"):
        if k in p and abs(float(p[k][0] if hasattr(p[k], "__len__") else p[k])) > 0:
            raise SSCTError(f"scene {loaded.name}: sensor has a {k}; only centred cameras are supported")
    to_world = np.array(p["to_world"].matrix, dtype=np.float64).reshape(4, 4)
    if to_world.ndim == 3:
        to_world = to_world[0]
    fov_x = float(np.ravel(np.array(p["x_fov"]))[0])
    return Camera(to_world=to_world, fov_x=fov_x, near_clip=float(p["near_clip"]),
                  far_clip=float(p["far_clip"]), width=int(width), height=int(height))


def pixel_centre_sensor(camera: Camera):
    """A Mitsuba sensor whose single stratified, non-jittered sample is each pixel's centre."""
    import mitsuba as mi
    return mi.load_dict({
        "type": "perspective", "fov": camera.fov_x, "fov_axis": "x",
        "near_clip": camera.near_clip, "far_clip": camera.far_clip,
        "to_world": mi.ScalarTransform4f(camera.to_world.tolist()),
        "film": {"type": "hdrfilm", "width": camera.width, "height": camera.height,
                 "rfilter": {"type": "box"}, "pixel_format": "rgb", "sample_border": False},
        "sampler": {"type": "stratified", "sample_count": 1, "jitter": False},
    })


def pixel_centre_rays(camera: Camera, pixels=None, spp: int = 1):
    """Mitsuba camera rays through the centres of `pixels` (flat indices; None = all), each
    repeated `spp` times: exactly the rays of `render_gbuffer` (origin moved by the near clip)."""
    import drjit as dr
    import mitsuba as mi
    sensor = pixel_centre_sensor(camera)
    n = camera.width * camera.height
    idx = dr.arange(mi.UInt32, n) if pixels is None else mi.UInt32(np.asarray(pixels, np.uint32))
    idx = dr.repeat(idx, spp) if spp > 1 else idx
    px = mi.Float(idx % camera.width) + 0.5
    py = mi.Float(idx // camera.width) + 0.5
    ray, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f(px / camera.width, py / camera.height), mi.Point2f(0.5))
    return ray


LAYER1_REHIT = 0.05       # the re-aimed ray must hit layer 1 within this share of its offset


def render_layer1(loaded, camera: Camera, direct_spp: int = DEFAULT_GBUFFER.direct_spp,
                  seed: int = DEFAULT_GBUFFER.seed) -> Layer1:
    """The second layer: each pixel-centre camera ray continues through its first hit
    (`spawn_ray`) to the next surface. Its `direct` is Mitsuba's `direct` estimate (emitter +
    BSDF sample, MIS, `direct_spp` times, minus emission) for a ray arriving from the side
    the surface's geometric normal faces: the continued ray itself when it arrives from that
    side, else the continued ray mirrored about the surface's tangent plane (the outside of a
    back face). That ray starts a small distance from the surface; where it does not hit the
    same point again (an occluder closer than the offset) `direct` is 0."""
    import drjit as dr
    import mitsuba as mi
    scene = loaded.scene
    n = camera.width * camera.height
    ray = pixel_centre_rays(camera)
    si0 = scene.ray_intersect(ray)
    ray1 = si0.spawn_ray(ray.d)
    si1 = scene.ray_intersect(ray1, si0.is_valid())
    hit = si0.is_valid() & si1.is_valid()
    ng = si1.n
    cos = dr.dot(ray1.d, ng)
    d_in = dr.select(cos < 0, ray1.d, ray1.d - 2.0 * cos * ng)
    offset = 1e-3 * (1.0 + dr.max(dr.abs(si1.p)))
    ray_out = mi.Ray3f(si1.p - offset * d_in, d_in)
    check = scene.ray_intersect(ray_out, hit)
    rehit = hit & check.is_valid() & (dr.abs(check.t - offset) <= LAYER1_REHIT * offset)
    integ = mi.load_dict({"type": "direct", "emitter_samples": 1, "bsdf_samples": 1})
    rng = mi.load_dict({"type": "independent", "sample_count": 1})
    total = mi.Color3f(0.0)
    for i in range(int(direct_spp)):
        rng.seed(int(seed) * 1_000_003 + 7919 + i, n)      # one independent stream per sample
        L, _, _ = integ.sample(scene, rng, ray_out, None, rehit)
        total = mi.Color3f(total + mi.Color3f(L))
        dr.eval(total)
    emission = mi.Color3f(check.emitter(scene, rehit).eval(check, rehit))
    direct = dr.select(rehit, dr.maximum(total / max(int(direct_spp), 1) - emission, 0.0), 0.0)
    dr.eval(direct)
    p_world = np.stack([np.asarray(si1.p[i], np.float64) for i in range(3)], -1)
    n_world = np.stack([np.asarray(si1.sh_frame.n[i], np.float64) for i in range(3)], -1)
    ok = np.asarray(hit).astype(bool)
    shape = (camera.height, camera.width)
    depth = np.where(ok, camera.world_to_view_points(p_world)[:, 2], np.inf).reshape(shape)
    nv = camera.world_to_view_normals(n_world)
    nv = nv / np.maximum(np.linalg.norm(nv, axis=-1, keepdims=True), 1e-30)
    normal = np.where(ok[:, None], nv, 0.0).reshape(shape + (3,))
    rgb = np.stack([np.asarray(direct[i], np.float32) for i in range(3)], -1).reshape(shape + (3,))
    ok2 = np.isfinite(depth) & (depth > 0)
    depth = np.where(ok2, depth, np.inf)
    return Layer1(depth=depth.astype(np.float32),
                  normal=np.where(ok2[..., None], normal, 0.0).astype(np.float32),
                  direct=np.where(ok2[..., None] & np.isfinite(rgb), rgb, 0.0).astype(np.float32))


def render_gbuffer(loaded, width: int, height: int, direct_spp: int = DEFAULT_GBUFFER.direct_spp,
                   albedo_spp: int = DEFAULT_GBUFFER.albedo_spp, seed: int = DEFAULT_GBUFFER.seed,
                   layers: int = DEFAULT_GBUFFER.layers) -> GBuffer:
    """Render the GBuffer of a loaded scene: one camera ray through each pixel centre.

    Mitsuba's `aov` integrator gives depth (ray distance t), shading normal and position;
    the nested `ssct_gbuffer` integrator gives the rest. t is converted to view z here.
    `layers` 2 adds the second layer (`render_layer1`, the `layer1.*` channels).
    """
    import time

    import drjit as dr
    import mitsuba as mi
    if width < 1 or height < 1:
        raise SSCTError(f"--res {width}x{height}: width and height must be >= 1")
    if direct_spp < 1 or albedo_spp < 1:
        raise SSCTError("--spp must be >= 1")
    if layers not in DEPTH_LAYERS:
        raise SSCTError(f"--layers: must be 1 or 2, got {layers}")
    camera = scene_camera(loaded, width, height)
    sensor = pixel_centre_sensor(camera)
    integrator = mi.load_dict({
        "type": "aov", "aovs": GEOMETRY_AOVS,
        "ssct": {"type": "ssct_gbuffer", "direct_samples": int(direct_spp),
                 "albedo_samples": int(albedo_spp), "seed": int(seed)},
    })
    t0 = time.perf_counter()
    mi.render(loaded.scene, sensor=sensor, integrator=integrator, spp=1, seed=seed)
    # Read the film's bitmap, whose struct names each channel. (The tensor mi.render
    # returns has a different channel count when a Python integrator is nested in `aov`.)
    bitmap = sensor.film().bitmap()
    data = np.array(bitmap, dtype=np.float32)
    names = [f.name for f in bitmap.struct_()]
    if len(names) != data.shape[-1]:
        raise SSCTError("internal: film channel names do not match the rendered image")
    ch = {n: data[..., i] for i, n in enumerate(names)}
    render_s = time.perf_counter() - t0

    def rgb(layer):
        return np.stack([ch[f"ssct.{layer}.{c}"] for c in RGB], axis=-1)

    position = np.stack([ch[f"pp.{c}"] for c in XYZ], axis=-1).astype(np.float64)
    normal_world = np.stack([ch[f"nn.{c}"] for c in XYZ], axis=-1).astype(np.float64)
    t = ch["dd.T"].astype(np.float64)
    surface = np.isfinite(t) & (t > 0) & (np.linalg.norm(normal_world, axis=-1) > 0.5)
    p_view = camera.world_to_view_points(position)
    depth = np.where(surface, p_view[..., 2], np.inf).astype(np.float32)
    n_view = camera.world_to_view_normals(normal_world)
    n_len = np.linalg.norm(n_view, axis=-1, keepdims=True)
    normal = np.where(surface[..., None], n_view / np.maximum(n_len, 1e-30), 0.0).astype(np.float32)
    surf3 = surface[..., None]
    g = GBuffer(
        depth=depth, normal=normal,
        emission=rgb("emission"),
        direct=np.where(surf3, rgb("direct"), 0.0).astype(np.float32),
        glossy_albedo=np.where(surf3, rgb("glossy_albedo"), 0.0).astype(np.float32),
        roughness=np.where(surface, ch["ssct.roughness"], 0.0).astype(np.float32),
        f0=np.where(surf3, rgb("f0"), 0.0).astype(np.float32),
        albedo=np.where(surf3, rgb("albedo"), 0.0).astype(np.float32),
        camera=camera,
        scene={"name": loaded.name, "hash": loaded.content_hash, "overrides": loaded.overrides},
        meta={"direct_spp": int(direct_spp), "albedo_spp": int(albedo_spp), "seed": int(seed),
              "variant": mi.variant(), "mitsuba": mi.__version__, "drjit": dr.__version__,
              "render_s": round(render_s, 4)},
    )
    for layer in LAYERS:
        a = g.layer(layer)
        if layer != "depth" and not np.isfinite(a).all():
            raise SSCTError(f"scene {loaded.name}: Mitsuba produced non-finite '{layer}' values")
    from .scenes.loading import unsupported_bsdfs
    unsupported = unsupported_bsdfs(loaded)
    if unsupported:
        import sys
        g.meta["unsupported"] = unsupported
        for line in unsupported:
            print(f"ssct: warning: {line}", file=sys.stderr)
    return with_layer1(loaded, g, direct_spp, seed) if layers == 2 else g


def with_layer1(loaded, g: GBuffer, direct_spp: int | None = None, seed: int | None = None) -> GBuffer:
    """`g` (a one-layer GBuffer of `loaded`) with its second layer (`render_layer1`, the samples
    and seed of `g` unless given): what `render_gbuffer(..., layers=2)` returns. Modifies `g`."""
    import time
    t1 = time.perf_counter()
    spp = int(g.meta.get("direct_spp", DEFAULT_GBUFFER.direct_spp)) if direct_spp is None else int(direct_spp)
    sd = int(g.meta.get("seed", DEFAULT_GBUFFER.seed)) if seed is None else int(seed)
    g.layer1 = render_layer1(loaded, g.camera, spp, sd)
    # a pixel without layer 0 has no layer 1 (the aov and this ray agree on layer 0's hits)
    g.layer1.depth[~g.surface_mask] = np.inf
    g.meta["layers"] = 2
    g.meta["layer1_s"] = round(time.perf_counter() - t1, 4)
    return g
