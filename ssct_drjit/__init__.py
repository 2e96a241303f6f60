"""ssct-eval: Screen Space Cone Tracing for glossy reflections on Dr.Jit, measured against Mitsuba.

Importing the package points Dr.Jit at a working libLLVM (>= 16) when DRJIT_LIBLLVM_PATH
is unset; nothing heavy is imported until a variant is chosen (`use_variant`).
"""
from .base import _llvm

_llvm.configure()

from .base.errors import SSCTError  # noqa: E402
from .base import variant as _variant  # noqa: E402
from .base.variant import choose_variant  # noqa: E402

PLUGINS = ("gbuffer.integrator", "reference.integrator")    # the Mitsuba integrators the stages define


def use_variant(requested: str | None = None):
    """Set the Mitsuba variant (once per process; `base.variant.use_variant`) and register the
    package's integrators with Mitsuba (`ssct_gbuffer`, `ssct_glossy`: a scene file may name
    them); returns `mi`."""
    mi = _variant.use_variant(requested)
    for name in PLUGINS:
        _variant.plugin_module(f"{__name__}.{name}")
    return mi

from .base.version import __version__  # noqa: E402


def load_gbuffer(path):
    """Read and validate a GBuffer EXR written by `ssct gbuffer` (see `gbuffer.load_gbuffer`)."""
    from .gbuffer import load_gbuffer as _load
    return _load(path)


# The stages' entry points, imported on first use (nothing heavy before a variant is chosen):
# `from ssct_drjit import load_scene, render_gbuffer, trace, TraceParams, get_reference, evaluate`,
# and a camera path's `render_path(FrameSpec, PathParams, TraceParams)`.
# `trace` is the stage's package, and calling it runs `trace.trace` (see trace/__init__.py; trace/frame.py runs a frame).
_LAZY = {"load_scene": "scenes", "render_gbuffer": "gbuffer", "TraceParams": "trace",
         "get_reference": "reference", "ReferenceParams": "reference", "evaluate": "measure.metrics",
         "render_probe": "probe", "load_probe": "probe", "ProbeParams": "probe",
         "PathParams": "paths", "render_path": "paths", "prepare_path": "paths", "score_path": "paths"}


# The root modules' old import paths (`ssct_drjit.metrics`, ...) before the package was grouped by
# role: importing one gives the module at its new place (the same module object).
MOVED = {m: f"{g}.{m}" for g, ms in {
    "base": ("_llvm", "llvm_target", "variant", "jit_types", "precision", "keys",
             "files", "exr", "errors", "exact"),
    "optics": ("brdf_table", "brdf_table_data", "lobes"),
    "measure": ("metrics", "budget", "temporal", "discontinuity", "video_quality", "frame_bench"),
    "ci": ("golden", "thresholds", "case_inputs", "render_check", "target_probe"),
    "outside": ("exchange", "gate")}.items() for m in ms}


class _OldPaths:
    """A meta path finder: `ssct_drjit.<old>` is the module `ssct_drjit.<group>.<old>`."""

    @staticmethod
    def find_spec(fullname, path=None, target=None):
        import importlib.util
        pkg, _, leaf = fullname.rpartition(".")
        if pkg != __name__ or leaf not in MOVED:
            return None
        return importlib.util.spec_from_loader(fullname, _OldPaths)

    @staticmethod
    def create_module(spec):
        return None

    @staticmethod
    def exec_module(module):
        import importlib
        import sys
        real = importlib.import_module(f"{__name__}.{MOVED[module.__name__.rpartition('.')[2]]}")
        sys.modules[module.__name__] = real       # the import statement returns this entry


def _install_old_paths():
    import sys
    if not any(f is _OldPaths for f in sys.meta_path):
        sys.meta_path.append(_OldPaths)


_install_old_paths()


def __getattr__(name):
    if name in _LAZY:
        import importlib
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'ssct_drjit' has no attribute {name!r}")


__all__ = ["SSCTError", "use_variant", "choose_variant", "load_gbuffer", "__version__", "trace", *_LAZY]
