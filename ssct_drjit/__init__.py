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


__all__ = ["SSCTError", "use_variant", "choose_variant", "load_gbuffer", "__version__"]
