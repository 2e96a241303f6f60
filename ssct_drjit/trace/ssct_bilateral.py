"""SSCT whose hit colour keeps to the hit's surface: 'ssct-bilateral'.

The march, cone and fade are SSCT's (`ssct.cone`). At the accepted hit, the pre-filtered
colour's 8 trilinear taps are weighted by whether the pre-filtered depth at each texel lies
within EDGE_TOLERANCE (10%) of the ray's view depth there (`prefilter.lookup.sample_bilateral`),
so a far surface's colour in the footprint does not leak into a near hit (and the reverse);
where no tap qualifies, SSCT's colour. A hit on layer 1 (layers 2) reads layer 1's colour as SSCT does.
"""
from __future__ import annotations

import drjit as dr

from .. import prefilter as pf
from .ssct import cone, finish, lanes, prepare  # noqa: F401  (the method's interface)

NAME = "ssct-bilateral"
RANK = 2                     # its place in the registry (`ssct methods`)
HELP = "SSCT whose hit colour keeps to the texels at the hit's depth"
READS_CONES = True
MAX_LAYERS = 2


def label(s, short: bool = False) -> str:
    return f"bilateral ({s.filter})" if short else f"SSCT bilateral {s.filter}"



def bilateral_colour(pref, u, v, mip_level, ok, on1, layers: int, z_hit):
    """The hit's colour from the taps at its own depth (layer 0), layer 1's plain colour."""
    if layers == 2:
        return (pf.sample_bilateral(pref, "direct", u, v, mip_level, z_hit, ok & ~on1)
                + pf.sample(pref, "direct1", u, v, mip_level, ok & on1))
    return pf.sample_bilateral(pref, "direct", u, v, mip_level, z_hit, ok)


def kernel(frame, screen, opaque, shape, extra=None, mark=None, key: str = "") -> tuple:
    """`ssct.kernel` with `bilateral_colour` at the hit."""
    return cone(frame, screen, opaque, shape, mark, bilateral_colour)


frozen = dr.freeze(kernel, warn_after=1000)
