"""The one place that decides which Mitsuba/Dr.Jit variant runs."""
from __future__ import annotations

import os

from . import _llvm
from .errors import SSCTError

DEFAULT_VARIANT = "llvm_ad_rgb"
SUPPORTED = ("llvm_ad_rgb", "cuda_ad_rgb")
ENV_VAR = "SSCT_VARIANT"

_active: str | None = None


def choose_variant(requested: str | None = None) -> str:
    """`requested` (e.g. from --variant), else $SSCT_VARIANT, else llvm_ad_rgb."""
    name = requested or os.environ.get(ENV_VAR) or DEFAULT_VARIANT
    if name not in SUPPORTED:
        raise SSCTError(f"unknown variant '{name}': choose one of {', '.join(SUPPORTED)}")
    return name


def use_variant(requested: str | None = None):
    """Set the Mitsuba variant (once per process), register the package's plugins, return `mi`."""
    global _active
    name = choose_variant(requested)
    if _active == name:                 # the per-call path (every stage asks): no file checks
        import mitsuba as mi
        return mi
    if name.startswith("llvm"):
        try:
            _llvm.select_libllvm()
        except _llvm.LLVMNotFound as e:
            raise SSCTError(str(e)) from None
    import drjit as dr
    import mitsuba as mi

    if _active != name:
        try:
            mi.set_variant(name)
        except Exception as e:  # noqa: BLE001 - mitsuba raises plain errors
            raise SSCTError(f"variant '{name}' is not available here ({e}); "
                            f"use --variant {DEFAULT_VARIANT}") from None
        if name.startswith("llvm"):
            from . import llvm_target
            llvm_target.apply()          # $SSCT_LLVM_TARGET, before any kernel of ours
        # CompressLoops breaks evaluated @dr.syntax loops (measured): keep it off.
        dr.set_flag(dr.JitFlag.CompressLoops, False)
        import importlib
        from ..gbuffer import integrator as gbuffer_integrator
        from ..reference import integrator as reference_integrator
        for module in (gbuffer_integrator, reference_integrator):
            if _active is not None:
                # its classes subclass the previous variant's mi.SamplingIntegrator
                module = importlib.reload(module)
            module.register()
        _active = name
    return mi


def active_variant() -> str | None:
    return _active
