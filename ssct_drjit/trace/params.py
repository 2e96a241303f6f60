"""The `trace` stage's parameters, `TraceParams`: composed of the settings each part declares
beside its code (`base.settings.compose`), and its results, `TraceResult`.

The parts: the march (`march.Settings`), the screen's edge fade (`screen.Settings`), the cone
(`cones.Settings`), the pre-filter (`prefilter.registry.Settings`), the skips (`skips.Settings`),
the precision (here), the method (`methods.Settings`), each built-in method's own settings
(its file's `Settings`, e.g. `sssr.Settings`, `ssct_subcones.Settings`), the fallback
(`fallback.Settings`) and the depth layers (`upload.Settings`). Each field keeps its flat name
and its place, so configs, rows, flags and docs read as before; `validate` runs each part's
`check`, then the checks that span parts. Units: view units (scene units along the camera's
axes) for distances and the ray parameter t, level-0 pixels for screen positions, radians for
angles.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass, field, fields

import numpy as np

from ..base.errors import SSCTError
from ..base.jit_types import PRECISIONS, check_precision
from ..base.settings import compose, part_of, setting
from ..prefilter.channels import DEPTH_FILTERS  # noqa: F401  (TraceParams.depth_filter's choices)
from ..prefilter.registry import PREFILTERS
from ..prefilter.registry import Settings as PrefilterSettings
from . import methods as _methods
from .cones import Settings as ConeSettings
from .constants import (CONE_MAPPING_NAMES, GGX_ENERGY_SHARE, MAX_CONE_ANGLE, MAX_SUB_STEPS,  # noqa: F401
                        MIN_NORMAL_LENGTH, MISS_UV, MODES, REFINE_MIN_DEPTH, REFINE_MIN_PX)
from .fallback import FALLBACKS, Settings as FallbackSettings  # noqa: F401
from .march import MARCH_ALIASES, MARCHES, Settings as MarchSettings  # noqa: F401
from .screen import Settings as ScreenSettings
from .skips import Settings as SkipSettings
from .upload import LAYERS, Settings as LayerSettings  # noqa: F401

FILTERS = tuple(PREFILTERS)                 # TraceParams.filter: the pre-filters' names


@dataclass
class FrameSettings:
    """The arithmetic of the whole trace (a TraceParams field)."""
    precision: str = setting("float32", "Dr.Jit arithmetic of the march and pre-filter", PRECISIONS, place=16)

    def check(self) -> None:
        check_precision(self.precision)


def _method_parts() -> tuple:
    """The built-in methods' own `Settings` classes (`methods.builtin_modules`), by rank."""
    mods = [importlib.import_module(f"{__package__}.{name}") for name in _methods.BUILTIN]
    return tuple(m.Settings for m in mods if hasattr(m, "Settings"))


PARTS = (MarchSettings, ScreenSettings, ConeSettings, PrefilterSettings, SkipSettings, FrameSettings,
         _methods.Settings, *_method_parts(), FallbackSettings, LayerSettings)
# the constants of the built-in methods' settings, where the rest of the package reads them
from .sssr import MAX_RAYS, RAY_SAMPLINGS, RESOLVES  # noqa: E402,F401
from .ssct_subcones import MAX_SUB_CONES  # noqa: E402,F401


def _post_init(self):
    """A value spelt by an old name (a field's `aliases`, e.g. march 'seed') reads as its name now."""
    for f in fields(self):
        aliases = f.metadata.get("aliases")
        if aliases and isinstance(getattr(self, f.name), str):
            setattr(self, f.name, aliases.get(getattr(self, f.name), getattr(self, f.name)))


def _validate(self):
    """Raise SSCTError naming the first bad parameter: each part's check, then those that span
    parts (a method's own settings, which other methods leave at their defaults, its layers)."""
    for part in PARTS:
        part_of(part, self).check()
    from .methods import get, owners, registry
    method = get(self.method)
    unknown = [k for k in method.settings if k not in self.field_names()]
    if unknown:
        raise SSCTError(f"method module {method.source}: its settings name {', '.join(unknown)}, "
                        "not TraceParams fields")
    defaults = type(self)()
    for k in sorted({k for m in registry().values() for k in m.exclusive} - set(method.settings)):
        if getattr(self, k) != getattr(defaults, k):
            who = " or ".join(f"'{n}'" for n in owners(k))
            raise SSCTError(f"{k}: only method {who} reads it, not '{self.method}' "
                            f"(got {k}={getattr(self, k)!r})")
    if self.layers > method.max_layers:
        raise SSCTError(f"layers: method '{self.method}' reads one depth layer, got layers={self.layers}")
    return self


def _to_dict(self) -> dict:
    """The fields by name (all scalars and strings: a shallow copy is a copy)."""
    return {f.name: getattr(self, f.name) for f in fields(self)}


@classmethod
def _field_names(cls) -> tuple[str, ...]:
    return tuple(f.name for f in fields(cls))


@classmethod
def _field_docs(cls) -> list[tuple[str, object, str, tuple | None]]:
    """(name, default, help, choices) of every field, in declaration order."""
    return [(f.name, f.default, f.metadata.get("help", ""), f.metadata.get("choices")) for f in fields(cls)]


TraceParams = compose("TraceParams", PARTS, __name__, {
    "__doc__": "Parameters of one trace: the parts' settings, flat (defaults from the poster: 100 steps, "
               "growth 1.5, 30 refinements).",
    "__post_init__": _post_init, "validate": _validate, "to_dict": _to_dict,
    "field_names": _field_names, "field_docs": _field_docs})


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
