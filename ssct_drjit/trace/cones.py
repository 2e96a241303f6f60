"""Cone mappings: GGX alpha -> cone half-angle `cone_angle` (radians), on Dr.Jit Floats."""
from __future__ import annotations

import math

import drjit as dr

from .params import CONE_MAPPING_NAMES, GGX_ENERGY_SHARE, MAX_CONE_ANGLE


def cone_roughness(alpha, max_angle=MAX_CONE_ANGLE):
    """Cone half-angle (radians) = GGX alpha, clamped to [0, max_angle] (Dr.Jit Float)."""
    return dr.clip(alpha, 0.0, max_angle)


def cone_ggx_energy(alpha, max_angle=MAX_CONE_ANGLE):
    """Half-angle (radians) of the reflected lobe holding GGX_ENERGY_SHARE of the NDF's projected energy.

    For GGX the share of microfacet normals within theta_h of n is
    P(theta_h) = tan^2 theta_h / (alpha^2 + tan^2 theta_h), so
    theta_h = atan(alpha sqrt(p / (1 - p))); reflecting about such normals
    spreads the mirror direction by ~2 theta_h. Clamped to [0, max_angle].
    """
    p = GGX_ENERGY_SHARE
    theta_h = dr.atan(alpha * math.sqrt(p / (1.0 - p)))
    return dr.clip(2.0 * theta_h, 0.0, max_angle)


CONE_MAPPINGS = {
    "ggx-energy": cone_ggx_energy,
    "roughness": cone_roughness,
}
assert tuple(CONE_MAPPINGS) == CONE_MAPPING_NAMES
