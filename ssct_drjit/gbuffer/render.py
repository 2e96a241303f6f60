"""Rendering the GBuffer with Mitsuba: the scene's camera, pixel-centre sensors and rays, both
layers. Needs a Mitsuba variant when called; imports nothing of Mitsuba at load time."""
from __future__ import annotations

import numpy as np

from ..base.errors import SSCTError
from ..base.variant import plugin_module
from .buffer import LAYERS, RGB, XYZ, GBuffer, Layer1
from .camera import Camera
from .settings import DEFAULT_GBUFFER, DEPTH_LAYERS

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


def camera_sensor(camera: Camera, sampler: dict):
    """A Mitsuba perspective sensor at `camera`: box filter, RGB film, the given sampler."""
    import mitsuba as mi
    return mi.load_dict({
        "type": "perspective", "fov": camera.fov_x, "fov_axis": "x",
        "near_clip": camera.near_clip, "far_clip": camera.far_clip,
        "to_world": mi.ScalarTransform4f(camera.to_world.tolist()),
        "film": {"type": "hdrfilm", "width": camera.width, "height": camera.height,
                 "rfilter": {"type": "box"}, "pixel_format": "rgb", "sample_border": False},
        "sampler": sampler,
    })


def pixel_centre_sensor(camera: Camera):
    """A sensor whose single stratified, non-jittered sample is each pixel's centre."""
    return camera_sensor(camera, {"type": "stratified", "sample_count": 1, "jitter": False})


def path_sensor(camera: Camera, spp: int):
    """A sensor with `spp` independent samples per pixel (for full path-traced images)."""
    return camera_sensor(camera, {"type": "independent", "sample_count": spp})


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
    plugin_module(f"{__package__}.integrator")     # `ssct_gbuffer`, registered for this variant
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
    from ..scenes.loading import unsupported_bsdfs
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
