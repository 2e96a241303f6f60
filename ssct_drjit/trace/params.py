"""Parameters and results of the `trace` stage (no Dr.Jit import: the numpy twin imports only this).

Units: view units (scene units along the camera's axes) for distances and the ray
parameter t, level-0 pixels for screen positions, radians for angles.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from ..base.errors import SSCTError
from ..gbuffer.settings import DEPTH_LAYERS as LAYERS   # TraceParams.layers
from ..base.jit_types import PRECISIONS
from ..prefilter.channels import DEPTH_FILTERS      # TraceParams.depth_filter  # noqa: F401
from ..prefilter.registry import PREFILTERS

MODES = ("symbolic", "evaluated")           # Dr.Jit loop modes (dr.hint(mode=...))
MARCHES = ("growing", "hiz")                # TraceParams.march
MARCH_ALIASES = {"seed": "growing"}         # names configs and rows may carry: read as their march
FALLBACKS = ("none", "probe")               # TraceParams.fallback
RESOLVES = ("none", "ratio")                # TraceParams.resolve
RAY_SAMPLINGS = ("random", "stratified")    # TraceParams.ray_sampling
MAX_RAYS = 64                               # TraceParams.rays: at most this many directions per pixel
MAX_SUB_CONES = 16                          # TraceParams.sub_cones: at most this many sub-cones per pixel
FILTERS = tuple(PREFILTERS)                 # TraceParams.filter: the pre-filters' names
CONE_MAPPING_NAMES = ("ggx-energy", "roughness")   # cones.CONE_MAPPINGS' names
MAX_CONE_ANGLE = math.pi / 4     # both cone mappings are clamped to this half-angle (radians)
GGX_ENERGY_SHARE = 0.5           # share of the GGX NDF's projected energy inside the "ggx-energy" cone
MIN_NORMAL_LENGTH = 1e-6         # shorter normals mark a pixel as not traced
MISS_UV = -1.0                   # hit_u / hit_v of pixels without a hit
REFINE_MIN_PX = 1.0 / 256.0      # the binary search stops once its step moves the projection less (pixels)
REFINE_MIN_DEPTH = 1.0 / 256.0   # ... and the ray's depth by less than this share of epsilon * z
MAX_SUB_STEPS = 64               # first_hit: the walk of a flagged step visits at most this many cells


def _registry():
    from .methods import registry
    return registry()


def _doc(text: str, choices: tuple[str, ...] | None = None, aliases: dict[str, str] | None = None) -> dict:
    """A field's help, its allowed values and the other names they are read under: the CLI flags
    and sweep keys come from them."""
    return {"help": text, "choices": choices, "aliases": aliases or {}}


@dataclass
class TraceParams:
    """Parameters of one SSCT run (defaults from the poster: 100 steps, growth 1.5, 30 refinements)."""
    max_steps: int = field(default=100, metadata=_doc("march steps per ray"))
    growth: float = field(default=1.5, metadata=_doc("step length factor per march step"))
    refine_steps: int = field(default=30, metadata=_doc("binary-search iterations after a crossing (at most)"))
    thickness: float = field(default=0.1, metadata=_doc("surface thickness, relative to the sampled depth"))
    epsilon: float = field(default=0.01, metadata=_doc("accept |z_ray - z_scene| < epsilon * z_scene at the refined hit"))
    edge_fade: float = field(default=0.1, metadata=_doc("fade-out border width, fraction of the screen width/height"))
    cone_mapping: str = field(default="ggx-energy", metadata=_doc("roughness -> cone half-angle", CONE_MAPPING_NAMES))
    max_distance: float | None = field(default=None, metadata=_doc("bound on the ray parameter t (view units); None = camera far clip"))
    initial_step_px: float = field(default=1.0, metadata=_doc("the first march step moves the projection by this many pixels"))
    filter: str = field(default="mip", metadata=_doc("pre-filter of depth, normals and colour", FILTERS))
    max_cone_angle: float = field(default=MAX_CONE_ANGLE, metadata=_doc("clamp of the cone half-angle (radians)"))
    levels: int | None = field(default=None, metadata=_doc("pre-filter levels to build (None = down to 1x1)"))
    max_rejections: int = field(default=4, metadata=_doc("rejected candidates after which a ray stops (0 = first candidate ends it)"))
    min_f0: float = field(default=0.0, metadata=_doc("skip: pixels with max(f0) <= min_f0 are not traced (0 = off)"))
    max_roughness: float | None = field(default=None, metadata=_doc("skip: pixels with roughness > max_roughness are not traced (None = off)"))
    precision: str = field(default="float32", metadata=_doc("Dr.Jit arithmetic of the march and pre-filter", PRECISIONS))
    first_hit: bool = field(default=True, metadata=_doc("growing march: re-march steps that may jump over an occluder (False: as written)"))
    march: str = field(default="growing", metadata=_doc("'growing': the poster's march, steps growing x growth, then bisection ('seed' is read as it); 'hiz': cell-by-cell min-depth pyramid walk", MARCHES, MARCH_ALIASES))
    method: str = field(default="ssct", metadata=_doc("tracing method: a name of the method registry (`ssct methods` lists them with their help; plug-ins: $SSCT_METHODS)"))
    rays: int = field(default=1, metadata=_doc("sssr: directions per pixel, sampled from the GGX distribution of visible normals"))
    sub_cones: int = field(default=4, metadata=_doc("ssct-subcones: sub-cones per pixel (GGX quadrature directions, each a cone of its share of the lobe)"))
    ray_seed: int = field(default=0, metadata=_doc("sssr: seed of the sampled directions"))
    ray_sampling: str = field(default="random", metadata=_doc("sssr: 'random' (each ray's two numbers independent) or 'stratified' (a pixel's rays jittered over a grid of equal strata of the lobe's sample square: the same mean, less noise)", RAY_SAMPLINGS))
    resolve: str = field(default="none", metadata=_doc("sssr: 'ratio' = Stachowiak's ratio-estimator spatial resolve over the 3x3 neighbours' rays", RESOLVES))
    fallback: str = field(default="none", metadata=_doc("what misses reflect: 'none' (black, as the poster) or 'probe' (the pre-filtered reflection probe, blended by 1 - confidence)", FALLBACKS))
    probe_parallax: bool = field(default=True, metadata=_doc("probe: correct lookup directions by the probe's distances (off: an infinitely distant probe)"))
    depth_filter: str = field(default="plain", metadata=_doc("depth pre-filter: 'plain' (averaged as the filter says, as the poster) or 'edge' (a footprint's depth is the mean of its nearest surface: no average across a depth discontinuity)", DEPTH_FILTERS))
    layers: int = field(default=1, metadata=_doc("depth layers the march reads: 1 (as the poster: `thickness` behind every surface) or 2 (layer 1 closes layer 0's slab where it is a back face; needs a GBuffer with layer1.* channels)"))

    def __post_init__(self):
        self.march = MARCH_ALIASES.get(self.march, self.march)

    def validate(self) -> "TraceParams":
        """Raise SSCTError naming the first bad parameter."""
        if int(self.max_steps) < 1:
            raise SSCTError(f"max_steps: must be >= 1, got {self.max_steps}")
        if not (self.growth >= 1.0 and math.isfinite(self.growth)):
            raise SSCTError(f"growth: must be a finite number >= 1, got {self.growth}")
        if int(self.refine_steps) < 0:
            raise SSCTError(f"refine_steps: must be >= 0, got {self.refine_steps}")
        if not (self.thickness >= 0 and math.isfinite(self.thickness)):
            raise SSCTError(f"thickness: must be a finite number >= 0, got {self.thickness}")
        if not (self.epsilon > 0 and math.isfinite(self.epsilon)):
            raise SSCTError(f"epsilon: must be a finite number > 0, got {self.epsilon}")
        if not (0 <= self.edge_fade <= 0.5):
            raise SSCTError(f"edge_fade: must lie in [0, 0.5], got {self.edge_fade}")
        if self.cone_mapping not in CONE_MAPPING_NAMES:
            raise SSCTError(f"cone_mapping: unknown mapping '{self.cone_mapping}', "
                            f"choose one of {', '.join(CONE_MAPPING_NAMES)}")
        if self.max_distance is not None and not (self.max_distance > 0):
            raise SSCTError(f"max_distance: must be > 0, got {self.max_distance}")
        if not (self.initial_step_px > 0 and math.isfinite(self.initial_step_px)):
            raise SSCTError(f"initial_step_px: must be a finite number > 0, got {self.initial_step_px}")
        if self.filter not in FILTERS:
            raise SSCTError(f"filter: unknown pre-filter '{self.filter}', choose one of {', '.join(FILTERS)}")
        if not (0 <= self.max_cone_angle < math.pi / 2):
            raise SSCTError(f"max_cone_angle: must lie in [0, pi/2), got {self.max_cone_angle}")
        if int(self.max_rejections) < 0:
            raise SSCTError(f"max_rejections: must be >= 0, got {self.max_rejections}")
        if self.levels is not None and int(self.levels) < 1:
            raise SSCTError(f"levels: must be >= 1, got {self.levels}")
        if not isinstance(self.first_hit, bool):
            raise SSCTError(f"first_hit: must be true or false, got {self.first_hit!r}")
        if self.march not in MARCHES:
            raise SSCTError(f"march: unknown march '{self.march}', choose one of {', '.join(MARCHES)}")
        from .methods import get, owners
        method = get(self.method)          # one line naming the known methods when unknown
        unknown = [k for k in method.settings if k not in self.field_names()]
        if unknown:
            raise SSCTError(f"method module {method.source}: SETTINGS names {', '.join(unknown)}, "
                            "not TraceParams fields")
        if isinstance(self.rays, bool) or not (1 <= int(self.rays) <= MAX_RAYS) or int(self.rays) != self.rays:
            raise SSCTError(f"rays: must be an integer in [1, {MAX_RAYS}], got {self.rays!r}")
        if isinstance(self.sub_cones, bool) or not (1 <= int(self.sub_cones) <= MAX_SUB_CONES) \
                or int(self.sub_cones) != self.sub_cones:
            raise SSCTError(f"sub_cones: must be an integer in [1, {MAX_SUB_CONES}], got {self.sub_cones!r}")
        if self.resolve not in RESOLVES:
            raise SSCTError(f"resolve: unknown resolve '{self.resolve}', choose one of {', '.join(RESOLVES)}")
        defaults = TraceParams()
        for k in sorted({k for m in _registry().values() for k in m.exclusive} - set(method.settings)):
            if getattr(self, k) != getattr(defaults, k):
                who = " or ".join(f"'{n}'" for n in owners(k))
                raise SSCTError(f"{k}: only method {who} reads it, not '{self.method}' "
                                f"(got {k}={getattr(self, k)!r})")
        if self.ray_sampling not in RAY_SAMPLINGS:
            raise SSCTError(f"ray_sampling: unknown sampling '{self.ray_sampling}', "
                            f"choose one of {', '.join(RAY_SAMPLINGS)}")
        if int(self.ray_seed) < 0:
            raise SSCTError(f"ray_seed: must be >= 0, got {self.ray_seed}")
        if self.fallback not in FALLBACKS:
            raise SSCTError(f"fallback: unknown fallback '{self.fallback}', choose one of {', '.join(FALLBACKS)}")
        if not isinstance(self.probe_parallax, bool):
            raise SSCTError(f"probe_parallax: must be true or false, got {self.probe_parallax!r}")
        if self.depth_filter not in DEPTH_FILTERS:
            raise SSCTError(f"depth_filter: unknown depth filter '{self.depth_filter}', "
                            f"choose one of {', '.join(DEPTH_FILTERS)}")
        if isinstance(self.layers, bool) or self.layers not in LAYERS:
            raise SSCTError(f"layers: must be 1 or 2, got {self.layers!r}")
        if self.layers > method.max_layers:
            raise SSCTError(f"layers: method '{self.method}' reads one depth layer, got layers={self.layers}")
        if self.precision not in PRECISIONS:
            raise SSCTError(f"precision: must be one of {', '.join(PRECISIONS)}, got {self.precision!r}")
        if not (math.isfinite(self.min_f0) and self.min_f0 >= 0):
            raise SSCTError(f"min_f0: must be a finite number >= 0, got {self.min_f0}")
        if self.max_roughness is not None and not (self.max_roughness >= 0):
            raise SSCTError(f"max_roughness: must be >= 0 or None, got {self.max_roughness}")
        return self

    def to_dict(self) -> dict:
        """The fields by name (all scalars and strings: a shallow copy is a copy)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    @classmethod
    def field_docs(cls) -> list[tuple[str, object, str, tuple | None]]:
        """(name, default, help, choices) of every field, in declaration order."""
        return [(f.name, f.default, f.metadata.get("help", ""), f.metadata.get("choices"))
                for f in fields(cls)]


@dataclass
class TraceResult:
    """Full-frame outputs of `trace` (numpy, row 0 = top) and how they were made."""
    reflection: np.ndarray    # HxWx3 reflected radiance added to the pixel (linear)
    confidence: np.ndarray    # HxW in [0, 1]; 0 = miss or not traced
    hit_u: np.ndarray         # HxW hit position, level-0 pixels (x right), MISS_UV where no hit
    hit_v: np.ndarray         # HxW hit position, level-0 pixels (y down), MISS_UV where no hit
    steps: np.ndarray         # HxW march steps taken (refinement not counted), 0 = not traced
    traced: np.ndarray        # HxW bool: pixel was traced
    params: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)   # seconds, see `trace`
    levels: int = 1           # pre-filter levels used (built, or of the shared pre-filter)
    levels_full: int = 1      # levels of the full pyramid (down to 1x1), for comparison
    levels_needed: int = 1    # levels the widest cone of the frame can reach (see `levels_needed`)
    refine_iterations: np.ndarray | None = None   # HxW binary-search iterations, all rounds (debug)
    reflection64: np.ndarray | None = None   # HxWx3 float64 reflection before the float32 cast (precision 'float64' only)

    @property
    def hit(self) -> np.ndarray:
        return self.confidence > 0
