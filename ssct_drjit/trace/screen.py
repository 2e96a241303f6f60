"""What every tracing method shares: the screen, the opaque settings, the kernel's shape, the
pixel's surface and the per-lane outputs.

Spaces and units: view space is Mitsuba camera space (x left, y up, z forward, scene units);
pixel coordinates are continuous level-0 pixels with (0, 0) the top-left corner and pixel
centres at i + 0.5; angles are radians; t is the ray parameter in view units.

Every camera and parameter number enters the kernels as an opaque Dr.Jit scalar (`Screen`,
`OpaqueParams`), so another resolution, camera or threshold reuses the compiled kernels; only
what `KernelShape` holds is baked into their code.
"""
from __future__ import annotations

from dataclasses import dataclass

import drjit as dr

from .. import prefilter as pf
from ..base.errors import SSCTError
from ..base.jit_types import jit_types
from ..base.settings import setting
from . import constants
from .constants import MISS_UV
from ..base import exact


@dataclass
class Settings:
    """The screen's edge fade (a TraceParams field)."""
    edge_fade: float = setting(0.1, "fade-out border width, fraction of the screen width/height", place=6)

    def check(self) -> None:
        if not (0 <= self.edge_fade <= 0.5):
            raise SSCTError(f"edge_fade: must lie in [0, 0.5], got {self.edge_fade}")


@dataclass
class Screen:
    """Projection of view-space points to level-0 pixels; every field a Dr.Jit scalar (opaque)."""
    width: object
    height: object
    tx: object          # tan(fov_x / 2)
    ty: object          # tan(fov_y / 2)
    near: object
    far: object
    focal_px: object    # W / (2 tx)
    max_t: object       # bound on t (view units)

    def project(self, q):
        """View point -> (u, v) pixels."""
        u = self.width * 0.5 * (1.0 - q.x / (q.z * self.tx))
        v = self.height * 0.5 * (1.0 - q.y / (q.z * self.ty))
        return u, v

    def inside(self, q, u, v):
        """Point in front of the near plane, before the far plane, projecting inside the image."""
        return ((q.z > self.near) & (q.z <= self.far) & (u >= 0.0) & (u < self.width)
                & (v >= 0.0) & (v < self.height))


@dataclass
class OpaqueParams:
    """The numeric TraceParams as opaque Dr.Jit scalars (a sweep over them does not recompile)."""
    max_steps: object
    growth: object
    refine_steps: object
    thickness: object
    epsilon: object
    edge_fade: object
    initial_step_px: object
    max_cone_angle: object
    refine_min_px: object   # constants.REFINE_MIN_PX
    refine_min_dz: object   # constants.REFINE_MIN_DEPTH * epsilon
    max_sub: object         # params.MAX_SUB_STEPS: cells a flagged step's walk may visit


@dataclass(frozen=True)
class KernelShape:
    """What shapes a method kernel's code (with its repr, the frozen function's key; the level
    count is not part of it: it enters as the opaque tables["max_level"])."""
    components: tuple
    precision: str
    cone_mapping: str
    max_rejections: int
    fade: bool          # edge_fade > 0
    first_hit: bool     # growing march: walk the steps that may hold an occluder (`hiz.first_texel`)
    march: str          # 'growing' (x growth steps) or 'hiz' (the min-depth pyramid walk)
    mode: str           # Dr.Jit loop mode
    method: str = "ssct"        # a name of the method registry (`methods.get`)
    rays: int = 1               # adjacent lanes per pixel: sssr's rays, ssct-subcones' sub-cones
    fallback: bool = False      # blend the probe by 1 - confidence (`fallback.probe_radiance`)
    parallax: bool = True       # probe: distance-corrected lookup direction
    resolve: bool = False       # sssr: also return each lane's sample for the ratio resolve
    layers: int = 1             # 2: layer 1 closes layer 0's slab (`hiz.slab`) and can be hit
    depth_filter: str = "plain"  # how the pre-filter's depth was filtered (`prefilter.sample` reads it)


@dataclass
class KernelFrame:
    """The device arrays a method kernel reads: the lanes to trace and the full-frame sanitised
    channels (`upload.DeviceFrame`), the pre-filter, and the optional min-depth pyramid and probe."""
    lanes: object           # UInt32 flat pixel index per lane
    depth: object           # Float, view z
    normal: object          # Vector3f, view space
    glossy_albedo: object   # Vector3f
    roughness: object       # Float, GGX alpha
    atlas: dict             # prefilter.Prefiltered.atlas
    tables: dict            # prefilter.Prefiltered.tables
    pyramid: object = None  # hiz.min_pyramid (first-hit growing march, hiz march)
    probe: object = None    # probe.ProbeView (fallback 'probe')


class PrefView:
    """What `prefilter.sample` reads of a Prefiltered: the atlas and tables (Dr.Jit arrays) and
    the static layout (components, precision). Built inside the frozen function."""

    def __init__(self, atlas, tables, levels, components, precision, depth_filter="plain"):
        self.atlas, self.tables, self.levels = atlas, tables, levels
        self.components, self.precision = dict(components), precision
        self.depth_filter = depth_filter
        self.types = jit_types(precision)


def make_screen(T, camera, max_t: float) -> Screen:
    def opaque(x):
        return dr.opaque(T.Float, float(x))
    return Screen(opaque(camera.width), opaque(camera.height), opaque(camera.tan_half_fov_x),
                  opaque(camera.tan_half_fov_y), opaque(camera.near_clip), opaque(camera.far_clip),
                  opaque(camera.width / (2.0 * camera.tan_half_fov_x)), opaque(max_t))


def make_opaque_params(T, p) -> OpaqueParams:
    """`p`'s numbers and the march's constants (read from `trace.constants` at each call)."""
    def opaque(x):
        return dr.opaque(T.Float, float(x))
    return OpaqueParams(dr.opaque(T.UInt32, int(p.max_steps)), opaque(p.growth), dr.opaque(T.UInt32, int(p.refine_steps)),
                        opaque(p.thickness), opaque(p.epsilon), opaque(p.edge_fade), opaque(p.initial_step_px),
                        opaque(p.max_cone_angle), opaque(constants.REFINE_MIN_PX),
                        opaque(constants.REFINE_MIN_DEPTH * p.epsilon), opaque(constants.MAX_SUB_STEPS))


def prefiltered_view(frame: KernelFrame, shape: KernelShape) -> PrefView:
    return PrefView(frame.atlas, frame.tables, None, shape.components, shape.precision, shape.depth_filter)


@dataclass
class Surface:
    """A lane's pixel: its view position P (pixel centre at its depth z), view direction V and
    normal N (normalised, flipped toward the viewer), GGX alpha and glossy albedo."""
    z: object
    P: object
    V: object
    N: object
    alpha: object
    glossy_albedo: object


def surface(frame: KernelFrame, screen: Screen, T) -> Surface:
    """Gather the lanes' pixels and place them in view space."""
    import mitsuba as mi
    idx = frame.lanes
    W = screen.width
    H = screen.height
    z = T.Float(dr.gather(mi.Float, frame.depth, idx))
    n_pix = T.Vector3f(dr.gather(mi.Vector3f, frame.normal, idx))
    glossy_albedo = T.Vector3f(dr.gather(mi.Vector3f, frame.glossy_albedo, idx))
    alpha = T.Float(dr.gather(mi.Float, frame.roughness, idx))
    px = T.Float(idx % T.UInt32(W)) + 0.5
    py = T.Float(idx // T.UInt32(W)) + 0.5
    P = T.Vector3f((1.0 - 2.0 * px / W) * screen.tx * z, (1.0 - 2.0 * py / H) * screen.ty * z, z)
    V = exact.normalize(P)
    N = exact.normalize(n_pix)
    N = dr.select(dr.dot(N, -V) < 0, -N, N)
    return Surface(z, P, V, N, alpha, glossy_albedo)


def initial_step(P, R, screen: Screen, opaque: OpaqueParams, T):
    """step_0 (view units): the first step moves the projection by initial_step_px pixels."""
    dxy = T.Vector2f(R.x * P.z - P.x * R.z, R.y * P.z - P.y * R.z)
    px_per_unit = screen.focal_px * dr.norm(dxy) / (P.z * P.z)
    return opaque.initial_step_px / dr.maximum(px_per_unit, 1e-8)


def px_per_unit(Q, R, screen: Screen):
    """|d(u, v)/dt| at view point Q on a ray of direction R: level-0 pixels per view unit of t."""
    dxy = (R.x * Q.z - Q.x * R.z, R.y * Q.z - Q.y * R.z)
    return screen.focal_px * dr.sqrt(dxy[0] * dxy[0] + dxy[1] * dxy[1]) / (Q.z * Q.z)


def exit_parameter(P, R, tx, ty, near, far, max_t):
    """Ray parameter where each ray leaves the march's domain: min(max_t, z = near (R.z < 0),
    z = far (R.z > 0), the 4 side planes x = +-z tx, y = +-z ty)."""
    t_exit = dr.zeros(type(P.z), dr.width(P.z)) + max_t
    for c, tan_half in ((0, tx), (1, ty)):
        for sign in (1.0, -1.0):
            g0 = sign * P[c] - tan_half * P.z
            g1 = sign * R[c] - tan_half * R.z
            t_exit = dr.minimum(t_exit, dr.select(g1 > 0, dr.maximum(-g0 / g1, 0.0), dr.inf))
    t_near = dr.select(R.z < 0, (near - P.z) / R.z, dr.inf)
    t_far = dr.select(R.z > 0, (far - P.z) / R.z, dr.inf)
    return dr.maximum(dr.minimum(t_exit, dr.minimum(t_near, t_far)), 0.0)


def footprint(P, R, t, tan_cone, pref, screen: Screen):
    """The cone at ray parameter t: its point Q, projection (u, v) and pre-filter `mip_level`
    (radius_px = t tan(cone_angle) focal_px / z, `prefilter.footprint_level`)."""
    Q = P + t * R
    u, v = screen.project(Q)
    mip_level = pf.footprint_level(t * tan_cone * screen.focal_px / Q.z, pref)
    return Q, u, v, mip_level


def hit_colour(pref, u, v, mip_level, ok, on1, layers: int, z_hit=None):
    """The pre-filtered colour at an accepted hit (layer 1's where the hit is on it); `z_hit`
    unused (the signature of `ssct.cone`'s colour)."""
    if layers == 2:
        return (pf.sample(pref, "direct", u, v, mip_level, ok & ~on1)
                + pf.sample(pref, "direct1", u, v, mip_level, ok & on1))
    return pf.sample(pref, "direct", u, v, mip_level, ok)


def edge_fade(s, width):
    """Smoothstep from the border: 0 at s = 0 or 1, 1 further than `width` inside."""
    x = dr.clip(dr.minimum(s, 1.0 - s) / width, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def confidence(u, v, ok, screen: Screen, opaque: OpaqueParams, shape: KernelShape, T):
    """The poster's edge fade: fade(u / W) fade(v / H) on accepted hits, 0 elsewhere."""
    fade = (edge_fade(u / screen.width, opaque.edge_fade) * edge_fade(v / screen.height, opaque.edge_fade)
            if shape.fade else T.Float(1.0))
    return dr.select(ok, fade, 0.0)


def finite(x):
    return dr.select(dr.isfinite(x), x, 0.0)


def finite3(x, T):
    return T.Vector3f(finite(x.x), finite(x.y), finite(x.z))


def lane_outputs(reflection, conf, u, v, ok, steps, refine_iterations, T) -> tuple:
    """(reflection Vector3f, confidence, hit_u, hit_v, steps, refine_iterations) per lane, all
    finite; hit_u / hit_v MISS_UV without a hit."""
    import mitsuba as mi
    return (finite3(reflection, T), mi.Float(dr.clip(finite(conf), 0.0, 1.0)),
            mi.Float(dr.select(ok & dr.isfinite(u), u, MISS_UV)), mi.Float(dr.select(ok & dr.isfinite(v), v, MISS_UV)),
            steps, refine_iterations)
