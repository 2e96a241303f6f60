"""Finding a lane's hit: the growing march (x growth steps, with the first-hit walk of steps that
may hold an occluder), or the Hi-Z walk (`hiz.first_texel`); then the binary search and the
accept rule, and a rejected candidate's resumed march (`find_hit`).

A candidate is a step after which the ray is behind the sampled depth while the step's depth
range overlaps the slab [z_scene, z_scene (1 + thickness)] (or layer 1's back, layers 2).
`refine` halves the bracket `refine_steps` times; `accept` wants |z_ray - z_scene| < epsilon
z_scene, not sky, on screen, and a filtered normal that does not face along the ray. Lookups
read the pre-filter at the cone's footprint (`screen.footprint`); a ray is a cone of angle 0.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import drjit as dr

from .. import prefilter as pf
from ..base.errors import SSCTError
from ..base.settings import choice, setting
from . import hiz
from .screen import KernelShape, OpaqueParams, Screen, exit_parameter, footprint, px_per_unit

MARCHES = ("growing", "hiz")                # Settings.march
MARCH_ALIASES = {"seed": "growing"}         # names configs and rows may carry: read as their march


@dataclass
class Settings:
    """The march's settings (TraceParams fields; defaults from the poster: 100 steps, growth 1.5,
    30 refinements). Distances in view units, screen steps in level-0 pixels."""
    max_steps: int = setting(100, "march steps per ray", place=1)
    growth: float = setting(1.5, "step length factor per march step", place=2)
    refine_steps: int = setting(30, "binary-search iterations after a crossing (at most)", place=3)
    thickness: float = setting(0.1, "surface thickness, relative to the sampled depth", place=4)
    epsilon: float = setting(0.01, "accept |z_ray - z_scene| < epsilon * z_scene at the refined hit", place=5)
    max_distance: float | None = setting(None, "bound on the ray parameter t (view units); None = camera far clip", place=8)
    initial_step_px: float = setting(1.0, "the first march step moves the projection by this many pixels", place=9)
    max_rejections: int = setting(4, "rejected candidates after which a ray stops (0 = first candidate ends it)", place=13)
    first_hit: bool = setting(True, "growing march: re-march steps that may jump over an occluder (False: as written)", place=17)
    march: str = setting("growing", "'growing': the poster's march, steps growing x growth, then bisection ('seed' is read as it); 'hiz': cell-by-cell min-depth pyramid walk", MARCHES, MARCH_ALIASES, place=18)

    def check(self) -> None:
        """SSCTError naming the first bad setting."""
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
        if self.max_distance is not None and not (self.max_distance > 0):
            raise SSCTError(f"max_distance: must be > 0, got {self.max_distance}")
        if not (self.initial_step_px > 0 and math.isfinite(self.initial_step_px)):
            raise SSCTError(f"initial_step_px: must be a finite number > 0, got {self.initial_step_px}")
        if int(self.max_rejections) < 0:
            raise SSCTError(f"max_rejections: must be >= 0, got {self.max_rejections}")
        if not isinstance(self.first_hit, bool):
            raise SSCTError(f"first_hit: must be true or false, got {self.first_hit!r}")
        choice("march", self.march, MARCHES)


def _depth_at(pref, u, v, mip_level, active, guide=None):
    return pf.sample(pref, "depth", u, v, mip_level, active, guide)


def march(P, R, t_start, step_start, steps_start, tan_cone, valid, pref, screen, opaque, mode, pyr=None, layers=1):
    """The growing march from t_start (0, or where a rejected candidate left off) with the next
    step step_start: as written (`pyr` None, `march_written`) or first-hit (a min-depth pyramid
    `pyr`, `march_first_hit`). Returns (t, t_prev, step, steps, hit)."""
    if pyr is None:
        return march_written(P, R, t_start, step_start, steps_start, tan_cone, valid, pref, screen, opaque, mode, layers)
    return march_first_hit(P, R, t_start, step_start, steps_start, tan_cone, valid, pref, pyr, screen, opaque,
                           mode, layers)


@dr.syntax
def march_written(P, R, t_start, step_start, steps_start, tan_cone, valid, pref, screen, opaque, mode, layers=1):
    """The growing march over all lanes: x growth steps until the ray passes behind the depth
    buffer (`hiz.slab`), leaves the screen or takes max_steps.
    `layers` 2: the slab behind a surface ends at layer 1 where layer 1 closes it (`hiz.slab`):
    a ray passing behind it goes on, a ray entering it from behind is a candidate too."""
    # --- loop state ----------------------------------------------------------
    t = type(t_start)(t_start)                # ray parameter of the current cone position Q_N
    t_prev = type(t_start)(t_start)           # ray parameter of the previous position Q_{N-1}
    step = type(step_start)(step_start)       # length of the next step (view units), grows by `growth`
    steps = type(steps_start)(steps_start)    # march steps taken (all rounds)
    hit = valid & False                       # stepped through the depth buffer between Q_{N-1} and Q_N
    active = valid & (steps < opaque.max_steps)    # still marching
    # -------------------------------------------------------------------------
    while dr.hint(active, label="march", mode=mode):
        t_prev = t
        t = t + step
        step = step * opaque.growth
        steps += 1
        Q = P + t * R
        u, v = screen.project(Q)
        on_screen = screen.inside(Q, u, v) & (t <= screen.max_t)
        cone_radius_px = t * tan_cone * screen.focal_px / Q.z
        mip_level = pf.footprint_level(cone_radius_px, pref)
        z_prev = P.z + t_prev * R.z
        z_scene, z_back, _ = hiz.slab(pref, u, v, mip_level, on_screen, opaque.thickness, layers, z_prev)
        hit = on_screen & (Q.z > z_scene) & (dr.minimum(z_prev, Q.z) < z_back)
        active = on_screen & ~hit & (steps < opaque.max_steps)
    return t, t_prev, step, steps, hit


@dr.syntax
def march_first_hit(P, R, t_start, step_start, steps_start, tan_cone, valid, pref, pyr, screen, opaque, mode,
                    layers=1):
    """The growing march that cannot jump over an occluder: a step whose segment may hold a
    depth texel in front of the ray (`maybe_occluded`) is walked cell by cell over the min-depth
    pyramid `pyr` (the walk of `hiz.first_texel`, stopping one level finer than the cone's
    footprint level), and its earliest crossing becomes the candidate step: the x1.5 step then
    cannot jump over an occluder, nor hand the bisection two crossings.

    One loop: each iteration a lane either takes a step or visits one cell of its step's walk,
    and both test their segment's end against the slab with one lookup; the parts run under
    branches, so a SIMD packet runs only those one of its lanes needs. Lane by lane the walk
    is `hiz.first_texel`'s (the same cells, tests and crossing), its entry test after the loop.
    Returns (t, t_prev, step, steps, hit)."""
    Float = type(t_start)
    UInt32 = dr.uint32_array_t(Float)
    su, sv = hiz.motion_signs(P, R)           # screen direction of the projection's motion
    # --- loop state ----------------------------------------------------------
    t = Float(t_start)                        # ray parameter of the current cone position Q_N
    t_prev = Float(t_start)                   # ray parameter of the previous position Q_{N-1}
    step = Float(step_start)                  # length of the next step (view units), grows by `growth`
    steps = UInt32(steps_start)               # march steps taken (all rounds)
    hit = valid & False                       # a candidate between Q_{N-1} and Q_N
    active = valid & (steps < opaque.max_steps)    # still marching (stepping or walking)
    walking = valid & False                   # walking the step [t_prev, t] cell by cell
    hit_step = valid & False                  # the walked step's own end test
    w_t = Float(t_start)                      # the walk's current point
    w_level = UInt32(dr.select(valid, 0, 0))  # its pyramid level
    w_it = UInt32(dr.select(valid, 0, 0))     # cells it visited
    w_nudge = Float(t_start) * 0.0            # its least advance (`hiz.cell_ahead`)
    w_lo = Float(t_start)                     # the crossing cell's ray interval
    w_hi = Float(t_start)
    walked = valid & False                    # the candidate is a walked cell (entry test after the loop)
    w_start = Float(t_start)                  # its walk's start (the step's Q_{N-1})
    # -------------------------------------------------------------------------
    while dr.hint(active, label="march", mode=mode):
        stepping = active & ~walking
        # a step: Q_N moves on by `step`
        t_prev = dr.select(stepping, t, t_prev)
        t = dr.select(stepping, t + step, t)
        step = dr.select(stepping, step * opaque.growth, step)
        steps = dr.select(stepping, steps + 1, steps)
        # a walk: the cell ahead of w_t, its exit and minimum depth (branches: a SIMD packet
        # runs only the parts one of its lanes needs)
        t_a = dr.select(walking, w_t, t_prev)         # the segment's start
        Q_a = P + t_a * R
        u_a, v_a = screen.project(Q_a)
        z_a = P.z + t_a * R.z
        t_exit = Float(t)
        in_front = walking & False
        at_texel = walking & False
        if walking:
            cx, cy, w_l, t_exit = hiz.cell_ahead(P, R, w_t, u_a, v_a, w_level, su, sv, t, w_nudge, pyr, screen)
            d = hiz.cell_min(pyr, w_level, cx, cy, w_l, walking)
            in_front = dr.maximum(z_a, P.z + t_exit * R.z) < d
            at_texel = w_level <= hiz.walk_base(w_t, Q_a, tan_cone, screen, pref, pyr)
        check = walking & ~in_front & at_texel
        # the segment's end: the step's Q_N, or the cell's exit; the slab test there
        t_b = dr.select(walking, t_exit, t)
        Q = P + t_b * R
        u, v = screen.project(Q)
        on_screen = screen.inside(Q, u, v) & (t <= screen.max_t)
        probe = (stepping & on_screen) | check
        crosses = probe & False
        mip_level = Float(t_b) * 0.0
        if probe:
            mip_level = pf.footprint_level(t_b * tan_cone * screen.focal_px / Q.z, pref)
            z_scene, z_back, _ = hiz.slab(pref, u, v, mip_level, probe, opaque.thickness, layers, z_a)
            crosses = (Q.z > z_scene) & (dr.minimum(z_a, Q.z) < z_back)
        # the step: a crossing at its end; walked when it may hold an occluder
        hit_s = on_screen & crosses
        may_walk = stepping & on_screen & (steps > 1) & (t_prev < t)
        flagged = may_walk & False
        level = UInt32(w_level)
        if may_walk:
            maybe, level = maybe_occluded(P, R, t_prev, t, pyr, screen, Q, u, v, Q_a, u_a, v_a, may_walk, (su, sv),
                                          mip_level)
            flagged = may_walk & maybe
        # the walk: a crossing at the cell's exit ends it; else on or up past a cleared cell, or down
        crossing = check & crosses
        advance = in_front | (at_texel & ~crossing)
        w_lo = dr.select(crossing, w_t, w_lo)
        w_hi = dr.select(crossing, t_exit, w_hi)
        w_t = dr.select(walking & advance, t_exit, w_t)
        w_level = dr.select(in_front, dr.minimum(w_level + 1, pyr.top), dr.select(~at_texel, w_level - 1, w_level))
        w_it = dr.select(walking, w_it + 1, w_it)
        walk_done = walking & ~(~crossing & (w_t < t) & (w_it < opaque.max_sub))
        # a walk ends: its crossing (if any) becomes the candidate step
        hit = dr.select(walk_done, hit_step | crossing, dr.select(stepping, hit_s, hit))
        walked = walked | (walk_done & crossing)
        w_start = dr.select(walk_done & crossing, t_prev, w_start)
        t_prev = dr.select(walk_done & crossing, w_lo, t_prev)
        t = dr.select(walk_done & crossing, w_hi, t)
        # a flagged step starts its walk at one level below its span's
        hit_step = dr.select(flagged, hit_s, hit_step)
        w_t = dr.select(flagged, t_prev, w_t)
        w_level = dr.select(flagged, dr.maximum(level, 1) - 1, w_level)
        w_it = dr.select(flagged, 0, w_it)
        w_nudge = dr.select(flagged, (t - t_prev) * 1e-5 + 1e-7 * dr.abs(t), w_nudge)
        w_lo = dr.select(flagged, t_prev, w_lo)
        w_hi = dr.select(flagged, t, w_hi)
        walking = flagged | (walking & ~walk_done)
        active = dr.select(stepping & ~flagged, on_screen & ~hit & (steps < opaque.max_steps),
                           dr.select(walk_done, ~hit & (steps < opaque.max_steps), active))
    # already behind the filtered depth where the crossing cell is entered (a wide cone's depth
    # reaches texels outside the cleared cells): the search starts at the walked step's start
    Q = P + t_prev * R
    u, v = screen.project(Q)
    level_e = pf.footprint_level(t_prev * tan_cone * screen.focal_px / Q.z, pref)
    z_e = pf.sample(pref, "depth", u, v, level_e, walked, P.z + t_prev * R.z)
    t_prev = dr.select(walked & (Q.z > z_e), w_start, t_prev)
    return t, t_prev, step, steps, hit


def maybe_occluded(P, R, t_a, t_b, pyr, screen, Qb, ub, vb, Qa, ua, va, active, signs, level_b):
    """Conservative: could a depth texel on the screen segment from t_a to the step's end
    t_b lie in front of the ray there? The segment spans at most 2 x 2 cells of the pyramid
    level whose cells are at least as long as it (4 gathers of their minimum depth). Each cell
    is compared with the ray's deepest point over the part of the segment inside it (the ray
    leaves a column or row at `hiz`'s cell exits, widened by more than the walk's least advance),
    a cell the segment does not enter with nothing, where the walk would stop below that level
    (`level_b`, the cone's footprint level at the step's end, where it is widest: its walk's
    cells then all lie in these 4): a step this clears is one whose walk would find no crossing.
    Elsewhere the 4 cells' minimum and the ray's deepest point decide. Qb, ub, vb (Qa, ua, va):
    the step's end (start) point and its projection, which the march has at hand; `signs`: the
    projection's motion (`hiz.motion_signs`); `active`: the lanes that gather. Returns (maybe,
    that level): the walk of a flagged step starts one level below it."""
    Float = type(t_a)
    UInt32 = dr.uint32_array_t(Float)
    Int32 = dr.int32_array_t(Float)
    su, sv = signs
    span = dr.maximum(dr.maximum(dr.abs(ub - ua), dr.abs(vb - va)), 1.0)
    level = dr.minimum(UInt32(dr.ceil(dr.log2(span))), pyr.top)
    size = dr.exp2(Float(level))
    w_l, h_l = hiz.level_size(pyr, level)
    base = dr.gather(UInt32, pyr.offset, level, active)
    x0 = dr.clip(Int32(dr.floor(dr.minimum(ua, ub) / size)), 0, w_l - 1)
    x1 = dr.clip(Int32(dr.floor(dr.maximum(ua, ub) / size)), 0, w_l - 1)
    y0 = dr.clip(Int32(dr.floor(dr.minimum(va, vb) / size)), 0, h_l - 1)
    y1 = dr.clip(Int32(dr.floor(dr.maximum(va, vb) / size)), 0, h_l - 1)
    # the ray parameter where the segment crosses from column x0 to x1 (row y0 to y1)
    eps = (t_b - t_a) * 1e-4 + 1e-6 * dr.abs(t_b)
    t_xm = dr.clip(hiz._boundary_t(P, R, 0, Float(x1) * size, screen.tx, screen.width), t_a, t_b)
    t_ym = dr.clip(hiz._boundary_t(P, R, 1, Float(y1) * size, screen.ty, screen.height), t_a, t_b)

    z_max = dr.maximum(Qa.z, Qb.z)
    per_cell = hiz.walk_base_at(level_b, pyr) < level

    def part(split, first, t_m):
        """The segment's t-interval in the column (row) `first` (entered first) or the other."""
        lo = dr.select(split & ~first, t_m - eps, t_a)
        hi = dr.select(split & first, t_m + eps, t_b)
        return lo, hi

    def cell(x, y, in_x0, in_y0):
        lo_x, hi_x = part(x1 > x0, in_x0 == (su > 0), t_xm)
        lo_y, hi_y = part(y1 > y0, in_y0 == (sv > 0), t_ym)
        lo, hi = dr.maximum(lo_x, lo_y), dr.minimum(hi_x, hi_y)
        d = dr.gather(Float, pyr.atlas, base + UInt32(y) * UInt32(w_l) + UInt32(x), active)
        inside = (lo <= hi) & (dr.maximum(P.z + lo * R.z, P.z + hi * R.z) >= d)
        return dr.select(per_cell, inside, z_max >= d)

    maybe = (cell(x0, y0, True, True) | cell(x1, y0, False, True)) | (cell(x0, y1, True, False) | cell(x1, y1, False, False))
    return maybe, level


def _past_crossing(pref, Q, u, v, mip_level, active, on1, z_lo):
    """Is Q past the surface the refinement searches: behind layer 0, or (on1) in front of layer 1.
    z_lo: the ray's depth where the candidate step started (an edge-aware depth's guide)."""
    if on1 is None:
        return Q.z > _depth_at(pref, u, v, mip_level, active, z_lo)
    z_0 = _depth_at(pref, u, v, mip_level, active & ~on1, z_lo)
    z_1 = pf.sample(pref, "depth1", u, v, mip_level, active & on1)
    return dr.select(on1, Q.z < z_1, Q.z > z_0)


def _accept_test(pref, Q, R, u, v, mip_level, inside, opaque, on1, z_lo):
    """The accept rule at a refined point (see `accept`)."""
    if on1 is None:
        z_scene = pf.sample(pref, "depth", u, v, mip_level, inside, z_lo)
        good = inside & dr.isfinite(z_scene) & (dr.abs(Q.z - z_scene) < opaque.epsilon * z_scene)
        n_hit = pf.sample(pref, "normal", u, v, mip_level, good)
        return good & (dr.dot(n_hit, R) <= 0)
    z_0 = pf.sample(pref, "depth", u, v, mip_level, inside & ~on1, z_lo)
    z_1 = pf.sample(pref, "depth1", u, v, mip_level, inside & on1)
    z_scene = dr.select(on1, z_1, z_0)
    good = inside & dr.isfinite(z_scene) & (dr.abs(Q.z - z_scene) < opaque.epsilon * z_scene)
    n_hit = pf.sample(pref, "normal", u, v, mip_level, good & ~on1)
    return good & (on1 | (dr.dot(n_hit, R) <= 0))


@dr.syntax
def refine(P, R, t, t_prev, tan_cone, hit, pref, screen, opaque, mode, on1=None):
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
    refining = hit & (opaque.refine_steps > 0)     # lanes still searching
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
        refining = (i < opaque.refine_steps) & ((dt * px_per_unit(Q, R, screen) >= opaque.refine_min_px)
                                           | (dt * dr.abs(R.z) >= opaque.refine_min_dz * Q.z))
    return t_hit, i


@dr.syntax
def accept(P, R, t_hit, tan_cone, hit, pref, screen, opaque, mode, on1=None, z_lo=None):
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
        ok = _accept_test(pref, Q, R, u, v, mip_level, inside, opaque, on1, z_lo)
        pending = pending & False
    return ok


@dataclass
class Hit:
    """A lane's accepted hit (t where `ok`), which layer it is on, and the work it took."""
    t: object                   # Float, ray parameter of the hit (0 without one)
    ok: object                  # Bool, a hit was accepted
    on1: object                 # Bool, the hit is on layer 1 (layers 2; False otherwise)
    steps: object               # UInt32, march steps (Hi-Z walk: cells visited), all rounds
    refine_iterations: object   # UInt32, binary-search halvings, all rounds


def find_hit(P, R, step_0, tan_cone, valid, pref, pyramid, screen: Screen, opaque: OpaqueParams,
             shape: KernelShape, mark=None) -> Hit:
    """March -> refine -> accept, for rays from P along R (`valid` lanes), with the cone
    tan(cone_angle) = `tan_cone` (0: a ray) and the first step `step_0`. A rejected candidate
    (the ray passed behind an object, or the hit faces away) resumes the march, at most
    max_rejections times. `pyramid`: the min-depth pyramid (first-hit growing march, hiz march).
    `mark(name, *vars)` (profiling, never when frozen) evaluates a phase's results."""
    T = pref.types
    two = shape.layers == 2
    # --- state over the rounds -----------------------------------------------
    t = P.z * 0.0                               # where the next round's march starts
    step = T.Float(step_0)                      # the growing march's next step length (view units)
    steps = T.UInt32(dr.select(valid, 0, 0))    # march steps, all rounds
    marching = T.Bool(valid)                    # lanes still looking for a hit
    ok = valid & False                          # a hit was accepted
    t_ok = P.z * 0.0                            # its ray parameter
    refine_iterations = T.UInt32(dr.select(valid, 0, 0))
    on1_ok = valid & False                      # the accepted hit is on layer 1 (layers 2)
    # -------------------------------------------------------------------------
    if shape.march == "hiz":
        t = T.Float(step_0)                     # the walk starts one initial step away (no self-hit)
        t_end = exit_parameter(P, R, screen.tx, screen.ty, screen.near, screen.far, screen.max_t)
        t_end = dr.minimum(t_end * (1.0 - 1e-6), screen.max_t)
    for _ in range(shape.max_rejections + 1):
        if shape.march == "hiz":
            hit, t_prev, t_c, it = hiz.first_texel(P, R, t, t_end, marching & (steps < opaque.max_steps), pyramid,
                                                   screen, opaque.thickness, opaque.max_steps - steps, shape.mode,
                                                   pref, tan_cone, cone_levels=True, layers=shape.layers)
            steps += it
            t = dr.select(hit, t_c, t)
        else:
            t, t_prev, step, steps, hit = march(P, R, t, step, steps, tan_cone, marching, pref, screen, opaque,
                                                shape.mode, pyramid if shape.first_hit else None, shape.layers)
        if mark:
            mark("march", t, t_prev, step, steps, hit)
        on1 = None
        if two:
            # which face the candidate step entered the slab through: from behind layer 1
            _, uc, vc, lc = footprint(P, R, t, tan_cone, pref, screen)
            _, _, z_1 = hiz.slab(pref, uc, vc, lc, hit, opaque.thickness, 2, P.z + t_prev * R.z)
            on1 = hit & dr.isfinite(z_1) & (P.z + t_prev * R.z > z_1)
        t_hit, iters = refine(P, R, t, t_prev, tan_cone, hit, pref, screen, opaque, shape.mode, on1)
        refine_iterations += iters
        if mark:
            mark("refine", t_hit, refine_iterations)
        accepted = accept(P, R, t_hit, tan_cone, hit, pref, screen, opaque, shape.mode, on1, P.z + t_prev * R.z)
        t_ok = dr.select(accepted, t_hit, t_ok)
        if two:
            on1_ok = dr.select(accepted, on1, on1_ok)
        ok |= accepted
        marching = hit & ~accepted & (steps < opaque.max_steps)
        if mark:
            mark("refine", t_ok, ok, marching)
    return Hit(t_ok, ok, on1_ok, steps, refine_iterations)
