"""The MIP pre-filter's device builds: a box-filtered pyramid, like hardware MIP generation.

Level 0 is the HxW input; each texel of level k+1 is the mean of the in-bounds texels of its
2x2 block in level k (`levels.reduce_levels`; on an odd edge the block holds 2 or 1 texels).
Level k's texels are 2^k level-0 pixels wide, texel (i, j) centred at level-0 pixel
((j + 0.5) 2^k, (i + 0.5) 2^k); for odd sizes the last row / column reaches past the image edge
by less than 2^k pixels (lookups clamp to the edge texel). Both builds compute in Float64 and
round once into the atlas: bitwise their host float64 twins (`build_mip`, `build_mip_edge` in
`ssct_drjit.testing.numpy_prefilter`). The edge build (depth_filter 'edge', a depth channel's
(pre, cov) planes) keeps the plain mean coverage and averages the depth of the children in
the nearest covered child's cluster (`cluster.nearest_cluster`).
"""
from __future__ import annotations

from ..base.jit_types import jit_types
from .cluster import DrOps, check_depth_planes, nearest_cluster, tap_depth
from .levels import mip_texel_size, reduce_levels_steps, run_steps
from .record import BASELINE, FilterMethod


def _in_bounds(my, mx):
    """Float64 count of a 2x2 block's in-bounds children: (1 + my) (1 + mx)."""
    F = jit_types("float64")
    return (1.0 + F.Float(my)) * (1.0 + F.Float(mx))


def _box_mean(t, n):
    """The mean of a block's four children t (those outside read 0), n of them in bounds."""
    return (t[0] + t[1] + t[2] + t[3]) / n


def _mean_2x2(taps, my, mx):
    """Each plane's mean of its in-bounds children."""
    n = _in_bounds(my, mx)
    return [_box_mean(t, n) for t in taps]


def _cluster_mean_2x2(taps, my, mx):
    """(pre, cov) of the edge filter: coverage the plain mean, depth the mean of the children in
    the nearest covered child's cluster."""
    import drjit as dr
    ops = DrOps()
    pres, covs = taps
    n = _in_bounds(my, mx)
    cov = _box_mean(covs, n)
    zs = [tap_depth(pp, cc, ops) for pp, cc in zip(pres, covs)]
    num, den, full = nearest_cluster([z for z, _ in zs], [m for _, m in zs], pres, covs,
                                     [0, 1, 2, 3], ops)
    pre = dr.select(full, num / n, (num / dr.select(den > 0, den, 1.0)) * cov)
    return [pre, cov]


def mip_steps(arrs: list, h: int, w: int, levels: int, T):
    """MIP atlas (T.Float, components interleaved) of C flat planes of h * w texels (T.Float),
    as steps (`levels.run_steps`)."""
    F = jit_types("float64")
    return reduce_levels_steps([F.Float(a) for a in arrs], h, w, levels, _mean_2x2, T)


def mip_edge_steps(arrs: list, h: int, w: int, levels: int, T):
    """Edge-aware MIP atlas (T.Float) of a depth channel's two flat planes (pre, cov), as steps."""
    check_depth_planes(arrs)
    F = jit_types("float64")
    return reduce_levels_steps([F.Float(a) for a in arrs], h, w, levels, _cluster_mean_2x2, T)


def mip_device(arrs: list, h: int, w: int, levels: int, T):
    """`mip_steps`, run."""
    return run_steps(mip_steps(arrs, h, w, levels, T))


def mip_edge_device(arrs: list, h: int, w: int, levels: int, T):
    """`mip_edge_steps`, run."""
    return run_steps(mip_edge_steps(arrs, h, w, levels, T))


RECORDS = (FilterMethod(
    "mip", "MIP", 0, mip_texel_size, lambda k: 0.0 if k == 0 else 2.0 ** (k - 1),
    texels=lambda w, h, levels: w * h * 4.0 / 3.0,
    device=mip_device, edge_device=mip_edge_device, steps=mip_steps, edge_steps=mip_edge_steps,
    role=BASELINE),)
