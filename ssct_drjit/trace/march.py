"""Finding a lane's hit: the seed's march (x growth steps, with the first-hit walk of steps that
may hold an occluder), or the Hi-Z walk (`hiz.first_texel`); then the binary search and the
accept rule, and a rejected candidate's resumed march (`find_hit`).

A candidate is a step after which the ray is behind the sampled depth while the step's depth
range overlaps the slab [z_scene, z_scene (1 + thickness)] (or layer 1's back, layers 2).
`refine` halves the bracket `refine_steps` times; `accept` wants |z_ray - z_scene| < epsilon
z_scene, not sky, on screen, and a filtered normal that does not face along the ray. Lookups
read the pre-filter at the cone's footprint (`screen.footprint`); a ray is a cone of angle 0.
"""
from __future__ import annotations

from dataclasses import dataclass

import drjit as dr

from .. import prefilter as pf
from . import hiz
from .screen import KernelShape, OpaqueParams, Screen, exit_parameter, footprint, px_per_unit


def _depth_at(pref, u, v, mip_level, active, guide=None):
    return pf.sample(pref, "depth", u, v, mip_level, active, guide)


@dr.syntax
def march(P, R, t_start, step_start, steps_start, tan_cone, valid, pref, screen, opaque, mode, pyr=None, layers=1):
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
        if pyr is not None:
            maybe, level = maybe_occluded(P, R, t_prev, pyr, screen, Q, u, v)
            flagged = on_screen & (steps > 1) & maybe
            found, s_lo, s_hi, _ = hiz.first_texel(P, R, t_prev, t, flagged, pyr, screen, opaque.thickness,
                                                   opaque.max_sub, mode, pref, tan_cone, dr.maximum(level, 1) - 1, cone_levels=True,
                                                   layers=layers)
            hit |= found
            t_prev = dr.select(found, s_lo, t_prev)
            t = dr.select(found, s_hi, t)
        active = on_screen & ~hit & (steps < opaque.max_steps)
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
