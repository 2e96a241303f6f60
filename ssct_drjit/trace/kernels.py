"""The march, the refinement and the shading of `trace`, as Dr.Jit kernels.

Spaces and units: view space is Mitsuba camera space (x left, y up, z forward, scene
units); pixel coordinates are continuous level-0 pixels with (0, 0) the top-left corner and
pixel centres at i + 0.5; angles are radians; t is the ray parameter in view units.

Per traced pixel (compacted lanes, `idx` = flat pixel index):

1. P = view position of the pixel centre at its depth, N (flipped toward the viewer when
   dot(N, -V) < 0, normalised), V = normalize(P), mirror direction R = V - 2 dot(V, N) N;
2. `march`: Q_n = P + t_n R, t_0 = 0, t_{n+1} = t_n + step_0 growth^n, step_0 chosen so the
   first step moves the projection by `initial_step_px`; stops with a miss when Q leaves the
   screen, z <= near, z > far, t > max_t or after max_steps steps;
3. each lookup samples the pre-filter at the cone footprint: radius_px = t tan(cone_angle)
   focal_px / z, mip_level = log2(max(2 radius_px, 1)) (`prefilter.footprint_level`);
4. a candidate when Q is behind the sampled depth and the last step's depth range overlaps
   the slab [z_scene, z_scene (1 + thickness)];
5. `refine`: binary search from the midpoint of Q_{n-1}, Q_n, `refine_steps` halvings;
   `accept`: |z_ray - z_scene| < epsilon z_scene, not sky, on screen, filtered normal not
   facing along the ray; a rejected candidate resumes the march (at most max_rejections);
6. `shade`: confidence = fade(u / W) fade(v / H) (smoothstep border of width edge_fade),
   reflection = confidence * direct(hit, mip_level) * glossy_albedo(pixel).

Every camera and parameter number enters the kernels as an opaque Dr.Jit scalar (`Screen`,
`Knobs`), so another resolution, camera or threshold reuses the compiled kernels; only the
loop structure (max_rejections, cone mapping, channel layout, precision) is baked in. In 'symbolic'
mode the whole per-ray body is a frozen function (`dr.freeze`): a repeated frame replays the
recorded kernels without re-tracing Python.
"""
from __future__ import annotations

from dataclasses import dataclass

import drjit as dr

from .. import prefilter as pf
from . import hiz
from ..jit_types import jit_types
from .cones import CONE_MAPPINGS
from .params import MISS_UV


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
class Knobs:
    """The numeric TraceParams as opaque Dr.Jit scalars (a sweep over them does not recompile)."""
    max_steps: object
    growth: object
    refine_steps: object
    thickness: object
    epsilon: object
    edge_fade: object
    initial_step_px: object
    max_cone_angle: object
    refine_min_px: object   # params.REFINE_MIN_PX
    refine_min_dz: object   # params.REFINE_MIN_DEPTH * epsilon
    max_sub: object         # params.MAX_SUB_STEPS: cells a flagged step's walk may visit



def make_screen(T, camera, max_t: float) -> Screen:
    o = lambda x: dr.opaque(T.Float, float(x))   # noqa: E731
    return Screen(o(camera.width), o(camera.height), o(camera.tan_half_fov_x), o(camera.tan_half_fov_y),
                  o(camera.near_clip), o(camera.far_clip),
                  o(camera.width / (2.0 * camera.tan_half_fov_x)), o(max_t))


def make_knobs(T, p) -> Knobs:
    o = lambda x: dr.opaque(T.Float, float(x))   # noqa: E731
    from . import params as _p
    return Knobs(dr.opaque(T.UInt32, int(p.max_steps)), o(p.growth), dr.opaque(T.UInt32, int(p.refine_steps)),
                 o(p.thickness), o(p.epsilon), o(p.edge_fade), o(p.initial_step_px), o(p.max_cone_angle),
                 o(_p.REFINE_MIN_PX), o(_p.REFINE_MIN_DEPTH * p.epsilon), o(_p.MAX_SUB_STEPS))


class PrefView:
    """What `prefilter.sample` reads of a Prefiltered: the atlas and tables (Dr.Jit arrays) and
    the static layout (components, precision). Rebuilt inside the frozen function."""

    def __init__(self, atlas, tables, levels, components, precision, depth_filter="plain"):
        self.atlas, self.tables, self.levels = atlas, tables, levels
        self.components, self.precision = dict(components), precision
        self.depth_filter = depth_filter
        self.types = jit_types(precision)


@dataclass(frozen=True)
class Static:
    """What shapes the kernels' code (part of the frozen function's key; the level count is
    not: it enters as the opaque tables["max_level"])."""
    components: tuple
    precision: str
    cone_mapping: str
    max_rejections: int
    fade: bool          # edge_fade > 0
    first_hit: bool     # march: re-march steps that may hold an occluder (`hiz.first_texel`)
    march: str          # 'seed' (x growth steps) or 'hiz' (the min-depth pyramid walk)
    mode: str
    method: str = "ssct"        # 'ssct' (one cone per pixel) or 'sssr' (`rays` GGX samples, level 0)
    rays: int = 1               # sssr: lanes per pixel (adjacent lanes, see `trace`)
    fallback: bool = False      # blend the probe (`probe.lookup`) by 1 - confidence
    parallax: bool = True       # probe: distance-corrected lookup direction
    resolve: bool = False       # sssr: also return each lane's sample for `ratio_resolve`
    layers: int = 1             # 2: layer 1 closes layer 0's slab (`hiz.slab`) and can be hit
    depth_filter: str = "plain"  # how the pre-filter's depth was filtered (`prefilter.sample` reads it)


@dataclass
class Stochastic:
    """Per-lane inputs of stochastic SSR: which of its pixel's `rays` directions a lane traces,
    the seed (opaque), and the GGX albedo table without Fresnel, A(alpha, mu) (brdf_table)."""
    ray_id: object      # UInt32 per lane, 0 .. rays - 1
    seed: object        # UInt32 scalar (opaque)
    albedo_table: object   # Float, brdf_table.N_ALPHA x N_MU, row-major


def _smith_lambda(w, alpha):
    """Smith's Lambda of GGX for a local direction w (z = normal)."""
    tan2 = dr.maximum(w.x * w.x + w.y * w.y, 0.0) / dr.maximum(w.z * w.z, 1e-20)
    return 0.5 * (dr.sqrt(1.0 + alpha * alpha * tan2) - 1.0)


def sample_vndf(wo, alpha, u1, u2, T):
    """GGX visible normal for the local view direction wo (z up), Heitz 2018, isotropic alpha."""
    Vh = dr.normalize(T.Vector3f(alpha * wo.x, alpha * wo.y, wo.z))
    lensq = Vh.x * Vh.x + Vh.y * Vh.y
    inv = dr.rsqrt(dr.maximum(lensq, 1e-30))
    T1 = dr.select(lensq > 0, T.Vector3f(-Vh.y * inv, Vh.x * inv, 0.0), T.Vector3f(1.0, 0.0, 0.0))
    T2 = dr.cross(Vh, T1)
    r = dr.sqrt(u1)
    phi = 2.0 * dr.pi * u2
    t1 = r * dr.cos(phi)
    t2 = r * dr.sin(phi)
    s = 0.5 * (1.0 + Vh.z)
    t2 = (1.0 - s) * dr.sqrt(dr.maximum(1.0 - t1 * t1, 0.0)) + s * t2
    Nh = t1 * T1 + t2 * T2 + dr.sqrt(dr.maximum(1.0 - t1 * t1 - t2 * t2, 0.0)) * Vh
    return dr.normalize(T.Vector3f(alpha * Nh.x, alpha * Nh.y, dr.maximum(Nh.z, 1e-6)))


def _table_lookup(table, alpha, mu, T):
    """Bilinear lookup of brdf_table's A(alpha, mu) (nodes at sqrt(alpha) and mu, uniform)."""
    from ..brdf_table import N_ALPHA, N_MU
    x = dr.clip(dr.sqrt(dr.maximum(alpha, 0.0)), 0.0, 1.0) * (N_ALPHA - 1)
    y = dr.clip(mu, 0.0, 1.0) * (N_MU - 1)
    x0 = dr.minimum(dr.floor(x), N_ALPHA - 2.0)
    y0 = dr.minimum(dr.floor(y), N_MU - 2.0)
    fx, fy = x - x0, y - y0
    i = T.UInt32(x0) * N_MU + T.UInt32(y0)
    g = lambda k: dr.gather(T.Float, table, k)   # noqa: E731
    top = g(i) * (1.0 - fy) + g(i + 1) * fy
    bot = g(i + N_MU) * (1.0 - fy) + g(i + N_MU + 1) * fy
    return top * (1.0 - fx) + bot * fx


def sssr_direction(V, N, alpha, pix, sto: Stochastic, T):
    """One GGX sample per lane: (R, weight). R = V reflected about a visible normal sampled for
    wo = -V (exactly the mirror direction at alpha 0); weight = G1(R) / A(alpha, mu): Mitsuba's
    GGX sample weight without Fresnel over its mean, so glossy_albedo * weight * L averages to
    the lobe's integral (the lobe's Fresnel variation aside). 0 below the surface; at alpha 0
    exactly the seed's mirror direction and weight 1 (a delta lobe)."""
    import mitsuba as mi
    up = dr.select(dr.abs(N.z) < 0.999, T.Vector3f(0, 0, 1), T.Vector3f(1, 0, 0))
    t_axis = dr.normalize(dr.cross(up, N))
    b_axis = dr.cross(N, t_axis)
    wo = -V
    wo_l = T.Vector3f(dr.dot(wo, t_axis), dr.dot(wo, b_axis), dr.dot(wo, N))
    stream = mi.UInt32(sto.seed) * 128 + mi.UInt32(sto.ray_id) * 2      # (pixel, seed, ray) -> 2 numbers
    u1 = mi.sample_tea_float32(mi.UInt32(pix), stream, 8)
    u2 = mi.sample_tea_float32(mi.UInt32(pix), stream + 1, 8)
    m_l = sample_vndf(wo_l, alpha, T.Float(u1), T.Float(u2), T)
    m = dr.select(alpha > 0, t_axis * m_l.x + b_axis * m_l.y + N * m_l.z, N)   # alpha 0: the mirror
    R = V - 2.0 * dr.dot(V, m) * m
    r_l = T.Vector3f(dr.dot(R, t_axis), dr.dot(R, b_axis), dr.dot(R, N))
    g1 = dr.select(r_l.z > 0, 1.0 / (1.0 + _smith_lambda(r_l, alpha)), 0.0)
    norm = _table_lookup(sto.albedo_table, alpha, wo_l.z, T)
    weight = dr.select(alpha > 0, dr.select(norm > 1e-4, g1 / dr.maximum(norm, 1e-4), 0.0), 1.0)
    return R, weight, vndf_pdf(wo_l, m_l, alpha)


def ggx_d(cos_m, alpha):
    """GGX normal distribution D(m) for cos(theta_m)."""
    a2 = alpha * alpha
    c2 = cos_m * cos_m
    return a2 / (dr.pi * dr.square(c2 * (a2 - 1.0) + 1.0))


def vndf_pdf(wo_l, m_l, alpha):
    """Density of the reflected direction of a visible-normal sample: G1(wo) D(m) / (4 n.wo)."""
    g1_o = 1.0 / (1.0 + _smith_lambda(wo_l, alpha))
    return g1_o * ggx_d(m_l.z, alpha) / (4.0 * dr.maximum(wo_l.z, 1e-6))


def _edge_fade(s, width):
    x = dr.clip(dr.minimum(s, 1.0 - s) / width, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _depth_at(pref, u, v, mip_level, active, guide=None):
    return pf.sample(pref, "depth", u, v, mip_level, active, guide)


@dr.syntax
def march(P, R, t_start, step_start, steps_start, tan_cone, valid, pref, screen, k, mode, pyr=None, layers=1):
    """March loop over all lanes, from t_start (0, or where a rejected candidate left off)
    with the next step step_start. Returns (t, t_prev, step, steps, hit).
    (The walk of a flagged step stops one level finer than the cone's footprint level, as the
    `hiz` march's does: walking to level 0 under a wide cone cost 2.2x more for the same hits.)

    With a min-depth pyramid `pyr` (`TraceParams.first_hit`), a step whose segment may hold
    a depth texel in front of the ray (`maybe_occluded`) is walked cell by cell
    (`hiz.first_texel`), and its earliest crossing becomes the candidate step: the
    x1.5 step then cannot jump over an occluder, nor hand the bisection two crossings.
    `layers` 2: the slab behind a surface ends at layer 1 where layer 1 closes it (`hiz.slab`):
    a ray passing behind it goes on, a ray entering it from behind is a candidate too."""
    # --- loop state ----------------------------------------------------------
    t = type(t_start)(t_start)                # ray parameter of the current cone position Q_N
    t_prev = type(t_start)(t_start)           # ray parameter of the previous position Q_{N-1}
    step = type(step_start)(step_start)       # length of the next step (view units), grows by `growth`
    steps = type(steps_start)(steps_start)    # march steps taken (all rounds)
    hit = valid & False                       # stepped through the depth buffer between Q_{N-1} and Q_N
    active = valid & (steps < k.max_steps)    # still marching
    # -------------------------------------------------------------------------
    while dr.hint(active, label="march", mode=mode):
        t_prev = t
        t = t + step
        step = step * k.growth
        steps += 1
        Q = P + t * R
        u, v = screen.project(Q)
        on_screen = screen.inside(Q, u, v) & (t <= screen.max_t)
        cone_radius_px = t * tan_cone * screen.focal_px / Q.z
        mip_level = pf.footprint_level(cone_radius_px, pref)
        z_prev = P.z + t_prev * R.z
        z_scene, z_back, _ = hiz.slab(pref, u, v, mip_level, on_screen, k.thickness, layers, z_prev)
        hit = on_screen & (Q.z > z_scene) & (dr.minimum(z_prev, Q.z) < z_back)
        if pyr is not None:
            maybe, level = maybe_occluded(P, R, t_prev, pyr, screen, Q, u, v)
            flagged = on_screen & (steps > 1) & maybe
            found, s_lo, s_hi, _ = hiz.first_texel(P, R, t_prev, t, flagged, pyr, screen, k.thickness,
                                                   k.max_sub, mode, pref, tan_cone, dr.maximum(level, 1) - 1, cone_levels=True,
                                                   layers=layers)
            hit |= found
            t_prev = dr.select(found, s_lo, t_prev)
            t = dr.select(found, s_hi, t)
        active = on_screen & ~hit & (steps < k.max_steps)
    return t, t_prev, step, steps, hit


def maybe_occluded(P, R, t_a, pyr, screen, Qb, ub, vb):
    """Conservative: could a depth texel on the screen segment from t_a to the step's end Qb
    lie in front of the ray's deepest point there? The segment spans at most 2 x 2 cells of the pyramid level
    whose cells are at least as long as it; their minimum depth decides (4 gathers). Qb, ub, vb:
    the step's end point and its projection, which the march has at hand. Returns (maybe, that
    level): the walk of a flagged step starts one level below it."""
    Float = type(t_a)
    UInt32 = dr.uint32_array_t(Float)
    Int32 = dr.int32_array_t(Float)
    Qa = P + t_a * R
    ua, va = screen.project(Qa)
    span = dr.maximum(dr.maximum(dr.abs(ub - ua), dr.abs(vb - va)), 1.0)
    level = dr.minimum(UInt32(dr.ceil(dr.log2(span))), pyr.top)
    size = dr.exp2(Float(level))
    w_l = Int32(dr.gather(UInt32, pyr.width, level))
    h_l = Int32(dr.gather(UInt32, pyr.height, level))
    base = dr.gather(UInt32, pyr.offset, level)
    x0 = dr.clip(Int32(dr.floor(dr.minimum(ua, ub) / size)), 0, w_l - 1)
    x1 = dr.clip(Int32(dr.floor(dr.maximum(ua, ub) / size)), 0, w_l - 1)
    y0 = dr.clip(Int32(dr.floor(dr.minimum(va, vb) / size)), 0, h_l - 1)
    y1 = dr.clip(Int32(dr.floor(dr.maximum(va, vb) / size)), 0, h_l - 1)

    def cell(x, y):
        return dr.gather(Float, pyr.atlas, base + UInt32(y) * UInt32(w_l) + UInt32(x))

    d = dr.minimum(dr.minimum(cell(x0, y0), cell(x1, y0)), dr.minimum(cell(x0, y1), cell(x1, y1)))
    return dr.maximum(Qa.z, Qb.z) >= d, level


def px_per_unit(Q, R, screen):
    """|d(u, v)/dt| at view point Q on a ray of direction R: level-0 pixels per view unit of t."""
    dxy = (R.x * Q.z - Q.x * R.z, R.y * Q.z - Q.y * R.z)
    return screen.focal_px * dr.sqrt(dxy[0] * dxy[0] + dxy[1] * dxy[1]) / (Q.z * Q.z)


def _past_crossing(pref, Q, u, v, mip_level, active, on1, z_lo):
    """Is Q past the surface the refinement searches: behind layer 0, or (on1) in front of layer 1.
    z_lo: the ray's depth where the candidate step started (an edge-aware depth's guide)."""
    if on1 is None:
        return Q.z > _depth_at(pref, u, v, mip_level, active, z_lo)
    z_0 = _depth_at(pref, u, v, mip_level, active & ~on1, z_lo)
    z_1 = pf.sample(pref, "depth1", u, v, mip_level, active & on1)
    return dr.select(on1, Q.z < z_1, Q.z > z_0)


def _accept_test(pref, Q, R, u, v, mip_level, inside, k, on1, z_lo):
    """The accept rule at a refined point (see `accept`)."""
    if on1 is None:
        z_scene = pf.sample(pref, "depth", u, v, mip_level, inside, z_lo)
        good = inside & dr.isfinite(z_scene) & (dr.abs(Q.z - z_scene) < k.epsilon * z_scene)
        n_hit = pf.sample(pref, "normal", u, v, mip_level, good)
        return good & (dr.dot(n_hit, R) <= 0)
    z_0 = pf.sample(pref, "depth", u, v, mip_level, inside & ~on1, z_lo)
    z_1 = pf.sample(pref, "depth1", u, v, mip_level, inside & on1)
    z_scene = dr.select(on1, z_1, z_0)
    good = inside & dr.isfinite(z_scene) & (dr.abs(Q.z - z_scene) < k.epsilon * z_scene)
    n_hit = pf.sample(pref, "normal", u, v, mip_level, good & ~on1)
    return good & (on1 | (dr.dot(n_hit, R) <= 0))


@dr.syntax
def refine(P, R, t, t_prev, tan_cone, hit, pref, screen, k, mode, on1=None):
    """Binary search between Q_{N-1} and Q_N, only on lanes with a crossing (`hit`; the others
    keep i = 0): at most `refine_steps` halvings of the step, and none once the bracket left
    (+-dt around t_hit) both moves the projection by less than `refine_min_px` pixels (no
    depth texel can change the answer) and the ray's depth by less than `refine_min_dz` z
    (a small fraction of the epsilon tolerance). Returns (t_hit, iterations).
    `on1` (layers 2): lanes whose candidate entered the slab from behind, through layer 1:
    their search is on layer 1's depth, and "past the crossing" is in front of it."""
    UInt32 = dr.uint32_array_t(type(t))
    # --- loop state ----------------------------------------------------------
    z_lo = P.z + t_prev * R.z                 # the ray's depth where the step started (edge-aware guide)
    dt = 0.5 * (t - t_prev)                   # current binary-search step (view units)
    t_hit = t_prev + dt                       # refined ray parameter, starts at the midpoint of Q_{N-1}, Q_N
    i = UInt32(dr.select(hit, 0, 0))          # refinement iterations done
    refining = hit & (k.refine_steps > 0)     # lanes still searching
    # -------------------------------------------------------------------------
    while dr.hint(refining, label="refine", mode=mode):
        Q = P + t_hit * R
        u, v = screen.project(Q)
        cone_radius_px = t_hit * tan_cone * screen.focal_px / Q.z
        mip_level = pf.footprint_level(cone_radius_px, pref)
        dt = dt * 0.5
        behind = _past_crossing(pref, Q, u, v, mip_level, refining, on1, z_lo)
        t_hit = dr.select(behind, t_hit - dt, t_hit + dt)
        i += 1
        refining = (i < k.refine_steps) & ((dt * px_per_unit(Q, R, screen) >= k.refine_min_px)
                                           | (dt * dr.abs(R.z) >= k.refine_min_dz * Q.z))
    return t_hit, i


@dr.syntax
def accept(P, R, t_hit, tan_cone, hit, pref, screen, k, mode, on1=None, z_lo=None):
    """Hit validation at the refined position: on screen, not sky, within epsilon (relative
    to the sampled depth), and the filtered normal does not face along the ray.

    Written as a loop that runs once for the lanes with a candidate: a symbolic loop skips
    the SIMD packets in which no lane has one, where straight-line code would run every
    lane's (masked) lookups, in each of the max_rejections + 1 rounds."""
    # --- loop state ----------------------------------------------------------
    ok = hit & False                          # the candidate is accepted
    pending = type(hit)(hit)                  # lanes still to validate
    # -------------------------------------------------------------------------
    while dr.hint(pending, label="accept", mode=mode):
        Q = P + t_hit * R
        u, v = screen.project(Q)
        mip_level = pf.footprint_level(t_hit * tan_cone * screen.focal_px / Q.z, pref)
        inside = screen.inside(Q, u, v)
        ok = _accept_test(pref, Q, R, u, v, mip_level, inside, k, on1, z_lo)
        pending = pending & False
    return ok


def rays(idx, depth, normal, albedo, roughness, atlas, tables, screen: Screen, k: Knobs, st: Static,
         pyr=None, probe=None, sto: Stochastic | None = None, mark=None, key: str = ""):
    """SSCT (or stochastic SSR) of the compacted pixels `idx` (flat indices) of one frame.

    depth/normal/albedo/roughness: full-frame sanitised float32 device arrays (`skips.upload`);
    atlas/tables: the pre-filter's (`prefilter.Prefiltered`); probe: a `probe.ProbeView`
    (st.fallback). With st.method 'sssr', `idx` holds each traced pixel `st.rays` times in a
    row (one lane per direction, `sto.ray_id`), each lane traces one GGX sample with a zero
    cone (level-0 lookups); `average_rays` then averages the lanes of a pixel. Returns per lane
    (reflection Vector3f, confidence, hit_u, hit_v, steps, refine_iterations), all finite,
    and with st.resolve each lane's sample for `ratio_resolve`. `mark(name, *vars)` (profiling only, never when frozen)
    evaluates a phase's results. `key`: repr(st), for `rays_frozen` (see there).
    """
    import mitsuba as mi
    T = jit_types(st.precision)
    pref = PrefView(atlas, tables, None, st.components, st.precision, st.depth_filter)
    W = screen.width
    H = screen.height
    z = T.Float(dr.gather(mi.Float, depth, idx))
    n_pix = T.Vector3f(dr.gather(mi.Vector3f, normal, idx))
    glossy_albedo = T.Vector3f(dr.gather(mi.Vector3f, albedo, idx))
    alpha = T.Float(dr.gather(mi.Float, roughness, idx))
    px = T.Float(idx % T.UInt32(W)) + 0.5
    py = T.Float(idx // T.UInt32(W)) + 0.5

    # view-space position of the pixel centre, view and mirror directions
    P = T.Vector3f((1.0 - 2.0 * px / W) * screen.tx * z, (1.0 - 2.0 * py / H) * screen.ty * z, z)
    V = dr.normalize(P)
    N = dr.normalize(n_pix)
    N = dr.select(dr.dot(N, -V) < 0, -N, N)
    if st.method == "sssr":
        R, ray_weight, ray_pdf = sssr_direction(V, N, alpha, idx, sto, T)
        tan_cone = z * 0.0                      # a ray, not a cone: every lookup at level 0
    else:
        R = V - 2.0 * dr.dot(V, N) * N
        cone_angle = CONE_MAPPINGS[st.cone_mapping](alpha, k.max_cone_angle)
        tan_cone = dr.tan(cone_angle)

    # step_0: the first step moves the projection by initial_step_px pixels
    dxy = T.Vector2f(R.x * P.z - P.x * R.z, R.y * P.z - P.y * R.z)
    px_per_unit = screen.focal_px * dr.norm(dxy) / (P.z * P.z)
    step_0 = k.initial_step_px / dr.maximum(px_per_unit, 1e-8)
    valid = (P.z < screen.far) & dr.isfinite(step_0)
    if st.method == "sssr":
        valid &= ray_weight > 0                 # a sample below the surface adds nothing: not traced

    # march -> refine -> validate; a rejected candidate (the ray passed behind an object,
    # or the hit faces away) resumes the march, at most max_rejections times
    t = z * 0.0
    step = T.Float(step_0)
    steps = T.UInt32(dr.select(valid, 0, 0))
    marching = T.Bool(valid)
    ok = valid & False
    t_ok = z * 0.0
    refine_iterations = T.UInt32(dr.select(valid, 0, 0))
    two = st.layers == 2
    on1_ok = valid & False                      # the accepted hit is on layer 1 (layers 2)
    if st.march == "hiz":
        from .skips import _exit_parameter
        t = T.Float(step_0)                    # the walk starts one initial step away (no self-hit)
        t_end = _exit_parameter(P, R, screen.tx, screen.ty, screen.near, screen.far, screen.max_t)
        t_end = dr.minimum(t_end * (1.0 - 1e-6), screen.max_t)
    for _ in range(st.max_rejections + 1):
        if st.march == "hiz":
            hit, t_prev, t_c, it = hiz.first_texel(P, R, t, t_end, marching & (steps < k.max_steps), pyr,
                                                   screen, k.thickness, k.max_steps - steps, st.mode,
                                                   pref, tan_cone, cone_levels=True, layers=st.layers)
            steps += it
            t = dr.select(hit, t_c, t)
        else:
            t, t_prev, step, steps, hit = march(P, R, t, step, steps, tan_cone, marching, pref, screen, k,
                                                st.mode, pyr if st.first_hit else None, st.layers)
        if mark:
            mark("march", t, t_prev, step, steps, hit)
        on1 = None
        if two:
            # which face the candidate step entered the slab through: from behind layer 1
            Qc = P + t * R
            uc, vc = screen.project(Qc)
            lc = pf.footprint_level(t * tan_cone * screen.focal_px / Qc.z, pref)
            _, _, z_1 = hiz.slab(pref, uc, vc, lc, hit, k.thickness, 2, P.z + t_prev * R.z)
            on1 = hit & dr.isfinite(z_1) & (P.z + t_prev * R.z > z_1)
        t_hit, iters = refine(P, R, t, t_prev, tan_cone, hit, pref, screen, k, st.mode, on1)
        refine_iterations += iters
        if mark:
            mark("refine", t_hit, refine_iterations)
        accepted = accept(P, R, t_hit, tan_cone, hit, pref, screen, k, st.mode, on1, P.z + t_prev * R.z)
        t_ok = dr.select(accepted, t_hit, t_ok)
        if two:
            on1_ok = dr.select(accepted, on1, on1_ok)
        ok |= accepted
        marching = hit & ~accepted & (steps < k.max_steps)
        if mark:
            mark("refine", t_ok, ok, marching)

    # shade the accepted hit
    Q = P + t_ok * R
    u, v = screen.project(Q)
    mip_level = pf.footprint_level(t_ok * tan_cone * screen.focal_px / Q.z, pref)
    if two:
        direct = (pf.sample(pref, "direct", u, v, mip_level, ok & ~on1_ok)
                  + pf.sample(pref, "direct1", u, v, mip_level, ok & on1_ok))
    else:
        direct = pf.sample(pref, "direct", u, v, mip_level, ok)
    fade = (_edge_fade(u / W, k.edge_fade) * _edge_fade(v / H, k.edge_fade)) if st.fade else T.Float(1.0)
    confidence = dr.select(ok, fade, 0.0)
    radiance = confidence * direct
    if st.fallback:
        from ..probe import lookup
        probe_alpha = z * 0.0 if st.method == "sssr" else alpha    # a ray reads the sharp level
        radiance += (1.0 - confidence) * lookup(T, probe, P, R, probe_alpha, valid, st.parallax)
    lane_radiance = radiance
    if st.method == "sssr":
        radiance = radiance * ray_weight
    reflection = radiance * glossy_albedo

    def finite(x):
        return dr.select(dr.isfinite(x), x, 0.0)

    c_refl = T.Vector3f(finite(reflection.x), finite(reflection.y), finite(reflection.z))
    c_conf = mi.Float(dr.clip(finite(confidence), 0.0, 1.0))
    c_u = mi.Float(dr.select(ok & dr.isfinite(u), u, MISS_UV))
    c_v = mi.Float(dr.select(ok & dr.isfinite(v), v, MISS_UV))
    out = (c_refl, c_conf, c_u, c_v, steps, refine_iterations)
    if st.method == "sssr" and st.resolve:
        # each lane's sample for the ratio resolve: radiance, direction, hit point, density
        hit_point = dr.select(ok, Q, P)
        pdf = dr.select(valid & (alpha > 0), ray_pdf, 0.0)
        out += (T.Vector3f(finite(lane_radiance.x), finite(lane_radiance.y), finite(lane_radiance.z)),
                R, hit_point, T.Bool(ok), T.Float(finite(pdf)))
    if mark:
        mark("shade", *out)
    return out


def average_rays(out, ray_id, n_r):
    """Per-pixel outputs from per-lane ones (a pixel's `n_r` lanes adjacent): reflection and
    confidence averaged, hit position of ray 0, steps and refinement iterations summed.
    (Outside the frozen function: a block sum inside it made the fused march kernel 7-13x
    slower at 2-8 rays on the LLVM backend, measured.)"""
    refl, conf, u, v, steps, riter = out
    first = ray_id == 0
    dr.eval(refl, conf, u, v, steps, riter)
    return (type(refl)(*(dr.block_sum(refl[i], n_r) / n_r for i in range(3))),
            dr.block_sum(conf, n_r) / n_r,
            dr.block_sum(dr.select(first, u, 0.0), n_r), dr.block_sum(dr.select(first, v, 0.0), n_r),
            dr.block_sum(steps, n_r), dr.block_sum(riter, n_r))


@dr.syntax
def ratio_resolve(idx, rays, depth, normal, roughness, samples, screen: Screen, own, T, mode):
    """Stachowiak's (2015) ratio-estimator spatial resolve of stochastic SSR, per traced pixel p:

        sum_j L_j f_p(l_j) / pdf_j(l_j)  /  sum_j f_p(l_j) / pdf_j(l_j)

    over the `rays` samples j of p and of its 8 neighbours (3x3 pixels), l_j the direction from
    p's surface point to sample j's hit (its ray direction when it missed), f_p = D G1(v) G1(l)
    / (4 n.v) p's GGX lobe without Fresnel, pdf_j the density the neighbour drew l_j with.
    The result times p's glossy albedo is p's reflection. Pixels of alpha 0 (a delta lobe: no
    neighbour's ray has weight) keep their own rays' estimate `own`. `samples`: full-frame
    (pixel * rays + ray) arrays (radiance, direction, hit point, hit, pdf; pdf 0 = no sample)."""
    import mitsuba as mi
    W = screen.width
    H = screen.height
    L_s, D_s, X_s, ok_s, pdf_s = samples
    z = T.Float(dr.gather(mi.Float, depth, idx))
    N = dr.normalize(T.Vector3f(dr.gather(mi.Vector3f, normal, idx)))
    alpha = T.Float(dr.gather(mi.Float, roughness, idx))
    ix = idx % T.UInt32(W)
    iy = idx // T.UInt32(W)
    px = T.Float(ix) + 0.5
    py = T.Float(iy) + 0.5
    P = T.Vector3f((1.0 - 2.0 * px / W) * screen.tx * z, (1.0 - 2.0 * py / H) * screen.ty * z, z)
    V = dr.normalize(P)
    N = dr.select(dr.dot(N, -V) < 0, -N, N)
    wo = -V
    n_v = dr.maximum(dr.dot(N, wo), 1e-6)
    up = dr.select(dr.abs(N.z) < 0.999, T.Vector3f(0, 0, 1), T.Vector3f(1, 0, 0))
    t_axis = dr.normalize(dr.cross(up, N))
    b_axis = dr.cross(N, t_axis)
    wo_l = T.Vector3f(dr.dot(wo, t_axis), dr.dot(wo, b_axis), n_v)
    g1_o = 1.0 / (1.0 + _smith_lambda(wo_l, alpha))
    Int32 = dr.int32_array_t(T.Float)
    # --- loop state ----------------------------------------------------------
    total = T.Vector3f(0.0)                   # sum of L_j f_p / pdf_j
    weight = T.Float(0.0)                     # sum of f_p / pdf_j
    k = T.UInt32(0)                           # neighbour-sample index, 0 .. 9 rays - 1
    # -------------------------------------------------------------------------
    while dr.hint(k < 9 * rays, label="resolve", mode=mode):
        o = k // rays
        qx = Int32(ix) + Int32(o % 3) - 1
        qy = Int32(iy) + Int32(o // 3) - 1
        inside = (qx >= 0) & (qx < Int32(W)) & (qy >= 0) & (qy < Int32(H))
        lane = (T.UInt32(qy) * T.UInt32(W) + T.UInt32(qx)) * rays + k % rays
        pdf = dr.gather(T.Float, pdf_s, lane, inside)
        use = inside & (pdf > 0)
        L = dr.gather(T.Vector3f, L_s, lane, use)
        d = dr.gather(T.Vector3f, D_s, lane, use)
        X = dr.gather(T.Vector3f, X_s, lane, use)
        hit = dr.gather(T.Bool, ok_s, lane, use)
        l_dir = dr.normalize(dr.select(hit, X - P, d))
        m = dr.normalize(l_dir + wo)
        n_l = dr.dot(N, l_dir)
        l_l = T.Vector3f(dr.dot(l_dir, t_axis), dr.dot(l_dir, b_axis), n_l)
        f = ggx_d(dr.dot(N, m), alpha) * g1_o / (1.0 + _smith_lambda(l_l, alpha)) / (4.0 * n_v)
        w = dr.select(use & (n_l > 0) & dr.isfinite(f), f / dr.maximum(pdf, 1e-30), 0.0)
        total += w * L
        weight += w
        k += 1
    resolved = dr.select(weight > 0, total / dr.maximum(weight, 1e-30), 0.0)
    return resolved, alpha > 1e-3


rays_frozen = dr.freeze(rays, warn_after=1000)   # sweeps re-record per frame and configuration: expected
"""`rays` as a frozen function. Call it with key=repr(st): Dr.Jit 1.5's freeze does not tell
apart `Static` instances that differ only in some of their bool or int fields (measured:
first_hit, rays, parallax, resolve were replayed from the other recording; fade, march,
max_rejections were not), while a different string always makes a new recording."""
