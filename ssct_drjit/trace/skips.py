"""Upload, sanitisation, the traced mask, the skips and the level bound: all on the device.

A frame crosses to the device once (`upload`: one flat float32 array per GBuffer channel);
everything per pixel after that is a Dr.Jit kernel. Only two scalars come back before the
march: the level bound (`level_bound`, a device reduction) and, through `dr.compress`,
the number of traced pixels.

Sanitisation (nothing non-finite leaves the tracer; README "Invalid GBuffer input"):
depth NaN / <= 0 / -inf -> sky (+inf); colours non-finite -> 0, clamped >= 0; normals
non-finite -> 0; roughness NaN/inf -> pixel not traced, else clamped to [0, 1]; normals of
length <= MIN_NORMAL_LENGTH (float64 length of the float32 components) -> not traced.
Sanitised inputs are float32 in both precisions (then cast to the trace precision).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import drjit as dr
import numpy as np

from ..jit_types import jit_types, upload as upload_array
from .. import prefilter as pf
from .cones import CONE_MAPPINGS
from .params import MIN_NORMAL_LENGTH, TraceParams

LEVEL_MARGIN = 0.01       # log2 margin on the level bound (covers float32 vs float64 footprints)
TRACE_CHANNELS = ("depth", "normal", "direct")   # what the march (depth) and the shading read
LAYER1_CHANNELS = ("depth1", "direct1")           # ... and with layers 2: layer 1's slab back and colour


@dataclass
class DeviceFrame:
    """A sanitised GBuffer frame on the device, float32, flat row-major (index = y W + x)."""
    height: int
    width: int
    depth: object           # Float, view z; +inf = sky
    normal: object          # Vector3f, view space, not normalised (non-finite -> 0)
    direct: object          # Vector3f, >= 0
    glossy_albedo: object   # Vector3f, >= 0
    roughness: object       # Float in [0, 1] (0 where non-finite)
    rough_ok: object        # Bool: roughness was finite
    f0_max: object | None   # Float max(f0) with non-finite -> 0 (uploaded only for the min_f0 skip)
    depth1: object = None   # layers 2: Float, layer 1's view z where it closes layer 0's slab, else +inf
    direct1: object = None  # layers 2: Vector3f, layer 1's direct (>= 0)


def _channel(name, a, H, W):
    """Host array -> (components, HxWxC view) after checking its size (HxW = 1 component)."""
    a = np.asarray(a)
    if a.ndim == 2:
        a = a[..., None]
    if a.shape[:2] != (H, W):
        from ..errors import SSCTError
        raise SSCTError(f"gbuffer: channel '{name}' has size {a.shape[1]}x{a.shape[0]}, the frame is {W}x{H}")
    return a.shape[2], a


def _upload_rgb(name, a, H, W):
    import mitsuba as mi
    c, arr = _channel(name, a, H, W)
    x = upload_array(mi.Float, arr, np.float32)
    if c == 3:
        return dr.unravel(mi.Vector3f, x)
    if c == 1:
        return mi.Vector3f(x, x, x)
    from ..errors import SSCTError
    raise SSCTError(f"gbuffer: channel '{name}' has {c} components, expected 1 or 3")


def _finite_nonneg(x):
    return dr.select(dr.isfinite(x), dr.maximum(x, 0.0), 0.0)


def upload(gbuffer, need_f0: bool = False, layers: int = 1) -> DeviceFrame:
    """One upload of the channels the tracer reads, sanitised on the device. `layers` 2 also
    uploads layer 1 (`gbuffer.Layer1`) and keeps its depth only where it closes layer 0's slab
    (`Layer1.slab_back`'s rule: a back face behind a layer-0 surface; +inf elsewhere)."""
    import mitsuba as mi
    H, W = int(gbuffer.height), int(gbuffer.width)
    depth = upload_array(mi.Float, _channel("depth", gbuffer.depth, H, W)[1], np.float32)
    normal = _upload_rgb("normal", gbuffer.normal, H, W)
    direct = _upload_rgb("direct", gbuffer.direct, H, W)
    albedo = _upload_rgb("glossy_albedo", gbuffer.glossy_albedo, H, W)
    rough = upload_array(mi.Float, _channel("roughness", gbuffer.roughness, H, W)[1], np.float32)
    f0_max = None
    if need_f0:
        f0 = _upload_rgb("f0", gbuffer.f0, H, W)
        f0 = dr.select(dr.isfinite(f0), f0, 0.0)
        f0_max = dr.maximum(dr.maximum(f0.x, f0.y), f0.z)
    rough_ok = dr.isfinite(rough)
    depth0 = dr.select(depth > 0, depth, dr.inf)          # NaN, <= 0, -inf -> sky
    depth1 = direct1 = None
    if layers == 2:
        l1 = gbuffer.layer1
        if l1 is None:
            from ..errors import SSCTError
            raise SSCTError("layers: 2 needs a GBuffer with a second layer (layer1.* channels: "
                            "ssct gbuffer --layers 2)")
        d1 = upload_array(mi.Float, _channel("layer1.depth", l1.depth, H, W)[1], np.float32)
        n1 = _upload_rgb("layer1.normal", l1.normal, H, W)
        direct1 = _finite_nonneg(_upload_rgb("layer1.direct", l1.direct, H, W))
        # the pixel's view direction (x left, y up: camera.pixel_to_view at z = 1); sizes and
        # angles opaque, so another camera reuses the kernel
        cam = gbuffer.camera
        W_u, W_f, H_f = dr.opaque(mi.UInt32, W), dr.opaque(mi.Float, W), dr.opaque(mi.Float, H)
        i = dr.arange(mi.UInt32, H * W)
        px = mi.Float(i % W_u) + 0.5
        py = mi.Float(i // W_u) + 0.5
        d = mi.Vector3f((1.0 - 2.0 * px / W_f) * dr.opaque(mi.Float, cam.tan_half_fov_x),
                        (1.0 - 2.0 * py / H_f) * dr.opaque(mi.Float, cam.tan_half_fov_y), 1.0)
        back = dr.dot(dr.select(dr.isfinite(n1), n1, 0.0), d) > 0
        closes = dr.isfinite(d1) & (d1 > 0) & dr.isfinite(depth0) & (d1 > depth0) & back
        depth1 = dr.select(closes, d1, dr.inf)
    return DeviceFrame(
        height=H, width=W,
        depth=depth0,
        normal=dr.select(dr.isfinite(normal), normal, 0.0),
        direct=_finite_nonneg(direct),
        glossy_albedo=_finite_nonneg(albedo),
        roughness=dr.clip(dr.select(rough_ok, rough, 0.0), 0.0, 1.0),
        rough_ok=rough_ok,
        f0_max=f0_max, depth1=depth1, direct1=direct1)


def traced_mask_device(f: DeviceFrame):
    """Bool per pixel: what the tracer traces before the skips (see the module doc)."""
    n64 = jit_types("float64").Vector3f(f.normal)
    length = dr.norm(n64)
    ga = f.glossy_albedo
    return (dr.isfinite(f.depth) & (dr.maximum(dr.maximum(ga.x, ga.y), ga.z) > 0) & f.rough_ok
            & (length > MIN_NORMAL_LENGTH))


def skipped_device(f: DeviceFrame, params: TraceParams):
    """Bool per pixel: what the skips of `params` leave out (min_f0, max_roughness; both off by default)."""
    out = f.depth != f.depth                 # all False (depth is never NaN after sanitising)
    if params.min_f0 > 0:
        out |= f.f0_max <= dr.opaque(type(f.depth), params.min_f0)
    if params.max_roughness is not None:
        out |= f.roughness > dr.opaque(type(f.depth), params.max_roughness)
    return out


def frame_mask(f: DeviceFrame, params: TraceParams):
    return traced_mask_device(f) & ~skipped_device(f, params)



def level_bound(f: DeviceFrame, params: TraceParams, mask, camera) -> int:
    """Pre-filter levels the widest cone of the frame can reach (at most `params.levels`).

    The footprint radius r(t) = t tan(cone) focal_px / z(t), z(t) = P.z + t R.z, grows
    monotonically with t for P.z > 0, so its maximum over a ray's march is at the ray's exit
    parameter (`_exit_parameter`). The bound is the largest `footprint_level` of r(t_exit)
    over the traced pixels, computed in float64 on the device (one reduction) with a 1%
    margin on r, plus one for the trilinear blend's upper level, clamped to the pyramid depth:
    no lookup of `trace` can then tell the truncated pyramid from the full one. A frame of
    rays (every cone angle 0) needs 1 level.
    """
    T = jit_types(params.precision)
    D = jit_types("float64")
    H, W = f.height, f.width
    full = pf.max_levels(H, W)
    cap = full if params.levels is None else min(int(params.levels), full)
    tx, ty = float(camera.tan_half_fov_x), float(camera.tan_half_fov_y)
    near, far = float(camera.near_clip), float(camera.far_clip)
    focal = float(W / (2.0 * camera.tan_half_fov_x))
    max_t = float(params.max_distance) if params.max_distance is not None else far

    # every number enters as an opaque scalar: another camera or size reuses the kernel
    o = lambda x: dr.opaque(D.Float, float(x))   # noqa: E731
    tx, ty, near, far, focal, max_t = (o(x) for x in (tx, ty, near, far, focal, max_t))
    Wf, Hf = o(W), o(H)
    tan_cone = D.Float(dr.tan(CONE_MAPPINGS[params.cone_mapping](T.Float(f.roughness),
                                                                dr.opaque(T.Float, params.max_cone_angle))))
    iy, ix = pf.divmod_opaque(dr.arange(D.UInt32, H * W), dr.opaque(D.UInt32, W), o(1.0 / W))
    ix, iy = D.Float(ix) + 0.5, D.Float(iy) + 0.5
    z = D.Float(dr.select(mask, f.depth, 1.0))
    P = D.Vector3f((1.0 - 2.0 * ix / Wf) * tx * z, (1.0 - 2.0 * iy / Hf) * ty * z, z)
    V = dr.normalize(P)
    N = dr.normalize(D.Vector3f(f.normal))
    N = dr.select(dr.dot(N, -V) < 0, -N, N)
    R = V - 2.0 * dr.dot(V, N) * N
    t_exit = _exit_parameter(P, R, tx, ty, near, far, max_t)
    z_exit = dr.maximum(P.z + t_exit * R.z, near)
    radius = t_exit * tan_cone * focal / z_exit
    m = D.Bool(mask)
    per_pixel = [dr.select(m, tan_cone, 0.0), dr.select(m & dr.isfinite(radius), radius, 0.0),
                 dr.select(m & ~dr.isfinite(radius), 1.0, 0.0)]
    dr.eval(per_pixel)                                   # one kernel, then three reductions
    stats = [dr.max(x) for x in per_pixel]
    dr.eval(stats)
    tan_max, r_max, bad = (float(s[0]) for s in stats)   # three scalars come back
    if not (tan_max > 0):
        return 1
    if bad > 0:
        return cap
    level = math.log2(max(2.0 * r_max * (1.0 + LEVEL_MARGIN), 1.0)) + LEVEL_MARGIN
    return max(1, min(cap, math.floor(level) + 2))


def _exit_parameter(P, R, tx, ty, near, far, max_t):
    """Ray parameter where each ray leaves the march's domain: min(max_t, z = near (R.z < 0),
    z = far (R.z > 0), the 4 side planes x = +-z tx, y = +-z ty); Dr.Jit float64."""
    t_exit = dr.zeros(type(P.z), dr.width(P.z)) + max_t
    for c, tan_half in ((0, tx), (1, ty)):
        for sign in (1.0, -1.0):
            g0 = sign * P[c] - tan_half * P.z
            g1 = sign * R[c] - tan_half * R.z
            t_exit = dr.minimum(t_exit, dr.select(g1 > 0, dr.maximum(-g0 / g1, 0.0), dr.inf))
    t_near = dr.select(R.z < 0, (near - P.z) / R.z, dr.inf)
    t_far = dr.select(R.z > 0, (far - P.z) / R.z, dr.inf)
    return dr.maximum(dr.minimum(t_exit, dr.minimum(t_near, t_far)), 0.0)


# --------------------------------------------------------------------------- host-side API
# For callers that want the masks as images (tests, sweeps, bench); `trace` itself never
# reads them back.


def traced_mask(gbuffer, params: TraceParams | None = None) -> np.ndarray:
    """HxW bool: pixels the tracer traces (after sanitisation), before the skips."""
    f = upload(gbuffer)
    return np.array(traced_mask_device(f), dtype=bool).reshape(f.height, f.width)


def skipped_pixels(gbuffer, params: TraceParams) -> np.ndarray:
    """HxW bool: pixels the skips of `params` leave out of the trace.

    min_f0 > 0: pixels with max(f0) <= min_f0 (non-finite f0 counts as 0);
    max_roughness set: pixels whose (sanitised) roughness exceeds it.
    Both off by default (min_f0 = 0, max_roughness = None): nothing is skipped.
    """
    params = params.validate()
    f = upload(gbuffer, need_f0=params.min_f0 > 0)
    return np.array(skipped_device(f, params), dtype=bool).reshape(f.height, f.width)


def levels_needed(gbuffer, params: TraceParams | None = None, mask: np.ndarray | None = None) -> int:
    """Pre-filter levels the widest cone of the frame can reach (at most `params.levels`);
    `mask` (HxW bool) replaces what `trace` traces (default). See `level_bound`."""
    import mitsuba as mi
    params = (params or TraceParams()).validate()
    f = upload(gbuffer, need_f0=params.min_f0 > 0)
    m = frame_mask(f, params) if mask is None else upload_array(mi.Bool, np.asarray(mask, bool))
    return level_bound(f, params, m, gbuffer.camera)
