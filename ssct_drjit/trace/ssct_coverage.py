"""SSCT that accumulates the cone's coverage front to back: 'ssct-coverage'.

The growing march along the cone's axis (steps x growth from the first step), but no single
hit. At each step the cone's footprint (radius t tan(cone_angle) focal_px / z pixels, at
least half a pixel) is probed at the 12 points of a 4 x 4 grid inside its disc, each on one
texel of the level COVERAGE_FINER finer than the footprint's level (so that a silhouette
inside the footprint splits the points rather than averaging into one depth). A point on
screen is occupied (share O) where its texel's surface slab [z, z (1 + thickness)] overlaps
the step's depth range and its normal does not face along the ray (not the surface the ray
leaves), in front (share F) where the slab lies wholly before the range: a surface the cone
went behind. The share of the cone blocked so far, B, grows front to back (as voxel cone
tracing composites occupancy) to B' = max(B, O + min(F, B)): points in front stand for the
part already blocked, up to B (the occluder that blocked it hides what lies behind it);
beyond B they are surfaces the cone passed behind, which block nothing. The cone takes
a = B' - B of the occupied points' mean colour, read where the ray's depth meets their mean
depth (`crossing`: one secant step inside the step, then the colour's probe), faded toward
the screen edge. The march ends when B > 1 - COVERAGE_DONE, off screen, past max_t, or after
max_steps. Confidence = sum a fade (the faded share found); the probe (fallback 'probe')
fills 1 - confidence: what the cone did not find. hit_u / hit_v: the probe point of the
largest a; refinement iterations: the steps whose occupancy blocked more (one secant step each).
"""
from __future__ import annotations

from dataclasses import dataclass

import drjit as dr

from .. import prefilter as pf
from .fallback import probe_radiance
from .constants import MISS_UV
from .screen import KernelFrame, KernelShape, OpaqueParams, Screen, edge_fade, lane_outputs
from .ssct import axis_cone, finish, lanes, prepare  # noqa: F401  (one lane per pixel, as SSCT)

NAME = "ssct-coverage"
RANK = 4                     # its place in the registry (`ssct methods`)
HELP = "the cone's occupancy accumulated front to back along its axis (no single hit)"
READS_CONES = True
MAX_LAYERS = 1                     # reads one depth layer


def label(s, short: bool = False) -> str:
    return f"coverage ({s.filter})" if short else f"SSCT coverage {s.filter}"


COVERAGE_FINER = 2       # the probe points read the level this many levels finer than the footprint's
COVERAGE_DONE = 0.01     # the march ends once less than this share of the cone is unblocked
POINTS = [(x, y) for x in (-0.75, -0.25, 0.25, 0.75) for y in (-0.75, -0.25, 0.25, 0.75)
          if x * x + y * y <= 1.0]      # the 4 x 4 grid's points inside the unit disc (12)


@dataclass
class Probe:
    """The footprint at one ray parameter: occupied share, the share in front, the occupied
    points' colour and depth sums, and the footprint's centre (pixels)."""
    share: object
    front: object
    colour: object
    depth: object
    u: object
    v: object


def probe_footprint(pref, P, R, t, z_lo, z_hi, tan_cone, screen: Screen, thickness, active,
                    with_colour: bool) -> Probe:
    """The footprint of the cone at t, its points tested against the depth range [z_lo, z_hi]."""
    T = pref.types
    Q = P + t * R
    u, v = screen.project(Q)
    on = T.Bool(active) & screen.inside(Q, u, v)
    radius = dr.maximum(t * tan_cone * screen.focal_px / Q.z, 0.5)
    level = pf.footprint_level(radius, pref)
    k = pf.level_info(pref, T.UInt32(dr.maximum(dr.floor(level) - COVERAGE_FINER, 0.0)), on)
    count = T.Float(0.0)
    front = T.Float(0.0)
    colour = T.Vector3f(0.0)
    depth = T.Float(0.0)
    for dx, dy in POINTS:
        us = u + dx * radius
        vs = v + dy * radius
        inside = on & (us >= 0.0) & (us < screen.width) & (vs >= 0.0) & (vs < screen.height)
        z = pf.texel(pref, "depth", k, us, vs, inside)
        before = inside & dr.isfinite(z) & (z * (1.0 + thickness) < z_lo)
        front += dr.select(before, 1.0, 0.0)
        inside &= dr.isfinite(z) & (z <= z_hi) & (z * (1.0 + thickness) >= z_lo)
        n = pf.texel(pref, "normal", k, us, vs, inside)
        inside &= dr.dot(n, R) <= 0.0
        count += dr.select(inside, 1.0, 0.0)
        depth += dr.select(inside, z, 0.0)
        if with_colour:
            colour += pf.texel(pref, "direct", k, us, vs, inside)
    return Probe(count / len(POINTS), front / len(POINTS), colour, depth, u, v)


def crossing(pref, P, R, t_prev, t, z_lo, z_hi, seen: Probe, tan_cone, screen, thickness, active) -> Probe:
    """Where in [t_prev, t] the ray's depth meets the occupied points' mean depth (`seen`'s,
    one secant step: the probe there gives the mean again), and the occupied points' mean
    colour probed at that point (the step's end where the ray's depth hardly changes)."""
    def meet(p: Probe):
        mean = p.depth / dr.maximum(p.share * len(POINTS), 1.0)
        t_m = dr.select(dr.abs(R.z) > 1e-6, (mean - P.z) / dr.select(dr.abs(R.z) > 1e-6, R.z, 1.0), t)
        return dr.select(p.share > 0, dr.clip(t_m, t_prev, t), t)
    t_1 = meet(seen)
    t_2 = meet(probe_footprint(pref, P, R, t_1, z_lo, z_hi, tan_cone, screen, thickness, active, False))
    at = probe_footprint(pref, P, R, t_2, z_lo, z_hi, tan_cone, screen, thickness, active, True)
    fallback = probe_footprint(pref, P, R, t, z_lo, z_hi, tan_cone, screen, thickness,
                               active & ~(at.share > 0), True)
    use = at.share > 0
    n = dr.select(use, at.share, fallback.share) * len(POINTS)
    colour = dr.select(use, at.colour, fallback.colour) / dr.maximum(n, 1.0)
    return Probe(dr.select(use, at.share, fallback.share), at.front, colour, t_2,
                 dr.select(use, at.u, fallback.u), dr.select(use, at.v, fallback.v))


@dataclass
class Coverage:
    """A lane's accumulated cone: radiance (sum a fade colour), the faded share found,
    where it found most, and the work it took."""
    radiance: object
    found: object
    u: object
    v: object
    steps: object
    rises: object


@dr.syntax
def accumulate(P, R, step_0, tan_cone, valid, pref, screen: Screen, opaque: OpaqueParams, mode: str,
               fade_on: bool) -> Coverage:
    """The march of `ssct-coverage` (module doc) for rays from P along R; `fade_on`: edge_fade > 0."""
    T = pref.types
    # --- loop state ----------------------------------------------------------
    t = P.z * 0.0                             # ray parameter of the current position Q_N
    step = T.Float(step_0)                    # length of the next step (view units), grows by `growth`
    steps = T.UInt32(dr.select(valid, 0, 0))  # march steps taken
    rises = T.UInt32(dr.select(valid, 0, 0))  # steps that blocked more of the cone (one secant step each)
    blocked = P.z * 0.0                       # B: the share of the cone blocked so far (monotone)
    found = P.z * 0.0                         # sum a fade
    radiance = T.Vector3f(found, found, found)   # sum a fade colour
    best = P.z * 0.0                          # the largest a so far ...
    u_hit = P.z * 0.0 + MISS_UV               # ... and where its colour was read
    v_hit = P.z * 0.0 + MISS_UV
    active = valid & (steps < opaque.max_steps)   # still marching
    # -------------------------------------------------------------------------
    while dr.hint(active, label="coverage", mode=mode):
        t_prev = t
        t = t + step
        step = step * opaque.growth
        steps += 1
        Q = P + t * R
        u, v = screen.project(Q)
        on_screen = screen.inside(Q, u, v) & (t <= screen.max_t)
        z_a = P.z + t_prev * R.z
        z_lo = dr.minimum(z_a, Q.z)
        z_hi = dr.maximum(z_a, Q.z)
        seen = probe_footprint(pref, P, R, t, z_lo, z_hi, tan_cone, screen, opaque.thickness, on_screen, False)
        a = dr.maximum(dr.minimum(seen.share + dr.minimum(seen.front, blocked), 1.0) - blocked, 0.0)
        rose = on_screen & (a > 0.0)
        hit = crossing(pref, P, R, t_prev, t, z_lo, z_hi, seen, tan_cone, screen, opaque.thickness, rose)
        fade = T.Float(1.0)
        if fade_on:
            fade = edge_fade(hit.u / screen.width, opaque.edge_fade) * edge_fade(hit.v / screen.height, opaque.edge_fade)
        a = dr.select(rose, a, 0.0)
        radiance += a * fade * hit.colour
        found += a * fade
        blocked += a
        rises += dr.select(rose, 1, 0)
        better = rose & (a > best)
        best = dr.select(better, a, best)
        u_hit = dr.select(better, hit.u, u_hit)
        v_hit = dr.select(better, hit.v, v_hit)
        active = on_screen & (blocked < 1.0 - COVERAGE_DONE) & (steps < opaque.max_steps)
    return Coverage(radiance, found, u_hit, v_hit, steps, rises)


def kernel(frame: KernelFrame, screen: Screen, opaque: OpaqueParams, shape: KernelShape,
           extra=None, mark=None, key: str = "") -> tuple:
    """The reflection of each lane's pixel (`screen.lane_outputs`); layer 0 only (`TraceParams`
    refuses layers 2). `key`: repr(shape), for `frozen`."""
    T, pref, s, R, tan_cone, step_0, valid = axis_cone(frame, screen, opaque, shape)

    cov = accumulate(s.P, R, step_0, tan_cone, valid, pref, screen, opaque, shape.mode, shape.fade)

    conf = dr.clip(cov.found, 0.0, 1.0)
    radiance = cov.radiance
    if shape.fallback:
        radiance += (1.0 - conf) * probe_radiance(T, frame.probe, s.P, R, s.alpha, valid, shape.parallax)
    out = lane_outputs(radiance * s.glossy_albedo, conf, cov.u, cov.v, conf > 0, cov.steps, cov.rises, T)
    if mark:
        mark("shade", *out)
    return out


frozen = dr.freeze(kernel, warn_after=1000)   # sweeps re-record per frame and configuration: expected
"""`kernel` as a frozen function; call it with key=repr(shape) (see `ssct.frozen`)."""
