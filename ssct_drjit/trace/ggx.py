"""GGX on Dr.Jit: Smith's Lambda, visible-normal sampling (Heitz 2018), the NDF, the density of
a sampled reflection and the albedo table's lookup; local frames have z along the normal.
Stochastic SSR draws its directions here and the ratio resolve weighs them."""
from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import numpy as np
from ..base import exact


@dataclass
class Stochastic:
    """Per-lane inputs of stochastic SSR: which of its pixel's `rays` directions a lane traces,
    the seed (opaque), the GGX albedo table without Fresnel, A(alpha, mu) (brdf_table), and the
    strata grid of ray_sampling 'stratified' (`strata`; 0 x 0: independent numbers)."""
    ray_id: object      # UInt32 per lane, 0 .. rays - 1
    seed: object        # UInt32 scalar (opaque)
    albedo_table: object   # Float, brdf_table.N_ALPHA x N_MU, row-major
    strata_x: object = 0   # UInt32 scalar (opaque): strata along u1, 0 = not stratified
    strata_y: object = 0   # UInt32 scalar (opaque): strata along u2


def strata(rays: int) -> tuple[int, int]:
    """The grid (sx, sy) of `rays` equal strata of the unit square, sx * sy = rays and sx the
    largest divisor <= sqrt(rays) (64: 8 x 8; 8: 2 x 4; a prime p: 1 x p)."""
    n = int(rays)
    sx = max(d for d in range(1, int(n ** 0.5) + 1) if n % d == 0)
    return sx, n // sx


_TABLES: dict = {}


def albedo_table(T):
    """brdf_table's A(alpha, mu) (GGX albedo without Fresnel) on the device, once per precision."""
    from ..optics.brdf_table import table
    key = T.numpy
    if key not in _TABLES:
        _TABLES[key] = T.Float(np.ascontiguousarray(table()[0]).ravel().astype(T.numpy))
    return _TABLES[key]


def tangent_frame(N, T):
    """Two unit tangents (t, b) with (t, b, N) right-handed: the local frame of a lobe."""
    up = dr.select(dr.abs(N.z) < 0.999, T.Vector3f(0, 0, 1), T.Vector3f(1, 0, 0))
    t_axis = exact.normalize(dr.cross(up, N))
    return t_axis, dr.cross(N, t_axis)


def smith_lambda(w, alpha):
    """Smith's Lambda of GGX for a local direction w (z = normal)."""
    tan2 = dr.maximum(w.x * w.x + w.y * w.y, 0.0) / dr.maximum(w.z * w.z, 1e-20)
    return 0.5 * (dr.sqrt(1.0 + alpha * alpha * tan2) - 1.0)


def sample_vndf(wo, alpha, u1, u2, T):
    """GGX visible normal for the local view direction wo (z up), Heitz 2018, isotropic alpha."""
    Vh = exact.normalize(T.Vector3f(alpha * wo.x, alpha * wo.y, wo.z))
    lensq = Vh.x * Vh.x + Vh.y * Vh.y
    inv = exact.rsqrt(dr.maximum(lensq, 1e-30))
    T1 = dr.select(lensq > 0, T.Vector3f(-Vh.y * inv, Vh.x * inv, 0.0), T.Vector3f(1.0, 0.0, 0.0))
    T2 = dr.cross(Vh, T1)
    r = dr.sqrt(u1)
    phi = 2.0 * dr.pi * u2
    t1 = r * dr.cos(phi)
    t2 = r * dr.sin(phi)
    s = 0.5 * (1.0 + Vh.z)
    t2 = (1.0 - s) * dr.sqrt(dr.maximum(1.0 - t1 * t1, 0.0)) + s * t2
    Nh = t1 * T1 + t2 * T2 + dr.sqrt(dr.maximum(1.0 - t1 * t1 - t2 * t2, 0.0)) * Vh
    return exact.normalize(T.Vector3f(alpha * Nh.x, alpha * Nh.y, dr.maximum(Nh.z, 1e-6)))


def albedo_lookup(table, alpha, mu, T):
    """Bilinear lookup of brdf_table's A(alpha, mu) (nodes at sqrt(alpha) and mu, uniform)."""
    from ..optics.brdf_table import N_ALPHA, N_MU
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


def reflect_visible_normal(V, N, alpha, u1, u2, table, T):
    """The reflection about the GGX visible normal at (u1, u2) for wo = -V: (R, weight, pdf).
    R = V reflected about it (exactly the mirror direction at alpha 0); weight = G1(R) /
    A(alpha, mu): Mitsuba's GGX sample weight without Fresnel over its mean (the albedo table
    `table`), so glossy_albedo * weight * L averages to the lobe's integral (the lobe's Fresnel
    variation aside); 0 below the surface, 1 at alpha 0 (a delta lobe); pdf: `vndf_pdf`."""
    t_axis, b_axis = tangent_frame(N, T)
    wo = -V
    wo_l = T.Vector3f(dr.dot(wo, t_axis), dr.dot(wo, b_axis), dr.dot(wo, N))
    m_l = sample_vndf(wo_l, alpha, u1, u2, T)
    m = dr.select(alpha > 0, t_axis * m_l.x + b_axis * m_l.y + N * m_l.z, N)   # alpha 0: the mirror
    R = V - 2.0 * dr.dot(V, m) * m
    r_l = T.Vector3f(dr.dot(R, t_axis), dr.dot(R, b_axis), dr.dot(R, N))
    g1 = dr.select(r_l.z > 0, 1.0 / (1.0 + smith_lambda(r_l, alpha)), 0.0)
    norm = albedo_lookup(table, alpha, wo_l.z, T)
    weight = dr.select(alpha > 0, dr.select(norm > 1e-4, g1 / dr.maximum(norm, 1e-4), 0.0), 1.0)
    return R, weight, vndf_pdf(wo_l, m_l, alpha)


def sample_reflection(V, N, alpha, pix, sto: Stochastic, T):
    """One GGX sample per lane (`reflect_visible_normal` at two random numbers per pixel, seed
    and ray): (R, weight, pdf). Stratified (sto.strata_x > 0): ray i jitters inside cell
    (i mod sx, i div sx) of the sx x sy grid, so a pixel's rays cover the sample square once
    each (jittered sampling: every ray still uniform, the pixel's mean unbiased)."""
    import mitsuba as mi
    stream = mi.UInt32(sto.seed) * 128 + mi.UInt32(sto.ray_id) * 2      # (pixel, seed, ray) -> 2 numbers
    u1 = T.Float(mi.sample_tea_float32(mi.UInt32(pix), stream, 8))
    u2 = T.Float(mi.sample_tea_float32(mi.UInt32(pix), stream + 1, 8))
    sx, sy = T.UInt32(sto.strata_x), T.UInt32(sto.strata_y)
    on = sx > 0
    ray = T.UInt32(sto.ray_id)
    cell_x = T.Float(ray % dr.maximum(sx, 1))
    cell_y = T.Float(ray // dr.maximum(sx, 1))
    u1 = dr.select(on, dr.minimum((cell_x + u1) / T.Float(dr.maximum(sx, 1)), 1.0 - 2.0 ** -24), u1)
    u2 = dr.select(on, dr.minimum((cell_y + u2) / T.Float(dr.maximum(sy, 1)), 1.0 - 2.0 ** -24), u2)
    return reflect_visible_normal(V, N, alpha, u1, u2, sto.albedo_table, T)


def ggx_d(cos_m, alpha):
    """GGX normal distribution D(m) for cos(theta_m)."""
    a2 = alpha * alpha
    c2 = cos_m * cos_m
    return a2 / (dr.pi * dr.square(c2 * (a2 - 1.0) + 1.0))


def vndf_pdf(wo_l, m_l, alpha):
    """Density of the reflected direction of a visible-normal sample: G1(wo) D(m) / (4 n.wo)."""
    g1_o = 1.0 / (1.0 + smith_lambda(wo_l, alpha))
    return g1_o * ggx_d(m_l.z, alpha) / (4.0 * dr.maximum(wo_l.z, 1e-6))
