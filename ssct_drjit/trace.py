"""The `trace` stage: Screen Space Cone Tracing (Hermanns & Franke) on Dr.Jit.

Spaces and units: view space is Mitsuba camera space (x left, y up, z
forward, scene units); pixel coordinates are continuous level-0 pixels with
(0, 0) the top-left corner and pixel centres at i + 0.5; angles are radians.

Per glossy pixel (glossy_albedo max > 0, finite depth > 0, finite roughness,
non-zero normal) the tracer

1. reconstructs P = view position of the pixel centre at its depth, N (flipped
   toward the viewer when dot(N, -V) < 0, normalised), V = normalize(P) and
   the mirror direction R = V - 2 dot(V, N) N;
2. marches Q_n = P + t_n R with t_0 = 0 and t_{n+1} = t_n + step_0 growth^n.
   step_0 = initial_step_px / |d(pixel)/dt| at t = 0, so the first step
   moves the projection by `initial_step_px` pixels. The march stops with a
   miss when Q leaves the screen, z <= near_clip, z > far_clip,
   t > max_distance or after max_steps steps;
3. samples the pre-filtered depth at the cone footprint: cone radius
   t tan(cone_angle) (view units) -> radius_px = t tan(cone_angle) focal_px / z
   with focal_px = W / (2 tan_half_fov_x) -> mip_level = log2(max(2 radius_px, 1))
   (see `prefilter.footprint_level`);
4. detects a hit candidate when the cone position is behind the sampled depth
   (z_ray > z_scene) and the depth range of the last step overlaps the slab
   [z_scene, z_scene (1 + thickness)], i.e. min(z_prev, z_ray) < z_scene (1 + thickness):
   surfaces are `thickness` * depth thick (relative), and a step that jumps
   across the slab still counts;
5. refines with a binary search: start at the midpoint of Q_{n-1} and Q_n,
   then `refine_steps` times halve the step and move backward if behind,
   forward otherwise; the final point is accepted when
   |z_ray - z_scene| < epsilon z_scene (relative), the sampled depth is
   finite (not sky), the point is on screen with z > near_clip and the
   filtered normal there does not face along the ray (dot(N_hit, R) <= 0).
   A rejected candidate is a miss (the march does not resume);
6. shades: confidence = fade(u / W) fade(v / H) with
   fade(s) = smoothstep(clamp(min(s, 1 - s) / edge_fade, 0, 1)) (1 when
   edge_fade = 0), reflection = confidence * direct(hit, mip_level at the hit)
   * glossy_albedo(pixel).

Sanitisation (nothing non-finite leaves the tracer): channels go through
`prefilter.sanitize_channel` (depth NaN / <= 0 -> sky; colours non-finite ->
0 and clamped >= 0; normals non-finite -> 0); roughness NaN/inf -> pixel not
traced, else clamped to [0, 1]; zero-length normals -> not traced; every
output passes `select(isfinite(x), x, 0)`.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import drjit as dr  # the package __init__ has pointed Dr.Jit at libLLVM already
import numpy as np

from .errors import SSCTError
from .jit_types import PRECISIONS, jit_types
from . import prefilter as pf

MODES = ("symbolic", "evaluated")
MAX_CONE_ANGLE = math.pi / 4     # both cone mappings are clamped to this half-angle (radians)
GGX_ENERGY_SHARE = 0.5           # share of the GGX NDF's projected energy inside the "ggx-energy" cone
MIN_NORMAL_LENGTH = 1e-6         # shorter normals mark a pixel as not traced
MISS_UV = -1.0                   # hit_u / hit_v of pixels without a hit


# --------------------------------------------------------------------------- parameters


@dataclass
class TraceParams:
    """Parameters of one SSCT run (defaults from the seed: 100 steps, growth 1.5, 30 refinements)."""
    max_steps: int = 100              # march steps per ray
    growth: float = 1.5               # step length factor per march step
    refine_steps: int = 30            # binary-search iterations after a crossing
    thickness: float = 0.1            # surface thickness, relative to the sampled depth
    epsilon: float = 0.01             # accept |z_ray - z_scene| < epsilon * z_scene at the refined hit
    edge_fade: float = 0.1            # fade-out border width, fraction of the screen width/height
    cone_mapping: str = "ggx-energy"  # name in CONE_MAPPINGS
    max_distance: float | None = None  # bound on the ray parameter t (view units); None = camera far clip
    initial_step_px: float = 1.0      # the first march step moves the projection by this many pixels
    filter: str = "mip"               # name in prefilter.PREFILTERS
    max_cone_angle: float = MAX_CONE_ANGLE  # clamp of the cone half-angle (radians)
    levels: int | None = None         # pre-filter levels to build (None = down to 1x1)
    max_rejections: int = 4           # rejected candidates after which a ray stops (0 = first candidate ends it)
    min_f0: float = 0.0               # skip: pixels with max(f0) <= min_f0 are not traced (0 = off)
    max_roughness: float | None = None  # skip: pixels with roughness > max_roughness are not traced (None = off)
    precision: str = "float32"        # Dr.Jit arithmetic: 'float32' (mi.Float ...) or 'float64' (jit_types)

    def validate(self) -> "TraceParams":
        """Raise SSCTError naming the first bad parameter."""
        if int(self.max_steps) < 1:
            raise SSCTError(f"max_steps: must be >= 1, got {self.max_steps}")
        if not (self.growth >= 1.0 and math.isfinite(self.growth)):
            raise SSCTError(f"growth: must be a finite number >= 1, got {self.growth}")
        if int(self.refine_steps) < 0:
            raise SSCTError(f"refine_steps: must be >= 0, got {self.refine_steps}")
        if not (self.thickness >= 0 and math.isfinite(self.thickness)):
            raise SSCTError(f"thickness: must be a finite number >= 0, got {self.thickness}")
        if not (self.epsilon > 0 and math.isfinite(self.epsilon)):
            raise SSCTError(f"epsilon: must be a finite number > 0, got {self.epsilon}")
        if not (0 <= self.edge_fade <= 0.5):
            raise SSCTError(f"edge_fade: must lie in [0, 0.5], got {self.edge_fade}")
        if self.cone_mapping not in CONE_MAPPINGS:
            raise SSCTError(f"cone_mapping: unknown mapping '{self.cone_mapping}', "
                            f"choose one of {', '.join(CONE_MAPPINGS)}")
        if self.max_distance is not None and not (self.max_distance > 0):
            raise SSCTError(f"max_distance: must be > 0, got {self.max_distance}")
        if not (self.initial_step_px > 0 and math.isfinite(self.initial_step_px)):
            raise SSCTError(f"initial_step_px: must be a finite number > 0, got {self.initial_step_px}")
        if self.filter not in pf.PREFILTERS:
            raise SSCTError(f"filter: unknown pre-filter '{self.filter}', "
                            f"choose one of {', '.join(pf.PREFILTERS)}")
        if not (0 <= self.max_cone_angle < math.pi / 2):
            raise SSCTError(f"max_cone_angle: must lie in [0, pi/2), got {self.max_cone_angle}")
        if int(self.max_rejections) < 0:
            raise SSCTError(f"max_rejections: must be >= 0, got {self.max_rejections}")
        if self.levels is not None and int(self.levels) < 1:
            raise SSCTError(f"levels: must be >= 1, got {self.levels}")
        if self.precision not in PRECISIONS:
            raise SSCTError(f"precision: must be one of {', '.join(PRECISIONS)}, got {self.precision!r}")
        return self

    def to_dict(self) -> dict:
        return asdict(self)


# --------------------------------------------------------------------------- cone mappings


def cone_roughness(alpha, max_angle=MAX_CONE_ANGLE):
    """Cone half-angle (radians) = GGX alpha, clamped to [0, max_angle] (Dr.Jit Float)."""
    return dr.clip(alpha, 0.0, max_angle)


def cone_ggx_energy(alpha, max_angle=MAX_CONE_ANGLE):
    """Half-angle (radians) of the reflected lobe holding GGX_ENERGY_SHARE of the NDF's projected energy.

    For GGX the share of microfacet normals within theta_h of n is
    P(theta_h) = tan^2 theta_h / (alpha^2 + tan^2 theta_h), so
    theta_h = atan(alpha sqrt(p / (1 - p))); reflecting about such normals
    spreads the mirror direction by ~2 theta_h. Clamped to [0, max_angle].
    """
    p = GGX_ENERGY_SHARE
    theta_h = dr.atan(alpha * math.sqrt(p / (1.0 - p)))
    return dr.clip(2.0 * theta_h, 0.0, max_angle)


CONE_MAPPINGS = {
    "ggx-energy": cone_ggx_energy,
    "roughness": cone_roughness,
}


# --------------------------------------------------------------------------- results


@dataclass
class TraceResult:
    """Full-frame outputs of `trace` (numpy, row 0 = top) and how they were made."""
    reflection: np.ndarray    # HxWx3 reflected radiance added to the pixel (linear)
    confidence: np.ndarray    # HxW in [0, 1]; 0 = miss or not traced
    hit_u: np.ndarray         # HxW hit position, level-0 pixels (x right), MISS_UV where no hit
    hit_v: np.ndarray         # HxW hit position, level-0 pixels (y down), MISS_UV where no hit
    steps: np.ndarray         # HxW march steps taken (refinement not counted), 0 = not traced
    traced: np.ndarray        # HxW bool: pixel was traced
    params: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)   # seconds, see `trace`
    levels: int = 1           # pre-filter levels used (built, or of the shared pre-filter)
    levels_full: int = 1      # levels of the full pyramid (down to 1x1), for comparison
    levels_needed: int = 1    # levels the widest cone of the frame can reach (see `levels_needed`)
    refine_iterations: np.ndarray | None = None   # HxW binary-search iterations, all rounds (debug)
    reflection64: np.ndarray | None = None   # HxWx3 float64 reflection before the float32 cast (precision 'float64' only)

    @property
    def hit(self) -> np.ndarray:
        return self.confidence > 0


# --------------------------------------------------------------------------- kernels


class _Screen:
    """Projection of view-space points to level-0 pixels (not a Dr.Jit PyTree on purpose)."""

    def __init__(self, camera):
        self.width = float(camera.width)
        self.height = float(camera.height)
        self.tx = float(camera.tan_half_fov_x)
        self.ty = float(camera.tan_half_fov_y)
        self.near = float(camera.near_clip)
        self.far = float(camera.far_clip)
        self.focal_px = float(camera.width / (2.0 * camera.tan_half_fov_x))

    def project(self, q):
        """View point -> (u, v) pixels."""
        u = self.width * 0.5 * (1.0 - q.x / (q.z * self.tx))
        v = self.height * 0.5 * (1.0 - q.y / (q.z * self.ty))
        return u, v

    def inside(self, q, u, v):
        """Point in front of the near plane, before the far plane, projecting inside the image."""
        return ((q.z > self.near) & (q.z <= self.far) & (u >= 0.0) & (u < self.width)
                & (v >= 0.0) & (v < self.height))


def _edge_fade(s, width):
    if width <= 0:
        return dr.full(type(s), 1.0, dr.width(s))
    x = dr.clip(dr.minimum(s, 1.0 - s) / width, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


@dr.syntax
def _march(P, R, t_start, step_start, steps_start, tan_cone, valid, depth_at, screen, p, max_t, mode):
    """March loop: one symbolic (or evaluated) loop over all compacted rays, from t_start
    (0, or where a rejected candidate left off) with the next step step_start."""
    Float = type(t_start)
    Bool = dr.mask_t(Float)
    n = dr.width(valid)
    # --- loop state ----------------------------------------------------------
    t = Float(t_start)                        # ray parameter of the current cone position Q_N
    t_prev = Float(t_start)                   # ray parameter of the previous position Q_{N-1}
    step = Float(step_start)                  # length of the next step (view units), grows by `growth`
    steps = type(steps_start)(steps_start)    # march steps taken (all rounds)
    hit = dr.zeros(Bool, n)                   # stepped through the depth buffer between Q_{N-1} and Q_N
    active = Bool(valid) & (steps < p.max_steps)  # still marching
    # -------------------------------------------------------------------------
    while dr.hint(active, max_iterations=p.max_steps, label="march", mode=mode):
        t_prev = t
        t = t + step
        step = step * p.growth
        steps += 1
        Q = P + t * R
        u, v = screen.project(Q)
        on_screen = screen.inside(Q, u, v) & (t <= max_t)
        cone_radius_px = t * tan_cone * screen.focal_px / Q.z
        mip_level = pf.footprint_level(cone_radius_px, depth_at.levels)
        z_scene = depth_at(u, v, mip_level, on_screen)
        z_prev = P.z + t_prev * R.z
        hit = on_screen & (Q.z > z_scene) & (dr.minimum(z_prev, Q.z) < z_scene * (1.0 + p.thickness))
        active = on_screen & ~hit & (steps < p.max_steps)
    return t, t_prev, step, steps, hit


@dr.syntax
def _refine(P, R, t, t_prev, tan_cone, hit, depth_at, screen, p, mode):
    """Binary search between Q_{N-1} and Q_N: `refine_steps` halvings of the step, only on
    lanes with a crossing (`hit`); the others keep i = 0. Returns (t_hit, iterations)."""
    UInt32 = dr.uint32_array_t(type(t))
    n = dr.width(hit)
    # --- loop state ----------------------------------------------------------
    dt = 0.5 * (t - t_prev)                   # current binary-search step (view units)
    t_hit = t_prev + dt                       # refined ray parameter, starts at the midpoint of Q_{N-1}, Q_N
    i = dr.zeros(UInt32, n)                   # refinement iterations done
    refining = hit & (p.refine_steps > 0)     # lanes still searching
    # -------------------------------------------------------------------------
    while dr.hint(refining, max_iterations=p.refine_steps, label="refine", mode=mode):
        Q = P + t_hit * R
        u, v = screen.project(Q)
        cone_radius_px = t_hit * tan_cone * screen.focal_px / Q.z
        mip_level = pf.footprint_level(cone_radius_px, depth_at.levels)
        z_scene = depth_at(u, v, mip_level, refining)
        dt = dt * 0.5
        behind = Q.z > z_scene
        t_hit = dr.select(behind, t_hit - dt, t_hit + dt)
        i += 1
        refining = i < p.refine_steps
    return t_hit, i


def _accept(P, R, t_hit, tan_cone, hit, pref, screen, p):
    """Hit validation at the refined position: on screen, not sky, within epsilon (relative
    to the sampled depth), and the filtered normal does not face along the ray."""
    Q = P + t_hit * R
    u, v = screen.project(Q)
    mip_level = pf.footprint_level(t_hit * tan_cone * screen.focal_px / Q.z, pref.levels)
    ok = hit & screen.inside(Q, u, v)
    z_scene = pf.sample(pref, "depth", u, v, mip_level, ok)
    ok &= dr.isfinite(z_scene) & (dr.abs(Q.z - z_scene) < p.epsilon * z_scene)
    n_hit = pf.sample(pref, "normal", u, v, mip_level, ok)
    return ok & (dr.dot(n_hit, R) <= 0)


class _Lookup:
    """A channel of a Prefiltered as a callable (u, v, mip_level, active) -> value."""

    def __init__(self, pref, name):
        self.pref, self.name, self.levels = pref, name, pref.levels

    def __call__(self, u, v, mip_level, active):
        return pf.sample(self.pref, self.name, u, v, mip_level, active)


def _sanitized(gbuffer) -> dict[str, np.ndarray]:
    out = {c: pf.sanitize_channel(c, getattr(gbuffer, c))
           for c in ("depth", "normal", "direct", "glossy_albedo")}
    rough = np.array(gbuffer.roughness, dtype=np.float32)
    out["rough_ok"] = np.isfinite(rough)
    out["roughness"] = np.clip(np.where(out["rough_ok"], rough, 0.0), 0.0, 1.0).astype(np.float32)
    return out


def traced_mask(gbuffer, sanitized: dict | None = None) -> np.ndarray:
    """HxW bool: pixels the tracer traces (after sanitisation, see module doc); pass
    `sanitized` (`_sanitized(gbuffer)`) when the caller already has it."""
    s = _sanitized(gbuffer) if sanitized is None else sanitized
    norm = np.linalg.norm(s["normal"].astype(np.float64), axis=-1)
    return (np.isfinite(s["depth"]) & (s["glossy_albedo"].max(axis=-1) > 0) & s["rough_ok"]
            & (norm > MIN_NORMAL_LENGTH))


# --------------------------------------------------------------------------- skips
# What a frame does not need is not computed: pixels the skips leave out are not traced
# (`skipped_pixels`), and only the pre-filter levels the widest cone can reach are built
# (`levels_needed`). Both keep the traced pixels' results identical (tests/test_skips.py).
LEVEL_MARGIN = 0.01       # log2 margin on the level bound (covers float32 vs float64 footprints)
TRACE_CHANNELS = ("depth", "normal", "direct")   # what the march (depth) and the shading read


def _validate_skips(params: TraceParams) -> None:
    if not (math.isfinite(params.min_f0) and params.min_f0 >= 0):
        raise SSCTError(f"min_f0: must be a finite number >= 0, got {params.min_f0}")
    if params.max_roughness is not None and not (params.max_roughness >= 0):
        raise SSCTError(f"max_roughness: must be >= 0 or None, got {params.max_roughness}")


def skipped_pixels(gbuffer, params: TraceParams, sanitized: dict | None = None) -> np.ndarray:
    """HxW bool: pixels the skips of `params` leave out of the trace.

    min_f0 > 0: pixels with max(f0) <= min_f0 (non-finite f0 counts as 0);
    max_roughness set: pixels whose (sanitised) roughness exceeds it.
    Both off by default (min_f0 = 0, max_roughness = None): nothing is skipped.
    """
    _validate_skips(params)
    s = sanitized if sanitized is not None else _sanitized(gbuffer)
    out = np.zeros(s["depth"].shape, dtype=bool)
    if params.min_f0 > 0:
        f0 = np.asarray(gbuffer.f0, dtype=np.float32)
        f0 = np.where(np.isfinite(f0), f0, 0.0)
        out |= f0.max(axis=-1) <= params.min_f0
    if params.max_roughness is not None:
        out |= s["roughness"] > params.max_roughness
    return out


def _exit_parameter(P, R, screen: _Screen, max_t: float) -> np.ndarray:
    """Per ray (float64 Nx3 P, R): the ray parameter where it leaves the march's domain:
    min(max_t, z = near (R.z < 0), z = far (R.z > 0), the 4 side planes x = +-z tx, y = +-z ty)."""
    t_exit = np.full(P.shape[0], max_t, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        # inside the side planes: g(t) = g0 + t g1 <= 0; the ray leaves where g crosses 0 upward
        for c, tan_half in ((0, screen.tx), (1, screen.ty)):
            for sign in (1.0, -1.0):
                g0 = sign * P[:, c] - tan_half * P[:, 2]
                g1 = sign * R[:, c] - tan_half * R[:, 2]
                t = np.where(g1 > 0, np.maximum(-g0 / g1, 0.0), np.inf)
                t_exit = np.minimum(t_exit, t)
        t_near = np.where(R[:, 2] < 0, (screen.near - P[:, 2]) / R[:, 2], np.inf)
        t_far = np.where(R[:, 2] > 0, (screen.far - P[:, 2]) / R[:, 2], np.inf)
    return np.maximum(np.minimum(t_exit, np.minimum(t_near, t_far)), 0.0)


def levels_needed(gbuffer, params: TraceParams | None = None, mask: np.ndarray | None = None) -> int:
    """Pre-filter levels the widest cone of the frame can reach (at most `params.levels`).

    The footprint radius r(t) = t tan(cone) focal_px / z(t), z(t) = P.z + t R.z, grows
    monotonically with t for P.z > 0, so its maximum over a ray's march is at the ray's exit
    parameter (`_exit_parameter`). The bound is the largest `footprint_level` of r(t_exit)
    over the traced pixels (`mask`, default: what `trace` traces), computed in float64 with a
    1% margin on r, plus one for the trilinear blend's upper level, clamped to the pyramid
    depth: no lookup of `trace` can then tell the truncated pyramid from the full one.
    A frame of rays (every cone angle 0) needs 1 level.
    """
    params = (params or TraceParams()).validate()
    s = _sanitized(gbuffer)
    if mask is None:
        mask = traced_mask(gbuffer, s) & ~skipped_pixels(gbuffer, params, s)
    return _levels_bound(gbuffer, params, s, mask)


def _levels_bound(gbuffer, params: TraceParams, s: dict, mask: np.ndarray) -> int:
    T = jit_types(params.precision)
    H, W = gbuffer.height, gbuffer.width
    full = pf.max_levels(H, W)
    cap = full if params.levels is None else min(int(params.levels), full)
    if not mask.any():
        return 1
    mapping = CONE_MAPPINGS[params.cone_mapping]
    alpha = T.Float(s["roughness"][mask].astype(T.numpy))
    tan_cone = np.array(dr.tan(mapping(alpha, params.max_cone_angle)), dtype=np.float64)
    if not (tan_cone.max() > 0):
        return 1
    screen = _Screen(gbuffer.camera)
    max_t = float(params.max_distance) if params.max_distance is not None else screen.far
    iy, ix = np.nonzero(mask)
    z = s["depth"][mask].astype(np.float64)
    P = np.stack([(1.0 - 2.0 * (ix + 0.5) / W) * screen.tx * z,
                  (1.0 - 2.0 * (iy + 0.5) / H) * screen.ty * z, z], axis=-1)
    V = P / np.linalg.norm(P, axis=-1, keepdims=True)
    N = s["normal"][mask].astype(np.float64)
    N = N / np.linalg.norm(N, axis=-1, keepdims=True)
    N = np.where((np.sum(N * -V, axis=-1) < 0)[:, None], -N, N)
    R = V - 2.0 * np.sum(V * N, axis=-1, keepdims=True) * N
    t_exit = _exit_parameter(P, R, screen, max_t)
    z_exit = np.maximum(P[:, 2] + t_exit * R[:, 2], screen.near)
    radius = t_exit * tan_cone * screen.focal_px / z_exit
    r_max = float(np.max(radius))
    if not math.isfinite(r_max):
        return cap
    level = math.log2(max(2.0 * r_max * (1.0 + LEVEL_MARGIN), 1.0)) + LEVEL_MARGIN
    return max(1, min(cap, math.floor(level) + 2))


def _check_prefiltered(pref, params: TraceParams, s: dict, needed: int, cap_binds: bool) -> None:
    """A shared pre-filter must be this frame's: same method, precision and size, the traced channels,
    level-0 depth coverage equal to the frame's, and enough levels (exactly `needed` when the
    `levels` cap binds, since the clamp to the last level then shapes the result)."""
    H, W = s["depth"].shape
    if not isinstance(pref, pf.Prefiltered):
        raise SSCTError(f"prefiltered: expected a prefilter.Prefiltered, got {type(pref).__name__}")
    if pref.method != params.filter:
        raise SSCTError(f"prefiltered: built with filter '{pref.method}', the trace uses '{params.filter}'")
    if pref.precision != params.precision:
        raise SSCTError(f"prefiltered: built in precision '{pref.precision}', "
                        f"the trace uses '{params.precision}'")
    if (pref.height, pref.width) != (H, W):
        raise SSCTError(f"prefiltered: size {pref.width}x{pref.height} differs from the GBuffer's {W}x{H}")
    missing = [c for c in TRACE_CHANNELS if c not in pref.channels]
    if missing:
        raise SSCTError(f"prefiltered: channels {missing} are missing")
    if cap_binds and pref.levels != needed:
        raise SSCTError(f"prefiltered: has {pref.levels} levels, levels={params.levels} needs exactly {needed}")
    if pref.levels < needed:
        raise SSCTError(f"prefiltered: has {pref.levels} levels, this frame needs {needed}")
    d0 = pref.host["depth"][0]
    if not (np.array_equal(d0[..., 1] > 0, np.isfinite(s["depth"]))
            and np.array_equal(d0[..., 0], np.where(np.isfinite(s["depth"]), s["depth"], 0.0))):
        raise SSCTError("prefiltered: its depth differs from this GBuffer's (built for another frame?)")


def _jit_times(history) -> dict:
    jit = [h for h in history if h.get("type") == _kernel_type_jit()]
    return {
        "kernels": len(jit),
        "kernel_exec_s": sum(h.get("execution_time", 0.0) for h in history) / 1e3,
        "jit_compile_s": sum(h.get("backend_time", 0.0) for h in jit) / 1e3,
        "jit_codegen_s": sum(h.get("codegen_time", 0.0) for h in jit) / 1e3,
    }


def _kernel_type_jit():
    return dr.KernelType.JIT


def trace(gbuffer, params: TraceParams | None = None, mode: str = "symbolic",
          prefiltered: "pf.Prefiltered | None" = None) -> TraceResult:
    """Trace glossy reflections of one GBuffer frame (see the module doc for the algorithm).

    `mode` ('symbolic' | 'evaluated') is forwarded to both loops' `dr.hint`.
    `prefiltered`: a `prefilter.Prefiltered` of this GBuffer (same filter and size, at least
    `levels_needed` levels; exactly that many when `params.levels` caps them) to share
    between calls (sweeps); else the needed levels of depth, normal and direct are built here.
    Results are the same either way. Only the traced pixels (`traced_mask` minus the skips
    of `skipped_pixels`) are uploaded and marched.
    `params.precision`: the Dr.Jit types of every kernel (`jit_types`); 'float32' computes
    with mi.Float / mi.Vector3f exactly, 'float64' with Float64 / Array3f64 (pre-filter
    included; a shared `prefiltered` must have been built in the same precision). The
    sanitised inputs are float32 in both; the outputs are cast to float32, and 'float64'
    also keeps the uncast reflection in `TraceResult.reflection64`.
    Timings (seconds): prefilter_s (host build + upload, wall clock),
    trace_s (wall clock of the Dr.Jit stage: tracing + compile + run),
    kernel_exec_s / jit_compile_s / jit_codegen_s / kernels from
    `dr.kernel_history()` (sums over the stage's kernels).
    """
    params = (params or TraceParams()).validate()
    if mode not in MODES:
        raise SSCTError(f"mode: unknown loop mode '{mode}', choose one of {', '.join(MODES)}")
    T = jit_types(params.precision)     # float32: mi.Float, mi.Vector3f, ... exactly

    cam = gbuffer.camera
    H, W = gbuffer.height, gbuffer.width
    if (cam.height, cam.width) != (H, W):
        raise SSCTError(f"gbuffer: camera size {cam.width}x{cam.height} differs from depth {W}x{H}")
    screen = _Screen(cam)
    max_t = float(params.max_distance) if params.max_distance is not None else screen.far
    mapping = CONE_MAPPINGS[params.cone_mapping]

    s = _sanitized(gbuffer)
    mask = traced_mask(gbuffer, s) & ~skipped_pixels(gbuffer, params, s)
    # levels: only those the widest cone can reach (1 when every traced cone is a ray)
    levels_full = pf.max_levels(H, W)
    reach = _levels_bound(gbuffer, replace(params, levels=None), s, mask)
    levels = reach if params.levels is None else min(reach, int(params.levels))
    cap_binds = levels < reach          # the `levels` cap, not the cones, decides the count

    t0 = time.perf_counter()
    if prefiltered is not None:
        _check_prefiltered(prefiltered, params, s, levels, cap_binds)
        pref = prefiltered
    else:
        # precision passed only when not the default: wrappers of build_prefilter with the
        # older signature (tests/test_skips.py's spy) keep working for float32
        extra = {} if params.precision == "float32" else {"precision": params.precision}
        pref = pf.build_prefilter(s, params.filter, levels, channels=TRACE_CHANNELS, **extra)
    prefilter_s = time.perf_counter() - t0

    t1 = time.perf_counter()
    N_PIX = H * W
    with dr.scoped_set_flag(dr.JitFlag.KernelHistory):
        dr.kernel_history_clear()
        idx = dr.compress(T.Bool(mask.ravel()))       # only the traced pixels are marched
        n = dr.width(idx)
        # full-frame outputs live on the host: the device computes and returns only the
        # traced pixels, so no full-frame memset or scatter kernel costs what a skip saves
        out_refl = np.zeros((N_PIX, 3), T.numpy)
        out_conf = np.zeros(N_PIX, np.float32)
        out_u = np.full(N_PIX, MISS_UV, np.float32)
        out_v = np.full(N_PIX, MISS_UV, np.float32)
        out_steps = np.zeros(N_PIX, np.uint32)
        out_refine = np.zeros(N_PIX, np.uint32)
        if n > 0:
            def rgb(a):        # HxWx3 (an HxWx1 channel is broadcast), flat
                return T.Float(np.ascontiguousarray(np.broadcast_to(a.reshape(H, W, -1), (H, W, 3)),
                                                    dtype=T.numpy).ravel())

            depth = dr.gather(T.Float, T.Float(s["depth"].ravel().astype(T.numpy)), idx)
            normal = dr.gather(T.Vector3f, rgb(s["normal"]), idx)
            albedo = dr.gather(T.Vector3f, rgb(s["glossy_albedo"]), idx)
            alpha = dr.gather(T.Float, T.Float(s["roughness"].ravel().astype(T.numpy)), idx)
            px = T.Float(idx % W) + 0.5
            py = T.Float(idx // W) + 0.5

            # view-space position of the pixel centre, view and mirror directions
            P = T.Vector3f((1.0 - 2.0 * px / W) * screen.tx * depth,
                           (1.0 - 2.0 * py / H) * screen.ty * depth,
                           depth)
            V = dr.normalize(P)
            N = dr.normalize(normal)
            N = dr.select(dr.dot(N, -V) < 0, -N, N)
            R = V - 2.0 * dr.dot(V, N) * N
            cone_angle = mapping(alpha, params.max_cone_angle)
            tan_cone = dr.tan(cone_angle)

            # step_0: the first step moves the projection by initial_step_px pixels
            dxy = T.Vector2f(R.x * P.z - P.x * R.z, R.y * P.z - P.y * R.z)
            px_per_unit = screen.focal_px * dr.norm(dxy) / (P.z * P.z)
            step_0 = params.initial_step_px / dr.maximum(px_per_unit, 1e-8)
            valid = (P.z < screen.far) & dr.isfinite(step_0)

            depth_at = _Lookup(pref, "depth")
            # march -> refine -> validate; a rejected candidate (the ray passed behind an
            # object, or the hit faces away) resumes the march, at most max_rejections times
            t = dr.zeros(T.Float, n)
            step = T.Float(step_0)
            steps = dr.zeros(T.UInt32, n)
            marching = T.Bool(valid)
            ok = dr.zeros(T.Bool, n)
            t_ok = dr.zeros(T.Float, n)
            refine_iterations = dr.zeros(T.UInt32, n)
            for _ in range(params.max_rejections + 1):
                t, t_prev, step, steps, hit = _march(P, R, t, step, steps, tan_cone, marching,
                                                     depth_at, screen, params, max_t, mode)
                t_hit, iters = _refine(P, R, t, t_prev, tan_cone, hit, depth_at, screen, params, mode)
                refine_iterations += iters
                accepted = _accept(P, R, t_hit, tan_cone, hit, pref, screen, params)
                t_ok = dr.select(accepted, t_hit, t_ok)
                ok |= accepted
                marching = hit & ~accepted & (steps < params.max_steps)

            # shade the accepted hit
            Q = P + t_ok * R
            u, v = screen.project(Q)
            mip_level = pf.footprint_level(t_ok * tan_cone * screen.focal_px / Q.z, pref.levels)
            direct = pf.sample(pref, "direct", u, v, mip_level, ok)
            confidence = dr.select(ok, _edge_fade(u / W, params.edge_fade)
                                   * _edge_fade(v / H, params.edge_fade), 0.0)
            reflection = confidence * direct * albedo

            def finite(x):
                return dr.select(dr.isfinite(x), x, 0.0)

            c_refl = T.Vector3f(finite(reflection.x), finite(reflection.y), finite(reflection.z))
            c_conf = dr.clip(finite(confidence), 0.0, 1.0)
            c_u = dr.select(ok & dr.isfinite(u), u, MISS_UV)
            c_v = dr.select(ok & dr.isfinite(v), v, MISS_UV)
            dr.eval(c_refl, c_conf, c_u, c_v, steps, refine_iterations)
            pix = np.array(idx, dtype=np.int64)
            out_refl[pix] = np.stack([np.array(c_refl[i], dtype=T.numpy) for i in range(3)], -1)
            out_conf[pix] = np.array(c_conf, dtype=np.float32)
            out_u[pix] = np.array(c_u, dtype=np.float32)
            out_v[pix] = np.array(c_v, dtype=np.float32)
            out_steps[pix] = np.array(steps, dtype=np.uint32)
            out_refine[pix] = np.array(refine_iterations, dtype=np.uint32)
        history = dr.kernel_history()
    trace_s = time.perf_counter() - t1

    timings = {"prefilter_s": prefilter_s, "trace_s": trace_s, "prefilter_shared": prefiltered is not None,
               "traced_pixels": n, **_jit_times(history)}
    refl = out_refl.reshape(H, W, 3)
    return TraceResult(
        reflection=refl.astype(np.float32),
        confidence=out_conf.reshape(H, W),
        hit_u=out_u.reshape(H, W),
        hit_v=out_v.reshape(H, W),
        steps=out_steps.reshape(H, W),
        traced=mask,
        params={**params.to_dict(), "mode": mode, "max_distance_used": max_t},
        timings=timings,
        levels=pref.levels,
        levels_full=levels_full,
        levels_needed=levels,
        refine_iterations=out_refine.reshape(H, W),
        reflection64=refl.astype(np.float64) if params.precision == "float64" else None,
    )


# --------------------------------------------------------------------------- outputs


def composite_base(gbuffer) -> np.ndarray:
    """HxWx3 float64 emission + direct (non-finite values as 0): what the reflection is added to."""
    return (pf.sanitize_channel("emission", gbuffer.emission).astype(np.float64)
            + pf.sanitize_channel("direct", gbuffer.direct).astype(np.float64))


def composite(gbuffer, result: TraceResult) -> np.ndarray:
    """HxWx3 final radiance: emission + direct + reflection (non-finite inputs count as 0)."""
    return (composite_base(gbuffer) + result.reflection).astype(np.float32)


def to_srgb8(rgb: np.ndarray) -> np.ndarray:
    """Linear HxWx3 -> 8-bit sRGB (clipped to [0, 1], sRGB transfer curve)."""
    x = np.clip(np.nan_to_num(rgb, nan=0.0, posinf=1.0, neginf=0.0), 0.0, 1.0)
    s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.round(s * 255.0).astype(np.uint8)


def _write_png(path: Path, rgb: np.ndarray) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    plt.imsave(path, to_srgb8(rgb))
    return path


def write_trace_outputs(gbuffer, result: TraceResult, outdir) -> dict[str, Path]:
    """Write reflection.exr (R, G, B, confidence, hit.u, hit.v, steps), composite.exr (R, G, B)
    and sRGB previews reflection.png / composite.png into `outdir`. Returns name -> path."""
    import json
    from .exr import write_exr

    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    attrs = {"ssct.trace.params": json.dumps(result.params),
             "ssct.trace.timings": json.dumps(result.timings),
             "ssct.scene": json.dumps(getattr(gbuffer, "scene", {}) or {}),
             "ssct.camera": gbuffer.camera.to_json()}
    r = result.reflection
    refl = write_exr(outdir / "reflection.exr", {
        "R": r[..., 0], "G": r[..., 1], "B": r[..., 2],
        "confidence": result.confidence, "hit.u": result.hit_u, "hit.v": result.hit_v,
        "steps": result.steps.astype(np.float32)}, attrs)
    comp = composite(gbuffer, result)
    compo = write_exr(outdir / "composite.exr",
                      {"R": comp[..., 0], "G": comp[..., 1], "B": comp[..., 2]}, attrs)
    return {"reflection.exr": refl, "composite.exr": compo,
            "reflection.png": _write_png(outdir / "reflection.png", r),
            "composite.png": _write_png(outdir / "composite.png", comp)}
