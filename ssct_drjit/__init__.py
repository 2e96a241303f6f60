"""ssct-eval: Screen Space Cone Tracing for glossy reflections on Dr.Jit, measured against Mitsuba.

Importing the package points Dr.Jit at a working libLLVM (>= 16) when DRJIT_LIBLLVM_PATH
is unset; nothing heavy is imported until a variant is chosen (`use_variant`).
"""
from . import _llvm

_llvm.configure()

from .errors import SSCTError  # noqa: E402
from .variant import use_variant, choose_variant  # noqa: E402

__version__ = "0.1.0"


def load_gbuffer(path):
    """Read and validate a GBuffer EXR written by `ssct gbuffer` (see `gbuffer.load_gbuffer`)."""
    from .gbuffer import load_gbuffer as _load
    return _load(path)


# The stages' entry points, imported on first use (nothing heavy before a variant is chosen):
# `from ssct_drjit import load_scene, render_gbuffer, trace, TraceParams, get_reference, evaluate`,
# and a camera path's `render_path(FrameSpec, PathParams, TraceParams)`.
# `trace` is the stage's package, and calling it runs `trace.trace` (see trace/__init__.py; trace/frame.py runs a frame).
_LAZY = {"load_scene": "scenes", "render_gbuffer": "gbuffer", "TraceParams": "trace",
         "get_reference": "reference", "ReferenceParams": "reference", "evaluate": "metrics",
         "render_probe": "probe", "load_probe": "probe", "ProbeParams": "probe",
         "PathParams": "paths", "render_path": "paths", "prepare_path": "paths", "score_path": "paths"}


def __getattr__(name):
    if name in _LAZY:
        import importlib
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'ssct_drjit' has no attribute {name!r}")


__all__ = ["SSCTError", "use_variant", "choose_variant", "load_gbuffer", "__version__", "trace", *_LAZY]
