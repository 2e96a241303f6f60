"""The tracer's constants (no Dr.Jit): what its kernels and the numpy twin share, below every
part that declares settings (`params` composes those)."""
from __future__ import annotations

import math

MODES = ("symbolic", "evaluated")           # Dr.Jit loop modes (dr.hint(mode=...))
CONE_MAPPING_NAMES = ("ggx-energy", "roughness")   # cones.CONE_MAPPINGS' names
MAX_CONE_ANGLE = math.pi / 4     # both cone mappings are clamped to this half-angle (radians)
GGX_ENERGY_SHARE = 0.5           # share of the GGX NDF's projected energy inside the "ggx-energy" cone
MIN_NORMAL_LENGTH = 1e-6         # shorter normals mark a pixel as not traced
MISS_UV = -1.0                   # hit_u / hit_v of pixels without a hit
REFINE_MIN_PX = 1.0 / 256.0      # the binary search stops once its step moves the projection less (pixels)
REFINE_MIN_DEPTH = 1.0 / 256.0   # ... and the ray's depth by less than this share of epsilon * z
MAX_SUB_STEPS = 64               # first_hit: the walk of a flagged step visits at most this many cells
