"""The traced mask, the skips and the level bound of an uploaded frame, on the device.

Traced: finite depth (not sky), a glossy albedo above 0, finite roughness, and a normal longer
than MIN_NORMAL_LENGTH (float64 length of the float32 components); the skips (min_f0,
max_roughness) then leave pixels out. Only two scalars come back before the march: the level
bound (`level_bound`, a device reduction) and, through `dr.compress`, the traced pixel count.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import drjit as dr
import numpy as np

from ..base.errors import SSCTError
from ..base.jit_types import jit_types, upload as upload_array
from ..base.settings import setting
from .. import prefilter as pf
from .cones import cone_angle
from .constants import MIN_NORMAL_LENGTH
from .screen import exit_parameter
from .upload import DeviceFrame, upload
from ..base import exact


@dataclass
class Settings:
    """The skips (TraceParams fields): pixels left untraced by their f0 or roughness."""
    min_f0: float = setting(0.0, "skip: pixels with max(f0) <= min_f0 are not traced (0 = off)", place=14)
    max_roughness: float | None = setting(None, "skip: pixels with roughness > max_roughness are not traced (None = off)", place=15)

    def check(self) -> None:
        if not (math.isfinite(self.min_f0) and self.min_f0 >= 0):
            raise SSCTError(f"min_f0: must be a finite number >= 0, got {self.min_f0}")
        if self.max_roughness is not None and not (self.max_roughness >= 0):
            raise SSCTError(f"max_roughness: must be >= 0 or None, got {self.max_roughness}")

LEVEL_MARGIN = 0.01       # log2 margin on the level bound (covers float32 vs float64 footprints)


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



def level_bound(f: DeviceFrame, params: TraceParams, mask, camera, T) -> int:
    """Pre-filter levels the widest cone of the frame can reach (at most `params.levels`);
    `T`: the trace's types (`jit_types(params.precision)`).

    The footprint radius r(t) = t tan(cone) focal_px / z(t), z(t) = P.z + t R.z, grows
    monotonically with t for P.z > 0, so its maximum over a ray's march is at the ray's exit
    parameter (`exit_parameter`). The bound is the largest `footprint_level` of r(t_exit)
    over the traced pixels, computed in float64 on the device (one reduction) with a 1%
    margin on r, plus one for the trilinear blend's upper level, clamped to the pyramid depth:
    no lookup of `trace` can then tell the truncated pyramid from the full one. A frame of
    rays (every cone angle 0) needs 1 level.
    """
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
    tan_cone = D.Float(dr.tan(cone_angle(params.cone_mapping, T.Float(f.roughness),
                                         dr.opaque(T.Float, params.max_cone_angle))))
    iy, ix = pf.divmod_opaque(dr.arange(D.UInt32, H * W), dr.opaque(D.UInt32, W), o(1.0 / W))
    ix, iy = D.Float(ix) + 0.5, D.Float(iy) + 0.5
    z = D.Float(dr.select(mask, f.depth, 1.0))
    P = D.Vector3f((1.0 - 2.0 * ix / Wf) * tx * z, (1.0 - 2.0 * iy / Hf) * ty * z, z)
    V = exact.normalize(P)
    N = exact.normalize(D.Vector3f(f.normal))
    N = dr.select(dr.dot(N, -V) < 0, -N, N)
    R = V - 2.0 * dr.dot(V, N) * N
    t_exit = exit_parameter(P, R, tx, ty, near, far, max_t)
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
