"""Hierarchical depth traversal: the first depth texel a ray segment passes behind.

`min_pyramid` builds, on the device, a min-depth pyramid of the (sanitised, level-0) depth
buffer: level 0 is the depth itself (+inf = sky), texel (i, j) of level k + 1 is the minimum of
the in-bounds texels of its 2x2 block of level k (sizes halve, rounded up, like the MIP). A
level-k texel covers level-0 pixels [j 2^k, (j + 1) 2^k) x [i 2^k, (i + 1) 2^k).

`first_texel` walks a ray segment [t_a, t_b] (view units, on screen) cell by cell in screen
space, as FidelityFX SSSR and ForkENGINE's SSCT shader do: in the cell of the current level that
holds the current point it compares the ray's depth range over the cell (z is linear in t, so
the range is its two ends) with the cell's minimum depth. When the ray stays in front of it,
no texel of the cell can be crossed: the walk moves to the cell's exit and climbs a level.
Otherwise it descends a level, and at level 0 the texel is a crossing when the ray's depth
range overlaps the slab [d, d (1 + thickness)] (the march's own surface model); a ray passing
behind the slab goes on. No level-0 texel on the segment's path is skipped.

Cell exits: the projection of P + t R moves along a straight screen line, monotonically, and
u = X is reached at t = (c P.z - P.x) / (R.x - c R.z) with c = (1 - 2 X / W) tan(fov_x / 2)
(the same for v with tan(fov_y / 2)).
"""
from __future__ import annotations

from dataclasses import dataclass

import drjit as dr

from .. import prefilter as pf
from ..base.jit_types import jit_types

PROBE_PX = 1.0 / 1024.0      # the walk's cell is the one 1/1024 px ahead of its point, along the motion
BASE_OFFSET = 1.0           # the walk stops one level finer than the cone's footprint level


@dataclass
class MinPyramid:
    """A min-depth pyramid: one flat atlas, level after level, row-major."""
    atlas: object          # Float
    offset: object         # UInt32 per level: first texel of level k
    top: object            # opaque UInt32: levels - 1
    w0: object             # opaque UInt32: level 0's width (level k's: ceil(w0 / 2^k), `level_size`)
    h0: object             # opaque UInt32: level 0's height


def _min_2x2(taps, my, mx):
    """The minimum of a 2x2 block's in-bounds children (`prefilter.reduce_levels`)."""
    (c00, c10, c01, c11), = taps
    c10, c01, c11 = (dr.select(m, c, dr.inf) for c, m in ((c10, my), (c01, mx), (c11, my & mx)))
    return [dr.minimum(dr.minimum(c00, c10), dr.minimum(c01, c11))]


_FROZEN: dict[tuple, tuple] = {}      # (h, w, levels, precision) -> the recorded build
_TABLES: dict[tuple, tuple] = {}      # (variant, h, w, precision) -> (offset, top, w0, h0)


def _min_atlas(depth, height: int, width: int, levels: int, T):
    return pf.reduce_levels([depth], height, width, levels, _min_2x2, T)


def min_pyramid(depth, height: int, width: int, T=None) -> MinPyramid:
    """Min-depth pyramid of a sanitised depth buffer (flat H*W, +inf = sky), down to 1x1, in
    the types `T` (`jit_types(precision)`; None: float32).
    The build is `dr.freeze`d per size and precision and replayed, as the pre-filter's
    (`prefilter.registry.FREEZE_BUILDS` off: traced every call); its level tables are made once."""
    import mitsuba as mi
    from ..prefilter import registry
    from .timing import no_gc
    T = jit_types() if T is None else T
    precision = T.precision
    levels = pf.max_levels(height, width)
    if registry.FREEZE_BUILDS:
        build = pf.frozen_build(_FROZEN, (height, width, levels, precision),
                                lambda d: _min_atlas(d, height, width, levels, T))
    else:
        def build(d):
            return _min_atlas(d, height, width, levels, T)
    with no_gc():
        atlas = build(T.Float(depth))
    tkey = (mi.variant(), height, width, precision)
    if tkey not in _TABLES:
        sizes = pf.level_sizes(pf.mip_texel_size, height, width, levels)   # the Hi-Z pyramid: MIP sizes
        _TABLES[tkey] = (T.UInt32(list(pf.level_offsets(sizes))), dr.opaque(T.UInt32, levels - 1),
                         dr.opaque(T.UInt32, width), dr.opaque(T.UInt32, height))
        dr.eval(*_TABLES[tkey])
    return MinPyramid(atlas, *_TABLES[tkey])


def slab(pref, u, v, mip_level, active, thickness, layers: int = 1, guide=None):
    """The surface slab at a cone lookup: (z_front, z_back, z_layer1). z_front: the filtered
    layer-0 depth; z_back: layer 1's filtered depth where it closes the slab (`layers` 2, a
    finite `depth1` behind z_front), else z_front (1 + thickness), the poster's rule; z_layer1:
    that layer-1 depth, +inf where the thickness rule applies (None with one layer).
    `guide`: the ray's depth where its step starts (an edge-aware depth reads the first surface
    of the footprint at or behind it: `prefilter.cluster.nearest_cluster`)."""
    z_front = pf.sample(pref, "depth", u, v, mip_level, active, guide)
    if layers != 2:
        return z_front, z_front * (1.0 + thickness), None
    z1 = pf.sample(pref, "depth1", u, v, mip_level, active)   # nearest cluster (a ray meets it from behind)
    closes = dr.isfinite(z1) & (z1 > z_front)
    return z_front, dr.select(closes, z1, z_front * (1.0 + thickness)), dr.select(closes, z1, dr.inf)


def _boundary_t(P, R, c_dir_x, pos, tan_half, size):
    """Ray parameter where the projection reaches screen coordinate `pos` (pixels) along the
    axis whose view coordinate is `c_dir_x` (0: x/u, 1: y/v): inf where it never does."""
    c = (1.0 - 2.0 * pos / size) * tan_half
    num = c * P.z - P[c_dir_x]
    den = R[c_dir_x] - c * R.z
    return dr.select(dr.abs(den) > 0, num / den, dr.inf)


def motion_signs(P, R):
    """The signs (su, sv) of du/dt and dv/dt along P + t R (constant along the ray: the
    projection moves along a straight screen line, monotonically)."""
    gx = R.x * P.z - P.x * R.z
    gy = R.y * P.z - P.y * R.z
    su = dr.select(gx < 0, 1, dr.select(gx > 0, -1, 0))       # du/dt has the sign of -gx
    sv = dr.select(gy < 0, 1, dr.select(gy > 0, -1, 0))
    return su, sv


def level_size(pyr: MinPyramid, level):
    """(width, height) of pyramid level `level` (UInt32 per lane) as Int32: ceil(size / 2^level),
    `prefilter.level_sizes`' rounding; arithmetic, not a gather from the tables."""
    UInt32 = dr.uint32_array_t(type(pyr.atlas))
    Int32 = dr.int32_array_t(type(pyr.atlas))
    up = (UInt32(1) << level) - 1
    return Int32((pyr.w0 + up) >> level), Int32((pyr.h0 + up) >> level)


def cell_ahead(P, R, t, u, v, level, su, sv, t_b, nudge, pyr: MinPyramid, screen):
    """The level-`level` cell the walk at P + t R (projecting to u, v) enters next, and where the
    ray leaves it: (cx, cy, w_l, t_exit), t_exit <= t_b and always past t (by `nudge` where the
    ray leaves no cell boundary ahead)."""
    Float = type(t)
    Int32 = dr.int32_array_t(Float)
    size = dr.exp2(Float(level))
    w_l, h_l = level_size(pyr, level)
    # the cell ahead: probe 1/1024 px along the motion (a point on a boundary, or rounded
    # just short of it, belongs to the next cell)
    cx = Int32(dr.floor((u + Float(su) * PROBE_PX) / size))
    cy = Int32(dr.floor((v + Float(sv) * PROBE_PX) / size))
    cx = dr.clip(cx, 0, w_l - 1)
    cy = dr.clip(cy, 0, h_l - 1)
    bx = Float(dr.select(su > 0, cx + 1, cx)) * size
    by = Float(dr.select(sv > 0, cy + 1, cy)) * size
    t_x = dr.select(su != 0, _boundary_t(P, R, 0, bx, screen.tx, screen.width), dr.inf)
    t_y = dr.select(sv != 0, _boundary_t(P, R, 1, by, screen.ty, screen.height), dr.inf)
    t_x = dr.select(t_x > t, t_x, dr.inf)
    t_y = dr.select(t_y > t, t_y, dr.inf)
    t_exit = dr.minimum(dr.minimum(t_x, t_y), t_b)
    t_exit = dr.select(t_exit > t, t_exit, t + nudge)         # always progress
    return cx, cy, w_l, t_exit


def cell_min(pyr: MinPyramid, level, cx, cy, w_l, active):
    """The minimum depth of cell (cx, cy) of level `level` (w_l: the level's width)."""
    Float = type(pyr.atlas)
    UInt32 = dr.uint32_array_t(Float)
    base = dr.gather(UInt32, pyr.offset, level, active)
    return dr.gather(Float, pyr.atlas, base + UInt32(cy) * UInt32(w_l) + UInt32(cx), active)


def walk_base(t, Q, tan_cone, screen, pref, pyr: MinPyramid):
    """The walk's finest level at P + t R = Q: BASE_OFFSET levels finer than the cone's
    footprint level there (0 for a mirror): the cone's filtered depth holds no finer detail."""
    return walk_base_at(pf.footprint_level(t * tan_cone * screen.focal_px / Q.z, pref), pyr)


def walk_base_at(mip_level, pyr: MinPyramid):
    """`walk_base` of a footprint level (continuous, `prefilter.footprint_level`)."""
    UInt32 = dr.uint32_array_t(type(mip_level))
    return dr.minimum(UInt32(dr.maximum(dr.floor(mip_level) - BASE_OFFSET, 0.0)), pyr.top)


@dr.syntax
def first_texel(P, R, t_a, t_b, active, pyr: MinPyramid, screen, thickness, max_iter, mode, pref, tan_cone,
                start_level=None, cone_levels: bool = False, layers: int = 1):
    """The first level-0 depth texel the segment P + t R, t in [t_a, t_b], crosses (see the
    module doc), starting at `start_level` (UInt32 per lane; default 0). `cone_levels`: the walk
    stops BASE_OFFSET levels finer than the cone's footprint level instead of at level 0. A level-0 texel the
    min test cannot clear is confirmed with the march's own test at the texel's exit point
    (the cone's filtered depth `pref` at its footprint): the texel's single depth would
    otherwise let a ray grazing a surface cross it. Returns (found, t_lo, t_hi, iterations):
    the crossing texel's ray interval. `layers` 2: the slab's back is layer 1 where it closes it
    (`slab`); the min pyramid is layer 0's (a ray in front of layer 0 is in front of layer 1)."""
    Float = type(t_a)
    UInt32 = dr.uint32_array_t(Float)
    su, sv = motion_signs(P, R)                 # screen direction of the projection's motion
    nudge = (t_b - t_a) * 1e-5 + 1e-7 * dr.abs(t_b)
    # --- loop state ----------------------------------------------------------
    t = Float(t_a)                              # current point of the walk
    level = UInt32(dr.select(active, 0, 0)) if start_level is None else UInt32(start_level)   # current level
    it = UInt32(dr.select(active, 0, 0))        # cells visited
    found = active & False                      # a crossing texel was found
    t_lo = Float(t_a)                           # its ray interval (entry point: the lane's t_a
    t_hi = Float(t_b)                           #   when already behind there, decided after the loop)
    walking = type(active)(active) & (t_a < t_b)
    # -------------------------------------------------------------------------
    while dr.hint(walking, label="hiz", mode=mode):
        Q = P + t * R
        u, v = screen.project(Q)
        cx, cy, w_l, t_exit = cell_ahead(P, R, t, u, v, level, su, sv, t_b, nudge, pyr, screen)
        z0 = P.z + t * R.z
        z1 = P.z + t_exit * R.z
        d = cell_min(pyr, level, cx, cy, w_l, walking)
        in_front = dr.maximum(z0, z1) < d
        # the walk's finest level (`cone_levels`; else level 0)
        base = walk_base(t, Q, tan_cone, screen, pref, pyr) if cone_levels else UInt32(0)
        at_texel = level <= base
        check = walking & ~in_front & at_texel
        Q1 = P + t_exit * R
        u1, v1 = screen.project(Q1)
        level_f = pf.footprint_level(t_exit * tan_cone * screen.focal_px / Q1.z, pref)
        z_f, z_back, _ = slab(pref, u1, v1, level_f, check, thickness, layers, z0)
        crossing = check & (Q1.z > z_f) & (dr.minimum(z0, Q1.z) < z_back)
        advance = in_front | (at_texel & ~crossing)
        found |= crossing
        t_lo = dr.select(crossing, t, t_lo)
        t_hi = dr.select(crossing, t_exit, t_hi)
        t = dr.select(advance, t_exit, t)
        level = dr.select(in_front, dr.minimum(level + 1, pyr.top),
                          dr.select(~at_texel, level - 1, level))
        it += 1
        walking = ~crossing & (t < t_b) & (it < max_iter)
    # already behind the filtered depth where the crossing texel is entered (a wide cone's depth
    # reaches texels outside the cleared cells): the search starts at the segment's start. Once
    # per lane, after the walk (inside, it cost a trilinear lookup per cell visited)
    Q = P + t_lo * R
    u, v = screen.project(Q)
    level_e = pf.footprint_level(t_lo * tan_cone * screen.focal_px / Q.z, pref)
    z_e = pf.sample(pref, "depth", u, v, level_e, found, P.z + t_lo * R.z)
    t_lo = dr.select(found & (Q.z > z_e), t_a, t_lo)
    return found, t_lo, t_hi, it
