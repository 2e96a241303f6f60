"""The workload `llvm_target.probe` runs under a target in a fresh process: one CI case of each
kind (`PROBE_CASES`: every method, the three pre-filters, both marches, the probe fallback's GGX
convolution, two layers) traced on the committed golden inputs, so a target whose kernels LLVM
cannot compile fails here, in its own process, and not inside a measurement.

    SSCT_LLVM_TARGET=NAME python -m ssct_drjit.ci.target_probe

Without the committed inputs (an installed package, no repository) one small kernel is run.
"""
from __future__ import annotations

PROBE_CASES = ("mirror-wall-medium-mip", "mirror-wall-medium-gaussian-hiz", "mirror-wall-medium-gaussian-pyramid",
               "mirror-wall-medium-mip-probe", "mirror-wall-medium-mip-sssr", "mirror-wall-medium-mip-edge",
               "mirror-wall-medium-mip-layers2")


def run() -> str:
    """Trace the probe cases (or one kernel); returns what ran, under which target."""
    from ..base import llvm_target
    from ..base.variant import use_variant
    mi = use_variant()
    from .golden import cases, inputs_file, trace_case
    if not inputs_file().is_file():
        import drjit as dr
        x = dr.arange(mi.Float, 1000)
        dr.eval(dr.sqrt(x) * dr.gather(mi.Float, x, mi.UInt32(x) // 2))
        return f"one kernel (no committed inputs) under {llvm_target.describe()}"
    chosen = [c for c in cases() if c.id in PROBE_CASES]
    for c in chosen:
        trace_case(c)
    return f"{len(chosen)} cases under {llvm_target.describe()}"


if __name__ == "__main__":
    print(run())
