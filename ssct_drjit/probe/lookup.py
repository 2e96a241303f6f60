"""The probe as the trace reads it: device views, the parallax-corrected direction and the
GGX-level lookup."""
from __future__ import annotations

from dataclasses import dataclass

from .bake import PARALLAX_BISECTIONS, PARALLAX_MARGIN, PARALLAX_STEPS
from .equirect import _bilinear, _to_uv
from .filter import PrefilteredProbe
from ..base import exact


@dataclass
class ProbeView:
    """What the trace kernels read of a PrefilteredProbe: device arrays and opaque scalars
    (another probe or camera reuses the kernels). `view_to_world`: 3x3 rotation + origin of
    the camera; `position`: the probe point; all world space."""
    radiance: object
    distance: object
    width: object
    height: object
    levels: object
    rot: tuple
    origin: tuple
    position: tuple


def probe_view(pp: PrefilteredProbe, camera, T) -> ProbeView:
    import drjit as dr
    o = lambda x: dr.opaque(T.Float, float(x))   # noqa: E731
    R = camera.to_world
    return ProbeView(pp.radiance, pp.distance, dr.opaque(T.UInt32, pp.width), dr.opaque(T.UInt32, pp.height),
                     o(pp.levels), tuple(o(R[i, j]) for i in range(3) for j in range(3)),
                     tuple(o(R[i, 3]) for i in range(3)), tuple(o(c) for c in pp.position))


def _rotate(pv, d, T):
    r = pv.rot
    return T.Vector3f(r[0] * d.x + r[1] * d.y + r[2] * d.z, r[3] * d.x + r[4] * d.y + r[5] * d.z,
                      r[6] * d.x + r[7] * d.y + r[8] * d.z)


def _distance(T, pv: ProbeView, q, active):
    """The probe's distance (nearest texel) in world direction q; inf = sky."""
    import drjit as dr
    u, v = _to_uv(q)
    xi = T.UInt32(dr.clip(u * T.Float(pv.width), 0.0, T.Float(pv.width) - 1.0))
    yi = T.UInt32(dr.clip(v * T.Float(pv.height), 0.0, T.Float(pv.height) - 1.0))
    return dr.gather(T.Float, pv.distance, yi * pv.width + xi, active)


@__import__("drjit").syntax
def parallax_direction(T, pv: ProbeView, c, d, active):
    """Where the ray c + t d (probe-relative origin c, world direction d) meets the surface the
    probe saw, as a probe direction: the ray is marched through the probe's distance image
    (Szirmay-Kalos et al. 2005's distance impostors, marched rather than iterated: a fixed point
    started from d fails where the probe sees sky along d but the ray, from elsewhere, meets a
    surface), PARALLAX_STEPS points at t = |c| 10^(-2 + 5 k / (steps - 1)), and the first step
    that passes behind the probe's surface (|x| >= distance(x)) bisected PARALLAX_BISECTIONS
    times; a crossing counts only after a point clearly in front (|x| < (1 - PARALLAX_MARGIN)
    distance), so the ray's own surface, where it starts, is not its hit. No crossing (sky) or
    c = 0: the ray's direction d."""
    import drjit as dr
    scale = dr.norm(c)
    ratio = 10.0 ** (5.0 / (PARALLAX_STEPS - 1))
    # --- loop state ----------------------------------------------------------
    t_prev = scale * 0.0                      # ray parameter of the last point in front of the surface
    t = scale * 0.01                          # current point
    found = active & False                    # crossed behind the probe's surface
    armed = active & False                    # a point was clearly in front of it (not the ray's own surface)
    k = T.UInt32(0)                           # march step
    marching = active & (scale > 0)
    # -------------------------------------------------------------------------
    while dr.hint(marching, label="probe_march"):
        x = c + t * d
        r = dr.norm(x)
        dist = _distance(T, pv, x / dr.maximum(r, 1e-30), marching)
        armed |= r < dist * (1.0 - PARALLAX_MARGIN)
        behind = armed & (r >= dist)
        found |= marching & behind
        t_prev = dr.select(behind, t_prev, t)
        t = dr.select(behind, t, t * ratio)
        k += 1
        marching &= ~behind & (k < PARALLAX_STEPS)
    # --- loop state ----------------------------------------------------------
    lo = T.Float(t_prev)                      # bisection bracket: lo in front, hi behind
    hi = T.Float(t)
    j = T.UInt32(0)
    bisecting = T.Bool(found)
    # -------------------------------------------------------------------------
    while dr.hint(bisecting, label="probe_bisect"):
        mid = 0.5 * (lo + hi)
        x = c + mid * d
        r = dr.norm(x)
        behind = r >= _distance(T, pv, x / dr.maximum(r, 1e-30), bisecting)
        hi = dr.select(behind, mid, hi)
        lo = dr.select(behind, lo, mid)
        j += 1
        bisecting &= j < PARALLAX_BISECTIONS
    x = c + hi * d
    return dr.select(found, exact.normalize(x), d)


def lookup(T, pv: ProbeView, P_view, R_view, alpha, active, parallax: bool = True):
    """Pre-filtered probe radiance (Vector3f) for the reflected ray P + t R (view space) of GGX
    `alpha`: level interpolated linearly in sqrt(alpha); with `parallax`, along the probe
    direction of the ray's hit on the probe's surfaces (`parallax_direction`), else along the
    ray's direction (an infinitely distant probe)."""
    import drjit as dr
    d = _rotate(pv, R_view, T)
    if parallax:
        X = _rotate(pv, P_view, T) + T.Vector3f(*pv.origin)
        d = parallax_direction(T, pv, X - T.Vector3f(*pv.position), d, active)
    u, v = _to_uv(d)
    lvl = dr.clip(dr.sqrt(dr.maximum(alpha, 0.0)) * (pv.levels - 1.0), 0.0, pv.levels - 1.0)
    k0 = dr.floor(lvl)
    k1 = dr.minimum(k0 + 1.0, pv.levels - 1.0)
    f = lvl - k0
    n_tex = pv.width * pv.height
    L0 = _bilinear(T, pv.radiance, T.UInt32(k0) * n_tex, pv.width, pv.height, u, v, active)
    L1 = _bilinear(T, pv.radiance, T.UInt32(k1) * n_tex, pv.width, pv.height, u, v, active)
    return L0 * (1.0 - f) + L1 * f
