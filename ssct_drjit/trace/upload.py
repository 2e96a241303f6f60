"""Upload and sanitisation: a GBuffer frame crosses to the device once, one flat float32 array
per channel, sanitised there (nothing non-finite reaches the kernels; README "Invalid GBuffer
input"): depth NaN / <= 0 / -inf -> sky (+inf); colours non-finite -> 0, clamped >= 0; normals
non-finite -> 0; roughness NaN/inf -> not traced (`rough_ok`), else clamped to [0, 1].
Sanitised inputs are float32 in both precisions (then cast to the trace precision)."""
from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import numpy as np

from ..base.errors import SSCTError
from ..base.jit_types import upload as upload_array
from ..base.settings import setting
from ..gbuffer.settings import DEPTH_LAYERS as LAYERS

TRACE_CHANNELS = ("depth", "normal", "direct")   # what the march (depth) and the shading read
LAYER1_CHANNELS = ("depth1", "direct1")           # ... and with layers 2: layer 1's slab back and colour


@dataclass
class Settings:
    """The depth layers the march reads (a TraceParams field)."""
    layers: int = setting(1, "depth layers the march reads: 1 (as the poster: `thickness` behind every surface) or 2 (layer 1 closes layer 0's slab where it is a back face; needs a GBuffer with layer1.* channels)", place=28)

    def check(self) -> None:
        if isinstance(self.layers, bool) or self.layers not in LAYERS:
            raise SSCTError(f"layers: must be 1 or 2, got {self.layers!r}")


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
