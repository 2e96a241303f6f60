"""The edge-aware depth filter's reduction: the mean depth of one cluster of weighted taps.

A set of taps (z_i, weight_i, coverage_i) of a depth channel's (pre, cov) planes reduces to
coverage = the plain weighted mean of coverage (the sky rule stays plain's, bitwise) and
depth = the weight_i * coverage_i weighted mean over one cluster: the covered taps with
z_ref / (1 + EDGE_TOLERANCE) <= z_i <= z_ref (1 + EDGE_TOLERANCE), a band of relative depth
(z_ref = 2 m keeps the taps from 1.82 to 2.2 m); the result is stored as (depth * coverage,
coverage) like plain's. Where the cluster holds every covered tap (no edge in the footprint)
the result is plain's, bitwise. z_ref is chosen by the caller:
- MIP build (`mip.mip_edge_device`): the nearest covered child of each 2x2 block, as a
  min-depth Hi-Z keeps it: an occluder grows by up to one texel per coarser level and never
  vanishes; a floor whose depth varies by more than 10% across a coarse texel splits into
  clusters (its depth biased toward the near side);
- Gaussian build (`gaussian.gaussian_edge_device`), each separable pass: the centre tap's
  depth (the nearest covered tap where the centre is sky), a bilateral filter around the
  texel's own surface;
- lookups (`lookup.sample`, 8 trilinear taps): with a `guide` (the ray's depth where its step
  starts), the nearest tap depth at or behind guide / (1 + EDGE_TOLERANCE), the farthest tap
  where none is: the first surface of the footprint the ray can still reach; without a guide,
  the nearest tap.
`nearest_cluster` is written once for numpy (`NpOps`: the host twins in
`ssct_drjit.testing.numpy_prefilter`) and Dr.Jit (`DrOps`: device builds and lookups).
"""
from __future__ import annotations

import numpy as np

from ..base.errors import SSCTError

EDGE_TOLERANCE = 0.1        # edge filter: relative depth band of the nearest cluster


class NpOps:
    """The few array operations `nearest_cluster` needs, for numpy (host twins)."""
    select = staticmethod(np.where)
    minimum = staticmethod(np.minimum)
    abs = staticmethod(np.abs)
    maximum = staticmethod(np.maximum)
    inf = np.inf


class DrOps:
    """The same for Dr.Jit (device builds and lookups)."""

    def __init__(self):
        import drjit as dr
        self.select, self.minimum, self.inf = dr.select, dr.minimum, dr.inf
        self.abs, self.maximum = dr.abs, dr.maximum


def nearest_cluster(z, covered, wpre, wcov, ref, xp, fallback=None, guide=None):
    """The edge filter's reduction of weighted depth taps (one list entry per tap).

    z[j]: the tap's depth (pre / cov; any value where not `covered[j]`), covered[j]: the tap
    counts (weight * coverage > 0), wpre[j] / wcov[j]: weight * pre and weight * cov.
    z_ref = min z over the `ref` taps that are covered (none covered: over `fallback`, if
    given); the cluster is the covered taps with z_ref / (1 + EDGE_TOLERANCE) <= z <=
    z_ref (1 + EDGE_TOLERANCE) (the lower bound only binds where `ref` is not every tap: the
    Gaussian's centre tap). Returns (num, den, full): sums of wpre and wcov over the
    cluster (in tap order, so where the cluster holds every covered tap they are bitwise the
    plain sums) and whether it does (`full`: then the plain result is the edge result).
    `guide` (a lookup's query depth: where the ray's step starts): z_ref is instead the nearest
    covered tap depth at or behind guide / (1 + EDGE_TOLERANCE) (the farthest tap where none
    is), so the cluster is the first surface of the footprint the ray can still reach.
    `xp`: `NpOps` or a `DrOps()`.
    """
    zz = [xp.select(m, zj, xp.inf) for zj, m in zip(z, covered)]

    def zmin(idx):
        out = zz[idx[0]]
        for i in idx[1:]:
            out = xp.minimum(out, zz[i])
        return out

    zref = zmin(ref)
    if fallback is not None:
        zref = xp.select(zref < xp.inf, zref, zmin(fallback))
    if guide is not None:
        # the first surface at or behind the query: the nearest tap depth >= guide / (1 + tol)
        # (a query just behind a surface, inside its band, keeps it); none: the farthest tap
        lo = guide / (1.0 + EDGE_TOLERANCE)
        first = far = None
        for zj, m in zip(zz, covered):
            cand = xp.select(zj >= lo, zj, xp.inf)
            first = cand if first is None else xp.minimum(first, cand)
            zf = xp.select(m, zj, 0.0)
            far = zf if far is None else xp.maximum(far, zf)
        zref = xp.select(first < xp.inf, first, xp.select(zref < xp.inf, far, zref))
    hi = zref * (1.0 + EDGE_TOLERANCE)
    num = den = full = None
    for j in range(len(z)):
        inn = covered[j] & (zz[j] <= hi) & (zz[j] * (1.0 + EDGE_TOLERANCE) >= zref)
        p = xp.select(inn, wpre[j], 0.0)
        c = xp.select(inn, wcov[j], 0.0)
        f = inn | ~covered[j]
        num = p if num is None else num + p
        den = c if den is None else den + c
        full = f if full is None else full & f
    return num, den, full


def tap_depth(pre, cov, xp):
    """pre / cov of a tap where cov > 0 (the division guarded: no 0/0), else +inf; and the
    mask cov > 0."""
    m = cov > 0
    return xp.select(m, pre / xp.select(m, cov, 1.0), xp.inf), m


def check_depth_planes(arrs: list) -> None:
    """The edge builds take a depth channel's two planes (pre, cov); raise SSCTError otherwise."""
    if len(arrs) != 2:
        raise SSCTError(f"channels: the edge depth filter takes (pre, cov) planes, got {len(arrs)}")
