"""The ratio-estimator spatial resolve of stochastic SSR (Stachowiak 2015): each pixel's
reflection from its own and its 8 neighbours' samples, weighted by its own GGX lobe."""
from __future__ import annotations

import drjit as dr

from .ggx import ggx_d, smith_lambda, tangent_frame
from .screen import KernelFrame, Screen, surface
from ..base import exact


def resolved_reflection(idx, lanes, sto, samples, own, f, screen: Screen, T, n_r: int, mode):
    """The resolved reflection of the traced pixels `idx`: the lanes' samples laid out per pixel
    and ray over the full frame (pdf 0 where none), resolved over 3x3 pixels (`ratio_resolve`),
    times the glossy albedo; `own` (the pixels' averaged rays) where the resolve has no weight."""
    n_pix = f.height * f.width
    slot = lanes * n_r + sto.ray_id
    full = []
    for x in samples:
        z = dr.zeros(type(x), n_pix * n_r)
        dr.scatter(z, x, slot)
        full.append(z)
    dr.eval(*full)
    frame = KernelFrame(idx, f.depth, f.normal, f.glossy_albedo, f.roughness, atlas={}, tables={})
    resolved, use = ratio_resolve(frame, n_r, tuple(full), screen, T, mode)
    albedo = T.Vector3f(dr.gather(type(f.glossy_albedo), f.glossy_albedo, idx))
    out = dr.select(use, resolved * albedo, own)
    return T.Vector3f(*(dr.select(dr.isfinite(out[i]), out[i], 0.0) for i in range(3)))


@dr.syntax
def ratio_resolve(frame: KernelFrame, rays, samples, screen: Screen, T, mode):
    """Stachowiak's (2015) ratio-estimator spatial resolve of stochastic SSR, per traced pixel p:

        sum_j L_j f_p(l_j) / pdf_j(l_j)  /  sum_j f_p(l_j) / pdf_j(l_j)

    over the `rays` samples j of p and of its 8 neighbours (3x3 pixels), l_j the direction from
    p's surface point to sample j's hit (its ray direction when it missed), f_p = D G1(v) G1(l)
    / (4 n.v) p's GGX lobe without Fresnel, pdf_j the density the neighbour drew l_j with.
    The result times p's glossy albedo is p's reflection. Pixels of alpha 0 (a delta lobe: no
    neighbour's ray has weight) get no weight (the second output, False): they keep their own
    rays' estimate. `frame.lanes`: the traced pixels; `samples`: full-frame (pixel * rays + ray)
    arrays (radiance, direction, hit point, hit, pdf; pdf 0 = no sample)."""
    W = screen.width
    H = screen.height
    L_s, D_s, X_s, ok_s, pdf_s = samples
    s = surface(frame, screen, T)
    P, V, N, alpha = s.P, s.V, s.N, s.alpha
    ix = frame.lanes % T.UInt32(W)
    iy = frame.lanes // T.UInt32(W)
    wo = -V
    n_v = dr.maximum(dr.dot(N, wo), 1e-6)
    t_axis, b_axis = tangent_frame(N, T)
    wo_l = T.Vector3f(dr.dot(wo, t_axis), dr.dot(wo, b_axis), n_v)
    g1_o = 1.0 / (1.0 + smith_lambda(wo_l, alpha))
    Int32 = dr.int32_array_t(T.Float)
    # --- loop state ----------------------------------------------------------
    total = T.Vector3f(0.0)                   # sum of L_j f_p / pdf_j
    weight = T.Float(0.0)                     # sum of f_p / pdf_j
    j = T.UInt32(0)                           # sample index over the 3x3 pixels, 0 .. 9 rays - 1
    # -------------------------------------------------------------------------
    while dr.hint(j < 9 * rays, label="resolve", mode=mode):
        neighbour = j // rays                 # 0 .. 8, row-major over the 3x3 pixels
        qx = Int32(ix) + Int32(neighbour % 3) - 1
        qy = Int32(iy) + Int32(neighbour // 3) - 1
        inside = (qx >= 0) & (qx < Int32(W)) & (qy >= 0) & (qy < Int32(H))
        lane = (T.UInt32(qy) * T.UInt32(W) + T.UInt32(qx)) * rays + j % rays
        pdf = dr.gather(T.Float, pdf_s, lane, inside)
        use = inside & (pdf > 0)
        L = dr.gather(T.Vector3f, L_s, lane, use)
        d = dr.gather(T.Vector3f, D_s, lane, use)
        X = dr.gather(T.Vector3f, X_s, lane, use)
        hit = dr.gather(T.Bool, ok_s, lane, use)
        l_dir = exact.normalize(dr.select(hit, X - P, d))
        m = exact.normalize(l_dir + wo)
        n_l = dr.dot(N, l_dir)
        l_l = T.Vector3f(dr.dot(l_dir, t_axis), dr.dot(l_dir, b_axis), n_l)
        f = ggx_d(dr.dot(N, m), alpha) * g1_o / (1.0 + smith_lambda(l_l, alpha)) / (4.0 * n_v)
        w = dr.select(use & (n_l > 0) & dr.isfinite(f), f / dr.maximum(pdf, 1e-30), 0.0)
        total += w * L
        weight += w
        j += 1
    resolved = dr.select(weight > 0, total / dr.maximum(weight, 1e-30), 0.0)
    return resolved, alpha > 1e-3
