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
    """Set the Mitsuba variant (once per process) and return `mi`; the stages register their
    plugins on use (`plugin_module`)."""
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
        _active = name
    return mi


_PLUGINS: dict[str, str] = {}       # plugin module name -> the variant it was registered under


def plugin_module(name: str):
    """A stage's Mitsuba plugin module (e.g. 'ssct_drjit.gbuffer.integrator'), imported for the
    active variant and its `register()` called once per variant: reloaded after a variant change,
    since its classes subclass the variant's `mi.SamplingIntegrator`. Each stage asks for its own
    plugin where it uses it, so this module imports no stage."""
    import importlib
    import sys
    if _active is None:
        use_variant()
    if _PLUGINS.get(name) == _active:
        return sys.modules[name]
    module = sys.modules.get(name)
    module = importlib.reload(module) if module is not None and name in _PLUGINS else importlib.import_module(name)
    module.register()
    _PLUGINS[name] = _active
    return module


def active_variant() -> str | None:
    return _active
