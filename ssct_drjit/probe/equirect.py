"""The equirect layout of a probe (Mitsuba's `envmap` convention, world space): texel directions
on the host, and their device twins with the bilinear lookup of one level."""
from __future__ import annotations


import numpy as np


def texel_directions(height: int, width: int, jitter: np.ndarray | None = None) -> np.ndarray:
    """HxWx3 world directions of the texel centres (or of centre + jitter - 0.5, jitter HxWx2)."""
    y, x = np.mgrid[0:height, 0:width].astype(np.float64)
    if jitter is not None:
        x, y = x + jitter[..., 0], y + jitter[..., 1]
    else:
        x, y = x + 0.5, y + 0.5
    return equirect_to_dir(x / width, y / height)


def equirect_to_dir(u, v) -> np.ndarray:
    phi, theta = 2.0 * np.pi * np.asarray(u), np.pi * np.asarray(v)
    st = np.sin(theta)
    return np.stack([np.sin(phi) * st, np.cos(theta), -np.cos(phi) * st], -1)


def _dir(T, u, v):
    import drjit as dr
    phi, theta = 2.0 * dr.pi * u, dr.pi * v
    st = dr.sin(theta)
    return T.Vector3f(dr.sin(phi) * st, dr.cos(theta), -dr.cos(phi) * st)


def _to_uv(d):
    import drjit as dr
    u = dr.atan2(d.x, -d.z) * (0.5 / dr.pi)
    return u - dr.floor(u), dr.acos(dr.clip(d.y, -1.0, 1.0)) / dr.pi


def _bilinear(T, atlas, base, w, h, u, v, active=True):
    """RGB bilinear lookup of an equirect level stored at `base` (texels), u wrapped, v clamped."""
    import drjit as dr
    Int32 = dr.int32_array_t(T.Float)
    UInt32 = T.UInt32
    x = u * T.Float(w) - 0.5
    y = dr.clip(v * T.Float(h) - 0.5, 0.0, T.Float(h) - 1.0)
    x0, y0 = dr.floor(x), dr.floor(y)
    fx, fy = x - x0, y - y0
    xi = Int32(x0)
    yi0 = Int32(y0)
    xa = UInt32(xi + Int32(w)) % UInt32(w)          # x in [-1, w - 1]: wrap around in phi
    xb = UInt32(xi + 1 + Int32(w)) % UInt32(w)
    ya = UInt32(yi0)
    yb = UInt32(dr.minimum(yi0 + 1, Int32(h) - 1))

    def texel(xx, yy):
        i = (base + yy * UInt32(w) + xx) * 3
        return T.Vector3f(dr.gather(T.Float, atlas, i, active), dr.gather(T.Float, atlas, i + 1, active),
                          dr.gather(T.Float, atlas, i + 2, active))

    top = texel(xa, ya) * (1.0 - fx) + texel(xb, ya) * fx
    bot = texel(xa, yb) * (1.0 - fx) + texel(xb, yb) * fx
    return top * (1.0 - fy) + bot * fy
