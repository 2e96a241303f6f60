"""Cone mappings: GGX alpha -> cone half-angle `cone_angle` (radians), one record per mapping
in two forms: on Dr.Jit Floats (`CONE_MAPPINGS`, the tracer's) and in numpy float64
(`HOST_CONE_MAPPINGS`, host-side measures)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import drjit as dr
import numpy as np

from ..base.errors import SSCTError
from ..base.settings import choice, setting
from .constants import CONE_MAPPING_NAMES, GGX_ENERGY_SHARE, MAX_CONE_ANGLE


@dataclass
class Settings:
    """The cone's settings (TraceParams fields): roughness -> half-angle, and its clamp (radians)."""
    cone_mapping: str = setting("ggx-energy", "roughness -> cone half-angle", CONE_MAPPING_NAMES, place=7)
    max_cone_angle: float = setting(MAX_CONE_ANGLE, "clamp of the cone half-angle (radians)", place=11)

    def check(self) -> None:
        choice("cone_mapping", self.cone_mapping, CONE_MAPPING_NAMES, "mapping")
        if not (0 <= self.max_cone_angle < math.pi / 2):
            raise SSCTError(f"max_cone_angle: must lie in [0, pi/2), got {self.max_cone_angle}")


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


def host_cone_roughness(alpha, max_angle=MAX_CONE_ANGLE) -> np.ndarray:
    """`cone_roughness` in numpy float64."""
    return np.clip(np.asarray(alpha, np.float64), 0.0, max_angle)


def host_cone_ggx_energy(alpha, max_angle=MAX_CONE_ANGLE) -> np.ndarray:
    """`cone_ggx_energy` in numpy float64."""
    p = GGX_ENERGY_SHARE
    return np.clip(2.0 * np.arctan(np.asarray(alpha, np.float64) * math.sqrt(p / (1.0 - p))), 0.0, max_angle)


CONE_MAPPINGS = {
    "ggx-energy": cone_ggx_energy,
    "roughness": cone_roughness,
}
HOST_CONE_MAPPINGS = {
    "ggx-energy": host_cone_ggx_energy,
    "roughness": host_cone_roughness,
}
assert tuple(CONE_MAPPINGS) == tuple(HOST_CONE_MAPPINGS) == CONE_MAPPING_NAMES


def cone_angle(mapping: str, alpha, max_angle=MAX_CONE_ANGLE):
    """The cone half-angle (radians) of GGX alpha under `mapping` (Dr.Jit Float)."""
    return CONE_MAPPINGS[mapping](alpha, max_angle)


def host_cone_angle(mapping: str, alpha, max_angle=MAX_CONE_ANGLE) -> np.ndarray:
    """`cone_angle` in numpy float64."""
    return HOST_CONE_MAPPINGS[mapping](alpha, max_angle)
